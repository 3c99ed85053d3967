//! Starting, driving and supervising the two solvers.
//!
//! The launcher creates every iceoryx2 service of the run, starts the solid and the fluid
//! (each in its own process group, so that a Ctrl-C reaches only the launcher), waits for both
//! READY, then for each step n sends STEP to both and waits for both DONE (the data dependency
//! markers -> fluid -> tractions -> solid orders the work, SPEC §3). Between waits it reaps its
//! children (`waitpid`) every [`TICK`], so a solver's death is seen within that time; it then
//! cleans up the dead node (which wakes the survivor), stops the survivor and names the one that
//! died.

use crate::check::Checked;
use coupler_proto::checkpoint;
use coupler_proto::coupling::StepInfo;
use coupler_proto::files::write_atomic;
use coupler_proto::messages::{
    PROTOCOL_VERSION, Status, command, control_flags, report, role, role_name,
};
use coupler_proto::participant::checkpoint_root;
use coupler_proto::plan::{FluidLimits, Plan};
use coupler_proto::transport::{self, RunId, Supervisor};
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use serde::{Deserialize, Serialize};
use std::os::unix::process::{CommandExt, ExitStatusExt};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

/// How often the launcher reaps its children and checks for Ctrl-C while it waits.
pub const TICK: Duration = Duration::from_millis(50);
/// How long a solver gets to exit after STOP before it is killed.
pub const STOP_GRACE: Duration = Duration::from_secs(10);

/// Why `launcher start` failed: the message to print and the exit status.
pub struct RunFailure {
    /// What happened, naming the program.
    pub message: String,
    /// Exit status: 1 failure, 2 refused, 130 interrupted by SIGINT, 143 by SIGTERM.
    pub code: u8,
}

struct Solver {
    role: u32,
    program: PathBuf,
    child: Child,
    log: PathBuf,
    exit: Option<ExitStatus>,
}

impl Solver {
    fn name(&self) -> &'static str {
        role_name(self.role)
    }

    fn describe(&self) -> String {
        format!(
            "the {} ({}, pid {})",
            self.name(),
            self.program.display(),
            self.child.id()
        )
    }

    /// SIGKILL to the solver's whole process group (it was started as the leader of its own
    /// group), so that a wrapper script's children go too.
    fn kill_group(&mut self) {
        let pgid = self.child.id() as i32;
        // SAFETY: killpg(2) on the group this launcher created for the child.
        unsafe { libc::killpg(pgid, libc::SIGKILL) };
        let _ = self.child.kill();
    }

    /// Reaps the child if it exited (non-blocking waitpid).
    fn poll(&mut self) -> Option<ExitStatus> {
        if self.exit.is_none()
            && let Ok(Some(s)) = self.child.try_wait()
        {
            self.exit = Some(s);
        }
        self.exit
    }

    /// The last `lines` lines of the solver's log that say something: blank lines and the
    /// frames of a Rust backtrace (`RUST_BACKTRACE=1`) are left out, so that the error line
    /// itself shows.
    fn log_tail(&self, lines: usize) -> String {
        let text = std::fs::read_to_string(&self.log).unwrap_or_default();
        let v = telling_lines(&text);
        let start = v.len().saturating_sub(lines);
        v[start..]
            .iter()
            .map(|l| format!("    | {l}"))
            .collect::<Vec<_>>()
            .join("\n")
    }
}

/// The lines of a log without blanks and without backtraces: from a `Stack backtrace:` /
/// `stack backtrace:` header on, its numbered frames (`  12: path::to::fn`) and their
/// `at file:line` lines are left out (a numbered `Caused by:` chain stays), and so are the
/// `note: run with RUST_BACKTRACE` hints.
pub(crate) fn telling_lines(text: &str) -> Vec<&str> {
    let is_frame = |l: &str| {
        let t = l.trim_start();
        let numbered = t
            .split_once(": ")
            .is_some_and(|(n, _)| !n.is_empty() && n.chars().all(|c| c.is_ascii_digit()));
        numbered || t.starts_with("at ")
    };
    let mut in_backtrace = false;
    let mut out = Vec::new();
    for l in text.lines().filter(|l| !l.trim().is_empty()) {
        let t = l.trim_start();
        if t.eq_ignore_ascii_case("stack backtrace:") {
            in_backtrace = true;
            continue;
        }
        if in_backtrace && is_frame(l) {
            continue;
        }
        in_backtrace = false;
        if t.starts_with("note: run with `RUST_BACKTRACE") || t.starts_with("note: Some details") {
            continue;
        }
        out.push(l);
    }
    out
}

fn describe_exit(s: ExitStatus) -> String {
    if let Some(sig) = s.signal() {
        let name = match sig {
            libc::SIGKILL => "SIGKILL",
            libc::SIGTERM => "SIGTERM",
            libc::SIGINT => "SIGINT",
            libc::SIGSEGV => "SIGSEGV",
            libc::SIGBUS => "SIGBUS (is /dev/shm too small?)",
            libc::SIGABRT => "SIGABRT",
            _ => "",
        };
        format!("was killed by signal {sig} {name}")
    } else {
        match s.code() {
            Some(0) => "exited with status 0".into(),
            Some(c) => format!("exited with status {c}"),
            None => "exited".into(),
        }
    }
}

enum Stop {
    /// A step cannot be taken as planned (the message names the step and the figures).
    Plan(String),
    /// The launcher's own files (checkpoint, CSV) could not be written.
    Io(String),
    Died(usize, ExitStatus),
    Failed(usize, String),
    Refused(String),
    Hung(usize, String),
    Interrupted(&'static str),
    Transport(String),
}

struct Driver<'a> {
    c: &'a Checked,
    sup: Supervisor,
    solvers: Vec<Solver>,
    step: u64,
    time: f64,
    /// Both solvers answered READY.
    started: bool,
    /// Ctrl-C / SIGTERM arrived while checkpoints are on: the step under way is finished and
    /// a checkpoint written before the run stops.
    stop_signal: Option<&'static str>,
}

