//! `solid-solver coupled CASE_DIR --run-id ID [--restore DIR]`: the solid's end of a coupled
//! run, a [`Participant`] served by [`coupler_proto::participant::serve`].
//!
//! Each STEP n (SPEC §3): apply the phase (held fixed for n < N_fix, bond breaking from
//! N_frac, both from the STEP's flags) → publish the interface markers at t_n → receive the
//! fluid's tractions of step n → advance t_n → t_{n+1} in R = ceil(dt / dt_s) sub-steps with
//! F_h held → report (sub-steps, markers, broken bonds, max damage, kinetic energy, load).
//! OUTPUT writes a VTK snapshot (`solid` series, at the same step numbers and times as the
//! fluid's) and rewrites `broken_bonds.csv`; the bond-stretch and von Mises histograms are
//! sampled and written per window of `solid.output.histograms`. CHECKPOINT saves the solid's
//! state, the log, the histograms being filled and the output series.

use crate::output::{histogram::Histograms, vtk::Series, write_atomic};
use crate::schema::SolidCase;
use crate::schema::SolidSection;
use crate::snapshot::Snapshot;
use crate::solid::Solid;
use anyhow::{Context, Result, bail};
use coupler_proto::checkpoint;
use coupler_proto::coupling::Coupling;
use coupler_proto::facts::{FLUID_FACTS_ENV, Facts};
use coupler_proto::messages::{Marker, Status, Traction, control_flags, role};
use coupler_proto::participant::{Command, Participant, serve};
use coupler_proto::transport::{Endpoint, EndpointOptions, RunId};
use serde::{Deserialize, Serialize};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Duration;

/// The solid of a coupled run: the case's `[solid]`, with the body force rho_s g of
/// `[coupling] gravity` added to any prescribed one, and Δf (`interface.fluid_spacing`) the
/// fluid grid's dx from the fluid's facts unless the case gives it. When the fluid returns its
/// forcing (the fluid's facts say `load = "forcing"`, the default), the solid adds the inertia
/// of the fluid it holds, rho_f = 1. Its markers report their particles' mean velocity and
/// acceleration over the last step. The solid reads nothing of `[fluid]`: what it needs of
/// the fluid comes from `fluid`, the facts the fluid's check printed.
pub fn coupled_solid(case: &SolidCase, base: &Path, fluid: &Facts) -> Result<Solid> {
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
    // Δf of the spreading volume and the gap rule: the fluid's own dx (not typed twice).
    if sec.interface.fluid_spacing == 0.0 {
        sec.interface.fluid_spacing = fluid.spacing;
    }
    let mut solid = Solid::with_base(&sec, base)?;
    solid.track_step_means();
    // The fluid's forcing rule (the default) leaves the inner fluid's inertia to the solid.
    if fluid.load.as_deref() == Some("forcing") {
        solid.set_fluid_inertia(1.0);
    }
    Ok(solid)
}

/// The fluid's facts a coupled solid started by the launcher reads: the file that
/// [`FLUID_FACTS_ENV`] names.
pub fn fluid_facts_from_env() -> Result<Facts> {
    let path = std::env::var_os(FLUID_FACTS_ENV).with_context(|| {
        format!(
            "{FLUID_FACTS_ENV} is not set: the launcher names the fluid's facts file there \
             (docs/coupling.md)"
        )
    })?;
    let path = PathBuf::from(path);
    let text = std::fs::read_to_string(&path)
        .with_context(|| format!("cannot read the fluid's facts {}", path.display()))?;
    Facts::from_toml(&text)
        .map_err(|e| anyhow::anyhow!("the fluid's facts {}: {e}", path.display()))
}

/// `solid-solver check CASE_DIR --facts`: the case's `[solid]` section checked by its schema
/// (the launcher checks `[coupling]` and `[run]`, the fluid program `[fluid]`) and what the
/// launcher checks across sections with.
pub fn check_facts(case_dir: &Path) -> Result<coupler_proto::facts::Facts> {
    let (case, path) = crate::schema::SolidCase::load_unvalidated(case_dir)?;
    let sec = case
        .solid
        .as_ref()
        .context("the case has no [solid] table")?;
    coupler_proto::case::validate_section(sec, "solid", &path)?;
    let from = case.coupling.as_ref().map_or(0, |c| c.fracture_from);
    Ok(crate::schema::solid_facts(sec, from))
}

/// Runs the solid's end of the coupled run `run_id` of the case in `case_dir` until the
/// launcher says STOP, first restoring the checkpoint folder `restore` when given.
pub fn run_coupled(case_dir: &Path, run_id: &str, restore: Option<&Path>) -> Result<()> {
    let run = RunId::parse(run_id).map_err(anyhow::Error::msg)?;
    let case = SolidCase::load(case_dir)?;
    let cpl = case
        .coupling
        .clone()
        .context("the case has no [coupling] table")?;
    // Set up first: the marker count sizes the shared-memory slices.
    let out = case_dir.join(&case.run.output_dir);
    let fluid = fluid_facts_from_env()?;
    let mut solid = CoupledSolid::new(&case, case_dir, &out, &fluid)?;
    let mut ep = Endpoint::connect(EndpointOptions {
        run,
        role: role::SOLID,
        deadline: Duration::from_secs_f64(cpl.step_deadline_s),
        expected_markers: 2 * solid.markers.len().max(1),
        protocol: coupler_proto::messages::PROTOCOL_VERSION,
    })?;
    serve(&mut ep, &mut solid, &out, restore)
}

