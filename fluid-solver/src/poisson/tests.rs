use super::*;
use crate::boundary::FaceBc;
use crate::rng::SplitMix64;

fn bc_of(p: Pair) -> [FaceBc; 2] {
    let n = FaceBc::FreeSlip;
    let d = FaceBc::Outflow;
    match p {
        Pair::PP => [FaceBc::Periodic; 2],
        Pair::NN => [n, n],
        Pair::DD => [d, d],
        Pair::ND => [n, d],
        Pair::DN => [d, n],
        Pair::DDf => unreachable!("no pressure condition gives DST-I"),
    }
}

/// 7-point Laplacian of `phi` (ghosts filled) at interior cells, as a no-ghost array.
fn laplacian(grid: &Grid, phi: &Field) -> Vec<f64> {
    let [nx, ny, nz] = grid.n;
    let mut out = Vec::with_capacity(nx * ny * nz);
    let i2 = grid.inv_d.map(|v| v * v);
    for k in 0..nz as isize {
        for j in 0..ny as isize {
            for i in 0..nx as isize {
                let c = phi.at(grid, i, j, k);
                let l = (phi.at(grid, i + 1, j, k) - 2.0 * c + phi.at(grid, i - 1, j, k)) * i2[0]
                    + (phi.at(grid, i, j + 1, k) - 2.0 * c + phi.at(grid, i, j - 1, k)) * i2[1]
                    + (phi.at(grid, i, j, k + 1) - 2.0 * c + phi.at(grid, i, j, k - 1)) * i2[2];
                out.push(l);
            }
        }
    }
    out
}

fn check(n: [usize; 3], pairs: [Pair; 3], chunks: usize) {
    let faces = pairs.map(bc_of);
    let bc = Boundary::new(faces);
    let grid = Grid::new(n, [1.0, 1.3, 0.7], bc.periodic());
    let mut ps = Poisson::new(&grid, &bc, chunks);
    let mut rng = SplitMix64::new(42 + n[0] as u64 * 7 + n[2] as u64);
    let mut rhs: Vec<f64> = (0..grid.cells()).map(|_| rng.uniform() - 0.5).collect();
    if ps.singular {
        let mean = rhs.iter().sum::<f64>() / rhs.len() as f64;
        rhs.iter_mut().for_each(|v| *v -= mean);
    }
    ps.rhs.copy_from_slice(&rhs);
    ps.solve();
    let mut phi = Field::zeros(&grid, crate::grid::Location::Center);
    ps.copy_to(&grid, &mut phi);
    bc.fill_pressure(&grid, &mut phi);
    let lap = laplacian(&grid, &phi);
    let scale = rhs.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    let err = lap
        .iter()
        .zip(&rhs)
        .fold(0.0f64, |m, (a, b)| m.max((a - b).abs()));
    assert!(
        err <= 1e-12 * scale * grid.inv_d[0].powi(0),
        "n={n:?} pairs={pairs:?}: max |lap phi - rhs| = {err:e} (scale {scale:e})"
    );
}

const ALL: [Pair; 5] = [Pair::PP, Pair::NN, Pair::DD, Pair::ND, Pair::DN];

#[test]
fn exact_for_every_pair_in_x_and_z() {
    for &px in &ALL {
        for &pz in &ALL {
            check([7, 5, 11], [px, Pair::PP, pz], 2);
            check([13, 4, 6], [px, Pair::NN, pz], 1);
        }
    }
}

#[test]
fn exact_for_every_pair_in_y() {
    for &py in &ALL {
        for &pz in &[Pair::PP, Pair::NN, Pair::ND] {
            check([6, 11, 9], [Pair::PP, py, pz], 3);
            check([5, 7, 2], [Pair::DD, py, pz], 1);
        }
    }
}

#[test]
fn exact_on_degenerate_sizes() {
    for &p in &ALL {
        check([1, 3, 1], [Pair::PP, p, p], 1);
        check([2, 1, 2], [p, Pair::PP, p], 2);
        check([3, 2, 1], [p, p, Pair::PP], 1);
    }
}

#[test]
fn eigenvalues_match_the_second_difference_for_each_pair() {
    // The transform's basis vector m, put through the 3-point stencil with the pair's ghost
    // rule, is lambda_m times itself: checked by transforming a single-mode line.
    for &p in ALL.iter().chain(&[Pair::DDf]) {
        for n in [1usize, 2, 5, 8, 13, 30] {
            let t = LineTransform::new(p, n);
            let mut s = t.scratch();
            let lam = eigenvalues::eigenvalues(p, n);
            for m in 0..n {
                let mut e = vec![0.0; n];
                e[m] = 1.0;
                t.inverse(&mut e, &mut s);
                let (lo, hi) = match p {
                    Pair::PP => (e[n - 1], e[0]),
                    Pair::NN => (e[0], e[n - 1]),
                    Pair::DD => (-e[0], -e[n - 1]),
                    Pair::ND => (e[0], -e[n - 1]),
                    Pair::DN => (-e[0], e[n - 1]),
                    Pair::DDf => (0.0, 0.0),
                };
                let scale = e.iter().fold(0.0f64, |a, v| a.max(v.abs()));
                // rustdct's DST-I of 30 runs an FFT of 62 = 2 x 31 (a prime factor): about
                // 5e-13 relative, where the other plans give 1e-14.
                let tol = if p == Pair::DDf { 1e-11 } else { 1e-12 };
                for i in 0..n {
                    let l = if i == 0 { lo } else { e[i - 1] };
                    let r = if i == n - 1 { hi } else { e[i + 1] };
                    let d2 = l - 2.0 * e[i] + r;
                    assert!(
                        (d2 - lam[m] * e[i]).abs() <= tol * scale.max(1.0),
                        "{p:?} n={n} m={m} i={i}: {d2} vs {}",
                        lam[m] * e[i]
                    );
                }
            }
        }
    }
}

#[test]
fn every_line_transform_returns_its_input_times_its_norm() {
    let mut rng = SplitMix64::new(3);
    for &p in ALL.iter().chain(&[Pair::DDf]) {
        // 30 and 31: rustdct's FFT-based plans (it uses naive ones below 25).
        for n in [1usize, 2, 7, 30, 31] {
            let t = LineTransform::new(p, n);
            let mut s = t.scratch();
            let x: Vec<f64> = (0..n).map(|_| rng.uniform() - 0.5).collect();
            let mut y = x.clone();
            t.forward(&mut y, &mut s);
            t.inverse(&mut y, &mut s);
            for (a, b) in x.iter().zip(&y) {
                assert!((a * t.norm() - b).abs() < 1e-12, "{p:?} n={n}: {a} -> {b}");
            }
        }
    }
}
