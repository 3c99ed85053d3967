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

/// max over interior faces of |u_c| / dx_c for each component c (NaN if any value is NaN or
/// infinite).
pub fn max_rate(grid: &Grid, vel: &Velocity) -> [f64; 3] {
    let [nx, ny, nz] = grid.n;
    [0, 1, 2].map(|c| {
        let d = &vel.0[c].data;
        let m = (0..nz)
            .into_par_iter()
            .map(|k| {
                let mut acc = MaxAbs::default();
                for j in 0..ny {
                    let m0 = grid.idx(0, j as isize, k as isize);
                    acc.add(&d[m0..m0 + nx]);
                }
                acc.value()
            })
            .reduce(|| 0.0, max_or_nan);
        m * grid.inv_d[c]
    })
}

/// max(a, b), NaN when either is: how [`max_rate`] combines its slabs.
#[inline]
pub(crate) fn max_or_nan(a: f64, b: f64) -> f64 {
    if a.is_nan() || b.is_nan() {
        f64::NAN
    } else {
        a.max(b)
    }
}

/// Lanes of [`MaxAbs`].
const LANES: usize = 8;

/// A running max |x| over slices, in lanes the compiler turns into vector maxima, with a lane
/// sum of x * 0 beside it that is 0 for finite values and NaN once any is NaN or infinite.
/// (A scalar loop with a NaN test per value cost 8 % of the thesis case's fluid step.)
#[derive(Default, Clone, Copy)]
pub(crate) struct MaxAbs {
    max: [f64; LANES],
    zero: [f64; LANES],
}

impl MaxAbs {
    /// Takes in the values of `x`, in AVX2 lanes where the CPU has them (the build assumes
    /// SSE2 only; the same maxima either way).
    #[inline]
    pub(crate) fn add(&mut self, x: &[f64]) {
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU has AVX2.
            return unsafe { self.add_avx2(x) };
        }
        self.add_lanes(x)
    }

    /// [`MaxAbs::add`] compiled for AVX2.
    ///
    /// # Safety
    /// The CPU must have AVX2.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn add_avx2(&mut self, x: &[f64]) {
        self.add_lanes(x)
    }

    #[inline(always)]
    fn add_lanes(&mut self, x: &[f64]) {
        let mut chunks = x.chunks_exact(LANES);
        for ch in &mut chunks {
            for i in 0..LANES {
                let a = ch[i].abs();
                self.max[i] = if a > self.max[i] { a } else { self.max[i] };
                self.zero[i] += ch[i] * 0.0;
            }
        }
        for (i, &v) in chunks.remainder().iter().enumerate() {
            let a = v.abs();
            self.max[i] = if a > self.max[i] { a } else { self.max[i] };
            self.zero[i] += v * 0.0;
        }
    }

    /// The maximum, or NaN when a value was not finite.
    pub(crate) fn value(&self) -> f64 {
        if self.zero.iter().any(|z| z.is_nan()) {
            f64::NAN
        } else {
            self.max.iter().fold(0.0, |a, &b| a.max(b))
        }
    }
}

/// Whether every interior value of the velocity and `p` is finite.
pub fn all_finite(grid: &Grid, vel: &Velocity, p: &Field) -> bool {
    let r = max_rate(grid, vel);
    if !r.iter().all(|x| x.is_finite()) {
        return false;
    }
    finite(p)
}

/// Whether every stored value of `f` is finite.
pub fn finite(f: &Field) -> bool {
    f.data.par_iter().all(|x| x.is_finite())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::SplitMix64;

    /// The plain loop the lanes replace.
    fn reference(grid: &Grid, vel: &Velocity) -> [f64; 3] {
        let [nx, ny, nz] = grid.n;
        [0, 1, 2].map(|c| {
            let mut m = 0.0f64;
            for k in 0..nz {
                for j in 0..ny {
                    let m0 = grid.idx(0, j as isize, k as isize);
                    for &x in &vel.0[c].data[m0..m0 + nx] {
                        if x.is_nan() || x.is_infinite() {
                            return f64::NAN;
                        }
                        m = m.max(x.abs());
                    }
                }
            }
            m * grid.inv_d[c]
        })
    }

    #[test]
    fn the_lane_maximum_is_the_plain_one_and_sees_every_non_finite_value() {
        // nx = 13: one chunk of 8 and a remainder of 5 per row.
        let grid = Grid::new([13, 4, 3], [1.3, 0.4, 0.6], [true, true, false]);
        let mut vel = Velocity::zeros(&grid);
        let mut rng = SplitMix64::new(5);
        for c in 0..3 {
            for v in vel.0[c].data.iter_mut() {
                *v = rng.uniform() - 0.5;
            }
        }
        let r = max_rate(&grid, &vel);
        assert_eq!(
            r.map(f64::to_bits),
            reference(&grid, &vel).map(f64::to_bits)
        );
        assert!(r.iter().all(|&x| x > 0.0));
        // A NaN or an infinity at any interior point of a row (chunk or remainder).
        for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
            for i in [0, 7, 8, 12] {
                let mut v = vel.clone();
                let m = grid.idx(i, 2, 1);
                v.0[1].data[m] = bad;
                let r = max_rate(&grid, &v);
                assert!(r[1].is_nan(), "{bad} at i = {i}: {r:?}");
                assert!(r[0].is_finite() && r[2].is_finite());
                assert!(!all_finite(
                    &grid,
                    &v,
                    &Field::zeros(&grid, crate::grid::Location::Center)
                ));
            }
        }
    }
}