/// Per-step figures for the summary and the CSV.
#[derive(Clone, Copy, Default, Serialize, Deserialize)]
struct StepRecord {
    step: u64,
    time: f64,
    dt: f64,
    wall_s: f64,
    fluid_s: f64,
    solid_s: f64,
    substeps: u64,
    markers: u64,
    broken: u64,
    /// The load the solid received (Σ F_h dV).
    load: [f64; 3],
    /// The fluid's forcing integral on the markers in the same step.
    forcing: [f64; 3],
}

fn idx_of(role_: u32) -> usize {
    if role_ == role::SOLID { 0 } else { 1 }
}

impl Driver<'_> {
    /// Waits until every solver in `want` has answered `answers` for the current step (or
    /// READY when `answers == 0`), within `deadline`.
    fn await_all(
        &mut self,
        answers: u32,
        deadline: Duration,
        what: &str,
    ) -> Result<[Status; 2], Stop> {
        let mut got: [Option<Status>; 2] = [None, None];
        // What each solver said it waits for (its WAITING report of this step), if anything.
        let mut waits: [Option<String>; 2] = [None, None];
        let t0 = Instant::now();
        loop {
            for i in 0..self.solvers.len() {
                if let Some(s) = self.solvers[i].poll() {
                    self.sup.cleanup_dead();
                    return Err(Stop::Died(i, s));
                }
            }
            // With checkpoints on, a signal during a step lets the solvers finish it (and the
            // outputs and checkpoint after it); the start-up handshake stops at once.
            let finish = answers != 0 && self.c.case.run.checkpoint_every > 0;
            if let Some(sig) = self.sup.interrupted() {
                self.on_signal(sig, finish)?;
            }
            if got.iter().all(Option::is_some) {
                return Ok([got[0].unwrap(), got[1].unwrap()]);
            }
            if t0.elapsed() > deadline {
                return Err(self.hung(&got, &waits, what, deadline));
            }
            let polled = if self.stop_signal.is_some() {
                let p = self.sup.poll_status();
                if matches!(p, Ok(None)) {
                    std::thread::sleep(Duration::from_millis(1));
                }
                p
            } else {
                self.sup.wait_status(TICK)
            };
            let s = match polled {
                Ok(Some(s)) => s,
                Ok(None) => continue,
                Err(coupler_proto::coupling::CouplingError::Interrupted(sig)) => {
                    self.on_signal(sig, finish)?;
                    continue;
                }
                Err(e) => return Err(Stop::Transport(e.to_string())),
            };
            if s.role != role::FLUID && s.role != role::SOLID {
                return Err(Stop::Transport(format!(
                    "a status of unknown role {}",
                    s.role
                )));
            }
            let i = idx_of(s.role);
            if s.header.protocol != PROTOCOL_VERSION {
                return Err(Stop::Refused(format!(
                    "{} speaks coupler protocol version {}, this launcher speaks version \
                     {PROTOCOL_VERSION}: refusing to couple them",
                    self.solvers[i].describe(),
                    s.header.protocol
                )));
            }
            match s.report {
                report::FAILED => return Err(Stop::Failed(i, s.message_text())),
                report::WAITING if answers != 0 && s.header.step == self.step => {
                    waits[i] = Some(s.message_text());
                }
                report::READY if answers == 0 => got[i] = Some(s),
                report::DONE if answers != 0 && s.answers == answers => {
                    if s.header.step != self.step {
                        return Err(Stop::Transport(format!(
                            "the {} answered step {} while step {} was running",
                            role_name(s.role),
                            s.header.step,
                            self.step
                        )));
                    }
                    got[i] = Some(s);
                }
                other => {
                    return Err(Stop::Transport(format!(
                        "unexpected report {other} (answers {}) from the {} during {what}",
                        s.answers,
                        role_name(s.role)
                    )));
                }
            }
        }
    }

    /// The solver to blame when `what` was not answered within `deadline`: the first one
    /// without an answer that is not itself waiting for its peer (a solid waiting for the
    /// tractions of a frozen fluid is not the one that hung). When every solver without an
    /// answer waits, the first is named, with what each waits for.
    fn hung(
        &self,
        got: &[Option<Status>; 2],
        waits: &[Option<String>; 2],
        what: &str,
        deadline: Duration,
    ) -> Stop {
        let silent: Vec<usize> = (0..2).filter(|&k| got[k].is_none()).collect();
        let i = silent
            .iter()
            .copied()
            .find(|&k| waits[k].is_none())
            .or(silent.first().copied())
            .unwrap_or(0);
        let mut m = format!(
            "sent no answer to {what} within {:.0} s",
            deadline.as_secs_f64()
        );
        for k in 0..2 {
            if let Some(w) = &waits[k] {
                let who = if k == i {
                    "it was itself".to_string()
                } else {
                    format!("the {} was", self.solvers[k].name())
                };
                m.push_str(&format!(" ({who} {w})"));
            }
        }
        Stop::Hung(i, m)
    }

    /// A signal seen while waiting: stop at once, or (`finish`) note it, and let the step,
    /// its outputs and a checkpoint be finished first.
    fn on_signal(&mut self, sig: &'static str, finish: bool) -> Result<(), Stop> {
        if !finish {
            return Err(Stop::Interrupted(sig));
        }
        if self.stop_signal.is_none() {
            eprintln!(
                "launcher: {sig}: finishing step {} and writing a checkpoint before stopping",
                self.step
            );
            self.stop_signal = Some(sig);
        }
        Ok(())
    }

    fn send_both(&mut self, cmd: u32, flags: u32, s: &StepInfo, index: u64) -> Result<(), Stop> {
        for r in [role::SOLID, role::FLUID] {
            match self.sup.send(r, cmd, flags, s, index) {
                Ok(true) => {}
                Ok(false) => {
                    return Err(Stop::Transport(format!(
                        "the {}'s control port is not connected",
                        role_name(r)
                    )));
                }
                Err(e) => return Err(Stop::Transport(e.to_string())),
            }
        }
        Ok(())
    }

    fn output(&mut self, index: u64, deadline: Duration) -> Result<(), Stop> {
        let s = StepInfo {
            step: self.step,
            time: self.time,
            dt: 0.0,
        };
        self.send_both(command::OUTPUT, 0, &s, index)?;
        self.await_all(command::OUTPUT, deadline, "OUTPUT")?;
        Ok(())
    }
}

