//! The momentum predictor (SPEC §1), fused with the right-hand side:
//!
//! ```text
//! RHS(u) = -div(u u) + nu lap u
//! u*     = u + dt (alpha_r RHS^{r-1} + beta_r RHS^{r-2}) - gamma_r dt grad p + gamma_r dt f_drive
//! ```
//!
//! With implicit diffusion RHS is the convection alone and u* gets the explicit half of the
//! Crank-Nicolson viscous term, `gamma_r dt / 2 nu lap u` (see `diffusion`).
//!
//! Convection in CaNS's divergence form with products of averaged velocities (`mom_xyz_ad`),
//! energy-conserving on a uniform grid. Every face `0..n` of each component is computed (the
//! boundary faces of Dirichlet components are overwritten by the ghost fill afterwards).

use crate::field::Velocity;
use crate::grid::Grid;
use rayon::prelude::*;

/// The coefficients of one substep.
#[derive(Debug, Clone, Copy)]
pub struct PredictCoefs {
    /// dt alpha_r.
    pub dt_alpha: f64,
    /// dt beta_r.
    pub dt_beta: f64,
    /// gamma_r dt.
    pub gamma_dt: f64,
    /// The kinematic viscosity.
    pub nu: f64,
    /// The constant driving force per unit volume (SPEC's f_drive from a pressure gradient).
    pub force: [f64; 3],
    /// Implicit diffusion (`diffusion`): RHS is the convection alone, and u* gets
    /// `gamma_r dt / 2 nu lap u` (the explicit half of Crank-Nicolson) instead.
    pub implicit: bool,
}

/// Computes `u*` into `ustar` (interior) and stores the new RHS into `rhs` (which holds the
/// previous substep's RHS on entry). `vel` and `p` must have their ghosts filled.
pub fn predict(
    grid: &Grid,
    vel: &Velocity,
    p: &[f64],
    rhs: &mut Velocity,
    ustar: &mut Velocity,
    c: &PredictCoefs,
) {
    let [nx, ny, _nz] = grid.n;
    debug_assert!(nx >= 1 && ny >= 1);
    let st = grid.strides();
    let (sy, sz) = (st[1] as isize, st[2] as isize);
    let slab = st[2];
    let [idx, idy, idz] = grid.inv_d;
    let (qx, qy, qz) = (0.25 * idx, 0.25 * idy, 0.25 * idz);
    let (vx, vy, vz) = (c.nu * idx * idx, c.nu * idy * idy, c.nu * idz * idz);
    let (gx, gy, gz) = (c.gamma_dt * idx, c.gamma_dt * idy, c.gamma_dt * idz);
    let f = c.force.map(|f| f * c.gamma_dt);
    // visc is permuted per component: own axis first, then t1, t2 (see `row_impl`).
    let base = RowCoefs {
        dt_alpha: c.dt_alpha,
        dt_beta: c.dt_beta,
        visc: [vx, vy, vz],
        g: 0.0,
        f: 0.0,
        ex: if c.implicit { 0.0 } else { 1.0 },
        cn: if c.implicit { 0.5 * c.gamma_dt } else { 0.0 },
    };
    let (u, v, w) = (&vel.0[0].data[..], &vel.0[1].data[..], &vel.0[2].data[..]);
    let nz = grid.n[2];
    let [r0, r1, r2] = &mut rhs.0;
    let [s0, s1, s2] = &mut ustar.0;
    (
        s0.data[slab..(nz + 1) * slab].par_chunks_mut(slab),
        s1.data[slab..(nz + 1) * slab].par_chunks_mut(slab),
        s2.data[slab..(nz + 1) * slab].par_chunks_mut(slab),
        r0.data[slab..(nz + 1) * slab].par_chunks_mut(slab),
        r1.data[slab..(nz + 1) * slab].par_chunks_mut(slab),
        r2.data[slab..(nz + 1) * slab].par_chunks_mut(slab),
    )
        .into_par_iter()
        .enumerate()
        .for_each(|(k, (su, sv, sw, ru, rv, rw))| {
            let k0 = (k + 1) * slab;
            // The slab's interior rows and the x ghosts between them form one contiguous run
            // (from (0, 0) to (nx-1, ny-1)); it is swept in blocks of BLOCK points, so that
            // the 17 input streams are long (prefetch-friendly) and the three components'
            // shared inputs stay in L2 between the three kernels. The points on x ghost
            // columns get values too: u*'s ghosts are refilled right after the predictor, and
            // the RHS there is never read except by this same kernel at the same point.
            let run0 = grid.idx(0, 0, -1);
            let run1 = grid.idx(nx as isize - 1, ny as isize - 1, -1) + 1;
            let mut l0 = run0;
            while l0 < run1 {
                let len = BLOCK.min(run1 - l0);
                let g0 = (k0 + l0) as isize;
                // Fixed-length views: indexing them with i < len needs no bounds check.
                macro_rules! r {
                    ($a:expr, $o:expr) => {
                        &$a[(g0 + $o) as usize..][..len]
                    };
                }
                let ku = RowCoefs {
                    g: gx,
                    f: f[0],
                    ..base
                };
                let kv = RowCoefs {
                    g: gy,
                    f: f[1],
                    visc: [vy, vx, vz],
                    ..base
                };
                let kw = RowCoefs {
                    g: gz,
                    f: f[2],
                    visc: [vz, vx, vy],
                    ..base
                };
                // Component a's own stencil: centre, -/+ x, -/+ y, -/+ z; the two transverse
                // components at the four corners of the two fluxes; the pressure pair.
                let ru_rows = [
                    r!(u, 0),
                    r!(u, -1),
                    r!(u, 1),
                    r!(u, -sy),
                    r!(u, sy),
                    r!(u, -sz),
                    r!(u, sz),
                    r!(v, 0),
                    r!(v, 1),
                    r!(v, -sy),
                    r!(v, 1 - sy),
                    r!(w, 0),
                    r!(w, 1),
                    r!(w, -sz),
                    r!(w, 1 - sz),
                    r!(p, 0),
                    r!(p, 1),
                ];
                row(
                    &mut su[l0..][..len],
                    &mut ru[l0..][..len],
                    &ru_rows,
                    &ku,
                    [qx, qy, qz],
                );
                let rv_rows = [
                    r!(v, 0),
                    r!(v, -sy),
                    r!(v, sy),
                    r!(v, -1),
                    r!(v, 1),
                    r!(v, -sz),
                    r!(v, sz),
                    r!(u, 0),
                    r!(u, sy),
                    r!(u, -1),
                    r!(u, sy - 1),
                    r!(w, 0),
                    r!(w, sy),
                    r!(w, -sz),
                    r!(w, sy - sz),
                    r!(p, 0),
                    r!(p, sy),
                ];
                row(
                    &mut sv[l0..][..len],
                    &mut rv[l0..][..len],
                    &rv_rows,
                    &kv,
                    [qy, qx, qz],
                );
                let rw_rows = [
                    r!(w, 0),
                    r!(w, -sz),
                    r!(w, sz),
                    r!(w, -1),
                    r!(w, 1),
                    r!(w, -sy),
                    r!(w, sy),
                    r!(u, 0),
                    r!(u, sz),
                    r!(u, -1),
                    r!(u, sz - 1),
                    r!(v, 0),
                    r!(v, sz),
                    r!(v, -sy),
                    r!(v, sz - sy),
                    r!(p, 0),
                    r!(p, sz),
                ];
                row(
                    &mut sw[l0..][..len],
                    &mut rw[l0..][..len],
                    &rw_rows,
                    &kw,
                    [qz, qx, qy],
                );
                l0 += len;
            }
        });
}

