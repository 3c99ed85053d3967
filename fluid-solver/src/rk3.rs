//! The solver: state, workspace and Wray's low-storage RK3 step with the incremental pressure
//! correction, in the order of SPEC §1 (CaNS `main.f90` / `rk.f90`, Breugem 2012):
//!
//! ```text
//! RHS(u)    = -div(u u) + nu lap u
//! u*        = u^{r-1} + dt (alpha_r RHS^{r-1} + beta_r RHS^{r-2} - gamma_r grad p^{r-3/2})
//! u^        = u* + gamma_r dt f_ibm                      (Forcing::apply)
//! lap phi   = div u^ / (gamma_r dt)
//! u^r       = u^ - gamma_r dt grad phi
//! p^{r-1/2} = p^{r-3/2} + phi
//! ```

use crate::boundary::{Boundary, FaceBc, Stage};
use crate::diagnostics;
use crate::diffusion::Diffusion;
use crate::field::{Field, Velocity};
use crate::forcing::{Forcing, SubstepInfo};
use crate::grid::{Grid, Location};
use crate::momentum::{self, PredictCoefs};
use crate::operators;
use crate::poisson::Poisson;

/// Wray's alpha_r.
pub const ALPHA: [f64; 3] = [8.0 / 15.0, 5.0 / 12.0, 3.0 / 4.0];
/// Wray's beta_r.
pub const BETA: [f64; 3] = [0.0, -17.0 / 60.0, -5.0 / 12.0];
/// gamma_r = alpha_r + beta_r.
pub const GAMMA: [f64; 3] = [8.0 / 15.0, 2.0 / 15.0, 1.0 / 3.0];

/// Viscous stability factor of RK3: dt <= VISC_SAFETY / (nu sum_i 4 / dx_i^2) (CaNS: 1.65).
pub const VISC_SAFETY: f64 = 1.65;

/// How the flow is driven.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Drive {
    /// Nothing.
    None,
    /// A constant force per unit volume.
    PressureGradient([f64; 3]),
    /// A mean pressure gradient adjusted each substep to keep the bulk velocity of `axis`.
    BulkVelocity {
        /// Flow axis (periodic).
        axis: usize,
        /// The bulk velocity.
        velocity: f64,
    },
}

/// The derived, validated parameters of a fluid run.
#[derive(Debug, Clone, PartialEq)]
pub struct Params {
    /// Kinematic viscosity.
    pub nu: f64,
    /// Driving.
    pub drive: Drive,
    /// CFL number.
    pub cfl: f64,
    /// A fixed time step (no CFL rule).
    pub dt_fixed: Option<f64>,
    /// Upper bound on dt.
    pub dt_max: f64,
    /// Recompute dt every this many steps.
    pub dt_every: u64,
    /// dt collapse threshold.
    pub dt_min: f64,
    /// Divergence tolerance on max|div u| dx_min / u_ref.
    pub div_tol: f64,
    /// Reference velocity of the divergence check.
    pub u_ref: f64,
    /// Run the health checks every this many steps.
    pub check_every: u64,
    /// Worker threads (0: one per core).
    pub threads: usize,
    /// Viscous term by Crank-Nicolson in each substep (`diffusion`): no viscous dt limit.
    pub implicit: bool,
}

/// What a step reports.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepReport {
    /// Steps taken so far (this one included).
    pub step: u64,
    /// Time at the end of the step.
    pub time: f64,
    /// The step's dt.
    pub dt: f64,
    /// CFL number of the step: dt max_i(max|u_i| / dx_i) at its start.
    pub cfl: f64,
    /// max|div u| dx_min / u_ref at the end of the step, when the checks ran.
    pub div: Option<f64>,
    /// The mean driving force per unit volume over the step (the mean pressure gradient
    /// -dP/dx_i of a bulk-velocity drive).
    pub drive_force: [f64; 3],
}

/// The fluid's state in a checkpoint (see [`Solver::snapshot`]).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Snapshot {
    /// The grid's cells per axis (checked on restore).
    pub n: [usize; 3],
    /// t.
    pub time: f64,
    /// Steps taken.
    pub step: u64,
    /// The dt of the last step.
    pub dt: f64,
    /// The three face-velocity components, ghosts included.
    pub vel: [Vec<f64>; 3],
    /// The pressure, ghosts included.
    pub p: Vec<f64>,
}

