//! What a program of a coupled run implements, and the one command loop that serves it.
//!
//! A solver implements [`Participant`]: `ready`, `step`, `output`, `checkpoint`, `restore`,
//! `finish`. [`serve`] answers the launcher's commands over the two-process transport with
//! those calls; [`run_in_process`] calls the very same functions for both solvers in one
//! process (the tests), with the steps planned by the same [`Plan`] as the launcher's. So the
//! coupled step of SPEC §3 reads in one place per solver, whichever way it runs:
//!
//! 1. the solid's `step` publishes its markers at t_n and waits for the tractions;
//! 2. the fluid's `step` receives the markers, advances t_n → t_{n+1} and publishes the
//!    tractions;
//! 3. the solid's `step` receives them and advances in R sub-steps.
//!
//! A solid solver written elsewhere implements the same commands over the messages of
//! [`crate::messages`] (docs/coupling.md says what each must do); it need not use this trait.

use crate::checkpoint;
use crate::coupling::{Coupling, CouplingError, InProcess, StepInfo};
use crate::messages::{Status, command, role, role_name};
use crate::plan::Plan;
use crate::transport::Endpoint;
use anyhow::{Context, Result, bail};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// A command as a participant receives it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Command {
    /// The step, its start time and dt (dt is 0 for OUTPUT and CHECKPOINT).
    pub info: StepInfo,
    /// [`crate::messages::control_flags`] of a STEP.
    pub flags: u32,
    /// The number of an OUTPUT.
    pub index: u64,
}

/// A program of a coupled run, as the command loop drives it. Every call returns the
/// [`Status`] fields it knows (dt_limit, markers, sub-steps, health, load); the loop fills in
/// the timings, the role and the header.
pub trait Participant {
    /// Which program this is ([`role`]).
    fn role(&self) -> u32;

    /// The program's time t (checked against every command's).
    fn time(&self) -> f64;

    /// Set up and, when resuming, restored: the READY report (the first `dt_limit`; the solid's
    /// marker count).
    fn ready(&mut self) -> Result<Status>;

    /// Coupled step n: t_n → t_{n+1}, exchanging markers and tractions through `edge` in the
    /// order of SPEC §3.
    fn step(&mut self, c: &Command, edge: &mut dyn Coupling) -> Result<Status>;

    /// Writes the outputs of the current state (output number `c.index`).
    fn output(&mut self, c: &Command) -> Result<Status>;

    /// Writes the whole state, enough to continue to the same bytes, to `file` (see
    /// [`checkpoint::write`]).
    fn checkpoint(&mut self, c: &Command, file: &Path) -> Result<Status>;

    /// Replaces the state by the one saved in `file`; returns the step it resumes at.
    fn restore(&mut self, file: &Path) -> Result<u64>;

    /// The run ends (STOP, or a stop while waiting for the peer): flush what is buffered.
    fn finish(&mut self) -> Result<()>;
}

/// Where the checkpoints of a run with output folder `out` go.
pub fn checkpoint_root(out: &Path) -> PathBuf {
    out.join("checkpoints")
}

fn check_time(p: &dyn Participant, c: &Command) -> Result<()> {
    let (t, want) = (p.time(), c.info.time);
    if (t - want).abs() > 1e-9 * want.abs().max(1.0) {
        bail!(
            "the launcher's step {} starts at t = {want:e} but the {} is at t = {t:e}",
            c.info.step,
            role_name(p.role())
        );
    }
    Ok(())
}

/// Serves the launcher's commands with `p` until STOP: READY, then STEP / OUTPUT /
/// CHECKPOINT, each answered DONE with the participant's status and the timings. When
/// `restore` names a checkpoint folder, the state is restored from it before READY. A STOP
/// while waiting for the peer (it died, or Ctrl-C) is a clean stop; any other error is
/// reported to the launcher (FAILED) and returned.
pub fn serve(
    ep: &mut Endpoint,
    p: &mut dyn Participant,
    out: &Path,
    restore: Option<&Path>,
) -> Result<()> {
    let result = serve_loop(ep, p, out, restore);
    match result {
        Err(e)
            if matches!(
                e.downcast_ref::<CouplingError>(),
                Some(CouplingError::Stopped { .. })
            ) =>
        {
            tracing::info!("{e}");
            p.finish()
        }
        Err(e) => {
            let _ = p.finish();
            let _ = ep.send_failed(&format!("{e:#}"));
            Err(e)
        }
        Ok(()) => Ok(()),
    }
}

