//! A scalar field on the staggered grid, ghost layers included.

use crate::grid::{Grid, Location};

/// Values at one [`Location`] of every stored point of a [`Grid`] (see `grid` for the indexing).
#[derive(Debug, Clone, PartialEq)]
pub struct Field {
    /// Where the values live.
    pub loc: Location,
    /// `grid.len()` values, x fastest; index with [`Grid::idx`].
    pub data: Vec<f64>,
}

impl Field {
    /// A zero field at `loc`.
    pub fn zeros(grid: &Grid, loc: Location) -> Field {
        Field {
            loc,
            data: vec![0.0; grid.len()],
        }
    }

    /// The value at `(i, j, k)`.
    #[inline(always)]
    pub fn at(&self, grid: &Grid, i: isize, j: isize, k: isize) -> f64 {
        self.data[grid.idx(i, j, k)]
    }

    /// A mutable reference to the value at `(i, j, k)`.
    #[inline(always)]
    pub fn at_mut(&mut self, grid: &Grid, i: isize, j: isize, k: isize) -> &mut f64 {
        &mut self.data[grid.idx(i, j, k)]
    }
}

/// The three staggered velocity components `u, v, w` (at `FaceX, FaceY, FaceZ`).
#[derive(Debug, Clone, PartialEq)]
pub struct Velocity(pub [Field; 3]);

impl Velocity {
    /// A zero velocity field.
    pub fn zeros(grid: &Grid) -> Velocity {
        Velocity([
            Field::zeros(grid, Location::FaceX),
            Field::zeros(grid, Location::FaceY),
            Field::zeros(grid, Location::FaceZ),
        ])
    }
}
