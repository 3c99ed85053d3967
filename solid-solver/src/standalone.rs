//! `solid-solver run CASE_DIR --standalone`: a solid-only run with the case's prescribed loads.
//!
//! Each outer step advances by `solid.time.dt_outer` (or one stable step), switches fracture on
//! at `solid.material.fracture_from_step`, logs every `run.log_every` steps, checks for blow-up
//! every `run.check_every` steps, appends to `broken_bonds.csv`, writes VTK every
//! `run.output_every` steps (and at the end) and the histogram windows.

use crate::error::{SetupError, StepError};
use crate::output::{histogram::Histograms, vtk::Series, write_atomic};
use crate::schema::SolidCase;
use crate::solid::Solid;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Why a standalone run stopped early.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// The case has no `[solid]` table.
    #[error("the case has no [solid] table: a standalone solid run needs one")]
    NoSolid,
    /// Set-up failed.
    #[error(transparent)]
    Setup(#[from] SetupError),
    /// A step failed.
    #[error(transparent)]
    Step(#[from] StepError),
    /// Output could not be written.
    #[error("writing output in {path:?}: {source}")]
    Io {
        /// The folder or file.
        path: PathBuf,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
}

/// What a run did.
#[derive(Debug, Clone)]
pub struct Summary {
    /// Outer steps.
    pub steps: u64,
    /// Substeps.
    pub substeps: u64,
    /// Final time.
    pub time: f64,
    /// Broken directed bonds.
    pub broken_total: u64,
    /// max φ.
    pub max_damage: f64,
    /// Wall time, seconds.
    pub wall_s: f64,
    /// Output folder.
    pub output_dir: PathBuf,
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> RunError + '_ {
    move |source| RunError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// Runs the case in `dir` standalone.
pub fn run(dir: &Path, case: &SolidCase) -> Result<Summary, RunError> {
    let sec = case.solid.as_ref().ok_or(RunError::NoSolid)?;
    let base = if dir.is_dir() {
        dir.to_path_buf()
    } else {
        dir.parent().unwrap_or(Path::new(".")).to_path_buf()
    };
    let start = Instant::now();
    let mut solid = Solid::with_base(sec, &base)?;
    let c = solid.constants();
    tracing::info!(
        particles = solid.len(),
        bonds = solid.bond_count(),
        dt_s = solid.stable_dt(),
        dt_limit = solid.dt_limit(),
        s0 = c.s0,
        s0_from = if c.s0_from_g0 { "G0" } else { "s0" },
        contact = solid.contact_enabled(),
        contact_from = sec.contact_source(),
        threads = solid.threads(),
        "solid set up"
    );
    let out = base.join(&case.run.output_dir);
    std::fs::create_dir_all(&out).map_err(io(&out))?;
    let dt_outer = if sec.time.dt_outer > 0.0 {
        sec.time.dt_outer
    } else {
        solid.stable_dt()
    };
    let mut series = Series::new(&out, "solid");
    let vtk = sec.output.vtk;
    if vtk {
        series.write(&mut solid, 0, 0.0).map_err(io(&out))?;
    }
    let hs = &sec.output.histograms;
    let mut histograms = Histograms::new(hs, solid.constants().s0, sec.material.e);
    let mut log = String::from("step,time,substeps,broken_total,max_damage,kinetic_energy\n");
    let _ = writeln!(log, "0,0,0,0,0,{:e}", solid.kinetic_energy());
    let mut last = Default::default();
    for step in 1..=case.run.steps {
        if sec.material.fracture && step >= sec.material.fracture_from_step && !solid.fracture() {
            solid.set_fracture(true);
            tracing::info!(step, "fracture enabled");
        }
        let _span = tracing::debug_span!("solid.substep", step).entered();
        last = solid.advance(dt_outer)?;
        if step % case.run.check_every == 0 {
            solid.check_finite()?;
        }
        let _ = writeln!(
            log,
            "{step},{:e},{},{},{:e},{:e}",
            solid.time(),
            solid.substeps(),
            last.broken_total,
            last.max_damage,
            solid.kinetic_energy()
        );
        if step % case.run.log_every == 0 {
            tracing::info!(
                step,
                t = solid.time(),
                dt = last.dt,
                substeps = last.substeps,
                broken_bonds = last.broken_total,
                max_damage = last.max_damage,
                "progress"
            );
        }
        if vtk
            && ((case.run.output_every > 0 && step % case.run.output_every == 0)
                || step == case.run.steps)
        {
            let t = solid.time();
            series.write(&mut solid, step, t).map_err(io(&out))?;
        }
        if hs.enabled {
            if step % hs.sample_every == 0 {
                histograms.sample(&solid);
            }
            if step % hs.window == 0 {
                histograms
                    .write_window(&out, step / hs.window)
                    .map_err(io(&out))?;
            }
        }
    }
    let path = out.join("broken_bonds.csv");
    write_atomic(&path, log.as_bytes()).map_err(io(&path))?;
    Ok(Summary {
        steps: case.run.steps,
        substeps: solid.substeps(),
        time: solid.time(),
        broken_total: last.broken_total,
        max_damage: last.max_damage,
        wall_s: start.elapsed().as_secs_f64(),
        output_dir: out,
    })
}
