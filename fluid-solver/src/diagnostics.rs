//! Reductions over the fields: bulk velocity, CFL, finiteness. Every sum is taken per k-slab in
//! index order and the slab sums are added in order, so results do not depend on the number of
//! threads.

use crate::field::{Field, Velocity};
use crate::grid::Grid;
use rayon::prelude::*;

/// Volume mean of a field over its interior points `0..n` (per-slab sums into `slabs`, a
/// scratch of `nz` values, then added in order).
pub fn interior_mean(grid: &Grid, f: &Field, slabs: &mut [f64]) -> f64 {
    let [nx, ny, _] = grid.n;
    slabs.par_iter_mut().enumerate().for_each(|(k, s)| {
        let mut acc = 0.0;
        for j in 0..ny {
            let m0 = grid.idx(0, j as isize, k as isize);
            acc += f.data[m0..m0 + nx].iter().sum::<f64>();
        }
        *s = acc;
    });
    slabs.iter().sum::<f64>() / grid.cells() as f64
}

/// max over interior faces of |u_c| / dx_c for each component c (NaN if any value is NaN).
pub fn max_rate(grid: &Grid, vel: &Velocity) -> [f64; 3] {
    let [nx, ny, nz] = grid.n;
    [0, 1, 2].map(|c| {
        let d = &vel.0[c].data;
        let m = (0..nz)
            .into_par_iter()
            .map(|k| {
                let mut mx = 0.0f64;
                for j in 0..ny {
                    let m0 = grid.idx(0, j as isize, k as isize);
                    for &x in &d[m0..m0 + nx] {
                        mx = if x.abs() > mx || x.is_nan() {
                            x.abs()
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
            );
        m * grid.inv_d[c]
    })
}

/// Whether every interior value of the velocity and `p` is finite.
pub fn all_finite(grid: &Grid, vel: &Velocity, p: &Field) -> bool {
    let r = max_rate(grid, vel);
    if !r.iter().all(|x| x.is_finite()) {
        return false;
    }
    p.data.par_iter().all(|x| x.is_finite())
}
