//! Implicit viscous diffusion: Crank-Nicolson inside each RK3 substep (CaNS's `is_impdiff`).
//!
//! With `[fluid.time] diffusion = "implicit"` the predictor keeps the convection explicit
//! (Wray's alpha_r, beta_r) and splits the viscous term evenly over the substep:
//!
//! ```text
//! u~ = u^{r-1} + dt (alpha_r N^{r-1} + beta_r N^{r-2}) - gamma_r dt grad p + c lap u^{r-1}
//! (1 - c lap) u* = u~,        c = gamma_r dt nu / 2
//! ```
//!
//! then forcing and projection as before, with the pressure update
//! `p += phi - c lap phi` (Brown, Cortez & Minion 2001). The step is then bounded by the
//! convective CFL only. Each component's Helmholtz problem is solved like the pressure's: a
//! transform per line in x and in y, a tridiagonal solve in z per mode (the Poisson solver's
//! stages, with the eigenvalues shifted by `-1/c`).
//!
//! Each component carries its own conditions: along an axis, a component tangential to the
//! faces lives half a cell inside them (a wall or inflow gives `ghost = 2v - u_0`: DST-II;
//! free-slip or outflow `ghost = u_0`: DCT-II; mixed: DCT-IV / DST-IV), a component normal to
//! them lives on the faces (a wall, free-slip face or inflow holds the boundary face: DST-I on
//! the `n - 1` interior faces). Along z any pair of conditions goes into the tridiagonal
//! matrix; along x and y the one the transforms cannot diagonalise, the outflow's normal
//! component, is refused (put the outflow on z, or keep the diffusion explicit).

use crate::boundary::{Boundary, VelocityEnd};
use crate::field::Velocity;
use crate::grid::{Axis, Grid};
use crate::poisson::Poisson;
use crate::poisson::eigenvalues::Pair;

/// Why implicit diffusion cannot be set up for a case.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DiffusionError {
    /// A condition the x or y transforms cannot diagonalise.
    #[error(
        "implicit diffusion cannot take the {side} face of {axis} ({what}); put it on z, or set fluid.time.diffusion = \"explicit\""
    )]
    Unsupported {
        /// The axis name.
        axis: &'static str,
        /// "lower" or "upper".
        side: &'static str,
        /// What is there.
        what: &'static str,
    },
    /// Too few cells for an unknown.
    #[error("implicit diffusion needs at least 2 cells along {axis} between its two faces")]
    TooFew {
        /// The axis name.
        axis: &'static str,
    },
}

const AXIS: [&str; 3] = ["x", "y", "z"];

/// One velocity component's Helmholtz problem.
struct Component {
    solver: Poisson,
    /// Unknowns per axis (starting at index 0 of the component's field).
    n: [usize; 3],
    /// The known boundary values' share of `lap u` at the first and last unknown of each axis
    /// (already divided by dx^2).
    ends: [[f64; 2]; 3],
}

/// The three components' solvers, sharing one right-hand-side buffer.
pub struct Diffusion {
    comps: [Component; 3],
    buf: Vec<f64>,
}

/// How one axis enters component `comp`'s problem: (pair, unknowns, z diagonal ends, boundary
/// shares). The z ends are in units of 1/dx^2, added to the -2 of the interior.
fn axis_plan(
    bc: &Boundary,
    grid: &Grid,
    comp: Axis,
    axis: Axis,
) -> Result<(Pair, usize, [f64; 2], [f64; 2]), DiffusionError> {
    let n = grid.n[axis];
    let i2 = grid.inv_d[axis] * grid.inv_d[axis];
    let ends = [0, 1].map(|s| bc.velocity_end(comp, axis, s));
    if ends[0] == VelocityEnd::Periodic {
        return Ok((Pair::PP, n, [0.0; 2], [0.0; 2]));
    }
    let side = |s: usize| if s == 0 { "lower" } else { "upper" };
    // Diagonal correction and boundary share of each end.
    let mut diag = [0.0; 2];
    let mut share = [0.0; 2];
    for s in 0..2 {
        match ends[s] {
            VelocityEnd::CenterDirichlet(v) => {
                diag[s] = -1.0;
                share[s] = 2.0 * v * i2;
            }
            VelocityEnd::CenterNeumann | VelocityEnd::FaceNeumann => diag[s] = 1.0,
            VelocityEnd::FaceDirichlet(v) => share[s] = v * i2,
            VelocityEnd::Periodic => unreachable!("both faces of an axis are periodic or neither"),
        }
    }
    // The normal component's unknowns end before a held upper face.
    let count = match ends[1] {
        VelocityEnd::FaceDirichlet(_) => n - 1,
        _ => n,
    };
    if count == 0 {
        return Err(DiffusionError::TooFew { axis: AXIS[axis] });
    }
    if axis == 2 {
        // Any pair: the tridiagonal matrix takes it as it is.
        return Ok((Pair::DD, count, diag, share));
    }
    use VelocityEnd as E;
    let pair = match ends {
        [E::CenterDirichlet(_), E::CenterDirichlet(_)] => Pair::DD,
        [E::CenterNeumann, E::CenterNeumann] => Pair::NN,
        [E::CenterNeumann, E::CenterDirichlet(_)] => Pair::ND,
        [E::CenterDirichlet(_), E::CenterNeumann] => Pair::DN,
        [E::FaceDirichlet(_), E::FaceDirichlet(_)] => Pair::DDf,
        _ => {
            let s = if matches!(ends[0], E::FaceNeumann) {
                0
            } else {
                1
            };
            return Err(DiffusionError::Unsupported {
                axis: AXIS[axis],
                side: side(s),
                what: "an outflow, whose normal velocity copies its neighbour",
            });
        }
    };
    Ok((pair, count, [0.0; 2], share))
}