fn serve_loop(
    ep: &mut Endpoint,
    p: &mut dyn Participant,
    out: &Path,
    restore: Option<&Path>,
) -> Result<()> {
    if let Some(dir) = restore {
        let file = checkpoint::file_of(dir, p.role());
        let step = p.restore(&file)?;
        tracing::info!(step, file = %file.display(), "restored");
    }
    let ready = p.ready()?;
    ep.send_ready(ready)?;
    let root = checkpoint_root(out);
    loop {
        let ctl = ep.next_command()?;
        let c = Command {
            info: ep.current,
            flags: ctl.flags,
            index: ctl.output_index,
        };
        let t0 = Instant::now();
        let _ = ep.take_wait_s();
        let mut status = match ctl.command {
            command::STEP => {
                let _span = tracing::debug_span!("coupled_step", step = c.info.step).entered();
                check_time(p, &c)?;
                p.step(&c, ep)?
            }
            command::OUTPUT => p.output(&c).context("writing the outputs")?,
            command::CHECKPOINT => {
                let file = checkpoint::file_of(&checkpoint::step_dir(&root, c.info.step), p.role());
                p.checkpoint(&c, &file)
                    .with_context(|| format!("writing the checkpoint {}", file.display()))?
            }
            command::STOP => return p.finish(),
            other => bail!("unknown command {other}"),
        };
        status.wait_s = ep.take_wait_s();
        status.compute_s = (t0.elapsed().as_secs_f64() - status.wait_s).max(0.0);
        ep.send_done(ctl.command, status)?;
    }
}

/// Runs a coupled case in one process: the solid's step on a second thread, the fluid's on
/// this one, coupled through [`InProcess`], every step planned by [`Plan`] from the limits
/// the two report, outputs and checkpoints where the launcher would write them. `from`, when
/// given, is a checkpoint folder to restore both from first. Returns the statuses of the last
/// step (solid, fluid).
pub fn run_in_process(
    plan: &Plan,
    solid: &mut (dyn Participant + Send),
    fluid: &mut (dyn Participant + Send),
    out: &Path,
    from: Option<&Path>,
) -> Result<[Status; 2]> {
    let mut first = 0;
    if let Some(dir) = from {
        first = solid.restore(&checkpoint::file_of(dir, role::SOLID))?;
        let f = fluid.restore(&checkpoint::file_of(dir, role::FLUID))?;
        if f != first {
            bail!("the checkpoint's solid is at step {first}, its fluid at step {f}");
        }
    }
    let mut last = [solid.ready()?, fluid.ready()?];
    let root = checkpoint_root(out);
    let mut time = fluid.time();
    let mut out_index = 0;
    let output = |solid: &mut dyn Participant,
                  fluid: &mut dyn Participant,
                  step: u64,
                  time: f64,
                  index: u64|
     -> Result<()> {
        let c = Command {
            info: StepInfo {
                step,
                time,
                dt: 0.0,
            },
            flags: 0,
            index,
        };
        solid.output(&c)?;
        fluid.output(&c)?;
        Ok(())
    };
    if from.is_none() && plan.output_at_start() {
        output(solid, fluid, 0, time, out_index)?;
        out_index += 1;
    }
    // One edge for the run, as the two programs' ports are: a solid may say its markers are
    // the last ones it sent (`send_markers_again`).
    let (mut solid_end, mut fluid_end) = InProcess::threaded_pair(Duration::from_secs(600));
    for n in first..plan.steps() {
        let fluid_limits = crate::plan::FluidLimits::of(&last[1]);
        let ps = plan.step(n, time, &fluid_limits, last[0].dt_limit)?;
        let c = Command {
            info: ps.info,
            flags: ps.flags,
            index: 0,
        };
        // A solver that fails closes its end, so that its peer's wait ends at once (not at
        // the deadline); the first failure is the one reported.
        let (s, f) = std::thread::scope(|sc| {
            let h = sc.spawn(|| {
                let s = solid.step(&c, &mut solid_end);
                if s.is_err() {
                    solid_end.close();
                }
                s
            });
            let f = fluid.step(&c, &mut fluid_end);
            if f.is_err() {
                fluid_end.close();
            }
            (h.join().expect("the solid's thread panicked"), f)
        });
        last = match (s, f) {
            (Ok(s), Ok(f)) => [s, f],
            (Err(e), Ok(_)) | (Ok(_), Err(e)) => return Err(e),
            (Err(s), Err(f)) => return Err(if peer_died(&s) { f } else { s }),
        };
        time += ps.info.dt;
        if plan.output_after(n) {
            output(solid, fluid, n + 1, time, out_index)?;
            out_index += 1;
        }
        if plan.checkpoint_after(n) {
            let c = Command {
                info: StepInfo {
                    step: n + 1,
                    time,
                    dt: 0.0,
                },
                flags: 0,
                index: 0,
            };
            let dir = checkpoint::step_dir(&root, n + 1);
            solid.checkpoint(&c, &checkpoint::file_of(&dir, role::SOLID))?;
            fluid.checkpoint(&c, &checkpoint::file_of(&dir, role::FLUID))?;
        }
    }
    solid.finish()?;
    fluid.finish()?;
    Ok(last)
}

