//! The uniform staggered grid (SPEC §1, CaNS's layout).
//!
//! Cells are numbered `i = 0..nx` (likewise `j`, `k`), the cell centre of `i` lies at
//! `x = (i + 1/2) dx`. A face field stores at index `i` the face on the *upper* side of cell
//! `i`, at `x = (i + 1) dx` (CaNS: `u(i)` at `x_i`); index `-1` is the lower boundary face
//! `x = 0`, index `nx - 1` the upper boundary face `x = L`. Every field has one ghost layer
//! on each side in every direction (`halo = 1`), so indices run over `-1..=n`.

/// One axis: 0 = x, 1 = y, 2 = z.
pub type Axis = usize;

/// The grid: cell counts, spacings and which axes are periodic. Shared by `&` everywhere.
#[derive(Debug, Clone, PartialEq)]
pub struct Grid {
    /// Cell counts per axis.
    pub n: [usize; 3],
    /// Domain lengths per axis.
    pub l: [f64; 3],
    /// Cell sizes `l / n`.
    pub d: [f64; 3],
    /// Reciprocal cell sizes.
    pub inv_d: [f64; 3],
    /// Whether each axis is periodic.
    pub periodic: [bool; 3],
}

/// Ghost layers on each side.
pub const HALO: usize = 1;

impl Grid {
    /// A grid of `n` cells over lengths `l`.
    #[track_caller]
    pub fn new(n: [usize; 3], l: [f64; 3], periodic: [bool; 3]) -> Grid {
        assert!(n.iter().all(|&n| n >= 1), "cell counts must be >= 1: {n:?}");
        assert!(l.iter().all(|&l| l > 0.0), "lengths must be > 0: {l:?}");
        let d = [l[0] / n[0] as f64, l[1] / n[1] as f64, l[2] / n[2] as f64];
        Grid {
            n,
            l,
            d,
            inv_d: [1.0 / d[0], 1.0 / d[1], 1.0 / d[2]],
            periodic,
        }
    }

    /// Stored points per axis, ghosts included (`n + 2`).
    #[inline]
    pub fn stored(&self) -> [usize; 3] {
        [
            self.n[0] + 2 * HALO,
            self.n[1] + 2 * HALO,
            self.n[2] + 2 * HALO,
        ]
    }

    /// Total number of stored values of one field (never 0: a grid has at least one cell).
    #[inline]
    #[allow(clippy::len_without_is_empty)]
    pub fn len(&self) -> usize {
        let s = self.stored();
        s[0] * s[1] * s[2]
    }

    /// Number of interior cells.
    #[inline]
    pub fn cells(&self) -> usize {
        self.n[0] * self.n[1] * self.n[2]
    }

    /// Linear index of the point `(i, j, k)`, each in `-1..=n`. x is contiguous.
    #[inline(always)]
    pub fn idx(&self, i: isize, j: isize, k: isize) -> usize {
        let s = self.stored();
        debug_assert!(i >= -1 && i <= self.n[0] as isize);
        debug_assert!(j >= -1 && j <= self.n[1] as isize);
        debug_assert!(k >= -1 && k <= self.n[2] as isize);
        (i + 1) as usize + s[0] * ((j + 1) as usize + s[1] * (k + 1) as usize)
    }

    /// Strides of the linear index along x, y, z.
    #[inline]
    pub fn strides(&self) -> [usize; 3] {
        let s = self.stored();
        [1, s[0], s[0] * s[1]]
    }
}

/// Where a field's values live on the staggered grid.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Location {
    /// Cell centres (pressure).
    Center,
    /// x faces (u).
    FaceX,
    /// y faces (v).
    FaceY,
    /// z faces (w).
    FaceZ,
}

impl Location {
    /// The face location of velocity component `axis`.
    pub fn face(axis: Axis) -> Location {
        [Location::FaceX, Location::FaceY, Location::FaceZ][axis]
    }

    /// Offset of the stored point `(i, j, k)` from `(i, j, k) * d`, in cell units:
    /// 1/2 in every direction for a centre, 1 along the staggered axis of a face.
    pub fn offset(self) -> [f64; 3] {
        match self {
            Location::Center => [0.5, 0.5, 0.5],
            Location::FaceX => [1.0, 0.5, 0.5],
            Location::FaceY => [0.5, 1.0, 0.5],
            Location::FaceZ => [0.5, 0.5, 1.0],
        }
    }
}

impl Grid {
    /// Physical coordinates of the stored point `(i, j, k)` of a field at `loc`.
    #[inline]
    pub fn position(&self, loc: Location, i: isize, j: isize, k: isize) -> [f64; 3] {
        let o = loc.offset();
        [
            (i as f64 + o[0]) * self.d[0],
            (j as f64 + o[1]) * self.d[1],
            (k as f64 + o[2]) * self.d[2],
        ]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn index_is_x_contiguous_and_covers_ghosts() {
        let g = Grid::new([3, 4, 5], [1.0, 1.0, 1.0], [true; 3]);
        assert_eq!(g.idx(-1, -1, -1), 0);
        assert_eq!(g.idx(3, 4, 5), g.len() - 1);
        assert_eq!(g.idx(1, 0, 0) - g.idx(0, 0, 0), 1);
        assert_eq!(g.idx(0, 1, 0) - g.idx(0, 0, 0), g.strides()[1]);
        assert_eq!(g.idx(0, 0, 1) - g.idx(0, 0, 0), g.strides()[2]);
    }

    #[test]
    fn face_positions_follow_cans() {
        let g = Grid::new([4, 4, 4], [1.0, 2.0, 4.0], [false; 3]);
        assert_eq!(g.position(Location::FaceX, -1, 0, 0)[0], 0.0);
        assert_eq!(g.position(Location::FaceX, 3, 0, 0)[0], 1.0);
        assert_eq!(g.position(Location::Center, 0, 0, 0), [0.125, 0.25, 0.5]);
    }
}