/// Component `c`'s solver (its right-hand side buffer left empty: the components share one).
fn component(
    grid: &Grid,
    bc: &Boundary,
    c: Axis,
    chunks: usize,
) -> Result<Component, DiffusionError> {
    let mut pairs = [Pair::PP; 3];
    let mut n = [0; 3];
    let mut ends = [[0.0; 2]; 3];
    let mut zdiag = [0.0; 2];
    for a in 0..3 {
        let (pair, count, diag, share) = axis_plan(bc, grid, c, a)?;
        pairs[a] = pair;
        n[a] = count;
        ends[a] = share;
        if a == 2 {
            zdiag = diag;
        }
    }
    let az = grid.inv_d[2] * grid.inv_d[2];
    let mut bz = vec![-2.0 * az; n[2]];
    bz[0] += zdiag[0] * az;
    bz[n[2] - 1] += zdiag[1] * az;
    let inv_d2 = grid.inv_d.map(|d| d * d);
    let solver = Poisson::with_parts(n, pairs, inv_d2, bz, false, chunks);
    Ok(Component { solver, n, ends })
}

impl Diffusion {
    /// Plans the three components' solvers for `chunks` parallel workers.
    pub fn new(grid: &Grid, bc: &Boundary, chunks: usize) -> Result<Diffusion, DiffusionError> {
        let [u, v, w] = [0, 1, 2].map(|c| component(grid, bc, c, chunks));
        let comps = [u?, v?, w?];
        let len = comps
            .iter()
            .map(|c| c.n.iter().product::<usize>())
            .max()
            .unwrap_or(0);
        Ok(Diffusion {
            comps,
            buf: Vec::with_capacity(len),
        })
    }

