//! The divergence, the projection and the pressure update (SPEC §1), as per-slab kernels.

use crate::diagnostics::{MaxAbs, max_or_nan};
use crate::field::{Field, Velocity};
use crate::grid::Grid;
use rayon::prelude::*;

/// `out[k][j][i] = factor * div u` at the interior cells (no ghosts in `out`):
/// `div u = (u_i - u_{i-1}) / dx + (v_j - v_{j-1}) / dy + (w_k - w_{k-1}) / dz`.
pub fn divergence_into(grid: &Grid, vel: &Velocity, factor: f64, out: &mut [f64]) {
    let [nx, ny, _] = grid.n;
    let st = grid.strides();
    let (sy, sz) = (st[1], st[2]);
    let [fx, fy, fz] = grid.inv_d.map(|d| d * factor);
    let (u, v, w) = (&vel.0[0].data[..], &vel.0[1].data[..], &vel.0[2].data[..]);
    out.par_chunks_mut(nx * ny).enumerate().for_each(|(k, o)| {
        for j in 0..ny {
            let m0 = grid.idx(0, j as isize, k as isize);
            let row = &mut o[j * nx..(j + 1) * nx];
            let (u0, uw) = (&u[m0..][..nx], &u[m0 - 1..][..nx]);
            let (v0, vs) = (&v[m0..][..nx], &v[m0 - sy..][..nx]);
            let (w0, wb) = (&w[m0..][..nx], &w[m0 - sz..][..nx]);
            for i in 0..nx {
                row[i] = (u0[i] - uw[i]) * fx + (v0[i] - vs[i]) * fy + (w0[i] - wb[i]) * fz;
            }
        }
    });
}

/// max over interior cells of |div u|.
pub fn divergence_max(grid: &Grid, vel: &Velocity) -> f64 {
    let [nx, ny, nz] = grid.n;
    let st = grid.strides();
    let (sy, sz) = (st[1], st[2]);
    let [fx, fy, fz] = grid.inv_d;
    let (u, v, w) = (&vel.0[0].data[..], &vel.0[1].data[..], &vel.0[2].data[..]);
    (0..nz)
        .into_par_iter()
        .map(|k| {
            let mut mx = 0.0f64;
            for j in 0..ny {
                let m0 = grid.idx(0, j as isize, k as isize);
                for m in m0..m0 + nx {
                    let d =
                        (u[m] - u[m - 1]) * fx + (v[m] - v[m - sy]) * fy + (w[m] - w[m - sz]) * fz;
                    // NaN propagates: a NaN divergence must fail the check.
                    mx = if d.abs() > mx || d.is_nan() {
                        d.abs()
                    } else {
                        mx
                    };
                }
            }
            mx
        })
        .reduce(
            || 0.0,
            |a, b| {
                if a.is_nan() || b.is_nan() {
                    f64::NAN
                } else {
                    a.max(b)
                }
            },
        )
}

/// The projection and the pressure update, fused:
/// `u += shift - gamma_r dt grad phi` on the interior faces `0..n` and `p += phi`.
/// `phi` must have its ghosts filled. `shift` is the uniform bulk-velocity correction.
///
/// With `scan`, also returns per component c the largest |u_c| over the interior points
/// `0..n` that [`crate::diagnostics::max_rate`] scans (NaN when a value is not finite): each
/// slab read again right after it is corrected, while it is still in the caches, in place of a
/// scan of the whole grid after the step. The boundary conditions filled afterwards change none
/// of those points' values: they write ghosts, and the boundary faces of walls, free slip and
/// inflow, which the correction leaves at their values (phi has a zero gradient across them),
/// so the maxima are those of the filled field (test
/// `the_limit_taken_in_the_correction_is_the_scans_on_every_boundary`).
pub fn correct(
    grid: &Grid,
    vel: &mut Velocity,
    p: &mut Field,
    phi: &Field,
    gamma_dt: f64,
    shift: [f64; 3],
    scan: bool,
) -> Option<[f64; 3]> {
    correct_impl(grid, vel, p, phi, gamma_dt, shift, false, scan)
}

/// [`correct`] swept over each slab as one contiguous run from (0, 0) to (nx-1, ny-1), so
/// that the x ghost columns between the rows are updated too (with finite junk): only for
/// fields whose x ghosts are all refilled afterwards, i.e. not when the lower x face is an
/// outflow (its normal velocity on face -1 is kept through the projection).
pub fn correct_sweep(
    grid: &Grid,
    vel: &mut Velocity,
    p: &mut Field,
    phi: &Field,
    gamma_dt: f64,
    shift: [f64; 3],
    scan: bool,
) -> Option<[f64; 3]> {
    correct_impl(grid, vel, p, phi, gamma_dt, shift, true, scan)
}

/// Rows a run of the correction that scans the velocity: 8 rows of 3 components of the
/// thesis grid's 256 cells are 49 kB, read again while in the first two caches.
const SCAN_ROWS: usize = 8;

