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
    /// s_x (j + 1), s_x s_y (k + 1)); 0 for a point outside the stored range. In 32 bits
    /// (the grid's stored length is checked to fit, [`check_index_range`]): the stencils are
    /// read from memory at every forcing iteration, and this keeps them a quarter smaller.
    part: [[u32; 3]; 3],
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
    let (i0, d) = axis_offset(grid, a, x, o);
    let w = weights(d);
    let mut out = Axis1 {
        i: [0; 3],
        w: [0.0; 3],
        valid: [false; 3],
        unknown: [false; 3],
    };
    for q in 0..3 {
        let i = i0 + q as isize - 1;
        if grid.periodic[a] {
            out.i[q] = wrap(i, n);
            out.w[q] = w[q];
            out.valid[q] = true;
            out.unknown[q] = true;
        } else {
            // Stored range -1..=n; a point needing neighbours i - reach[0] .. i + reach[1].
            let ok = i - reach[0] >= -1 && i + reach[1] <= n;
            out.i[q] = if ok { i } else { 0 };
            out.w[q] = if ok { w[q] } else { 0.0 };
            out.valid[q] = ok;
            // Unknowns: centres 0..n-1; faces normal to this axis 0..n-2 (n-1 and -1 are the
            // boundary faces, fixed by the boundary condition).
            let last = if face { n - 2 } else { n - 1 };
            out.unknown[q] = ok && i >= 0 && i <= last;
        }
    }
    out
}

/// The kernel's middle point along axis `a` for coordinate `x` of a location with offset `o`
/// (cell units), and the point's offset from it in cells, in [-1/2, 1/2).
#[inline]
fn axis_offset(grid: &Grid, a: usize, x: f64, o: f64) -> (isize, f64) {
    let s = x * grid.inv_d[a] - o;
    let c = floor(s + 0.5);
    (c as isize, s - c)
}

/// floor(v) for |v| < 2^63 (positions in cell units), without the library call that
/// `f64::floor` is on CPUs the build does not assume SSE4.1 of.
#[inline]
fn floor(v: f64) -> f64 {
    let t = v as i64 as f64;
    if t > v { t - 1.0 } else { t }
}

/// `i` wrapped into 0..n, without a division for the points a period away or nearer.
#[inline]
fn wrap(i: isize, n: isize) -> isize {
    if i < 0 {
        if i >= -n { i + n } else { i.rem_euclid(n) }
    } else if i >= n {
        if i < 2 * n { i - n } else { i.rem_euclid(n) }
    } else {
        i
    }
}

