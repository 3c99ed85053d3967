//! `fluid-solver coupled CASE_DIR --run-id ID [--restore DIR]`: the fluid's end of a coupled
//! run, a [`Participant`] served by [`coupler_proto::participant::serve`].
//!
//! Each STEP n (SPEC §3): receive the solid's markers of t_n → advance t_n → t_{n+1} with the
//! immersed boundary on those markers and the dt the launcher planned → publish the probe
//! tractions of step n. Every answer carries the fluid's stability limit for the next step
//! (its CFL rule, or `fluid.time.dt`), from which the launcher plans that step's dt. OUTPUT
//! writes a VTK snapshot (`fluid_<step>.vti` + `fluid.pvd`); CHECKPOINT saves u, p, t, the
//! drive's mean pressure gradient and the output series, which `--restore` reads back.

use crate::Solver;
use crate::case::solver_from_case;
use crate::ibm::Ibm;
use crate::output::VtkSeries;
use crate::rk3::Snapshot;
use crate::schema::FluidCase;
use crate::schema::ibm::IbmSection;
use anyhow::{Context, Result};
use coupler_proto::checkpoint;
use coupler_proto::coupling::Coupling;
use coupler_proto::messages::{Status, role};
use coupler_proto::participant::{Command, Participant, serve};
use coupler_proto::transport::{Endpoint, EndpointOptions, RunId};
use serde::{Deserialize, Serialize};
use std::path::Path;
use std::time::Duration;

/// `fluid-solver check CASE_DIR --facts`: the case's `[fluid]` section checked by its schema
/// (the launcher checks `[coupling]` and `[run]`, the solid program `[solid]`) and what the
/// launcher checks across sections with.
pub fn check_facts(case_dir: &Path) -> Result<coupler_proto::facts::Facts> {
    let (case, path) = FluidCase::load_unvalidated(case_dir)?;
    let f = case
        .fluid
        .as_ref()
        .context("the case has no [fluid] table")?;
    coupler_proto::case::validate_section(f, "fluid", &path)?;
    Ok(crate::schema::fluid_facts(f))
}

/// Runs the fluid's end of the coupled run `run_id` of the case in `case_dir` until the
/// launcher says STOP, first restoring the checkpoint folder `restore` when given.
pub fn run_coupled(case_dir: &Path, run_id: &str, restore: Option<&Path>) -> Result<()> {
    let run = RunId::parse(run_id).map_err(anyhow::Error::msg)?;
    let case = FluidCase::load(case_dir)?;
    let cpl = case
        .coupling
        .clone()
        .context("the case has no [coupling] table")?;
    case.fluid
        .as_ref()
        .context("the case has no [fluid] table")?;
    let mut ep = Endpoint::connect(EndpointOptions {
        run,
        role: role::FLUID,
        deadline: Duration::from_secs_f64(cpl.step_deadline_s),
        expected_markers: 1 << 12,
        protocol: coupler_proto::messages::PROTOCOL_VERSION,
    })?;
    let out = case_dir.join(&case.run.output_dir);
    let mut fluid = match CoupledFluid::new(&case, &out) {
        Ok(f) => f,
        Err(e) => {
            let _ = ep.send_failed(&format!("{e:#}"));
            return Err(e);
        }
    };
    serve(&mut ep, &mut fluid, &out, restore)
}

/// The immersed boundary of a coupled run: no bodies of its own (the markers come from the
/// solid each step), the forcing and probe rules of `[fluid.ibm]` and the gravity of
/// `[coupling]`.
pub fn coupled_ibm(case: &FluidCase, grid: &crate::grid::Grid) -> Ibm {
    let (section, nu) = match &case.fluid {
        Some(f) => (
            f.ibm.clone().unwrap_or_else(IbmSection::default),
            f.viscosity(),
        ),
        None => (IbmSection::default(), 0.0),
    };
    let mut ibm = Ibm::with_markers(
        grid,
        &[],
        section.iterations as usize,
        section.retraction,
        section.probe_length,
        nu,
    );
    ibm.set_probe_rules(&section);
    if let Some(c) = &case.coupling {
        ibm.gravity = c.gravity;
    }
    ibm
}

/// The fluid of a coupled run: the solver, its immersed boundary on the solid's markers, and
/// its output series.
pub struct CoupledFluid {
    solver: Solver,
    ibm: Ibm,
    series: VtkSeries,
    case_hash: u64,
}