#[allow(clippy::too_many_arguments)]
fn correct_impl(
    grid: &Grid,
    vel: &mut Velocity,
    p: &mut Field,
    phi: &Field,
    gamma_dt: f64,
    shift: [f64; 3],
    sweep: bool,
    scan: bool,
) -> Option<[f64; 3]> {
    let [nx, ny, nz] = grid.n;
    let st = grid.strides();
    let (sy, sz) = (st[1], st[2]);
    let slab = sz;
    let [gx, gy, gz] = grid.inv_d.map(|d| d * gamma_dt);
    let ph = &phi.data[..];
    let [u, v, w] = &mut vel.0;
    // Runs of rows: all of a slab's in one where `sweep` (the x ghosts between them too), or
    // row by row; while scanning, `SCAN_ROWS` rows a run, each run's rows read again right
    // after it is corrected (from the nearest caches).
    let rows = match (sweep, scan) {
        (false, _) => 1,
        (true, false) => ny,
        (true, true) => SCAN_ROWS,
    };
    let maxima = (
        u.data[slab..(nz + 1) * slab].par_chunks_mut(slab),
        v.data[slab..(nz + 1) * slab].par_chunks_mut(slab),
        w.data[slab..(nz + 1) * slab].par_chunks_mut(slab),
        p.data[slab..(nz + 1) * slab].par_chunks_mut(slab),
    )
        .into_par_iter()
        .enumerate()
        .map(|(k, (us, vs, ws, ps))| {
            let k0 = (k + 1) * slab;
            let mut acc = [MaxAbs::default(); 3];
            for j0 in (0..ny).step_by(rows) {
                let j1 = (j0 + rows).min(ny);
                // From (0, j0) to (nx - 1, j1 - 1) within the slab.
                let l0 = grid.idx(0, j0 as isize, -1);
                let len = grid.idx(nx as isize - 1, j1 as isize - 1, -1) + 1 - l0;
                let m0 = k0 + l0;
                let (c0, ce, cn, ct) = (
                    &ph[m0..][..len],
                    &ph[m0 + 1..][..len],
                    &ph[m0 + sy..][..len],
                    &ph[m0 + sz..][..len],
                );
                let us = &mut us[l0..][..len];
                let vs = &mut vs[l0..][..len];
                let ws = &mut ws[l0..][..len];
                let ps = &mut ps[l0..][..len];
                for i in 0..len {
                    let c = c0[i];
                    us[i] += shift[0] - gx * (ce[i] - c);
                    vs[i] += shift[1] - gy * (cn[i] - c);
                    ws[i] += shift[2] - gz * (ct[i] - c);
                    ps[i] += c;
                }
                if scan {
                    // The run's interior rows again, as max_rate reads them.
                    for j in 0..j1 - j0 {
                        let r = j * sy;
                        for (a, f) in acc.iter_mut().zip([&*us, &*vs, &*ws]) {
                            a.add(&f[r..r + nx]);
                        }
                    }
                }
            }
            acc.map(|a| a.value())
        })
        .reduce(
            || [0.0; 3],
            |a, b| std::array::from_fn(|c| max_or_nan(a[c], b[c])),
        );
    scan.then_some(maxima)
}

/// At a lower outflow face along `axis` the normal velocity (index -1) is part of the
/// projection: `u_{-1} -= gamma_r dt (phi_0 - phi_{-1}) / dx`.
pub fn correct_lower_face(grid: &Grid, f: &mut Field, phi: &Field, axis: usize, gamma_dt: f64) {
    let n = grid.n;
    let g = gamma_dt * grid.inv_d[axis];
    let st = grid.strides()[axis];
    for k in 0..n[2] as isize {
        for j in 0..n[1] as isize {
            for i in 0..n[0] as isize {
                let ijk = [i, j, k];
                if ijk[axis] != 0 {
                    continue;
                }
                let mut lo = ijk;
                lo[axis] = -1;
                let m = grid.idx(lo[0], lo[1], lo[2]);
                f.data[m] -= g * (phi.data[m + st] - phi.data[m]);
            }
        }
    }
}

/// The 7-point Laplacian of a centre field at (i, j, k) (ghosts filled).
#[inline]
pub fn laplacian_at(grid: &Grid, f: &Field, i: isize, j: isize, k: isize) -> f64 {
    let i2 = grid.inv_d.map(|v| v * v);
    let c = f.at(grid, i, j, k);
    (f.at(grid, i + 1, j, k) - 2.0 * c + f.at(grid, i - 1, j, k)) * i2[0]
        + (f.at(grid, i, j + 1, k) - 2.0 * c + f.at(grid, i, j - 1, k)) * i2[1]
        + (f.at(grid, i, j, k + 1) - 2.0 * c + f.at(grid, i, j, k - 1)) * i2[2]
}

/// `p += coef lap phi` on the interior cells (`phi`'s ghosts filled): the pressure update of
/// implicit diffusion, `p += phi - (gamma_r dt nu / 2) lap phi` (Brown, Cortez & Minion 2001;
/// CaNS's `updatep`), of which [`correct`] did the first part.
pub fn add_laplacian(grid: &Grid, p: &mut Field, phi: &Field, coef: f64) {
    let [nx, ny, nz] = grid.n;
    let st = grid.strides();
    let (sy, sz) = (st[1], st[2]);
    let i2 = grid.inv_d.map(|v| v * v * coef);
    let ph = &phi.data[..];
    p.data[sz..(nz + 1) * sz]
        .par_chunks_mut(sz)
        .enumerate()
        .for_each(|(k, ps)| {
            let k0 = (k + 1) * sz;
            for j in 0..ny {
                let l0 = grid.idx(0, j as isize, -1);
                let m0 = k0 + l0;
                let c = &ph[m0..][..nx];
                let (w, e) = (&ph[m0 - 1..][..nx], &ph[m0 + 1..][..nx]);
                let (s, n) = (&ph[m0 - sy..][..nx], &ph[m0 + sy..][..nx]);
                let (b, t) = (&ph[m0 - sz..][..nx], &ph[m0 + sz..][..nx]);
                let out = &mut ps[l0..][..nx];
                for i in 0..nx {
                    let c2 = 2.0 * c[i];
                    out[i] += (e[i] - c2 + w[i]) * i2[0]
                        + (n[i] - c2 + s[i]) * i2[1]
                        + (t[i] - c2 + b[i]) * i2[2];
                }
            }
        });
}