fn spawn(
    program: &Path,
    args: &[String],
    case_dir: &Path,
    run: RunId,
    restore: Option<&Path>,
    log: &Path,
    env: &[(&str, &Path)],
) -> std::io::Result<Child> {
    let out = std::fs::File::create(log)?;
    let err = out.try_clone()?;
    let mut cmd = Command::new(program);
    cmd.envs(env.iter().copied());
    cmd.args(coupler_proto::cli::coupled_argv(case_dir, run, restore));
    cmd.args(args)
        .stdin(Stdio::null())
        .stdout(out)
        .stderr(err)
        .process_group(0)
        .spawn()
}

/// The median (of an even count, the mean of the two middle values); 0 for none.
fn median(v: &mut [f64]) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    v.sort_by(|a, b| a.total_cmp(b));
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

fn added_mass_hint(c: &Checked, step: u64) -> String {
    let cpl = c.case.coupling.as_ref().expect("checked");
    if step < cpl.fixed_steps {
        return String::new();
    }
    let density = c.solid.density;
    let ratio = density
        .map(|r| format!(" (rho_s/rho_f = {r})"))
        .unwrap_or_default();
    let forcing = c.fluid.load.as_deref() == Some("forcing");
    let limit = if forcing {
        coupler_proto::case::coupling::FORCING_RATIO_WARN
    } else {
        coupler_proto::case::coupling::ADDED_MASS_RATIO_WARN
    };
    let near = density.is_none_or(|r| r < limit);
    if !near {
        return String::new();
    }
    let mut hint = format!(
        "\n  the solid was free{ratio}: a blow-up here is the added-mass instability of the \
         explicit (weak) coupling scheme, which needs rho_s/rho_f well above 1 (SPEC §3)"
    );
    if forcing {
        hint.push_str(&format!(
            "\n  under [fluid.ibm] load = \"forcing\" a free body below rho_s/rho_f = {limit} may \
             see its deformation modes grow (docs/ibm.md, \"Which mode grows, and why\"): \
             pair damping holds them and leaves the rigid motion alone ([solid.damping] \
             pair = 3 holds the settling validation's sphere), or load = \"probes\""
        ));
    }
    hint
}

/// "critical stretch s0 = S (from G0 | given), fracture from step N" from the solid's log line
/// `critical stretch s0=S from="G0" fracture=B fracture_from=N ...` (our solid program writes
/// it at start-up; another program may not, and then there is no line).
fn critical_stretch(log: &Path) -> Option<String> {
    let text = std::fs::read_to_string(log).ok()?;
    let line = text.lines().find(|l| l.contains("critical stretch s0="))?;
    let field = |name: &str| {
        line.split_whitespace()
            .find_map(|w| w.strip_prefix(name))
            .map(|v| v.trim_matches('"').to_string())
    };
    let s0 = field("s0=")?;
    let source = match field("from=").as_deref() {
        Some("G0") => "derived from G0",
        _ => "given",
    };
    let when = match (field("fracture=").as_deref(), field("fracture_from=")) {
        (Some("true"), Some(n)) => format!("bonds break from step {n}"),
        _ => "fracture off".to_string(),
    };
    Some(format!("critical stretch s0 = {s0} ({source}); {when}"))
}

/// The launcher's own part of a checkpoint: where the run stands and the CSV rows so far.
#[derive(Clone, Serialize, Deserialize)]
struct LauncherState {
    /// The step the run resumes at.
    step: u64,
    /// t there.
    time: f64,
    /// The dt limit the solid reported after the previous step.
    solid_limit: f64,
    /// The limits the fluid reported after the previous step.
    fluid_limits: FluidLimits,
    /// The number of the next OUTPUT.
    out_index: u64,
    /// The rows of coupling-steps.csv so far.
    records: Vec<StepRecord>,
}

/// Where a run starts: from scratch, or from a checkpoint folder with the launcher's state.
struct Origin {
    dir: PathBuf,
    state: LauncherState,
}

fn refuse(message: String) -> RunFailure {
    RunFailure { message, code: 2 }
}

/// Finds the newest complete checkpoint of the case and reads the launcher's state there.
fn find_origin(c: &Checked, out_dir: &Path, hash: u64) -> Result<Origin, RunFailure> {
    let root = checkpoint_root(out_dir);
    let (found, skipped) = checkpoint::latest(&root, hash);
    for (dir, why) in &skipped {
        eprintln!(
            "launcher: passing over the checkpoint {}: {why}",
            dir.display()
        );
    }
    let Some((dir, m)) = found else {
        let mut message = format!(
            "nothing to resume: no complete checkpoint of this case under {}",
            root.display()
        );
        if c.case.run.checkpoint_every == 0 {
            message.push_str(" (the case sets no run.checkpoint_every)");
        }
        return Err(refuse(message));
    };
    let file = checkpoint::file_of(&dir, checkpoint::LAUNCHER_ROLE);
    let (step, state): (u64, LauncherState) =
        checkpoint::read(&file, checkpoint::LAUNCHER_ROLE, hash)
            .map_err(|e| refuse(e.to_string()))?;
    if step != m.step || state.step != m.step {
        return Err(refuse(format!(
            "{}: the launcher's state is of step {step}, the manifest's of step {}",
            file.display(),
            m.step
        )));
    }
    if m.step >= c.case.run.steps {
        return Err(refuse(format!(
            "the checkpoint {} is at step {}, and the case ends at run.steps = {}: raise run.steps to continue the run",
            dir.display(),
            m.step,
            c.case.run.steps
        )));
    }
    Ok(Origin { dir, state })
}