/// The solid of a coupled run with its outputs: the VTK series, `broken_bonds.csv` and the
/// histograms.
pub struct CoupledSolid {
    solid: Solid,
    sec: SolidSection,
    out: PathBuf,
    markers: Vec<Marker>,
    tractions: Vec<Traction>,
    series: Series,
    histograms: Histograms,
    log: String,
    /// The phase applied so far (None before the first step).
    fixed: Option<bool>,
    /// `markers` are those of the solid as it is now held fixed: a held solid does not change,
    /// so the next fixed step neither builds them (the thesis block's 117,739 markers take
    /// about 13 ms to build at 2 threads) nor sends them: it tells the fluid they are the last
    /// ones again (`send_markers_again`).
    markers_held: bool,
    /// The largest marker speed of `markers` (a health figure of the status).
    markers_vmax: f64,
    case_hash: u64,
    /// Time spent per part of the steps (logged at the end of the run).
    timing: StepTiming,
}

/// Seconds spent in the parts of the steps so far, for the log line at the end of a run.
#[derive(Debug, Default)]
struct StepTiming {
    steps: u64,
    /// The steps that built their markers (a held solid sends the last ones again).
    builds: u64,
    markers: f64,
    advance: f64,
    substeps: u64,
    rest: f64,
}

/// What the solid's checkpoint file holds.
#[derive(Serialize, Deserialize)]
struct SolidCheckpoint {
    solid: Snapshot,
    log: String,
    histograms: Histograms,
    fixed: Option<bool>,
    series: Vec<(f64, String)>,
}

impl CoupledSolid {
    /// The solid of `case` (image folders relative to `base`) at t = 0, writing into `out`,
    /// coupled to the fluid of the facts `fluid`.
    pub fn new(case: &SolidCase, base: &Path, out: &Path, fluid: &Facts) -> Result<CoupledSolid> {
        let solid = coupled_solid(case, base, fluid)?;
        let sec = case
            .solid
            .clone()
            .context("the case has no [solid] table")?;
        std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
        let hs = &sec.output.histograms;
        let mut s = CoupledSolid {
            histograms: Histograms::new(hs, solid.constants().s0, sec.material.e),
            series: Series::new(out, "solid"),
            solid,
            sec,
            out: out.to_path_buf(),
            markers: Vec::new(),
            tractions: Vec::new(),
            log: String::from(
                "step,time,substeps,broken_total,max_damage,kinetic_energy,markers,\
                 u_x,u_y,u_z,x_c,y_c,z_c\n",
            ),
            fixed: None,
            markers_held: false,
            markers_vmax: 0.0,
            case_hash: checkpoint::case_hash(case),
            timing: StepTiming::default(),
        };
        s.solid.interface_markers(&mut s.markers);
        s.tractions.reserve(s.markers.len());
        let k = s.solid.constants();
        tracing::info!(
            s0 = k.s0,
            from = if k.s0_from_g0 { "G0" } else { "s0" },
            fracture = s.sec.material.fracture,
            fracture_from = case.coupling.as_ref().map_or(0, |c| c.fracture_from),
            contact = s.solid.contact_enabled(),
            contact_from = s.sec.contact_source(),
            particles = s.solid.len(),
            bonds = s.solid.bond_count(),
            markers = s.markers.len(),
            "critical stretch"
        );
        Ok(s)
    }

    /// The solid.
    pub fn solid(&self) -> &Solid {
        &self.solid
    }

    fn write_log(&self) -> Result<()> {
        let path = self.out.join("broken_bonds.csv");
        write_atomic(&path, self.log.as_bytes())
            .with_context(|| format!("writing {}", path.display()))
    }

    /// Samples the histograms after step `step` and writes a window's when it is full.
    fn histograms(&mut self, step: u64) -> Result<()> {
        let hs = &self.sec.output.histograms;
        if !hs.enabled {
            return Ok(());
        }
        if step.is_multiple_of(hs.sample_every) {
            self.histograms.sample(&self.solid);
        }
        if step.is_multiple_of(hs.window) {
            self.histograms.write_window(&self.out, step / hs.window)?;
        }
        Ok(())
    }
}

impl Participant for CoupledSolid {
    fn role(&self) -> u32 {
        role::SOLID
    }

    fn time(&self) -> f64 {
        self.solid.time()
    }

    fn ready(&mut self) -> Result<Status> {
        Ok(Status {
            dt_limit: self.solid.stable_dt(),
            markers: self.markers.len() as u64,
            ..Default::default()
        })
    }

