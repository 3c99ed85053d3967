//! `solid-solver coupled CASE_DIR --run-id ID`: the solid's end of a coupled run.
//!
//! The loop has the preCICE shape (SPEC §3, STYLE §9): for each STEP n of the launcher, apply
//! the phase (held fixed for n < N_fix, bond breaking from N_frac, both from the STEP's flags)
//! → publish the interface markers at t_n → receive the fluid's tractions of step n → advance
//! t_n → t_{n+1} in R = ceil(dt / dt_s) sub-steps with F_h held → report DONE (sub-steps,
//! markers, broken bonds, max damage, kinetic energy). OUTPUT writes a VTK snapshot
//! (`solid` series, at the same step numbers and times as the fluid's) and rewrites
//! `broken_bonds.csv`; the bond-stretch and von Mises histograms are sampled and written per
//! window of `solid.output.histograms`. Every file is written to a temporary name and renamed.
//! Any error is reported to the launcher (FAILED) before returning it.

use crate::output::{histogram::Histogram, vtk::Series, write_atomic};
use crate::solid::Solid;
use crate::stress::von_mises;
use anyhow::{Context, Result, bail};
use coupler_proto::case::Case;
use coupler_proto::coupling::Coupling;
use coupler_proto::messages::{Marker, Status, Traction, command, control_flags, role};
use coupler_proto::transport::{Endpoint, EndpointOptions, RunId};
use std::fmt::Write as _;
use std::path::Path;
use std::time::{Duration, Instant};

/// The solid of a coupled run: the case's `[solid]`, with the body force rho_s g of
/// `[coupling] gravity` added to any prescribed one. The in-process driver of the tests builds
/// it here too.
pub fn coupled_solid(case: &Case, base: &Path) -> Result<Solid> {
    let sec = case
        .solid
        .as_ref()
        .context("the case has no [solid] table")?;
    let mut sec = sec.clone();
    if let Some(c) = &case.coupling {
        for d in 0..3 {
            sec.loads.body_force[d] += sec.material.rho * c.gravity[d];
        }
    }
    Ok(Solid::with_base(&sec, base)?)
}

