//! The three-point regularised delta of Roma, Peskin & Berger (1999) and the per-marker stencils
//! built from it (SPEC §3).
//!
//! A [`Stencil`] holds, for one Lagrangian point and one grid location, the kernel's three points
//! along each axis (their share of the linear index and their weights), from which the 27 grid
//! points of the support and their weights follow. It is built once per substep (the markers do
//! not move within a step) and reused by interpolation and spreading. Stored per axis it is 148
//! bytes against 436 for the 27 indices and weights: interpolation and spreading with 10^5
//! markers read the stencils from memory at every forcing iteration.

use crate::grid::{Grid, Location};

/// The 1D Roma kernel phi(r), r in cell units:
///
/// phi(r) = (1 + sqrt(1 - 3 r²)) / 3 for |r| <= 1/2,
/// (5 - 3|r| - sqrt(1 - 3 (1 - |r|)²)) / 6 for 1/2 <= |r| <= 3/2, 0 beyond.
///
/// [Roma, Peskin & Berger 1999, eq. 22]
#[inline]
pub fn phi(r: f64) -> f64 {
    let r = r.abs();
    if r <= 0.5 {
        (1.0 + (1.0 - 3.0 * r * r).sqrt()) / 3.0
    } else if r <= 1.5 {
        let s = 1.0 - r;
        (5.0 - 3.0 * r - (1.0 - 3.0 * s * s).max(0.0).sqrt()) / 6.0
    } else {
        0.0
    }
}

/// Kernel points per marker and location (3 per axis).
pub const POINTS: usize = 27;

/// The `unknown` bit set with every point set.
const ALL_POINTS: u32 = (1 << POINTS) - 1;

/// The kernel footprint of one Lagrangian point on one staggered location.
///
/// Point q = i + 3 j + 9 k (i, j, k the kernel points along x, y, z) has the weight
/// [`Stencil::weight`]`(q)` = phi(rx) phi(ry) phi(rz) (the kernel times dx dy dz) and the linear
/// index [`Stencil::index`]`(q)`, so interpolation is `sum_q weight(q) f[index(q)]`. Points
/// outside the stored range (beyond the ghost layer of a wall) get weight 0. Bit `q` of
/// `unknown` is set where the point is an unknown of the solver (interior, not a boundary face or
/// ghost): only those receive spread forces.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Stencil {
    /// Per axis, each kernel point's share of the linear index ([`Grid::idx`]: i + 1,
    /// s_x (j + 1), s_x s_y (k + 1)); 0 for a point outside the stored range.
    part: [[usize; 3]; 3],
    /// Per axis, each kernel point's phi (0 outside the stored range).
    w: [[f64; 3]; 3],
    /// Bit set of the points that are solver unknowns.
    pub unknown: u32,
}

/// One axis of a stencil: three stored indices (or `None` when out of range), their weights and
/// whether each is an unknown.
#[derive(Debug, Clone, Copy)]
struct Axis1 {
    i: [isize; 3],
    w: [f64; 3],
    valid: [bool; 3],
    unknown: [bool; 3],
}

/// The three kernel points along axis `a` for coordinate `x` of a location with offset `o`
/// (cell units). `reach` widens the stored range needed around a point (for differences).
#[inline]
fn axis_points(grid: &Grid, a: usize, x: f64, o: f64, face: bool, reach: [isize; 2]) -> Axis1 {
    let n = grid.n[a] as isize;
    let s = x * grid.inv_d[a] - o;
    let i0 = (s + 0.5).floor() as isize;
    let mut out = Axis1 {
        i: [0; 3],
        w: [0.0; 3],
        valid: [false; 3],
        unknown: [false; 3],
    };
    for q in 0..3 {
        let i = i0 + q as isize - 1;
        let w = phi(s - i as f64);
        if grid.periodic[a] {
            out.i[q] = i.rem_euclid(n);
            out.w[q] = w;
            out.valid[q] = true;
            out.unknown[q] = true;
        } else {
            // Stored range -1..=n; a point needing neighbours i - reach[0] .. i + reach[1].
            let ok = i - reach[0] >= -1 && i + reach[1] <= n;
            out.i[q] = if ok { i } else { 0 };
            out.w[q] = if ok { w } else { 0.0 };
            out.valid[q] = ok;
            // Unknowns: centres 0..n-1; faces normal to this axis 0..n-2 (n-1 and -1 are the
            // boundary faces, fixed by the boundary condition).
            let last = if face { n - 2 } else { n - 1 };
            out.unknown[q] = ok && i >= 0 && i <= last;
        }
    }
    out
}