/// How `launcher start` / `resume` runs.
#[derive(Debug, Clone, Copy, Default)]
pub struct StartOptions {
    /// A progress bar (else a log line every `run.log_every` steps).
    pub progress: bool,
    /// Continue from the newest complete checkpoint.
    pub resume: bool,
    /// Delete an earlier run's outputs first (`start --replace`).
    pub replace: bool,
    /// Run at most this many steps now (`--steps`): a checkpoint is written after the last,
    /// and `launcher resume` continues from it.
    pub steps: Option<u64>,
}

/// The lock file of a running launcher in its output folder (its pid inside).
pub const LOCK_FILE: &str = ".launcher.lock";

/// An output folder held by this launcher: removed when dropped.
struct OutputLock(PathBuf);

impl Drop for OutputLock {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.0);
    }
}

/// Takes the output folder for this run: refused while another launcher holds it (naming its
/// pid); a lock left by a launcher that died is taken over.
fn lock_output(out_dir: &Path) -> Result<OutputLock, RunFailure> {
    let path = out_dir.join(LOCK_FILE);
    for _ in 0..2 {
        match std::fs::OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(&path)
        {
            Ok(mut f) => {
                use std::io::Write as _;
                let _ = writeln!(f, "{}", std::process::id());
                return Ok(OutputLock(path));
            }
            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {
                let text = std::fs::read_to_string(&path).unwrap_or_default();
                let pid: i32 = text.trim().parse().unwrap_or(0);
                if transport::pid_alive(pid) {
                    return Err(refuse(format!(
                        "the output folder {} is in use by the launcher with pid {pid} (lock \
                         {}): one run per output folder",
                        out_dir.display(),
                        path.display()
                    )));
                }
                // The launcher that held it is gone (killed): take the folder over.
                let _ = std::fs::remove_file(&path);
            }
            Err(e) => {
                return Err(RunFailure {
                    message: format!("cannot lock the output folder {}: {e}", path.display()),
                    code: 1,
                });
            }
        }
    }
    Err(refuse(format!("cannot take the lock {}", path.display())))
}

/// The files of an earlier run in `out_dir` (everything but the lock), sorted.
fn earlier_outputs(out_dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(out_dir)
        .into_iter()
        .flatten()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n != LOCK_FILE)
        .collect();
    v.sort();
    v
}