/// A step that cannot go on (SPEC: checks that stop the run).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum StepError {
    /// A NaN or infinity in the fields.
    #[error("step {step}, t = {time}: non-finite velocity or pressure")]
    NonFinite {
        /// The step.
        step: u64,
        /// Its time.
        time: f64,
    },
    /// The divergence after the projection exceeds the tolerance.
    #[error(
        "step {step}, t = {time}: max|div u| dx / u_ref = {div:e} above fluid.checks.div_tol = {tol:e}"
    )]
    Divergence {
        /// The step.
        step: u64,
        /// Its time.
        time: f64,
        /// The divergence measure.
        div: f64,
        /// The tolerance.
        tol: f64,
    },
    /// The CFL time step fell below fluid.time.dt_min.
    #[error(
        "step {step}, t = {time}: dt = {dt:e} below fluid.time.dt_min = {dt_min:e} (max|u| = {umax:e})"
    )]
    DtCollapse {
        /// The step.
        step: u64,
        /// Its time.
        time: f64,
        /// The time step.
        dt: f64,
        /// The threshold.
        dt_min: f64,
        /// Largest velocity magnitude component.
        umax: f64,
    },
}

/// Why a solver could not be built.
#[derive(Debug, thiserror::Error)]
pub enum SetupError {
    /// The thread pool could not be started.
    #[error("cannot start {threads} fluid threads: {message}")]
    Threads {
        /// Requested count.
        threads: usize,
        /// rayon's message.
        message: String,
    },
    /// Implicit diffusion cannot take the case's conditions.
    #[error(transparent)]
    Diffusion(#[from] crate::diffusion::DiffusionError),
    /// A bulk-velocity drive along an axis that is not periodic (the case schema refuses it
    /// too): its shift would move that axis's boundary faces.
    #[error("a bulk-velocity drive along axis {axis}, which is not periodic")]
    DriveAxis {
        /// The drive's axis.
        axis: usize,
    },
}

/// The fluid solver: grid, boundary conditions, state and workspace. Build it with
/// [`Solver::new`] (or `case::solver_from_section`), set the velocity if needed, and call
/// [`Solver::step`].
pub struct Solver {
    grid: Grid,
    bc: Boundary,
    params: Params,
    vel: Velocity,
    p: Field,
    ustar: Velocity,
    rhs: Velocity,
    phi: Field,
    poisson: Poisson,
    diffusion: Option<Diffusion>,
    pool: rayon::ThreadPool,
    time: f64,
    step: u64,
    dt: f64,
    cfl_now: f64,
    /// [`Solver::stability`] of the current velocity, once asked for (`None` after the
    /// velocity changes).
    stability_memo: Option<(f64, f64)>,
}

impl Solver {
    /// A solver at rest (u = 0, p = 0, t = 0).
    pub fn new(grid: Grid, bc: Boundary, params: Params) -> Result<Solver, SetupError> {
        if let Drive::BulkVelocity { axis, .. } = params.drive
            && !grid.periodic[axis]
        {
            return Err(SetupError::DriveAxis { axis });
        }
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(params.threads)
            .build()
            .map_err(|e| SetupError::Threads {
                threads: params.threads,
                message: e.to_string(),
            })?;
        let chunks = pool.current_num_threads();
        let poisson = Poisson::new(&grid, &bc, chunks);
        let diffusion = if params.implicit {
            Some(Diffusion::new(&grid, &bc, chunks)?)
        } else {
            None
        };
        let mut s = Solver {
            vel: Velocity::zeros(&grid),
            p: Field::zeros(&grid, Location::Center),
            ustar: Velocity::zeros(&grid),
            rhs: Velocity::zeros(&grid),
            phi: Field::zeros(&grid, Location::Center),
            poisson,
            diffusion,
            pool,
            grid,
            bc,
            params,
            time: 0.0,
            step: 0,
            dt: 0.0,
            cfl_now: 0.0,
            stability_memo: None,
        };
        s.bc.fill_velocity(&s.grid, &mut s.vel, Stage::Predicted);
        Ok(s)
    }