/// Points per block of the predictor's sweep (32 KiB per input stream).
const BLOCK: usize = 4096;

/// Coefficients of one component's row kernel.
#[derive(Clone, Copy)]
struct RowCoefs {
    dt_alpha: f64,
    dt_beta: f64,
    /// nu / dx^2 along the component's own axis, then the two others (see `row`).
    visc: [f64; 3],
    /// gamma dt / dx along the component's axis.
    g: f64,
    /// gamma dt f_drive of the component.
    f: f64,
    /// The viscous term's weight in RHS: 1 explicit, 0 implicit.
    ex: f64,
    /// The viscous term's weight in u* outside RHS: 0 explicit, gamma dt / 2 implicit.
    cn: f64,
}

/// One row of one velocity component `a`, written in the component's own frame: `s` is the
/// component's own axis, `t1` and `t2` the two others, in the order the rows are given:
/// `[a, a-s, a+s, a-t1, a+t1, a-t2, a+t2, b, b+t1-ish...]` (see the callers). For u:
/// `d(uu)/dx + d(vu)/dy + d(wu)/dz` with `uu` at centres and `vu`, `wu` at edges.
#[inline(always)]
fn row_impl(out: &mut [f64], rhs: &mut [f64], r: &[&[f64]; 17], k: &RowCoefs, q: [f64; 3]) {
    let n = out.len();
    let rhs = &mut rhs[..n];
    let [
        a0,
        am,
        ap,
        at1m,
        at1p,
        at2m,
        at2p,
        b0,
        bs,
        bt1m,
        bst1m,
        c0,
        cs,
        ct2m,
        cst2m,
        p0,
        ps,
    ] = r.map(|x| &x[..n]);
    // The transverse stencil of the mixed fluxes. For u (s = x, t1 = y, t2 = z):
    //   vu at (i+1/2, j+1/2): (u_j+1 + u) (v_i+1 + v); at (i+1/2, j-1/2): (u_j-1 + u) (v_i+1,j-1 + v_j-1)
    // For v the roles of the offsets swap: the callers pass rows so that this holds: the "b"
    // component is the one whose flux is taken across t1, the "c" component across t2, with
    // "bs" = b shifted by +s and "bt1m" = b shifted by -t1, "bst1m" = b shifted by +s -t1.
    let (qs, qt1, qt2) = (q[0], q[1], q[2]);
    let [vs, vt1, vt2] = k.visc;
    for i in 0..n {
        let c = a0[i];
        let (e, w) = (ap[i], am[i]);
        let (nn, ss) = (at1p[i], at1m[i]);
        let (t, bb) = (at2p[i], at2m[i]);
        let fsp = (e + c) * (e + c);
        let fsm = (w + c) * (w + c);
        let ft1p = (nn + c) * (bs[i] + b0[i]);
        let ft1m = (ss + c) * (bst1m[i] + bt1m[i]);
        let ft2p = (t + c) * (cs[i] + c0[i]);
        let ft2m = (bb + c) * (cst2m[i] + ct2m[i]);
        let conv = -(fsp - fsm) * qs - (ft1p - ft1m) * qt1 - (ft2p - ft2m) * qt2;
        let lap = (e - 2.0 * c + w) * vs + (nn - 2.0 * c + ss) * vt1 + (t - 2.0 * c + bb) * vt2;
        let rr = conv + k.ex * lap;
        out[i] =
            c + k.dt_alpha * rr + k.dt_beta * rhs[i] + k.cn * lap - k.g * (ps[i] - p0[i]) + k.f;
        rhs[i] = rr;
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn row_avx2(out: &mut [f64], rhs: &mut [f64], r: &[&[f64]; 17], k: &RowCoefs, q: [f64; 3]) {
    row_impl(out, rhs, r, k, q)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx2")]
fn row_avx512(out: &mut [f64], rhs: &mut [f64], r: &[&[f64]; 17], k: &RowCoefs, q: [f64; 3]) {
    row_impl(out, rhs, r, k, q)
}

/// Dispatches to an AVX-512 or AVX2 build of the row kernel where the CPU has one. Rust never
/// fuses a multiply and an add on its own and the row has no sums across points, so every
/// build gives the same bits (test `every_build_of_the_row_kernel_gives_the_same_bits`).
#[inline]
fn row(out: &mut [f64], rhs: &mut [f64], r: &[&[f64]; 17], k: &RowCoefs, q: [f64; 3]) {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx512f") {
            // SAFETY: the CPU supports AVX-512F (checked just above).
            return unsafe { row_avx512(out, rhs, r, k, q) };
        }
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU supports AVX2 (checked just above).
            return unsafe { row_avx2(out, rhs, r, k, q) };
        }
    }
    row_impl(out, rhs, r, k, q)
}