impl Stencil {
    /// The stencil of the point `x` on grid location `offset` (cell units, as
    /// [`Location::offset`]); `face[a]` says whether the location is staggered along `a` (its
    /// boundary points along a wall axis are then boundary faces); `reach[a]` are the neighbours
    /// (below, above) along `a` that a difference at the point needs in the stored range.
    pub fn at_offset(
        grid: &Grid,
        x: [f64; 3],
        offset: [f64; 3],
        face: [bool; 3],
        reach: [[isize; 2]; 3],
    ) -> Stencil {
        let ax: [Axis1; 3] =
            std::array::from_fn(|a| axis_points(grid, a, x[a], offset[a], face[a], reach[a]));
        let s = grid.stored();
        let stride = [1, s[0], s[0] * s[1]];
        let mut st = Stencil::default();
        for a in 0..3 {
            for q in 0..3 {
                if ax[a].valid[q] {
                    st.part[a][q] = (ax[a].i[q] + 1) as usize * stride[a];
                    st.w[a][q] = ax[a].w[q];
                }
            }
        }
        let mut q = 0;
        for k in 0..3 {
            for j in 0..3 {
                for i in 0..3 {
                    let valid = ax[0].valid[i] && ax[1].valid[j] && ax[2].valid[k];
                    if valid && ax[0].unknown[i] && ax[1].unknown[j] && ax[2].unknown[k] {
                        st.unknown |= 1 << q;
                    }
                    q += 1;
                }
            }
        }
        debug_assert!((0..POINTS).all(|q| st.weight(q) == 0.0
            || st.index(q) == {
                let (i, j, k) = (q % 3, q / 3 % 3, q / 9);
                grid.idx(ax[0].i[i], ax[1].i[j], ax[2].i[k])
            }));
        st
    }

    /// The stencil of the point `x` on the values of a field at `loc`.
    pub fn new(grid: &Grid, loc: Location, x: [f64; 3]) -> Stencil {
        let face = match loc {
            Location::Center => [false; 3],
            Location::FaceX => [true, false, false],
            Location::FaceY => [false, true, false],
            Location::FaceZ => [false, false, true],
        };
        Stencil::at_offset(grid, x, loc.offset(), face, [[0, 0]; 3])
    }

    /// The linear index of point `q` (any in-range index where its weight is 0).
    #[inline]
    pub fn index(&self, q: usize) -> usize {
        self.part[0][q % 3] + self.part[1][q / 3 % 3] + self.part[2][q / 9]
    }

    /// The weight of point `q`: phi(rx) phi(ry) phi(rz), multiplied in that order.
    #[inline]
    pub fn weight(&self, q: usize) -> f64 {
        self.w[0][q % 3] * self.w[1][q / 3 % 3] * self.w[2][q / 9]
    }

    /// Interpolates `f` (stored values of a field) to the point: `sum_q weight_q f_q`, in the
    /// order of q.
    #[inline]
    pub fn interpolate(&self, f: &[f64]) -> f64 {
        let mut s = 0.0;
        for k in 0..3 {
            for j in 0..3 {
                let (row, wjk) = (self.part[1][j] + self.part[2][k], self.w[2][k]);
                let wy = self.w[1][j];
                for i in 0..3 {
                    s += self.w[0][i] * wy * wjk * f[self.part[0][i] + row];
                }
            }
        }
        s
    }

    /// Adds `value * weight_q` to the unknown points of `f` (spreading; `value` already holds
    /// the factor dV / (dx dy dz) that turns the weights into delta_D dV).
    #[inline]
    pub fn spread(&self, value: f64, f: &mut [f64]) {
        for q in 0..POINTS {
            if self.unknown & (1 << q) != 0 {
                f[self.index(q)] += value * self.weight(q);
            }
        }
    }

    /// [`Stencil::spread`] through a raw pointer, for spreading from several threads.
    ///
    /// # Safety
    /// `f` must point at a field of the grid the stencil was built on, and no other thread
    /// may touch this stencil's points during the call.
    #[inline]
    pub unsafe fn spread_raw(&self, value: f64, f: *mut f64) {
        if self.unknown == ALL_POINTS {
            // Every point an unknown (a marker away from walls): the points axis by axis, in
            // the order of q, with the same products as `weight(q)`, without the index
            // arithmetic and the mask test per point.
            for k in 0..3 {
                for j in 0..3 {
                    let (row, wy, wz) = (
                        self.part[1][j] + self.part[2][k],
                        self.w[1][j],
                        self.w[2][k],
                    );
                    for i in 0..3 {
                        unsafe {
                            *f.add(self.part[0][i] + row) += value * (self.w[0][i] * wy * wz)
                        };
                    }
                }
            }
            return;
        }
        for q in 0..POINTS {
            if self.unknown & (1 << q) != 0 {
                unsafe { *f.add(self.index(q)) += value * self.weight(q) };
            }
        }
    }