    /// The state a checkpoint holds: u^n, p^n (ghosts included), t, the step count and the
    /// current dt. Everything else is scratch of a step or set up from the case.
    pub fn snapshot(&self) -> Snapshot {
        Snapshot {
            n: self.grid.n,
            time: self.time,
            step: self.step,
            dt: self.dt,
            vel: std::array::from_fn(|d| self.vel.0[d].data.clone()),
            p: self.p.data.clone(),
        }
    }

    /// Restores a [`Solver::snapshot`] of a solver of the same grid.
    pub fn restore(&mut self, s: Snapshot) -> Result<(), String> {
        self.stability_memo = None;
        let len = self.grid.len();
        if s.n != self.grid.n || s.p.len() != len || s.vel.iter().any(|v| v.len() != len) {
            return Err(format!(
                "the saved fluid has a {:?} grid, this case a {:?} grid",
                s.n, self.grid.n
            ));
        }
        let [u, v, w] = s.vel;
        self.vel.0[0].data = u;
        self.vel.0[1].data = v;
        self.vel.0[2].data = w;
        self.p.data = s.p;
        self.time = s.time;
        self.step = s.step;
        self.dt = s.dt;
        Ok(())
    }

    /// The grid.
    pub fn grid(&self) -> &Grid {
        &self.grid
    }
    /// The boundary conditions.
    pub fn boundary(&self) -> &Boundary {
        &self.bc
    }
    /// The parameters.
    pub fn params(&self) -> &Params {
        &self.params
    }
    /// The velocity u^n (ghosts filled).
    pub fn velocity(&self) -> &Velocity {
        &self.vel
    }
    /// The pressure p^{n-1/2} (ghosts filled).
    pub fn pressure(&self) -> &Field {
        &self.p
    }
    /// Current time.
    pub fn time(&self) -> f64 {
        self.time
    }
    /// Steps taken.
    pub fn steps(&self) -> u64 {
        self.step
    }
    /// The dt of the last step (0 before the first).
    pub fn dt(&self) -> f64 {
        self.dt
    }
    /// Worker threads in use.
    pub fn threads(&self) -> usize {
        self.pool.current_num_threads()
    }

    /// Replaces the velocity and pressure (e.g. an initial condition); ghosts are filled.
    pub fn set_state(&mut self, vel: Velocity, p: Field) {
        self.stability_memo = None;
        assert_eq!(
            vel.0[0].data.len(),
            self.grid.len(),
            "velocity of another grid"
        );
        assert_eq!(p.data.len(), self.grid.len(), "pressure of another grid");
        self.vel = vel;
        self.p = p;
        self.bc
            .fill_velocity(&self.grid, &mut self.vel, Stage::Predicted);
        self.bc.fill_pressure(&self.grid, &mut self.p);
    }

    /// Projects the current velocity onto divergence-free fields (p unchanged).
    pub fn project(&mut self) {
        self.stability_memo = None;
        let Solver {
            grid,
            bc,
            vel,
            phi,
            poisson,
            pool,
            ..
        } = self;
        pool.install(|| {
            poisson.solve_div(grid, vel, 1.0, phi, None);
            bc.fill_pressure(grid, phi);
            let mut dummy = Field::zeros(grid, Location::Center);
            operators::correct(grid, vel, &mut dummy, phi, 1.0, [0.0; 3], false);
            for a in 0..3 {
                if bc.faces[a][0] == FaceBc::Outflow {
                    operators::correct_lower_face(grid, &mut vel.0[a], phi, a, 1.0);
                }
            }
            bc.fill_velocity(grid, vel, Stage::Projected);
        });
    }

    /// max|div u| dx_min / u_ref of the current velocity.
    pub fn divergence(&self) -> f64 {
        let dmin = self.grid.d.iter().cloned().fold(f64::INFINITY, f64::min);
        self.pool
            .install(|| operators::divergence_max(&self.grid, &self.vel))
            * dmin
            / self.params.u_ref
    }

    /// The stable time step of the current velocity:
    /// `min(cfl / max_i(max|u_i| / dx_i), VISC_SAFETY / (4 nu sum 1/dx_i^2), dt_max)`.
    pub fn stable_dt(&self) -> (f64, f64) {
        let (rate, other) = self.stability();
        (Solver::dt_at_cfl(self.params.cfl, rate, other), rate)
    }