/// Runs the solid's end of the coupled run `run_id` of the case in `case_dir` until the
/// launcher says STOP.
pub fn run_coupled(case_dir: &Path, run_id: &str) -> Result<()> {
    let run = RunId::parse(run_id).map_err(anyhow::Error::msg)?;
    let case = Case::load(case_dir)?;
    let cpl = case
        .coupling
        .clone()
        .context("the case has no [coupling] table")?;
    let base = if case_dir.is_dir() {
        case_dir.to_path_buf()
    } else {
        case_dir.parent().unwrap_or(Path::new(".")).to_path_buf()
    };
    // Set up first: the marker count sizes the shared-memory slices.
    let mut solid = coupled_solid(&case, &base)?;
    let mut markers: Vec<Marker> = Vec::new();
    solid.interface_markers(&mut markers);
    let mut ep = Endpoint::connect(EndpointOptions {
        run,
        role: role::SOLID,
        deadline: Duration::from_secs_f64(cpl.step_deadline_s),
        expected_markers: 2 * markers.len().max(1),
        protocol: coupler_proto::messages::PROTOCOL_VERSION,
    })?;
    let out = base.join(&case.run.output_dir);
    let result = std::fs::create_dir_all(&out)
        .with_context(|| format!("cannot create {}", out.display()))
        .and_then(|()| coupled_loop(&mut ep, &case, &mut solid, markers, &out));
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

fn coupled_loop(
    ep: &mut Endpoint,
    case: &Case,
    solid: &mut Solid,
    mut markers: Vec<Marker>,
    out: &Path,
) -> Result<()> {
    let sec = case.solid.as_ref().expect("checked");
    let mut tractions: Vec<Traction> = Vec::with_capacity(markers.len());
    let mut series = Series::new(out, "solid");
    let hs = &sec.output.histograms;
    let mut h_stretch = Histogram::new(hs.stretch_bins, hs.stretch_max);
    let mut h_vm = Histogram::new(hs.von_mises_bins, hs.von_mises_max);
    let mut log =
        String::from("step,time,substeps,broken_total,max_damage,kinetic_energy,markers\n");
    let mut fixed = None;
    ep.send_ready(Status {
        dt_limit: solid.stable_dt(),
        markers: markers.len() as u64,
        ..Default::default()
    })?;
    loop {
        let c = ep.next_command()?;
        let s = ep.current;
        match c.command {
            command::STEP => {
                let _span = tracing::debug_span!("solid.coupled_step", step = s.step).entered();
                let t0 = Instant::now();
                let want_fixed = c.flags & control_flags::SOLID_FIXED != 0;
                if fixed != Some(want_fixed) {
                    solid.set_fixed(want_fixed);
                    fixed = Some(want_fixed);
                }
                let fracture = c.flags & control_flags::FRACTURE != 0 && sec.material.fracture;
                if fracture != solid.fracture() {
                    solid.set_fracture(fracture);
                    tracing::info!(step = s.step, fracture, "fracture switched");
                }
                if (solid.time() - s.time).abs() > 1e-9 * s.time.abs().max(1.0) {
                    bail!(
                        "the launcher's step {} starts at t = {:e} but the solid is at t = {:e}",
                        s.step,
                        s.time,
                        solid.time()
                    );
                }
                solid.interface_markers(&mut markers);
                let mut compute_s = t0.elapsed().as_secs_f64();
                ep.send_markers(&s, &markers)?;
                ep.recv_tractions(&s, &mut tractions)?;
                if tractions.len() != markers.len() {
                    bail!(
                        "step {}: {} tractions for {} markers",
                        s.step,
                        tractions.len(),
                        markers.len()
                    );
                }
                let t1 = Instant::now();
                solid.set_external_forces(&tractions);
                let load = solid.external_load();
                let r = solid.advance(s.dt)?;
                let step = s.step + 1;
                if hs.enabled && step.is_multiple_of(hs.sample_every) {
                    for p in 0..solid.len() {
                        solid.for_each_stretch(p, |x| h_stretch.add(x));
                        h_vm.add(von_mises(&solid.stress(p)));
                    }
                }
                if hs.enabled && step.is_multiple_of(hs.window) {
                    let w = step / hs.window;
                    h_stretch.write(out, &format!("stretch_w{w:04}"), "bond stretch")?;
                    h_vm.write(out, &format!("von_mises_w{w:04}"), "von Mises stress")?;
                    h_stretch.clear();
                    h_vm.clear();
                }
                let ke = solid.kinetic_energy();
                let _ = writeln!(
                    log,
                    "{step},{:e},{},{},{:e},{ke:e},{}",
                    solid.time(),
                    r.substeps,
                    r.broken_total,
                    r.max_damage,
                    markers.len()
                );
                compute_s += t1.elapsed().as_secs_f64();
                let vmax = markers
                    .iter()
                    .map(|m| m.velocity.iter().map(|v| v * v).sum::<f64>().sqrt())
                    .fold(0.0, f64::max);
                let wait_s = ep.take_wait_s();
                ep.send_done(
                    command::STEP,
                    Status {
                        dt_limit: solid.stable_dt(),
                        compute_s,
                        wait_s,
                        substeps: r.substeps,
                        markers: markers.len() as u64,
                        broken_bonds: r.broken_total,
                        health: [vmax, r.max_damage, ke, 0.0],
                        load,
                        ..Default::default()
                    },
                )?;
            }
            command::OUTPUT => {
                let t0 = Instant::now();
                let t = solid.time();
                series
                    .write(solid, s.step, t)
                    .context("writing the solid's VTK output")?;
                let path = out.join("broken_bonds.csv");
                write_atomic(&path, log.as_bytes())
                    .with_context(|| format!("writing {}", path.display()))?;
                ep.send_done(
                    command::OUTPUT,
                    Status {
                        compute_s: t0.elapsed().as_secs_f64(),
                        dt_limit: solid.stable_dt(),
                        ..Default::default()
                    },
                )?;
            }
            command::CHECKPOINT => {
                ep.send_done(command::CHECKPOINT, Status::default())?;
            }
            command::STOP => {
                let path = out.join("broken_bonds.csv");
                write_atomic(&path, log.as_bytes())
                    .with_context(|| format!("writing {}", path.display()))?;
                return Ok(());
            }
            other => bail!("unknown command {other}"),
        }
    }
}