    fn step(&mut self, c: &Command, edge: &mut dyn Coupling) -> Result<Status> {
        let s = c.info;
        let want_fixed = c.flags & control_flags::SOLID_FIXED != 0;
        if self.fixed != Some(want_fixed) {
            self.solid.set_fixed(want_fixed);
            self.fixed = Some(want_fixed);
        }
        let fracture = c.flags & control_flags::FRACTURE != 0 && self.sec.material.fracture;
        if fracture != self.solid.fracture() {
            self.solid.set_fracture(fracture);
            tracing::info!(step = s.step, fracture, "fracture switched");
        }
        let t0 = std::time::Instant::now();
        if want_fixed && self.markers_held {
            // The held solid's markers are the last ones sent, bit for bit: the fluid keeps
            // its copy (a copy of 27 MB each side on the thesis case).
            edge.send_markers_again(&s, self.markers.len())?;
        } else {
            self.solid.interface_markers(&mut self.markers);
            self.markers_held = want_fixed;
            self.markers_vmax = self
                .markers
                .iter()
                .map(|m| m.velocity.iter().map(|v| v * v).sum::<f64>().sqrt())
                .fold(0.0, f64::max);
            self.timing.builds += 1;
            self.timing.markers += t0.elapsed().as_secs_f64();
            edge.send_markers(&s, &self.markers)?;
        }
        edge.recv_tractions(&s, &mut self.tractions)?;
        if self.tractions.len() != self.markers.len() {
            bail!(
                "step {}: {} tractions for {} markers",
                s.step,
                self.tractions.len(),
                self.markers.len()
            );
        }
        self.solid.set_external_forces(&self.tractions);
        let load = self.solid.external_load();
        let t1 = std::time::Instant::now();
        let r = self.solid.advance(s.dt)?;
        let t2 = std::time::Instant::now();
        let step = s.step + 1;
        self.histograms(step)?;
        let ke = self.solid.kinetic_energy();
        let (u, xc) = (self.solid.mean_velocity(), self.solid.centroid());
        let _ = writeln!(
            self.log,
            "{step},{:e},{},{},{:e},{ke:e},{},{:e},{:e},{:e},{:e},{:e},{:e}",
            self.solid.time(),
            r.substeps,
            r.broken_total,
            r.max_damage,
            self.markers.len(),
            u[0],
            u[1],
            u[2],
            xc[0],
            xc[1],
            xc[2]
        );
        let vmax = self.markers_vmax;
        let tm = &mut self.timing;
        tm.steps += 1;
        tm.advance += (t2 - t1).as_secs_f64();
        tm.substeps += r.substeps;
        tm.rest += t2.elapsed().as_secs_f64();
        Ok(Status {
            dt_limit: self.solid.stable_dt(),
            substeps: r.substeps,
            markers: self.markers.len() as u64,
            broken_bonds: r.broken_total,
            health: [vmax, r.max_damage, ke, 0.0],
            load,
            ..Default::default()
        })
    }

    fn output(&mut self, c: &Command) -> Result<Status> {
        let t = self.solid.time();
        self.series
            .write(&mut self.solid, c.info.step, t)
            .context("writing the solid's VTK output")?;
        self.write_log()?;
        Ok(Status {
            dt_limit: self.solid.stable_dt(),
            ..Default::default()
        })
    }

    fn checkpoint(&mut self, c: &Command, file: &Path) -> Result<Status> {
        let state = SolidCheckpoint {
            solid: self.solid.snapshot(),
            log: self.log.clone(),
            histograms: self.histograms.clone(),
            fixed: self.fixed,
            series: self.series.pvd.entries().to_vec(),
        };
        checkpoint::write(file, role::SOLID, self.case_hash, c.info.step, &state)?;
        Ok(Status {
            dt_limit: self.solid.stable_dt(),
            ..Default::default()
        })
    }

    fn restore(&mut self, file: &Path) -> Result<u64> {
        let (step, state): (u64, SolidCheckpoint) =
            checkpoint::read(file, role::SOLID, self.case_hash)?;
        self.solid
            .restore(state.solid)
            .map_err(anyhow::Error::msg)
            .with_context(|| format!("restoring {}", file.display()))?;
        self.log = state.log;
        self.histograms = state.histograms;
        self.fixed = state.fixed;
        self.series.pvd.set_entries(state.series);
        self.solid.interface_markers(&mut self.markers);
        self.markers_held = false;
        Ok(step)
    }

    fn finish(&mut self) -> Result<()> {
        let tm = &self.timing;
        if tm.steps > 0 {
            let per = |t: f64| 1e3 * t / tm.steps as f64;
            tracing::info!(
                steps = tm.steps,
                "solid per step: markers {:.1} ms a build ({} builds), advance {:.1} ms ({:.1} \
                 sub-steps of {:.2} ms), after the advance {:.1} ms",
                1e3 * tm.markers / tm.builds.max(1) as f64,
                tm.builds,
                per(tm.advance),
                tm.substeps as f64 / tm.steps as f64,
                1e3 * tm.advance / tm.substeps.max(1) as f64,
                per(tm.rest)
            );
        }
        self.write_log()
    }
}