/// Whether `e` is a wait ended by the peer's failure.
fn peer_died(e: &anyhow::Error) -> bool {
    e.chain().any(|c| {
        matches!(
            c.downcast_ref::<CouplingError>(),
            Some(CouplingError::PeerDied { .. })
        )
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::case::coupling::CouplingSection;
    use crate::case::run::RunSection;
    use crate::messages::{Marker, Traction};

    /// A solver of either role that fails at step `fail_at` before it sends anything.
    struct Fake {
        role: u32,
        fail_at: u64,
        markers: Vec<Marker>,
        tractions: Vec<Traction>,
    }

    impl Participant for Fake {
        fn role(&self) -> u32 {
            self.role
        }
        fn time(&self) -> f64 {
            0.0
        }
        fn ready(&mut self) -> Result<Status> {
            Ok(Status {
                dt_limit: 0.1,
                ..Default::default()
            })
        }
        fn step(&mut self, c: &Command, edge: &mut dyn Coupling) -> Result<Status> {
            if c.info.step == self.fail_at {
                bail!("the {} fails at step {}", self.role, self.fail_at);
            }
            if self.role == role::SOLID {
                edge.send_markers(&c.info, &[Marker::default(); 2])?;
                edge.recv_tractions(&c.info, &mut self.tractions)?;
            } else {
                edge.recv_markers(&c.info, &mut self.markers)?;
                edge.send_tractions(&c.info, &[Traction::default(); 2])?;
            }
            self.ready()
        }
        fn output(&mut self, _c: &Command) -> Result<Status> {
            self.ready()
        }
        fn checkpoint(&mut self, _c: &Command, _file: &Path) -> Result<Status> {
            self.ready()
        }
        fn restore(&mut self, _file: &Path) -> Result<u64> {
            Ok(0)
        }
        fn finish(&mut self) -> Result<()> {
            Ok(())
        }
    }

    #[test]
    fn a_solver_that_fails_in_process_ends_the_run_at_once_with_its_own_error() {
        let plan = Plan::new(
            &CouplingSection::default(),
            &RunSection {
                steps: 4,
                ..Default::default()
            },
        );
        let out = std::env::temp_dir().join(format!("fsi-in-process-{}", std::process::id()));
        for (failing, other) in [(role::SOLID, role::FLUID), (role::FLUID, role::SOLID)] {
            let fake = |role, fail_at| Fake {
                role,
                fail_at,
                markers: Vec::new(),
                tractions: Vec::new(),
            };
            let mut a = fake(failing, 2);
            let mut b = fake(other, u64::MAX);
            let (solid, fluid) = if failing == role::SOLID {
                (&mut a, &mut b)
            } else {
                (&mut b, &mut a)
            };
            let t0 = Instant::now();
            let err = run_in_process(&plan, solid, fluid, &out, None).unwrap_err();
            // Not the 600 s deadline of the peer's wait.
            assert!(t0.elapsed().as_secs_f64() < 5.0, "{:?}", t0.elapsed());
            assert_eq!(err.to_string(), format!("the {failing} fails at step 2"));
        }
        let _ = std::fs::remove_dir_all(&out);
    }
}
