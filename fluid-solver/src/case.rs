//! From the `[fluid]` table of a case to a ready [`Solver`]: derived parameters and the
//! initial condition.

use crate::boundary::{Boundary, FaceBc};
use crate::field::{Field, Velocity};
use crate::grid::{Grid, Location};
use crate::rk3::{Drive, Params, SetupError, Solver};
use crate::rng::SplitMix64;
use crate::schema::FluidCase;
use crate::schema::fluid::{Diffusion, DriveSpec, FluidSection, InitSpec};
use std::f64::consts::PI;

/// The grid of a (validated) section.
pub fn grid_of(f: &FluidSection) -> Grid {
    let bc = Boundary::new(f.bc.faces());
    Grid::new(f.grid.n, f.grid.l, bc.periodic())
}

/// The solver parameters of a (validated) section; `check_every` comes from `[run]`.
pub fn params_of(f: &FluidSection, check_every: u64) -> Params {
    Params {
        nu: f.viscosity(),
        drive: match f.drive {
            DriveSpec::None => Drive::None,
            DriveSpec::PressureGradient { gradient } => Drive::PressureGradient(gradient),
            DriveSpec::BulkVelocity { axis, velocity } => Drive::BulkVelocity {
                axis: axis.index(),
                velocity,
            },
        },
        cfl: f.time.cfl,
        dt_fixed: f.time.dt,
        dt_max: f.time.dt_max,
        dt_every: f.time.dt_every,
        dt_min: f.time.dt_min,
        div_tol: f.checks.div_tol,
        u_ref: f.checks.u_ref,
        check_every: check_every.max(1),
        threads: f.threads,
        implicit: f.time.diffusion == Diffusion::Implicit,
    }
}

/// A solver for a validated `[fluid]` section, with its initial condition set.
pub fn solver_from_section(f: &FluidSection, check_every: u64) -> Result<Solver, SetupError> {
    let grid = grid_of(f);
    let bc = Boundary::new(f.bc.faces());
    let mut s = Solver::new(grid, bc, params_of(f, check_every))?;
    let (vel, p) = initial_state(s.grid(), s.boundary(), &f.init);
    s.set_state(vel, p);
    if matches!(f.init, InitSpec::Laminar { noise, .. } if noise > 0.0) {
        s.project();
    }
    Ok(s)
}

/// A solver for a loaded case (which must have a `[fluid]` table).
pub fn solver_from_case(case: &FluidCase) -> Result<Solver, SetupError> {
    let f = case
        .fluid
        .as_ref()
        .expect("solver_from_case needs a case with a [fluid] table");
    solver_from_section(f, case.run.check_every)
}

/// The initial velocity and pressure of `init` on `grid`.
pub fn initial_state(grid: &Grid, bc: &Boundary, init: &InitSpec) -> (Velocity, Field) {
    let mut vel = Velocity::zeros(grid);
    let mut p = Field::zeros(grid, Location::Center);
    let n = grid.n.map(|n| n as isize);
    let each = |f: &mut Field, fun: &dyn Fn([f64; 3]) -> f64| {
        for k in 0..n[2] {
            for j in 0..n[1] {
                for i in 0..n[0] {
                    let x = grid.position(f.loc, i, j, k);
                    *f.at_mut(grid, i, j, k) = fun(x);
                }
            }
        }
    };
    match *init {
        InitSpec::Rest => {}
        InitSpec::Uniform { velocity } => {
            for c in 0..3 {
                each(&mut vel.0[c], &|_| velocity[c]);
            }
        }
        InitSpec::TaylorGreen { amplitude: a } => {
            let (kx, ky) = (2.0 * PI / grid.l[0], 2.0 * PI / grid.l[1]);
            let [u, v, _] = &mut vel.0;
            each(u, &|x| a * (kx * x[0]).sin() * (ky * x[1]).cos());
            each(v, &|x| -a * kx / ky * (kx * x[0]).cos() * (ky * x[1]).sin());
            each(&mut p, &|x| {
                a * a / 4.0
                    * ((2.0 * kx * x[0]).cos() + (kx / ky).powi(2) * (2.0 * ky * x[1]).cos())
            });
        }
        InitSpec::Laminar {
            axis,
            wall_axis,
            velocity,
            noise,
        } => {
            let (a, w) = (axis.index(), wall_axis.index());
            let wall = |s: usize| matches!(bc.faces[w][s], FaceBc::Wall { .. });
            let lw = grid.l[w];
            let profile = move |x: [f64; 3]| {
                let z = x[w] / lw;
                match (wall(0), wall(1)) {
                    (true, true) => 6.0 * velocity * z * (1.0 - z),
                    (true, false) => 1.5 * velocity * z * (2.0 - z),
                    _ => 1.5 * velocity * (1.0 - z) * (1.0 + z),
                }
            };
            each(&mut vel.0[a], &profile);
            if noise > 0.0 {
                let mut rng = SplitMix64::new(12345);
                for c in 0..3 {
                    let f = &mut vel.0[c];
                    for k in 0..n[2] {
                        for j in 0..n[1] {
                            for i in 0..n[0] {
                                *f.at_mut(grid, i, j, k) +=
                                    noise * velocity * 2.0 * (rng.uniform() - 0.5);
                            }
                        }
                    }
                }
            }
        }
    }
    (vel, p)
}

impl Solver {
    /// A solver for a loaded case with a `[fluid]` table (see [`solver_from_case`]).
    pub fn from_case(case: &FluidCase) -> Result<Solver, SetupError> {
        solver_from_case(case)
    }

    /// A solver for a validated `[fluid]` section, checks every `check_every` steps (see
    /// [`solver_from_section`]).
    pub fn from_section(f: &FluidSection, check_every: u64) -> Result<Solver, SetupError> {
        solver_from_section(f, check_every)
    }
}