/// Runs a checked case to its end; with `resume`, from its newest complete checkpoint.
pub fn start(c: Checked, opts: StartOptions) -> Result<(), RunFailure> {
    let StartOptions {
        progress,
        resume,
        replace,
        steps: steps_now,
    } = opts;
    let run = RunId::new_unique();
    let cpl = c.case.coupling.clone().expect("checked: a coupled case");
    let plan = Plan::of(&c.case).expect("checked: a coupled case");
    let hash = checkpoint::case_hash(&c.case);
    let out_dir = c.case_dir.join(&c.case.run.output_dir);
    std::fs::create_dir_all(&out_dir).map_err(|e| RunFailure {
        message: format!("cannot create the output folder {}: {e}", out_dir.display()),
        code: 1,
    })?;
    let _lock = lock_output(&out_dir)?;
    if !resume {
        let old = earlier_outputs(&out_dir);
        if !old.is_empty() && !replace {
            return Err(refuse(format!(
                "the output folder {} holds an earlier run's outputs ({} files: {}{}): \
                 `launcher resume {}` continues that run, `launcher start --replace {}` deletes \
                 them first",
                out_dir.display(),
                old.len(),
                old[..old.len().min(3)].join(", "),
                if old.len() > 3 { ", ..." } else { "" },
                c.case_dir.display(),
                c.case_dir.display()
            )));
        }
        for name in &old {
            let p = out_dir.join(name);
            let gone = if p.is_dir() {
                std::fs::remove_dir_all(&p)
            } else {
                std::fs::remove_file(&p)
            };
            gone.map_err(|e| RunFailure {
                message: format!("cannot remove the earlier output {}: {e}", p.display()),
                code: 1,
            })?;
        }
    }
    let origin = if resume {
        Some(find_origin(&c, &out_dir, hash)?)
    } else {
        None
    };
    // What the solid needs of the fluid (its dx, what it returns), from the fluid's check:
    // written before the run's shared memory exists, so that a failure leaves none behind.
    let fluid_facts = out_dir.join("fluid-facts.toml");
    write_atomic(&fluid_facts, c.fluid.to_toml().as_bytes()).map_err(|e| RunFailure {
        message: format!("cannot write {}: {e}", fluid_facts.display()),
        code: 1,
    })?;
    for (stale, pid) in transport::remove_stale_runs() {
        println!(
            "launcher: removed the shared memory of run {stale}, left by a launcher (pid {pid}) \
             that was killed"
        );
    }
    let sup = Supervisor::create(run).map_err(|e| {
        transport::remove_run_files(run);
        RunFailure {
            message: format!("cannot set up the run's shared memory: {e}"),
            code: 1,
        }
    })?;
    match &origin {
        Some(o) => println!(
            "launcher: run {run}: {} resumed at step {} of {} (t = {:.6e}) from {}, output in {}",
            c.case_path.display(),
            o.state.step,
            c.case.run.steps,
            o.state.time,
            o.dir.display(),
            out_dir.display()
        ),
        None => println!(
            "launcher: run {run}: {} ({} steps), output in {}",
            c.case_path.display(),
            c.case.run.steps,
            out_dir.display()
        ),
    }
    let mut solvers = Vec::new();
    for (r, program, args) in [
        (role::SOLID, &c.solid_program, &cpl.solid_args),
        (role::FLUID, &c.fluid_program, &cpl.fluid_args),
    ] {
        let log = out_dir.join(format!("{}.log", role_name(r)));
        let restore = origin.as_ref().map(|o| o.dir.as_path());
        let env: &[(&str, &Path)] = if r == role::SOLID {
            &[(coupler_proto::facts::FLUID_FACTS_ENV, fluid_facts.as_path())]
        } else {
            &[]
        };
        match spawn(program, args, &c.case_dir, run, restore, &log, env) {
            Ok(child) => {
                // A later launcher removes this run's files only once this solver is gone too.
                if let Err(e) = transport::record_child(run, child.id()) {
                    eprintln!(
                        "launcher: cannot record the solver's pid in the run's owner file: {e}"
                    );
                }
                println!(
                    "launcher: started the {} {} (pid {}), log {}",
                    role_name(r),
                    program.display(),
                    child.id(),
                    log.display()
                );
                solvers.push(Solver {
                    role: r,
                    program: program.clone(),
                    child,
                    log,
                    exit: None,
                })
            }
            Err(e) => {
                let message = format!(
                    "cannot start the {} {}: {e}",
                    role_name(r),
                    program.display()
                );
                let mut d = Driver {
                    c: &c,
                    sup,
                    solvers,
                    step: 0,
                    time: 0.0,
                    started: false,
                    stop_signal: None,
                };
                let _ = shutdown(&mut d);
                drop(d);
                transport::remove_run_files(run);
                return Err(RunFailure { message, code: 1 });
            }
        }
    }
    let (step0, time0) = origin
        .as_ref()
        .map_or((0, 0.0), |o| (o.state.step, o.state.time));
    let mut d = Driver {
        c: &c,
        sup,
        solvers,
        step: step0,
        time: time0,
        started: false,
        stop_signal: None,
    };
    let t_run = Instant::now();
    let mut records = origin
        .as_ref()
        .map(|o| o.state.records.clone())
        .unwrap_or_default();
    let first_new = records.len();
    let ctx = RunContext {
        plan: &plan,
        hash,
        out_dir: &out_dir,
        progress,
        steps_now,
    };
    let result = drive(&mut d, &cpl, &ctx, origin.map(|o| o.state), &mut records);
    let wall = t_run.elapsed().as_secs_f64();
    let outcome = match result {
        Ok(()) => shutdown(&mut d).map_err(|m| RunFailure {
            message: m,
            code: 1,
        }),
        Err(stop) => Err(report_stop(&mut d, stop)),
    };
    // Nothing outlives the run: what is left of each solver's process group (a wrapper
    // script's children, say) is killed.
    for sv in d.solvers.iter_mut() {
        // SAFETY: killpg(2) on the group this launcher created for the child.
        unsafe { libc::killpg(sv.child.id() as i32, libc::SIGKILL) };
    }
    // A solver killed while writing leaves its temporary file: with every solver gone, they
    // are removed (the complete files they were to replace stay as they were).
    remove_temporaries(&out_dir);
    let csv_path = out_dir.join("coupling-steps.csv");
    let csv_written = write_atomic(&csv_path, csv_of(&records).as_bytes());
    let step = d.step;
    drop(d);
    transport::remove_run_files(run);
    let left = transport::run_files(run);
    if !left.is_empty() {
        eprintln!("launcher: warning: files of run {run} remain: {left:?}");
    }
    let csv_failure = csv_written
        .err()
        .map(|e| format!("cannot write {}: {e}", csv_path.display()));
    let outcome = match (outcome, csv_failure) {
        (Ok(()), Some(m)) => Err(RunFailure {
            message: m,
            code: 1,
        }),
        (Err(mut f), Some(m)) => {
            // The run's own failure stays the message; the lost CSV is said too.
            f.message.push_str(&format!("\n  and {m}"));
            Err(f)
        }
        (outcome, None) => outcome,
    };
    if outcome.is_ok() {
        print_summary(&c, &plan, &mut records[first_new..], wall, &out_dir);
    } else {
        eprintln!("launcher: stopped at step {step} after {wall:.1} s");
    }
    outcome
}

/// What the step loop needs besides the driver.
struct RunContext<'a> {
    plan: &'a Plan,
    hash: u64,
    out_dir: &'a Path,
    progress: bool,
    /// `--steps`: at most this many steps in this session.
    steps_now: Option<u64>,
}

/// Removes the `*.tmp` files of [`write_atomic`] under `dir` (and its checkpoint folders).
fn remove_temporaries(dir: &Path) {
    for e in std::fs::read_dir(dir).into_iter().flatten().flatten() {
        let p = e.path();
        if p.is_dir() {
            remove_temporaries(&p);
        } else if p.extension().is_some_and(|x| x == "tmp") {
            let _ = std::fs::remove_file(&p);
        }
    }
}

/// coupling-steps.csv: one row per coupled step, numbered like broken_bonds.csv and the VTK
/// files, by the state it leads to: row k is the step t_{k-1} -> t_k (`time` = t_k, `dt` its
/// step), k = 1..N.
fn csv_of(records: &[StepRecord]) -> String {
    let mut s = String::from(
        "step,time,dt,wall_s,fluid_s,solid_s,exchange_s,substeps,markers,broken_bonds,\
         load_x,load_y,load_z,forcing_x,forcing_y,forcing_z\n",
    );
    for r in records {
        s.push_str(&format!(
            "{},{:e},{:e},{:e},{:e},{:e},{:e},{},{},{},{:e},{:e},{:e},{:e},{:e},{:e}\n",
            r.step + 1,
            r.time + r.dt,
            r.dt,
            r.wall_s,
            r.fluid_s,
            r.solid_s,
            (r.wall_s - r.fluid_s - r.solid_s).max(0.0),
            r.substeps,
            r.markers,
            r.broken,
            r.load[0],
            r.load[1],
            r.load[2],
            r.forcing[0],
            r.forcing[1],
            r.forcing[2]
        ));
    }
    s
}