    /// Sum of the weights of the points that receive spread values (1 away from walls).
    pub fn spread_weight(&self) -> f64 {
        (0..POINTS)
            .filter(|&q| self.unknown & (1 << q) != 0)
            .map(|q| self.weight(q))
            .sum()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A small deterministic generator (no dependency needed for test offsets).
    fn lcg(state: &mut u64) -> f64 {
        *state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (*state >> 11) as f64 / (1u64 << 53) as f64
    }

    #[test]
    fn kernel_moments_hold_at_random_offsets() {
        let mut s = 12345;
        for _ in 0..1000 {
            let x = lcg(&mut s) * 10.0 - 5.0;
            let (mut m0, mut m1, mut m2) = (0.0, 0.0, 0.0);
            for j in (x.floor() as i64 - 3)..=(x.floor() as i64 + 3) {
                let r = x - j as f64;
                let p = phi(r);
                m0 += p;
                m1 += r * p;
                m2 += p * p;
            }
            assert!((m0 - 1.0).abs() < 1e-12, "sum phi = {m0} at {x}");
            assert!(m1.abs() < 1e-12, "sum r phi = {m1} at {x}");
            assert!((m2 - 0.5).abs() < 1e-12, "sum phi^2 = {m2} at {x}");
        }
    }

    #[test]
    fn kernel_is_continuous_and_compact() {
        for &r in &[0.5, 1.5] {
            assert!((phi(r - 1e-12) - phi(r + 1e-12)).abs() < 1e-6);
        }
        assert_eq!(phi(1.5000001), 0.0);
        assert_eq!(phi(-2.0), 0.0);
    }

    #[test]
    fn interpolation_of_a_linear_field_is_exact() {
        let g = Grid::new([12, 10, 14], [1.2, 1.0, 1.4], [true, true, false]);
        for loc in [
            Location::Center,
            Location::FaceX,
            Location::FaceY,
            Location::FaceZ,
        ] {
            let mut f = vec![0.0; g.len()];
            let lin = |x: [f64; 3]| 0.3 + 1.7 * x[0] - 0.9 * x[1] + 2.1 * x[2];
            for k in -1..=g.n[2] as isize {
                for j in -1..=g.n[1] as isize {
                    for i in -1..=g.n[0] as isize {
                        f[g.idx(i, j, k)] = lin(g.position(loc, i, j, k));
                    }
                }
            }
            let mut s = 7;
            for _ in 0..200 {
                // Away from the periodic seams (where a linear field is not periodic) and from
                // the z walls' cut-off.
                let x = [
                    0.3 + 0.6 * lcg(&mut s),
                    0.3 + 0.4 * lcg(&mut s),
                    0.3 + 0.8 * lcg(&mut s),
                ];
                let st = Stencil::new(&g, loc, x);
                let v = st.interpolate(&f);
                assert!(
                    (v - lin(x)).abs() < 64.0 * f64::EPSILON * 4.0,
                    "{loc:?} at {x:?}: {v} vs {}",
                    lin(x)
                );
            }
        }
    }

    #[test]
    fn the_raw_spreading_gives_the_bits_of_the_general_one() {
        // Periodic in x and y, walls in z: stencils by a wall have some points that are not
        // unknowns (the general path), the others all 27 (the fast path).
        let g = Grid::new([8, 8, 8], [1.0, 1.0, 1.0], [true, true, false]);
        let (mut a, mut b) = (vec![0.0; g.len()], vec![0.0; g.len()]);
        let mut s = 11;
        let mut full = 0;
        for _ in 0..200 {
            let x = [lcg(&mut s), lcg(&mut s), lcg(&mut s)];
            for loc in [Location::FaceX, Location::FaceZ] {
                let st = Stencil::new(&g, loc, x);
                full += (st.unknown == ALL_POINTS) as usize;
                let v = lcg(&mut s) - 0.5;
                st.spread(v, &mut a);
                unsafe { st.spread_raw(v, b.as_mut_ptr()) };
            }
        }
        assert!(
            full > 50 && full < 350,
            "both paths taken: {full} of 400 full"
        );
        assert_eq!(
            a.iter().map(|x| x.to_bits()).collect::<Vec<_>>(),
            b.iter().map(|x| x.to_bits()).collect::<Vec<_>>()
        );
    }

    #[test]
    fn spreading_conserves_the_total_across_periodic_seams() {
        let g = Grid::new([8, 8, 8], [1.0, 1.0, 1.0], [true; 3]);
        let mut f = vec![0.0; g.len()];
        let mut s = 3;
        let mut total = 0.0;
        for _ in 0..100 {
            let x = [lcg(&mut s), lcg(&mut s), lcg(&mut s)];
            let st = Stencil::new(&g, Location::FaceY, x);
            assert!((st.spread_weight() - 1.0).abs() < 1e-14);
            let v = lcg(&mut s) - 0.5;
            st.spread(v, &mut f);
            total += v;
        }
        let sum: f64 = f.iter().sum();
        assert!((sum - total).abs() < 1e-13, "{sum} vs {total}");
    }
}
