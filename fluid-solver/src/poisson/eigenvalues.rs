//! Eigenvalues of the 1D discrete second difference `f[i-1] - 2 f[i] + f[i+1]` under each pair
//! of pressure conditions, in the order of the transform coefficients of `transform`
//! (CaNS `eigenvalues.f90`; values are lambda dx^2, l = 1..n):
//!
//! - PP: -(2 - 2 cos(2 pi (l-1) / n)), real FFT, coefficient slots `[r0, r1, i1, r2, i2, ..]`
//! - NN: -(2 - 2 cos(pi (l-1) / n)), DCT-II
//! - DD: -(2 - 2 cos(pi l / n)), DST-II
//! - ND, DN: -(2 - 2 cos(pi (2l-1) / (2n))), DCT-IV / DST-IV
//! - DDf: -(2 - 2 cos(pi l / (n+1))), DST-I: `n` values on the nodes between two Dirichlet
//!   nodes (a velocity component normal to two walls, on its interior faces; implicit
//!   diffusion only, never the pressure)

use std::f64::consts::PI;

/// The pair of conditions of one axis (lower, upper).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Pair {
    /// Periodic.
    PP,
    /// Neumann - Neumann.
    NN,
    /// Dirichlet - Dirichlet.
    DD,
    /// Neumann (lower) - Dirichlet (upper).
    ND,
    /// Dirichlet (lower) - Neumann (upper).
    DN,
    /// Dirichlet at the two nodes beyond the line's ends (values on nodes, not cells).
    DDf,
}

/// The eigenvalue `lambda dx^2` of coefficient slot `m` (0-based) of an axis of `n` cells.
pub fn eigenvalue(pair: Pair, n: usize, m: usize) -> f64 {
    let nf = n as f64;
    let theta = match pair {
        Pair::PP => {
            // slot 0: k = 0; slots 2k-1, 2k: k; slot n-1 of an even n: n/2.
            let k = m.div_ceil(2);
            2.0 * PI * k as f64 / nf
        }
        Pair::NN => PI * m as f64 / nf,
        Pair::DD => PI * (m + 1) as f64 / nf,
        Pair::ND | Pair::DN => PI * (2 * m + 1) as f64 / (2.0 * nf),
        Pair::DDf => PI * (m + 1) as f64 / (nf + 1.0),
    };
    -(2.0 - 2.0 * theta.cos())
}

/// All `n` eigenvalues `lambda dx^2`.
pub fn eigenvalues(pair: Pair, n: usize) -> Vec<f64> {
    (0..n).map(|m| eigenvalue(pair, n, m)).collect()
}
