//! The momentum predictor (SPEC §1), fused with the right-hand side:
//!
//! ```text
//! RHS(u) = -div(u u) + nu lap u
//! u*     = u + dt (alpha_r RHS^{r-1} + beta_r RHS^{r-2}) - gamma_r dt grad p + gamma_r dt f_drive
//! ```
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
    let st = grid.strides();
    let (sy, sz) = (st[1] as isize, st[2] as isize);
    let slab = st[2];
    let [idx, idy, idz] = grid.inv_d;
    let (qx, qy, qz) = (0.25 * idx, 0.25 * idy, 0.25 * idz);
    let (vx, vy, vz) = (c.nu * idx * idx, c.nu * idy * idy, c.nu * idz * idz);
    let (gx, gy, gz) = (c.gamma_dt * idx, c.gamma_dt * idy, c.gamma_dt * idz);
    let f = c.force.map(|f| f * c.gamma_dt);
    let (u, v, w) = (&vel.0[0].data[..], &vel.0[1].data[..], &vel.0[2].data[..]);
    let nz = grid.n[2];
    let [r0, r1, r2] = &mut rhs.0;
    let [s0, s1, s2] = &mut ustar.0;
    let chunks = |d: &mut Vec<f64>| -> *mut Vec<f64> { d as *mut _ };
    let _ = chunks;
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
            for j in 0..ny {
                let l0 = grid.idx(0, j as isize, -1);
                let g0 = k0 + l0;
                for i in 0..nx {
                    let l = l0 + i;
                    let m = (g0 + i) as isize;
                    let at = |a: &[f64], o: isize| a[(m + o) as usize];
                    let uc = at(u, 0);
                    let vc = at(v, 0);
                    let wc = at(w, 0);
                    let pc = at(p, 0);
                    // u at (i+1/2, j, k)
                    {
                        let ue = at(u, 1);
                        let uw = at(u, -1);
                        let un = at(u, sy);
                        let us = at(u, -sy);
                        let ut = at(u, sz);
                        let ub = at(u, -sz);
                        let uuip = (ue + uc) * (ue + uc);
                        let uuim = (uw + uc) * (uw + uc);
                        let uvjp = (un + uc) * (at(v, 1) + vc);
                        let uvjm = (us + uc) * (at(v, 1 - sy) + at(v, -sy));
                        let uwkp = (ut + uc) * (at(w, 1) + wc);
                        let uwkm = (ub + uc) * (at(w, 1 - sz) + at(w, -sz));
                        let r = -(uuip - uuim) * qx - (uvjp - uvjm) * qy - (uwkp - uwkm) * qz
                            + (ue - 2.0 * uc + uw) * vx
                            + (un - 2.0 * uc + us) * vy
                            + (ut - 2.0 * uc + ub) * vz;
                        su[l] =
                            uc + c.dt_alpha * r + c.dt_beta * ru[l] - gx * (at(p, 1) - pc) + f[0];
                        ru[l] = r;
                    }
                    // v at (i, j+1/2, k)
                    {
                        let ve = at(v, 1);
                        let vw = at(v, -1);
                        let vn = at(v, sy);
                        let vs = at(v, -sy);
                        let vt = at(v, sz);
                        let vb = at(v, -sz);
                        let uvip = (ve + vc) * (at(u, sy) + uc);
                        let uvim = (vw + vc) * (at(u, sy - 1) + at(u, -1));
                        let vvjp = (vn + vc) * (vn + vc);
                        let vvjm = (vs + vc) * (vs + vc);
                        let wvkp = (vt + vc) * (at(w, sy) + wc);
                        let wvkm = (vb + vc) * (at(w, sy - sz) + at(w, -sz));
                        let r = -(uvip - uvim) * qx - (vvjp - vvjm) * qy - (wvkp - wvkm) * qz
                            + (ve - 2.0 * vc + vw) * vx
                            + (vn - 2.0 * vc + vs) * vy
                            + (vt - 2.0 * vc + vb) * vz;
                        sv[l] =
                            vc + c.dt_alpha * r + c.dt_beta * rv[l] - gy * (at(p, sy) - pc) + f[1];
                        rv[l] = r;
                    }
                    // w at (i, j, k+1/2)
                    {
                        let we = at(w, 1);
                        let ww = at(w, -1);
                        let wn = at(w, sy);
                        let ws = at(w, -sy);
                        let wt = at(w, sz);
                        let wb = at(w, -sz);
                        let uwip = (we + wc) * (at(u, sz) + uc);
                        let uwim = (ww + wc) * (at(u, sz - 1) + at(u, -1));
                        let vwjp = (wn + wc) * (at(v, sz) + vc);
                        let vwjm = (ws + wc) * (at(v, sz - sy) + at(v, -sy));
                        let wwkp = (wt + wc) * (wt + wc);
                        let wwkm = (wb + wc) * (wb + wc);
                        let r = -(uwip - uwim) * qx - (vwjp - vwjm) * qy - (wwkp - wwkm) * qz
                            + (we - 2.0 * wc + ww) * vx
                            + (wn - 2.0 * wc + ws) * vy
                            + (wt - 2.0 * wc + wb) * vz;
                        sw[l] =
                            wc + c.dt_alpha * r + c.dt_beta * rw[l] - gz * (at(p, sz) - pc) + f[2];
                        rw[l] = r;
                    }
                }
            }
        });
}