#[cfg(test)]
mod row_tests {
    use super::*;

    /// The portable, AVX2 and AVX-512 builds of the momentum row on the same 37 points (a
    /// remainder after the vectors at every width): the same bits, where the CPU runs them.
    #[test]
    fn every_build_of_the_row_kernel_gives_the_same_bits() {
        let n = 37;
        let rows: Vec<Vec<f64>> = (0..17)
            .map(|r| {
                (0..n)
                    .map(|i| ((r * 131 + i * 17) as f64 * 0.37).sin())
                    .collect()
            })
            .collect();
        let r: [&[f64]; 17] = std::array::from_fn(|i| &rows[i][..]);
        let k = RowCoefs {
            dt_alpha: 0.0123,
            dt_beta: -0.0071,
            visc: [0.3, 0.7, 1.1],
            g: 0.25,
            f: 1e-3,
            ex: 1.0,
            cn: 0.0,
        };
        let q = [0.9, 1.3, 0.4];
        let run = |f: &dyn Fn(&mut [f64], &mut [f64])| {
            let (mut out, mut rhs) = (
                vec![0.0; n],
                (0..n).map(|i| i as f64 * 0.01).collect::<Vec<_>>(),
            );
            f(&mut out, &mut rhs);
            (out, rhs)
        };
        let plain = run(&|o, h| row_impl(o, h, &r, &k, q));
        assert!(plain.0.iter().all(|x| x.is_finite() && *x != 0.0));
        let mut builds = 0;
        #[cfg(target_arch = "x86_64")]
        {
            let bits = |v: &(Vec<f64>, Vec<f64>)| {
                v.0.iter()
                    .chain(&v.1)
                    .map(|x| x.to_bits())
                    .collect::<Vec<_>>()
            };
            if std::arch::is_x86_feature_detected!("avx2") {
                // SAFETY: the CPU has AVX2.
                let v = run(&|o, h| unsafe { row_avx2(o, h, &r, &k, q) });
                assert_eq!(bits(&v), bits(&plain), "AVX2");
                builds += 1;
            }
            if std::arch::is_x86_feature_detected!("avx512f") {
                // SAFETY: the CPU has AVX-512F.
                let v = run(&|o, h| unsafe { row_avx512(o, h, &r, &k, q) });
                assert_eq!(bits(&v), bits(&plain), "AVX-512");
                builds += 1;
            }
        }
        eprintln!("vector builds compared: {builds}");
    }
}