/// The kernel's three weights phi(d + 1), phi(d), phi(d - 1) at the points nearest a point
/// `d` cells from the middle one, d in [-1/2, 1/2): with r = d the inner branch of [`phi`],
/// with r = d ± 1 the outer one, and both hold the same root sqrt(1 - 3 d²), so one square
/// root serves the three (they sum to 1 to round-off).
#[inline]
fn weights(d: f64) -> [f64; 3] {
    let root = (1.0 - 3.0 * d * d).sqrt();
    const SIXTH: f64 = 1.0 / 6.0;
    [
        (2.0 - 3.0 * d - root) * SIXTH,
        (1.0 + root) * (2.0 * SIXTH),
        (2.0 + 3.0 * d - root) * SIXTH,
    ]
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
        Stencil::from_axes(grid, &ax)
    }

    /// The stencils of the point `x` on the three face locations (x-, y- and z-faces), as
    /// [`Stencil::new`] gives them one by one: along each axis a face is either staggered (the
    /// face normal to it) or centred (the other two), so two sets of axis points serve all three.
    pub fn faces(grid: &Grid, x: [f64; 3]) -> [Stencil; 3] {
        let none = [0, 0];
        let stag: [Axis1; 3] = std::array::from_fn(|a| axis_points(grid, a, x[a], 1.0, true, none));
        let cent: [Axis1; 3] =
            std::array::from_fn(|a| axis_points(grid, a, x[a], 0.5, false, none));
        std::array::from_fn(|c| {
            let ax: [Axis1; 3] = std::array::from_fn(|a| if a == c { stag[a] } else { cent[a] });
            Stencil::from_axes(grid, &ax)
        })
    }

    fn from_axes(grid: &Grid, ax: &[Axis1; 3]) -> Stencil {
        check_index_range(grid);
        let s = grid.stored();
        let stride = [1, s[0], s[0] * s[1]];
        let mut st = Stencil::default();
        let mut mask = [0u32; 3];
        for a in 0..3 {
            for q in 0..3 {
                if ax[a].valid[q] {
                    st.part[a][q] = ((ax[a].i[q] + 1) as usize * stride[a]) as u32;
                    st.w[a][q] = ax[a].w[q];
                    if ax[a].unknown[q] {
                        mask[a] |= 1 << q;
                    }
                }
            }
        }
        // Point q = i + 3 j + 9 k is an unknown where its three axis points are.
        for k in 0..3 {
            for j in 0..3 {
                if mask[2] & (1 << k) != 0 && mask[1] & (1 << j) != 0 {
                    st.unknown |= mask[0] << (3 * j + 9 * k);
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
        (self.part[0][q % 3] + self.part[1][q / 3 % 3] + self.part[2][q / 9]) as usize
    }

    /// The weight of point `q`: phi(rx) phi(ry) phi(rz), multiplied in that order.
    #[inline]
    pub fn weight(&self, q: usize) -> f64 {
        self.w[0][q % 3] * self.w[1][q / 3 % 3] * self.w[2][q / 9]
    }

    /// The largest linear index the stencil reaches (each axis's largest share).
    #[inline]
    fn max_index(&self) -> usize {
        let m = |a: usize| self.part[a][0].max(self.part[a][1]).max(self.part[a][2]) as usize;
        m(0) + m(1) + m(2)
    }

    /// Whether the three points along every axis are consecutive (none wrapped or cut).
    #[cfg(test)]
    fn runs(&self) -> bool {
        (0..3).all(|a| {
            let p = &self.part[a];
            p[1] > p[0] && p[2] > p[1] && p[2] - p[1] == p[1] - p[0]
        })
    }

    /// Interpolates `f` (stored values of a field) to the point, `sum_q weight_q f_q`, as the
    /// tensor product it is: the nine rows summed along y then z for each of the three x
    /// points, then those three along x (short chains of additions where the sum in the order
    /// of q is one chain of 27).
    ///
    /// Panics when the stencil reaches beyond `f`.
    #[inline]
    pub fn interpolate(&self, f: &[f64]) -> f64 {
        assert!(
            self.max_index() < f.len(),
            "a stencil reaches beyond its field"
        );
        // SAFETY: every index is at most max_index, checked above.
        unsafe { self.interpolate_unchecked(f.as_ptr()) }
    }

    /// [`Stencil::interpolate`] without the bounds check.
    ///
    /// # Safety
    /// `f` must hold at least `max_index() + 1` values.
    #[inline]
    unsafe fn interpolate_unchecked(&self, f: *const f64) -> f64 {
        unsafe { block_sum(f, &self.parts(), &self.w) }
    }

    /// The index parts as `usize`, for [`block_sum`] and [`block_spread`].
    #[inline]
    fn parts(&self) -> [[usize; 3]; 3] {
        self.part.map(|a| a.map(|p| p as usize))
    }

    /// Adds `value * weight_q` to the unknown points of `f` (spreading; `value` already holds
    /// the factor dV / (dx dy dz) that turns the weights into delta_D dV), each point's share
    /// as (value phi_z phi_y) phi_x.
    #[inline]
    pub fn spread(&self, value: f64, f: &mut [f64]) {
        for q in 0..POINTS {
            if self.unknown & (1 << q) != 0 {
                f[self.index(q)] += row_value(value, &self.w, q / 3 % 3, q / 9) * self.w[0][q % 3];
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
            // Every point an unknown (a marker away from walls): row by row, without the index
            // arithmetic and the mask test per point.
            unsafe { block_spread(f, &self.parts(), &self.w, value) };
            return;
        }
        for q in 0..POINTS {
            if self.unknown & (1 << q) != 0 {
                let v = row_value(value, &self.w, q / 3 % 3, q / 9) * self.w[0][q % 3];
                unsafe { *f.add(self.index(q)) += v };
            }
        }
    }

    /// Sum of the weights of the points that receive spread values (1 away from walls): the
    /// unknown points are a product of a set along each axis, so the sum is the product of
    /// the axes' sums.
    pub fn spread_weight(&self) -> f64 {
        let axis = |a: usize, bit: [u32; 3]| -> f64 {
            (0..3)
                .filter(|&q| self.unknown & bit[q] != 0)
                .map(|q| self.w[a][q])
                .sum()
        };
        if self.unknown == 0 {
            return 0.0;
        }
        // Point q = i + 3 j + 9 k; the axes' sets are read off the points' bits: along x
        // from the row (j, k) of the lowest unknown point, and so on.
        let low = self.unknown.trailing_zeros();
        let (j0, k0) = (low / 3 % 3, low / 9);
        let x = axis(0, [0, 1, 2].map(|i| 1 << (i + 3 * j0 + 9 * k0)));
        let y = axis(1, [0, 1, 2].map(|j| 1 << (low % 3 + 3 * j + 9 * k0)));
        let z = axis(2, [0, 1, 2].map(|k| 1 << (low % 3 + 3 * j0 + 9 * k)));
        x * y * z
    }
}

/// A marker's three face stencils in one cache line, for the sweeps over many markers
/// (interpolation and spreading read them at every forcing iteration: 64 bytes a marker where
/// three [`Stencil`]s are 336).
///
/// A *regular* marker has every point of its three stencils an unknown and no stencil
/// wrapped across a periodic seam: each is a 3 x 3 x 3 block of the stored grid from a corner
/// index, and its weights follow from the point's offset along each axis ([`weights`], one
/// square root each). Along an axis the x-face stencil is staggered where the others are
/// centred, and so on: two offsets per axis serve the three. Other markers (by walls, on the
/// seams) keep their [`Stencil`]s in a table beside. The sweeps give the bits of the
/// [`Stencil`] sums either way (`the_compact_sweeps_give_the_bits_of_the_stencils`).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Compact {
    /// Per component: the linear index of the stencil's first point (regular markers).
    corner: [u32; 3],
    /// The marker's row in the table of irregular stencils; `REGULAR` for a regular marker.
    irregular: u32,
    /// Per axis: the offset of the centred points and of the staggered ones.
    d: [[f64; 2]; 3],
}

/// `Compact::irregular` of a regular marker.
const REGULAR: u32 = u32::MAX;

/// The strides of the stored grid, for the sweeps.
#[derive(Debug, Clone, Copy)]
pub struct Strides {
    y: usize,
    z: usize,
    len: usize,
}

impl Strides {
    /// The index parts of the 3 x 3 x 3 block from `corner`, as [`Stencil`] holds them.
    #[inline]
    fn block(&self, corner: usize) -> [[usize; 3]; 3] {
        [
            [corner, corner + 1, corner + 2],
            [0, self.y, 2 * self.y],
            [0, self.z, 2 * self.z],
        ]
    }

    /// The strides of `grid`'s stored fields.
    pub fn of(grid: &Grid) -> Strides {
        let s = grid.stored();
        Strides {
            y: s[0],
            z: s[0] * s[1],
            len: grid.len(),
        }
    }
}

impl Compact {
    /// The compact form of the point `x`'s face stencils and their spread weights, or `None`
    /// where the marker is not regular (the caller keeps [`Stencil::faces`] for it).
    pub fn regular(grid: &Grid, x: [f64; 3]) -> Option<(Compact, [f64; 3])> {
        check_index_range(grid);
        let s = grid.stored();
        let stride = [1, s[0], s[0] * s[1]];
        let mut c = Compact {
            irregular: REGULAR,
            ..Compact::default()
        };
        // Per axis and kind (0: centred, 1: staggered): the first point's share of the index
        // and the sum of the three weights.
        let mut part = [[0usize; 2]; 3];
        let mut sum = [[0.0; 2]; 3];
        for a in 0..3 {
            let n = grid.n[a] as isize;
            for kind in 0..2 {
                let (i0, d) = axis_offset(grid, a, x[a], if kind == 1 { 1.0 } else { 0.5 });
                // The unknowns along the axis: all of 0..n-1 where it is periodic (without
                // wrapping), centres 0..n-1 and faces 0..n-2 between walls.
                let last = if kind == 1 && !grid.periodic[a] {
                    n - 2
                } else {
                    n - 1
                };
                // Written without i0 ± 1, which would overflow for a point at an infinite or
                // enormous coordinate (`floor` saturates): such a point is not regular.
                if i0 < 1 || i0 > last - 1 {
                    return None;
                }
                part[a][kind] = i0 as usize * stride[a];
                c.d[a][kind] = d;
                let w = weights(d);
                // As `Stencil::spread_weight` sums an axis: (w0 + w1) + w2.
                sum[a][kind] = (w[0] + w[1]) + w[2];
            }
        }
        let mut sw = [0.0; 3];
        for comp in 0..3 {
            let k = |a: usize| (a == comp) as usize;
            c.corner[comp] = (part[0][k(0)] + part[1][k(1)] + part[2][k(2)]) as u32;
            sw[comp] = sum[0][k(0)] * sum[1][k(1)] * sum[2][k(2)];
        }
        Some((c, sw))
    }

    /// An irregular marker's entry: its stencils are row `row` of the table beside.
    pub fn irregular(row: usize) -> Compact {
        Compact {
            irregular: row as u32,
            ..Compact::default()
        }
    }

    /// The row of the irregular table, for an irregular marker.
    #[inline]
    pub fn table_row(&self) -> Option<usize> {
        (self.irregular != REGULAR).then_some(self.irregular as usize)
    }

    /// Per axis and kind (centred, staggered), the three weights (regular markers).
    #[inline]
    pub fn weights(&self) -> [[[f64; 3]; 2]; 3] {
        std::array::from_fn(|a| std::array::from_fn(|kind| weights(self.d[a][kind])))
    }

    /// Component `comp`'s weights along each axis.
    #[inline]
    fn component(w: &[[[f64; 3]; 2]; 3], comp: usize) -> [[f64; 3]; 3] {
        std::array::from_fn(|a| w[a][(a == comp) as usize])
    }

    /// Interpolates the three components `vel` to a regular marker, with the operations and
    /// order of [`Stencil::interpolate`]. Panics when a stencil reaches beyond its component.
    #[inline]
    pub fn interpolate(&self, vel: [&[f64]; 3], st: Strides) -> [f64; 3] {
        let w = self.weights();
        std::array::from_fn(|comp| {
            let f = vel[comp];
            let base = self.corner[comp] as usize;
            assert!(
                f.len() == st.len && base + 2 + 2 * st.y + 2 * st.z < f.len(),
                "a stencil reaches beyond its field"
            );
            // SAFETY: the block's last point is the index checked above.
            unsafe { block_sum(f.as_ptr(), &st.block(base), &Compact::component(&w, comp)) }
        })
    }

    /// [`Compact::interpolate`] with each row's three points in the lanes of one AVX2
    /// register: the same bits (see `rows`). Panics when a stencil reaches beyond its
    /// component.
    ///
    /// # Safety
    /// The CPU must have AVX2 ([`rows_available`]).
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    #[inline]
    pub unsafe fn interpolate_rows(&self, vel: [&[f64]; 3], st: Strides) -> [f64; 3] {
        for (f, &c) in vel.iter().zip(&self.corner) {
            // The rows' fourth values are read too: each row's ghost at most.
            assert!(
                f.len() == st.len && c as usize + 3 + 2 * st.y + 2 * st.z < f.len(),
                "a stencil reaches beyond its field"
            );
        }
        // SAFETY: AVX2 (this function's); every row's four values lie within the fields.
        unsafe { rows::interpolate(self, vel.map(|f| f.as_ptr()), st) }
    }

    /// Asks the caches for the nine rows of each component's block ahead of a sweep's visit
    /// (a hint only: nothing is read or written, so nothing changes but the time). An
    /// irregular marker asks for nothing. `vel`: the three components of the grid the marker
    /// was built on.
    #[inline(always)]
    pub fn prefetch(&self, vel: [*const f64; 3], st: Strides) {
        for (comp, f) in vel.into_iter().enumerate() {
            self.prefetch_component(comp, f, st);
        }
    }

    /// [`Compact::prefetch`] of component `comp` only, `f` that component's field.
    #[inline(always)]
    pub fn prefetch_component(&self, comp: usize, f: *const f64, st: Strides) {
        if self.irregular != REGULAR {
            return;
        }
        #[cfg(target_arch = "x86_64")]
        {
            use std::arch::x86_64::{_MM_HINT_T0, _mm_prefetch};
            let base = self.corner[comp] as usize;
            for k in 0..3 {
                for j in 0..3 {
                    // The row's first and last points, which may lie in two cache lines.
                    let row = f.wrapping_add(base + j * st.y + k * st.z);
                    // SAFETY: a prefetch reads nothing and cannot fault.
                    unsafe {
                        _mm_prefetch::<_MM_HINT_T0>(row as *const i8);
                        _mm_prefetch::<_MM_HINT_T0>(row.wrapping_add(2) as *const i8);
                    }
                }
            }
        }
        #[cfg(not(target_arch = "x86_64"))]
        let _ = (comp, f, st);
    }

    /// Spreads `value[c]` from a regular marker onto component `c` of `vel`, with the
    /// operations of [`Stencil::spread_raw`].
    ///
    /// # Safety
    /// The pointers must be fields of the grid the marker was built on (of `st.len` values),
    /// and no other thread may touch the marker's points during the call.
    #[inline]
    pub unsafe fn spread(&self, value: [f64; 3], vel: [*mut f64; 3], st: Strides) {
        let w = self.weights();
        for comp in 0..3 {
            // SAFETY: the caller's promise.
            unsafe { self.spread_component(&w, comp, value[comp], vel[comp], st) };
        }
    }

    /// Component `comp` of [`Compact::spread`]: `value` onto `f`, with the marker's
    /// [`Compact::weights`] `w`.
    ///
    /// # Safety
    /// As [`Compact::spread`], for `f` component `comp`'s field.
    #[inline]
    pub unsafe fn spread_component(
        &self,
        w: &[[[f64; 3]; 2]; 3],
        comp: usize,
        value: f64,
        f: *mut f64,
        st: Strides,
    ) {
        let base = self.corner[comp] as usize;
        debug_assert!(base + 2 + 2 * st.y + 2 * st.z < st.len);
        let w = Compact::component(w, comp);
        // SAFETY: the caller's promise; the block lies within the field.
        unsafe { block_spread(f, &st.block(base), &w, value) };
    }
}

/// The compact interpolation with a block's rows of three points in the lanes of one AVX2
/// register (the fourth lane, the next point along x or the row's ghost, is read, carried
/// along and dropped): the same multiplications and additions lane by lane as [`block_sum`]
/// does point by point (Rust fuses none), so the same bits (test
/// `the_row_sweep_gives_the_bits_of_the_point_sweep`).
///
/// The spreading stays on [`block_spread`]: its rows in lanes (a four-value store with the
/// fourth written back as read, or a masked store) and its loop compiled for AVX2 at all took
/// 1.06-1.26 and 1.10 times its time on the thesis case (docs/ibm.md).
#[cfg(target_arch = "x86_64")]
mod rows {
    use super::{Compact, Strides};
    use std::arch::x86_64::*;

    /// [`Compact::interpolate`] row by row.
    ///
    /// # Safety
    /// AVX2; the four values from each row's first point lie within each field.
    #[target_feature(enable = "avx2")]
    #[inline]
    pub unsafe fn interpolate(c: &Compact, vel: [*const f64; 3], st: Strides) -> [f64; 3] {
        let w = c.weights();
        std::array::from_fn(|comp| {
            let w = Compact::component(&w, comp);
            let base = c.corner[comp] as usize;
            let mut u = _mm256_setzero_pd();
            for k in 0..3 {
                let mut t = _mm256_setzero_pd();
                for j in 0..3 {
                    // SAFETY: the caller's promise.
                    let row = unsafe { _mm256_loadu_pd(vel[comp].add(base + j * st.y + k * st.z)) };
                    t = _mm256_add_pd(t, _mm256_mul_pd(_mm256_set1_pd(w[1][j]), row));
                }
                u = _mm256_add_pd(u, _mm256_mul_pd(_mm256_set1_pd(w[2][k]), t));
            }
            let mut l = [0.0; 4];
            // SAFETY: four values into four.
            unsafe { _mm256_storeu_pd(l.as_mut_ptr(), u) };
            (w[0][0] * l[0] + w[0][1] * l[1]) + w[0][2] * l[2]
        })
    }
}

/// Whether the row sweeps can run here (AVX2).
#[inline]
pub fn rows_available() -> bool {
    #[cfg(target_arch = "x86_64")]
    return std::arch::is_x86_feature_detected!("avx2");
    #[cfg(not(target_arch = "x86_64"))]
    false
}

/// What row (j, k) of a block receives per unit of phi along x: `value` phi_z phi_y.
#[inline]
fn row_value(value: f64, w: &[[f64; 3]; 3], j: usize, k: usize) -> f64 {
    value * w[2][k] * w[1][j]
}

/// `sum_q weight_q f_q` over the 3 x 3 x 3 block whose point (i, j, k) is `f[p[0][i] +
/// p[1][j] + p[2][k]]` with weight `w[0][i] w[1][j] w[2][k]`, as the tensor product it is: the
/// nine rows summed along y then z for each of the three x points, then those three along x.
/// [`Stencil`] and [`Compact`] both sum through it, so their bits agree by construction.
///
/// # Safety
/// Every index of the block must be within `f`.
#[inline(always)]
unsafe fn block_sum(f: *const f64, p: &[[usize; 3]; 3], w: &[[f64; 3]; 3]) -> f64 {
    let mut u = [0.0; 3];
    for k in 0..3 {
        let mut t = [0.0; 3];
        for j in 0..3 {
            let row = p[1][j] + p[2][k];
            for i in 0..3 {
                t[i] += w[1][j] * unsafe { *f.add(p[0][i] + row) };
            }
        }
        for i in 0..3 {
            u[i] += w[2][k] * t[i];
        }
    }
    (w[0][0] * u[0] + w[0][1] * u[1]) + w[0][2] * u[2]
}

/// Adds `value w[0][i] w[1][j] w[2][k]`, as (value phi_z phi_y) phi_x, to every point of the
/// block of [`block_sum`].
///
/// # Safety
/// Every index of the block must be within `f`, and no other thread may touch the block.
#[inline(always)]
unsafe fn block_spread(f: *mut f64, p: &[[usize; 3]; 3], w: &[[f64; 3]; 3], value: f64) {
    for k in 0..3 {
        for j in 0..3 {
            let (row, v) = (p[1][j] + p[2][k], row_value(value, w, j, k));
            for i in 0..3 {
                unsafe { *f.add(p[0][i] + row) += v * w[0][i] };
            }
        }
    }
}

/// Panics when a grid's stored length does not fit the stencils' 32-bit indices (2^32
/// points a component, 34 GB: beyond any grid this solver runs).
#[inline]
fn check_index_range(grid: &Grid) {
    assert!(
        grid.len() <= u32::MAX as usize,
        "the grid's {} stored points a component exceed the immersed boundary's 32-bit indices",
        grid.len()
    );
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
    fn the_compact_sweeps_give_the_bits_of_the_stencils() {
        // Periodic x and y (seams), walls in z: regular markers and both kinds of irregular.
        let g = Grid::new([12, 10, 9], [1.2, 1.0, 0.9], [true, true, false]);
        let st = Strides::of(&g);
        let mut s = 31;
        let field = |s: &mut u64| (0..g.len()).map(|_| lcg(s) - 0.5).collect::<Vec<_>>();
        let vel = [field(&mut s), field(&mut s), field(&mut s)];
        let (mut regular, mut irregular) = (0, 0);
        for _ in 0..2000 {
            let x = [
                1.4 * lcg(&mut s) - 0.1,
                1.2 * lcg(&mut s) - 0.1,
                0.9 * lcg(&mut s),
            ];
            let faces = Stencil::faces(&g, x);
            let Some((c, sw)) = Compact::regular(&g, x) else {
                irregular += 1;
                // Irregular: some stencil cut by a wall or wrapped.
                assert!(
                    faces.iter().any(|f| f.unknown != ALL_POINTS || !f.runs()),
                    "{x:?}"
                );
                continue;
            };
            regular += 1;
            let u = c.interpolate([&vel[0], &vel[1], &vel[2]], st);
            for comp in 0..3 {
                assert_eq!(faces[comp].unknown, ALL_POINTS, "{x:?}");
                assert_eq!(faces[comp].index(0), c.corner[comp] as usize, "{x:?}");
                assert_eq!(
                    sw[comp].to_bits(),
                    faces[comp].spread_weight().to_bits(),
                    "{x:?}"
                );
                let v = faces[comp].interpolate(&vel[comp]);
                assert_eq!(u[comp].to_bits(), v.to_bits(), "{comp} at {x:?}");
            }
            // Spreading: the same bits onto two copies of the fields.
            let value = [lcg(&mut s) - 0.5, lcg(&mut s) - 0.5, lcg(&mut s) - 0.5];
            let (mut a, mut b) = (vel.clone(), vel.clone());
            let ptrs = [a[0].as_mut_ptr(), a[1].as_mut_ptr(), a[2].as_mut_ptr()];
            unsafe { c.spread(value, ptrs, st) };
            for comp in 0..3 {
                unsafe { faces[comp].spread_raw(value[comp], b[comp].as_mut_ptr()) };
                assert!(
                    a[comp]
                        .iter()
                        .zip(&b[comp])
                        .all(|(p, q)| p.to_bits() == q.to_bits()),
                    "{comp} at {x:?}"
                );
            }
        }
        assert!(
            regular > 500 && irregular > 300,
            "{regular} regular, {irregular} not"
        );
    }

    /// The AVX2 row sweep against the portable one, on fields whose ghosts are NaN: a row's
    /// fourth lane, read beside its three points, must never reach the result.
    #[cfg(target_arch = "x86_64")]
    #[test]
    fn the_row_sweep_gives_the_bits_of_the_point_sweep() {
        if !rows_available() {
            eprintln!("no AVX2 here: nothing to compare");
            return;
        }
        for (n, periodic) in [
            ([12, 10, 9], [true, true, false]),
            ([9, 11, 8], [false, true, true]),
        ] {
            let g = Grid::new(n, [1.0; 3], periodic);
            let (st, sz) = (Strides::of(&g), g.stored());
            let mut s = 77;
            let field = |s: &mut u64| {
                (0..g.len())
                    .map(|q| {
                        let i = [q % sz[0], q / sz[0] % sz[1], q / (sz[0] * sz[1])];
                        let ghost = (0..3).any(|a| i[a] == 0 || i[a] == sz[a] - 1);
                        if ghost { f64::NAN } else { lcg(s) - 0.5 }
                    })
                    .collect::<Vec<_>>()
            };
            let vel = [field(&mut s), field(&mut s), field(&mut s)];
            let (mut regular, mut by_ghost) = (0, 0);
            for _ in 0..3000 {
                let x = [lcg(&mut s), lcg(&mut s), lcg(&mut s)];
                let Some((c, _)) = Compact::regular(&g, x) else {
                    continue;
                };
                regular += 1;
                // Some rows' fourth value is the ghost at the row's end.
                by_ghost +=
                    c.corner
                        .iter()
                        .any(|&q| q as usize % sz[0] + 3 == sz[0] - 1) as usize;
                let data = [&vel[0][..], &vel[1], &vel[2]];
                let want = c.interpolate(data, st);
                // SAFETY: AVX2 is there (checked above).
                let got = unsafe { c.interpolate_rows(data, st) };
                for comp in 0..3 {
                    assert!(want[comp].is_finite(), "{x:?}");
                    assert_eq!(got[comp].to_bits(), want[comp].to_bits(), "{comp} at {x:?}");
                }
            }
            assert!(
                regular > 500 && by_ghost > 50,
                "{regular} regular, {by_ghost} by a ghost"
            );
        }
    }

    #[test]
    fn a_point_at_an_enormous_coordinate_is_not_regular() {
        let g = Grid::new([8, 8, 8], [1.0; 3], [true, true, false]);
        for bad in [f64::INFINITY, f64::NEG_INFINITY, 1e300, -1e300, f64::NAN] {
            for a in 0..3 {
                let mut x = [0.5; 3];
                x[a] = bad;
                assert!(Compact::regular(&g, x).is_none(), "{x:?}");
            }
        }
    }

    #[test]
    fn the_quick_floor_and_wrap_are_the_library_ones() {
        let mut s = 29;
        for t in 0..5000 {
            let v = match t {
                0 => -1.0,
                1 => 0.0,
                2 => -0.0,
                3 => 3.0,
                4 => -2.5,
                _ => (lcg(&mut s) - 0.5) * 1e4,
            };
            assert_eq!(floor(v), v.floor(), "{v}");
        }
        for n in [1, 2, 7, 256] {
            for i in -3 * n - 2..3 * n + 2 {
                assert_eq!(wrap(i, n), i.rem_euclid(n), "{i} mod {n}");
            }
        }
    }

    #[test]
    fn the_weights_from_one_root_are_the_kernel() {
        let mut s = 17;
        for t in 0..2000 {
            // Random offsets and the ends of the range.
            let d = match t {
                0 => -0.5,
                1 => 0.5 - f64::EPSILON,
                2 => 0.0,
                _ => lcg(&mut s) - 0.5,
            };
            let w = weights(d);
            let exact = [phi(d + 1.0), phi(d), phi(d - 1.0)];
            for q in 0..3 {
                assert!(
                    (w[q] - exact[q]).abs() < 4.0 * f64::EPSILON,
                    "{d}: {w:?} vs {exact:?}"
                );
            }
            assert!(
                (w.iter().sum::<f64>() - 1.0).abs() < 4.0 * f64::EPSILON,
                "{d}: {w:?}"
            );
        }
    }

    #[test]
    fn the_spread_weight_is_the_sum_over_the_unknown_points() {
        // Walls in y and z cut the stencils near them.
        let g = Grid::new([8, 7, 6], [1.0, 0.7, 0.6], [true, false, false]);
        let mut s = 23;
        let mut cut = 0;
        for _ in 0..400 {
            let x = [lcg(&mut s), 0.7 * lcg(&mut s), 0.6 * lcg(&mut s)];
            for st in Stencil::faces(&g, x) {
                let sum: f64 = (0..POINTS)
                    .filter(|&q| st.unknown & (1 << q) != 0)
                    .map(|q| st.weight(q))
                    .sum();
                cut += (st.unknown != ALL_POINTS) as usize;
                assert!(
                    (st.spread_weight() - sum).abs() < 8.0 * f64::EPSILON,
                    "{x:?}"
                );
            }
        }
        assert!(cut > 100, "few stencils cut by the walls: {cut}");
    }

    #[test]
    fn the_three_face_stencils_at_once_are_those_built_one_by_one() {
        // Periodic in x, walls in y and z, points near and away from the walls.
        let g = Grid::new([10, 9, 8], [1.0, 0.9, 0.8], [true, false, false]);
        let mut s = 5;
        for _ in 0..500 {
            let x = [
                1.2 * lcg(&mut s) - 0.1,
                0.9 * lcg(&mut s),
                0.8 * lcg(&mut s),
            ];
            let f = Stencil::faces(&g, x);
            for (c, st) in f.iter().enumerate() {
                assert_eq!(*st, Stencil::new(&g, Location::face(c), x), "{c} at {x:?}");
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
