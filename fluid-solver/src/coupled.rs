//! `fluid-solver coupled CASE_DIR --run-id ID`: the fluid's end of a coupled run.
//!
//! The loop has the preCICE shape (SPEC §3, STYLE §9): for each STEP n of the launcher,
//! receive the solid's markers of t_n → advance t_n → t_{n+1} with the immersed boundary on
//! those markers → publish the probe tractions of step n → report DONE with the next stable dt.
//! OUTPUT writes a VTK snapshot (`fluid_<step>.vti` + `fluid.pvd`, written to a temporary name
//! and renamed). STOP ends the loop. Any error is reported to the launcher (FAILED) before
//! returning it.
//!
//! The coupled dt is the fluid's: READY and every DONE carry the dt the solver will take next
//! (its CFL rule, or `fluid.time.dt`), the launcher sends it back in the next STEP, and a step
//! whose dt differs is an error.

use crate::Solver;
use crate::case::solver_from_case;
use crate::ibm::Ibm;
use crate::output::VtkSeries;
use anyhow::{Context, Result, bail};
use coupler_proto::case::Case;
use coupler_proto::case::ibm::IbmSection;
use coupler_proto::coupling::Coupling;
use coupler_proto::messages::{Marker, Status, command, role};
use coupler_proto::transport::{Endpoint, EndpointOptions, RunId};
use std::path::Path;
use std::time::{Duration, Instant};

/// The dt the solver takes on its next step.
fn next_dt(s: &Solver) -> f64 {
    s.params().dt_fixed.unwrap_or_else(|| s.stable_dt().0)
}

/// Runs the fluid's end of the coupled run `run_id` of the case in `case_dir` until the
/// launcher says STOP.
pub fn run_coupled(case_dir: &Path, run_id: &str) -> Result<()> {
    let run = RunId::parse(run_id).map_err(anyhow::Error::msg)?;
    let case = Case::load(case_dir)?;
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
    let result = (|| -> Result<()> {
        let solver = solver_from_case(&case)?;
        let ibm = coupled_ibm(&case, solver.grid());
        let base = if case_dir.is_dir() {
            case_dir.to_path_buf()
        } else {
            case_dir.parent().unwrap_or(Path::new(".")).to_path_buf()
        };
        let out = base.join(&case.run.output_dir);
        let series = VtkSeries::new(&out, "fluid")
            .with_context(|| format!("cannot create {}", out.display()))?;
        coupled_loop(&mut ep, solver, ibm, series)
    })();
    match result {
        // A STOP while waiting for the peer (it died, or Ctrl-C) is a clean stop.
        Err(e)
            if matches!(
                e.downcast_ref::<coupler_proto::coupling::CouplingError>(),
                Some(coupler_proto::coupling::CouplingError::Stopped { .. })
            ) =>
        {
            tracing::info!("{e}");
            Ok(())
        }
        Err(e) => {
            let _ = ep.send_failed(&format!("{e:#}"));
            Err(e)
        }
        Ok(()) => Ok(()),
    }
}

/// The immersed boundary of a coupled run: no bodies of its own (the markers come from the
/// solid each step), the forcing and probe rules of `[fluid.ibm]` and the gravity of
/// `[coupling]`. The in-process driver of the tests builds it here too.
pub fn coupled_ibm(case: &Case, grid: &crate::grid::Grid) -> Ibm {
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

fn coupled_loop(
    ep: &mut Endpoint,
    mut solver: Solver,
    mut ibm: Ibm,
    mut series: VtkSeries,
) -> Result<()> {
    let mut markers: Vec<Marker> = Vec::new();
    ep.send_ready(Status {
        dt_limit: next_dt(&solver),
        ..Default::default()
    })?;
    loop {
        let c = ep.next_command()?;
        let s = ep.current;
        match c.command {
            command::STEP => {
                let _span = tracing::debug_span!("fluid.coupled_step", step = s.step).entered();
                if (solver.time() - s.time).abs() > 1e-9 * s.time.abs().max(1.0) {
                    bail!(
                        "the launcher's step {} starts at t = {:e} but the fluid is at t = {:e}",
                        s.step,
                        s.time,
                        solver.time()
                    );
                }
                ep.recv_markers(&s, &mut markers)?;
                let t0 = Instant::now();
                ibm.set_markers(solver.grid(), &markers);
                let r = solver.step(&mut ibm)?;
                if (r.dt - s.dt).abs() > 1e-12 * s.dt.abs() {
                    bail!(
                        "step {}: the fluid took dt = {:e}, the launcher commanded dt = {:e}",
                        s.step,
                        r.dt,
                        s.dt
                    );
                }
                let dt_next = next_dt(&solver);
                let compute_s = t0.elapsed().as_secs_f64();
                ep.send_tractions(&s, &ibm.tractions)?;
                let wait_s = ep.take_wait_s();
                ep.send_done(
                    command::STEP,
                    Status {
                        dt_limit: dt_next,
                        compute_s,
                        wait_s,
                        markers: markers.len() as u64,
                        health: [r.cfl, r.div.unwrap_or(0.0), r.drive_force[0], 0.0],
                        load: ibm.loads[0].force_forcing,
                        ..Default::default()
                    },
                )?;
            }
            command::OUTPUT => {
                let t0 = Instant::now();
                series
                    .write(
                        solver.grid(),
                        solver.velocity(),
                        solver.pressure(),
                        solver.time(),
                        solver.steps(),
                    )
                    .context("writing the fluid's VTK output")?;
                ep.send_done(
                    command::OUTPUT,
                    Status {
                        compute_s: t0.elapsed().as_secs_f64(),
                        dt_limit: next_dt(&solver),
                        ..Default::default()
                    },
                )?;
            }
            command::CHECKPOINT => {
                ep.send_done(command::CHECKPOINT, Status::default())?;
            }
            command::STOP => return Ok(()),
            other => bail!("unknown command {other}"),
        }
    }
}