/// The phase a step's flags command: "fixed", "free" or "fracture".
fn phase_name(flags: u32) -> &'static str {
    if flags & control_flags::SOLID_FIXED != 0 {
        "fixed"
    } else if flags & control_flags::FRACTURE != 0 {
        "fracture"
    } else {
        "free"
    }
}

/// The medians of each phase's steps, in the order the phases ran: (phase, first and last
/// step numbers as coupling-steps.csv numbers them, median wall, fluid and solid seconds).
fn phase_medians(
    records: &[StepRecord],
    phase_of: impl Fn(u64) -> &'static str,
) -> Vec<(&'static str, u64, u64, [f64; 3])> {
    let mut groups: Vec<(&'static str, Vec<&StepRecord>)> = Vec::new();
    for r in records {
        let p = phase_of(r.step);
        match groups.iter_mut().find(|(q, _)| *q == p) {
            Some((_, g)) => g.push(r),
            None => groups.push((p, vec![r])),
        }
    }
    groups
        .into_iter()
        .map(|(p, g)| {
            let part =
                |f: fn(&StepRecord) -> f64| median(&mut g.iter().map(|r| f(r)).collect::<Vec<_>>());
            let m = [part(|r| r.wall_s), part(|r| r.fluid_s), part(|r| r.solid_s)];
            let first = g.iter().map(|r| r.step + 1).min().unwrap_or(0);
            let last = g.iter().map(|r| r.step + 1).max().unwrap_or(0);
            (p, first, last, m)
        })
        .collect()
}

fn print_summary(c: &Checked, plan: &Plan, records: &mut [StepRecord], wall: f64, out_dir: &Path) {
    let n = records.len();
    let t_end = records.last().map(|r| r.time + r.dt).unwrap_or(0.0);
    let mut wall_v: Vec<f64> = records.iter().map(|r| r.wall_s).collect();
    let mut fl: Vec<f64> = records.iter().map(|r| r.fluid_s).collect();
    let mut so: Vec<f64> = records.iter().map(|r| r.solid_s).collect();
    let mut ex: Vec<f64> = records
        .iter()
        .map(|r| (r.wall_s - r.fluid_s - r.solid_s).max(0.0))
        .collect();
    let sum = |v: &[f64]| v.iter().sum::<f64>();
    let (tw, tf, ts, te) = (sum(&wall_v), sum(&fl), sum(&so), sum(&ex));
    let last = records.last().copied().unwrap_or_default();
    println!(
        "launcher: run finished: {} steps to t = {t_end:.6e} in {wall:.2} s wall",
        n
    );
    // Medians of the parts do not add up to the median of the whole; each is labelled.
    println!(
        "  per step: median wall {:.3} ms; medians of the parts: fluid {:.3} ms, solid {:.3} ms, \
         exchange {:.3} ms",
        1e3 * median(&mut wall_v),
        1e3 * median(&mut fl),
        1e3 * median(&mut so),
        1e3 * median(&mut ex)
    );
    let phases = phase_medians(records, |n| phase_name(plan.flags(n)));
    if phases.len() > 1 {
        for (p, a, b, m) in &phases {
            println!(
                "  {p} (steps {a}-{b}): median wall {:.3} ms, fluid {:.3} ms, solid {:.3} ms",
                1e3 * m[0],
                1e3 * m[1],
                1e3 * m[2]
            );
        }
    }
    if tw > 0.0 {
        println!(
            "  whole run: fluid {:.1}%, solid {:.1}%, exchange {:.2}% of the stepping time ({tw:.2} s)",
            100.0 * tf / tw,
            100.0 * ts / tw,
            100.0 * te / tw
        );
    }
    println!(
        "  last step: {} interface markers, {} sub-steps, {} broken bonds",
        last.markers, last.substeps, last.broken
    );
    if let Some(line) = critical_stretch(&out_dir.join("solid.log")) {
        println!("  {line}");
    }
    let v = |a: [f64; 3]| format!("({:.4e}, {:.4e}, {:.4e})", a[0], a[1], a[2]);
    println!(
        "  load on the solid, last step: {} received, {} \
         the fluid's forcing integral",
        v(last.load),
        v(last.forcing)
    );
    println!(
        "  outputs and logs in {} (per-step timings: coupling-steps.csv)",
        out_dir.display()
    );
    let _ = c;
}

/// Writes a checkpoint of step `d.step`: both solvers' files, then the launcher's, then the
/// manifest that makes the folder complete; older checkpoints beyond `run.checkpoint_keep`
/// are removed and coupling-steps.csv is brought up to date.
fn checkpoint(
    d: &mut Driver,
    ctx: &RunContext,
    deadline: Duration,
    state: LauncherState,
) -> Result<(), Stop> {
    let root = checkpoint_root(ctx.out_dir);
    let dir = checkpoint::step_dir(&root, d.step);
    let io = |e: &dyn std::fmt::Display| Stop::Io(format!("checkpoint {}: {e}", dir.display()));
    if dir.exists() {
        std::fs::remove_dir_all(&dir).map_err(|e| io(&e))?;
    }
    std::fs::create_dir_all(&dir).map_err(|e| io(&e))?;
    let s = StepInfo {
        step: d.step,
        time: d.time,
        dt: 0.0,
    };
    d.send_both(command::CHECKPOINT, 0, &s, 0)?;
    d.await_all(command::CHECKPOINT, deadline, "CHECKPOINT")?;
    let file = checkpoint::file_of(&dir, checkpoint::LAUNCHER_ROLE);
    checkpoint::write(&file, checkpoint::LAUNCHER_ROLE, ctx.hash, d.step, &state)
        .map_err(|e| io(&e))?;
    checkpoint::write_manifest(
        &dir,
        d.step,
        d.time,
        ctx.hash,
        &[role::SOLID, role::FLUID, checkpoint::LAUNCHER_ROLE],
    )
    .map_err(|e| io(&e))?;
    checkpoint::prune(&root, ctx.hash, d.c.case.run.checkpoint_keep as usize);
    let csv = ctx.out_dir.join("coupling-steps.csv");
    write_atomic(&csv, csv_of(&state.records).as_bytes())
        .map_err(|e| Stop::Io(format!("cannot write {}: {e}", csv.display())))?;
    Ok(())
}

fn drive(
    d: &mut Driver,
    cpl: &coupler_proto::case::coupling::CouplingSection,
    ctx: &RunContext,
    from: Option<LauncherState>,
    records: &mut Vec<StepRecord>,
) -> Result<(), Stop> {
    let plan = ctx.plan;
    let startup = Duration::from_secs_f64(cpl.startup_deadline_s);
    let deadline = Duration::from_secs_f64(cpl.step_deadline_s);
    let ready = d.await_all(0, startup, "the start-up handshake (READY)")?;
    d.started = true;
    // The limits the next step is planned from.
    let (first, mut solid_limit, mut fluid_limits, mut out_index) = match &from {
        Some(st) => (st.step, st.solid_limit, st.fluid_limits, st.out_index),
        None => (0, ready[0].dt_limit, FluidLimits::of(&ready[1]), 0),
    };
    // `--steps k` ends this session k steps on (or at the case's end, if sooner).
    let steps = match ctx.steps_now {
        Some(k) => plan.steps().min(first + k),
        None => plan.steps(),
    };
    let cut_short = steps < plan.steps();
    let log_every = d.c.case.run.log_every.max(1);
    let pb = if ctx.progress {
        ProgressBar::with_draw_target(Some(steps), ProgressDrawTarget::stderr())
    } else {
        ProgressBar::hidden()
    };
    pb.set_style(
        ProgressStyle::with_template("{bar:30} {pos}/{len} {msg} [{elapsed_precise}, ETA {eta}]")
            .expect("a valid template"),
    );
    pb.set_position(first);
    if from.is_none() && plan.output_at_start() {
        d.output(out_index, deadline)?;
        out_index += 1;
    }
    for n in first..steps {
        d.step = n;
        let ps = plan
            .step(n, d.time, &fluid_limits, solid_limit)
            .map_err(|e| Stop::Plan(e.to_string()))?;
        let (s, flags, dt) = (ps.info, ps.flags, ps.info.dt);
        let t0 = Instant::now();
        d.send_both(command::STEP, flags, &s, 0)?;
        let done = d.await_all(command::STEP, deadline, &format!("STEP {n}"))?;
        let wall = t0.elapsed().as_secs_f64();
        let [solid, fluid] = done;
        for (i, st) in done.iter().enumerate() {
            let finite = st.health.iter().all(|x| x.is_finite()) && !st.dt_limit.is_nan();
            if !finite {
                return Err(Stop::Failed(
                    i,
                    format!(
                        "reported a non-finite state after step {n} (health {:?})",
                        st.health
                    ),
                ));
            }
        }
        solid_limit = solid.dt_limit;
        fluid_limits = FluidLimits::of(&fluid);
        d.time += dt;
        let rec = StepRecord {
            step: n,
            time: s.time,
            dt,
            wall_s: wall,
            fluid_s: fluid.compute_s,
            solid_s: solid.compute_s,
            substeps: solid.substeps,
            markers: solid.markers,
            broken: solid.broken_bonds,
            load: solid.load,
            forcing: fluid.load,
        };
        records.push(rec);
        let phase = phase_name(flags);
        let msg = format!(
            "t={:.4e} dt={:.3e} R={} markers={} broken={} {phase}",
            d.time, dt, rec.substeps, rec.markers, rec.broken
        );
        pb.set_position(n + 1);
        pb.set_message(msg.clone());
        if pb.is_hidden() && ((n + 1) % log_every == 0 || n + 1 == steps) {
            println!("step {}/{steps} {msg}", n + 1);
        }
        d.step = n + 1;
        if plan.output_after(n) {
            d.output(out_index, deadline)?;
            out_index += 1;
        }
        let last_now = cut_short && n + 1 == steps;
        if plan.checkpoint_after(n) || d.stop_signal.is_some() || last_now {
            let state = LauncherState {
                step: d.step,
                time: d.time,
                solid_limit,
                fluid_limits,
                out_index,
                records: records.clone(),
            };
            checkpoint(d, ctx, deadline, state)?;
            if pb.is_hidden() || d.stop_signal.is_some() {
                println!("launcher: checkpoint of step {} written", d.step);
            }
        }
        if let Some(sig) = d.stop_signal {
            return Err(Stop::Interrupted(sig));
        }
    }
    pb.finish();
    if cut_short {
        println!(
            "launcher: stopped after step {steps} of {} as --steps asked; `launcher resume {}` continues",
            plan.steps(),
            d.c.case_dir.display()
        );
    }
    Ok(())
}

/// Sends STOP to every live solver and reaps them; kills one that does not exit in time.
/// Returns an error naming a solver that exited non-zero.
fn shutdown(d: &mut Driver) -> Result<(), String> {
    let s = StepInfo {
        step: d.step,
        time: d.time,
        dt: 0.0,
    };
    for sv in &d.solvers {
        if sv.exit.is_none() {
            let _ = d.sup.send(sv.role, command::STOP, 0, &s, 0);
        }
    }
    let t0 = Instant::now();
    loop {
        let mut all = true;
        for sv in d.solvers.iter_mut() {
            if sv.poll().is_none() {
                all = false;
            }
        }
        if all {
            break;
        }
        if t0.elapsed() > STOP_GRACE {
            for sv in d.solvers.iter_mut() {
                if sv.exit.is_none() {
                    sv.kill_group();
                    sv.exit = sv.child.wait().ok();
                }
            }
            break;
        }
        std::thread::sleep(TICK);
    }
    d.sup.cleanup_dead();
    let bad: Vec<String> = d
        .solvers
        .iter()
        .filter(|sv| sv.exit.is_some_and(|e| !e.success()))
        .map(|sv| {
            format!(
                "{} {} after STOP; its log ends:\n{}",
                sv.describe(),
                describe_exit(sv.exit.expect("reaped")),
                sv.log_tail(5)
            )
        })
        .collect();
    if bad.is_empty() {
        Ok(())
    } else {
        Err(bad.join("\n"))
    }
}

fn report_stop(d: &mut Driver, stop: Stop) -> RunFailure {
    let step = d.step;
    let (mut message, code, culprit) = match &stop {
        Stop::Died(i, s) => (
            format!(
                "{} {} during step {step} (t = {:.6e})",
                d.solvers[*i].describe(),
                describe_exit(*s),
                d.time
            ),
            1,
            Some(*i),
        ),
        Stop::Failed(i, m) => (
            format!(
                "{} failed at step {step} (t = {:.6e}): {m}",
                d.solvers[*i].describe(),
                d.time
            ),
            1,
            Some(*i),
        ),
        Stop::Hung(i, m) => (
            format!("{} {m}: stopping the run", d.solvers[*i].describe()),
            1,
            Some(*i),
        ),
        Stop::Refused(m) => (m.clone(), 2, None),
        Stop::Plan(m) => (format!("stopping the run: {m}"), 1, None),
        Stop::Io(m) => (m.clone(), 1, None),
        Stop::Interrupted(sig) => {
            let saved = if d.stop_signal.is_some() {
                format!(
                    "; the checkpoint of step {step} is written: `launcher resume {}` continues",
                    d.c.case_dir.display()
                )
            } else {
                String::new()
            };
            // The shell's convention: 128 + the signal's number.
            let code = if *sig == "SIGTERM" { 143 } else { 130 };
            (
                format!("interrupted by {sig} at step {step}{saved}"),
                code,
                None,
            )
        }
        Stop::Transport(m) => (format!("coupling failed at step {step}: {m}"), 1, None),
    };
    if matches!(stop, Stop::Died(..) | Stop::Failed(..)) {
        message.push_str(&added_mass_hint(d.c, step));
    }
    if !d.started {
        // During start-up there is nothing to flush: the others are stopped at once.
        for (k, sv) in d.solvers.iter_mut().enumerate() {
            if Some(k) != culprit && sv.poll().is_none() {
                sv.kill_group();
                sv.exit = sv.child.wait().ok();
            }
        }
    }
    if let Some(i) = culprit {
        if let Stop::Hung(..) = stop {
            d.solvers[i].kill_group();
        }
        let tail = d.solvers[i].log_tail(5);
        if !tail.is_empty() {
            message.push_str(&format!(
                "\n  its log ({}) ends:\n{tail}",
                d.solvers[i].log.display()
            ));
        }
    }
    let _ = shutdown(d);
    for (i, sv) in d.solvers.iter().enumerate() {
        if Some(i) == culprit {
            continue;
        }
        let how = sv
            .exit
            .map(describe_exit)
            .unwrap_or_else(|| "is gone".into());
        message.push_str(&format!("\n  stopped {}: it {how}", sv.describe()));
    }
    RunFailure { message, code }
}

#[cfg(test)]
mod tests {
    use super::{StepRecord, phase_medians, telling_lines};

    /// Each phase's medians come from its own steps, in the order the phases ran.
    #[test]
    fn the_summary_takes_the_medians_of_each_phase() {
        let rec = |step: u64, wall_s: f64, fluid_s: f64, solid_s: f64| StepRecord {
            step,
            wall_s,
            fluid_s,
            solid_s,
            ..Default::default()
        };
        let records: Vec<StepRecord> = (0..7)
            .map(|n| {
                let k = n as f64;
                if n < 3 {
                    rec(n, 0.5 + 0.01 * k, 0.49, 0.01)
                } else {
                    rec(n, 0.8 + 0.1 * k, 0.5, 0.3 + 0.01 * k)
                }
            })
            .collect();
        let m = phase_medians(&records, |n| if n < 3 { "fixed" } else { "free" });
        assert_eq!(m.len(), 2);
        assert_eq!((m[0].0, m[0].1, m[0].2), ("fixed", 1, 3));
        assert_eq!((m[1].0, m[1].1, m[1].2), ("free", 4, 7));
        // Fixed: walls 0.50, 0.51, 0.52; free: 1.1, 1.2, 1.3, 1.4 (an even count: the mean of
        // the middle two), solids 0.33..0.36.
        assert!((m[0].3[0] - 0.51).abs() < 1e-12, "{:?}", m[0].3);
        assert!((m[1].3[0] - 1.25).abs() < 1e-12, "{:?}", m[1].3);
        assert!((m[1].3[1] - 0.5).abs() < 1e-12 && (m[1].3[2] - 0.345).abs() < 1e-12);
    }

    #[test]
    fn backtrace_frames_are_left_out_of_a_log_tail() {
        let log = "INFO step 3\nError: the solid broke at step 4\n\nCaused by:\n    0: NaN in \
                   particle 12\n    1: at t = 0.5\n\nStack backtrace:\n   0: anyhow::error::msg\n   \
                   at /rustc/abc/src/error.rs:83:36\n  11: std::rt::lang_start\nnote: run with \
                   `RUST_BACKTRACE=full` for a verbose backtrace.\n";
        assert_eq!(
            telling_lines(log),
            [
                "INFO step 3",
                "Error: the solid broke at step 4",
                "Caused by:",
                "    0: NaN in particle 12",
                "    1: at t = 0.5"
            ]
        );
    }
}