/// What the fluid's checkpoint file holds.
#[derive(Serialize, Deserialize)]
struct FluidCheckpoint {
    solver: Snapshot,
    mean_pressure_gradient: [f64; 3],
    series: Vec<(f64, String)>,
}

impl CoupledFluid {
    /// The fluid of `case` at t = 0, writing its outputs into `out`.
    pub fn new(case: &FluidCase, out: &Path) -> Result<CoupledFluid> {
        let solver = solver_from_case(case)?;
        let ibm = coupled_ibm(case, solver.grid());
        let series = VtkSeries::new(out, "fluid")
            .with_context(|| format!("cannot create {}", out.display()))?;
        Ok(CoupledFluid {
            solver,
            ibm,
            series,
            case_hash: checkpoint::case_hash(case),
        })
    }

    /// The solver.
    pub fn solver(&self) -> &Solver {
        &self.solver
    }

    /// A status carrying the limits of the next step: `dt_limit` (the CFL rule of
    /// `fluid.time`, or its fixed dt), and its parts `dt_convective` (at CFL 1) and
    /// `dt_viscous`, from which the launcher may take a CFL per phase.
    fn limits(&mut self) -> Status {
        let (rate, other) = self.solver.stability_memo();
        let s = &self.solver;
        let conv = if rate > 0.0 {
            1.0 / rate
        } else if rate.is_nan() {
            f64::NAN
        } else {
            f64::INFINITY
        };
        let dt_limit =
            s.params()
                .dt_fixed
                .unwrap_or(Solver::dt_at_cfl(s.params().cfl, rate, other));
        Status {
            dt_limit,
            dt_convective: conv,
            dt_viscous: other,
            ..Default::default()
        }
    }
}

impl Participant for CoupledFluid {
    fn role(&self) -> u32 {
        role::FLUID
    }

    fn time(&self) -> f64 {
        self.solver.time()
    }

    fn ready(&mut self) -> Result<Status> {
        Ok(self.limits())
    }

    fn step(&mut self, c: &Command, edge: &mut dyn Coupling) -> Result<Status> {
        let s = c.info;
        self.ibm
            .fill_markers(self.solver.grid(), |m| edge.recv_markers(&s, m))?;
        let r = self.solver.step_dt(s.dt, &mut self.ibm)?;
        // The limits before the tractions go: the solid's sub-steps then never overlap fluid
        // work, so that the launcher's fluid / solid / exchange split adds up.
        let limits = self.limits();
        edge.send_tractions(&s, &self.ibm.tractions)?;
        Ok(Status {
            markers: self.ibm.markers.len() as u64,
            health: [r.cfl, r.div.unwrap_or(0.0), r.drive_force[0], 0.0],
            load: self.ibm.loads[0].force_forcing,
            ..limits
        })
    }

    fn output(&mut self, _c: &Command) -> Result<Status> {
        let s = &self.solver;
        self.series
            .write(s.grid(), s.velocity(), s.pressure(), s.time(), s.steps())
            .context("writing the fluid's VTK output")?;
        Ok(self.limits())
    }

    fn checkpoint(&mut self, c: &Command, file: &Path) -> Result<Status> {
        let state = FluidCheckpoint {
            solver: self.solver.snapshot(),
            mean_pressure_gradient: self.ibm.mean_pressure_gradient,
            series: self.series.pvd.entries().to_vec(),
        };
        checkpoint::write(file, role::FLUID, self.case_hash, c.info.step, &state)?;
        Ok(self.limits())
    }

    fn restore(&mut self, file: &Path) -> Result<u64> {
        let (step, state): (u64, FluidCheckpoint) =
            checkpoint::read(file, role::FLUID, self.case_hash)?;
        self.solver
            .restore(state.solver)
            .map_err(anyhow::Error::msg)
            .with_context(|| format!("restoring {}", file.display()))?;
        self.ibm.mean_pressure_gradient = state.mean_pressure_gradient;
        self.series.pvd.set_entries(state.series);
        Ok(step)
    }

    fn finish(&mut self) -> Result<()> {
        let t = &self.ibm.timing;
        if t.steps > 0 {
            let [st, int, spr, loads] = t.per_step_ms();
            tracing::info!(
                steps = t.steps,
                markers = self.ibm.markers.len(),
                "immersed boundary per step: stencils {st:.1} ms ({} builds), interpolation \
                 {int:.1} ms, spreading {spr:.1} ms, loads {loads:.1} ms",
                t.builds
            );
        }
        Ok(())
    }
}