    /// The stable dt at CFL `cfl` of the two parts of [`Solver::stability`]:
    /// min(cfl / rate, other) (other alone at rest or with a NaN rate).
    pub fn dt_at_cfl(cfl: f64, rate: f64, other: f64) -> f64 {
        let conv = if rate > 0.0 {
            cfl / rate
        } else {
            f64::INFINITY
        };
        conv.min(other)
    }

    /// [`Solver::stability`], remembered until the velocity changes: a coupled fluid reports
    /// its limits after a step and checks the commanded dt against them at the start of the
    /// next, one scan of the grid for both.
    pub fn stability_memo(&mut self) -> (f64, f64) {
        if let Some(s) = self.stability_memo {
            return s;
        }
        let s = self.stability();
        self.stability_memo = Some(s);
        s
    }

    /// The two parts of the stability limit: the convective rate max_i(max|u_i| / dx_i) (NaN
    /// when the velocity is not finite), and the other bounds, min(viscous limit, dt_max).
    /// The stable dt at CFL c is min(c / rate, other).
    pub fn stability(&self) -> (f64, f64) {
        let rates = self
            .pool
            .install(|| diagnostics::max_rate(&self.grid, &self.vel));
        self.stability_of(rates)
    }

    /// [`Solver::stability`] from the per-component rates max|u_c| / dx_c.
    fn stability_of(&self, rates: [f64; 3]) -> (f64, f64) {
        let rate = rates.into_iter().fold(0.0, diagnostics::max_or_nan);
        let s2: f64 = self.grid.inv_d.iter().map(|v| v * v).sum();
        let visc = if self.params.implicit {
            f64::INFINITY
        } else {
            VISC_SAFETY / (4.0 * self.params.nu * s2)
        };
        (rate, visc.min(self.params.dt_max))
    }

    /// Advances t_n -> t_{n+1}: three RK3 substeps, the forcing hook after each predictor,
    /// `forcing.end_of_step` at the end. On return the velocity is divergence-free to round-off
    /// and its ghosts and the pressure's are filled.
    pub fn step(&mut self, forcing: &mut dyn Forcing) -> Result<StepReport, StepError> {
        self.step_with(None, forcing)
    }

    /// [`Solver::step`] with the dt `dt` a coupled run's launcher planned (from this solver's
    /// [`Solver::stable_dt`] and the other limits), instead of the solver's own rule.
    pub fn step_dt(&mut self, dt: f64, forcing: &mut dyn Forcing) -> Result<StepReport, StepError> {
        self.step_with(Some(dt), forcing)
    }