    /// Replaces the interior unknowns of `u` by the solution of `(1 - c lap) u* = u` with each
    /// component's conditions (`c = gamma_r dt nu / 2 > 0`). Ghosts are not touched: the
    /// caller refills them. Allocates nothing; call it inside the solver's thread pool.
    pub fn solve(&mut self, grid: &Grid, u: &mut Velocity, c: f64) {
        debug_assert!(c > 0.0);
        let inv_c = 1.0 / c;
        let st = grid.strides();
        let (sy, sz) = (st[1], st[2]);
        let row0 = grid.idx(0, 0, -1);
        for (comp, field) in self.comps.iter_mut().zip(u.0.iter_mut()) {
            let [nx, ny, nz] = comp.n;
            let len = nx * ny * nz;
            // Within the capacity reserved at set-up: no allocation.
            self.buf.resize(len, 0.0);
            std::mem::swap(&mut comp.solver.rhs, &mut self.buf);
            let scale = comp.solver.scale();
            let ends = comp.ends;
            let data = &field.data;
            comp.solver.load(&|j, k, line: &mut [f64]| {
                let mut base = 0.0;
                if j == 0 {
                    base += ends[1][0];
                }
                if j == ny - 1 {
                    base += ends[1][1];
                }
                if k == 0 {
                    base += ends[2][0];
                }
                if k == nz - 1 {
                    base += ends[2][1];
                }
                let m0 = grid.idx(0, j as isize, k as isize);
                let src = &data[m0..][..nx];
                for (l, s) in line[..nx].iter_mut().zip(src) {
                    *l = -(s * inv_c + base) * scale;
                }
                line[0] -= ends[0][0] * scale;
                line[nx - 1] -= ends[0][1] * scale;
            });
            comp.solver
                .solve_into(-inv_c, &mut field.data, sz, sz, row0, sy);
            std::mem::swap(&mut comp.solver.rhs, &mut self.buf);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::boundary::{FaceBc, Stage};
    use crate::rng::SplitMix64;

    /// The unknowns of component `c` per axis: the range its problem solves for.
    fn range(bc: &Boundary, g: &Grid, c: usize, a: usize) -> std::ops::Range<isize> {
        let n = g.n[a] as isize;
        match bc.velocity_end(c, a, 1) {
            VelocityEnd::FaceDirichlet(_) => 0..n - 1,
            _ => 0..n,
        }
    }

    /// Solves with random right-hand sides, then applies `1 - c lap` to the result with the
    /// ghosts the boundary fill gives: it must return the right-hand side.
    fn residual(n: [usize; 3], faces: [[FaceBc; 2]; 3], chunks: usize) -> f64 {
        let bc = Boundary::new(faces);
        let g = Grid::new(n, [1.0, 1.3, 0.8], bc.periodic());
        let mut d = Diffusion::new(&g, &bc, chunks).unwrap();
        let mut rng = SplitMix64::new(11);
        let mut u = Velocity::zeros(&g);
        for f in u.0.iter_mut() {
            for v in f.data.iter_mut() {
                *v = rng.uniform() - 0.5;
            }
        }
        let b = u.clone();
        // c of a coarse step: the off-diagonal terms matter as much as the diagonal.
        let c = 0.3 * g.d[0] * g.d[0];
        d.solve(&g, &mut u, c);
        bc.fill_velocity(&g, &mut u, Stage::Predicted);
        let i2 = g.inv_d.map(|v| v * v);
        let mut worst = 0.0f64;
        for comp in 0..3 {
            let (rx, ry, rz) = (
                range(&bc, &g, comp, 0),
                range(&bc, &g, comp, 1),
                range(&bc, &g, comp, 2),
            );
            let f = &u.0[comp];
            for k in rz.clone() {
                for j in ry.clone() {
                    for i in rx.clone() {
                        let x = f.at(&g, i, j, k);
                        let lap = (f.at(&g, i + 1, j, k) - 2.0 * x + f.at(&g, i - 1, j, k)) * i2[0]
                            + (f.at(&g, i, j + 1, k) - 2.0 * x + f.at(&g, i, j - 1, k)) * i2[1]
                            + (f.at(&g, i, j, k + 1) - 2.0 * x + f.at(&g, i, j, k - 1)) * i2[2];
                        let r = x - c * lap - b.0[comp].at(&g, i, j, k);
                        worst = worst.max(r.abs());
                    }
                }
            }
        }
        worst
    }

    const P: FaceBc = FaceBc::Periodic;
    const W: FaceBc = FaceBc::Wall { velocity: [0.0; 3] };
    const S: FaceBc = FaceBc::FreeSlip;
    const O: FaceBc = FaceBc::Outflow;

    #[test]
    fn each_component_solves_its_own_helmholtz_problem() {
        let moving = FaceBc::Wall {
            velocity: [0.7, -0.4, 0.0],
        };
        let inflow = FaceBc::Inflow {
            velocity: [0.3, 1.1, -0.6],
        };
        let inflow_x = FaceBc::Inflow {
            velocity: [1.0, 0.2, 0.1],
        };
        let cases: [(&str, [[FaceBc; 2]; 3]); 7] = [
            ("periodic", [[P, P], [P, P], [P, P]]),
            ("channel", [[P, P], [P, P], [W, moving]]),
            ("channel, free-slip top", [[P, P], [P, P], [W, S]]),
            ("box", [[W, S], [S, moving], [W, W]]),
            ("inflow / outflow on z", [[P, P], [W, W], [inflow, O]]),
            ("outflow below", [[S, S], [P, P], [O, W]]),
            ("inflow on x, periodic z", [[inflow_x, W], [W, S], [P, P]]),
        ];
        for (name, faces) in cases {
            for chunks in [1, 3] {
                let r = residual([6, 5, 7], faces, chunks);
                assert!(r < 1e-11, "{name}, {chunks} chunks: residual {r:e}");
            }
        }
        // Degenerate sizes: one periodic cell, two cells between walls.
        let r = residual([1, 2, 3], [[P, P], [W, W], [W, S]], 2);
        assert!(r < 1e-11, "degenerate: residual {r:e}");
    }

    #[test]
    fn an_outflow_on_x_or_y_is_refused_and_named() {
        let bc = Boundary::new([[W, O], [P, P], [W, W]]);
        let g = Grid::new([4, 4, 4], [1.0; 3], bc.periodic());
        let e = Diffusion::new(&g, &bc, 1).err().expect("refused");
        let text = e.to_string();
        assert!(text.contains("upper face of x"), "{text}");
        assert!(text.contains("explicit"), "{text}");
    }
}