    fn step_with(
        &mut self,
        commanded: Option<f64>,
        forcing: &mut dyn Forcing,
    ) -> Result<StepReport, StepError> {
        let first = self.step == 0;
        if let Some(dt) = commanded {
            let (rate, _) = self.stability_memo();
            if !rate.is_finite() {
                return Err(StepError::NonFinite {
                    step: self.step,
                    time: self.time,
                });
            }
            self.dt = dt;
            self.cfl_now = rate * dt;
        } else if first
            || self.step.is_multiple_of(self.params.dt_every)
            || self.params.dt_fixed.is_some()
        {
            let (dt_cfl, rate) = self.stable_dt();
            if !rate.is_finite() {
                return Err(StepError::NonFinite {
                    step: self.step,
                    time: self.time,
                });
            }
            let dt = self.params.dt_fixed.unwrap_or(dt_cfl);
            if dt_cfl < self.params.dt_min && self.params.dt_fixed.is_none() {
                return Err(StepError::DtCollapse {
                    step: self.step,
                    time: self.time,
                    dt,
                    dt_min: self.params.dt_min,
                    umax: rate * self.grid.d.iter().cloned().fold(0.0, f64::max),
                });
            }
            self.dt = dt;
            self.cfl_now = rate * dt;
        }
        // The velocity changes from here on.
        self.stability_memo = None;
        let dt = self.dt;
        let mut drive_force = [0.0; 3];
        // The last substep's correction also takes the new velocity's largest |u_c|: the
        // stability limit of the next step without a scan of the grid of its own.
        let mut maxima = None;
        for r in 0..3 {
            let gamma_dt = GAMMA[r] * dt;
            let force = match self.params.drive {
                Drive::PressureGradient(g) => g,
                _ => [0.0; 3],
            };
            let coefs = PredictCoefs {
                dt_alpha: ALPHA[r] * dt,
                dt_beta: BETA[r] * dt,
                gamma_dt,
                nu: self.params.nu,
                force,
                implicit: self.params.implicit,
            };
            let cn = 0.5 * gamma_dt * self.params.nu;
            {
                let Solver {
                    grid,
                    bc,
                    vel,
                    p,
                    ustar,
                    rhs,
                    pool,
                    diffusion,
                    ..
                } = self;
                pool.install(|| {
                    momentum::predict(grid, vel, &p.data, rhs, ustar, &coefs);
                    if let Some(d) = diffusion {
                        d.solve(grid, ustar, cn);
                    }
                });
                bc.fill_velocity(grid, ustar, Stage::Predicted);
            }
            let info = SubstepInfo {
                step: self.step,
                substep: r + 1,
                time: self.time,
                dt,
                gamma_dt,
            };
            if forcing.is_active() {
                forcing.apply(&self.grid, &mut self.ustar, &info);
                self.bc
                    .fill_velocity(&self.grid, &mut self.ustar, Stage::Predicted);
            }
            let Solver {
                grid,
                bc,
                vel,
                p,
                ustar,
                phi,
                poisson,
                pool,
                ..
            } = self;
            pool.install(|| {
                let mut shift = [0.0; 3];
                let mean_of = match self.params.drive {
                    Drive::BulkVelocity { axis, .. } => Some(axis),
                    _ => None,
                };
                // The divergence does not see a uniform shift along a periodic axis, so the
                // bulk correction is computed in the same pass and applied with the projection.
                let mean = poisson.solve_div(grid, ustar, 1.0 / gamma_dt, phi, mean_of);
                match self.params.drive {
                    Drive::BulkVelocity { axis, velocity } => {
                        shift[axis] = velocity - mean;
                        drive_force[axis] += shift[axis] / dt;
                    }
                    Drive::PressureGradient(g) => {
                        for a in 0..3 {
                            drive_force[a] += GAMMA[r] * g[a];
                        }
                    }
                    Drive::None => {}
                }
                bc.fill_pressure(grid, phi);
                // The x ghosts of u* and p are all refilled below unless x_lo is an outflow.
                let scan = r == 2;
                maxima = if bc.faces[0][0] == FaceBc::Outflow {
                    operators::correct(grid, ustar, p, phi, gamma_dt, shift, scan)
                } else {
                    operators::correct_sweep(grid, ustar, p, phi, gamma_dt, shift, scan)
                };
                if self.params.implicit {
                    operators::add_laplacian(grid, p, phi, -cn);
                }
                for a in 0..3 {
                    if bc.faces[a][0] == FaceBc::Outflow {
                        operators::correct_lower_face(grid, &mut ustar.0[a], phi, a, gamma_dt);
                    }
                }
            });
            std::mem::swap(vel, ustar);
            bc.fill_velocity(grid, vel, Stage::Projected);
            bc.fill_pressure(grid, p);
        }
        let m = maxima.expect("the third substep's correction takes the maxima");
        let limit = self.stability_of(std::array::from_fn(|c| m[c] * self.grid.inv_d[c]));
        self.stability_memo = Some(limit);
        self.time += dt;
        self.step += 1;
        let mut report = StepReport {
            step: self.step,
            time: self.time,
            dt,
            cfl: self.cfl_now,
            div: None,
            drive_force,
        };
        if self.step.is_multiple_of(self.params.check_every) {
            // The velocity's part from the limit the correction took (NaN or infinite where a
            // value is not finite).
            let finite = limit.0.is_finite() && self.pool.install(|| diagnostics::finite(&self.p));
            if !finite {
                return Err(StepError::NonFinite {
                    step: self.step,
                    time: self.time,
                });
            }
            let div = self.divergence();
            // Written so that a NaN divergence fails too.
            #[allow(clippy::neg_cmp_op_on_partial_ord)]
            if !(div <= self.params.div_tol) {
                return Err(StepError::Divergence {
                    step: self.step,
                    time: self.time,
                    div,
                    tol: self.params.div_tol,
                });
            }
            report.div = Some(div);
        }
        let end = crate::forcing::StepEnd {
            time: self.time,
            dt,
            drive_force,
        };
        forcing.end_of_step(&self.grid, &self.vel, &self.p, &end);
        Ok(report)
    }
}
