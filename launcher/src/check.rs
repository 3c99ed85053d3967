//! Whole-case validation before any process starts: the launcher's own sections, each
//! program's check of its own section (`PROGRAM check CASE_DIR --facts`), the checks across
//! sections from the facts the programs print, and /dev/shm. Every problem is listed at once.

use coupler_proto::case::{CaseError, Problems, RawCase, Validate};
use coupler_proto::facts::{Facts, check_across};
use coupler_proto::messages::PROTOCOL_VERSION;
use coupler_proto::transport;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// A case that passed every check, with its programs resolved and their facts.
pub struct Checked {
    /// The case directory.
    pub case_dir: PathBuf,
    /// Its case.toml.
    pub case_path: PathBuf,
    /// The case: `[coupling]` and `[run]` by the launcher's schema, `[fluid]` and `[solid]` as
    /// written (their programs check them).
    pub case: RawCase,
    /// The solid executable.
    pub solid_program: PathBuf,
    /// The fluid executable.
    pub fluid_program: PathBuf,
    /// What the solid program's check reported.
    pub solid: Facts,
    /// What the fluid program's check reported.
    pub fluid: Facts,
}

fn is_executable(p: &Path) -> bool {
    use std::os::unix::fs::PermissionsExt;
    std::fs::metadata(p)
        .map(|m| m.is_file() && m.permissions().mode() & 0o111 != 0)
        .unwrap_or(false)
}

/// Resolves a program: a name with a `/` is a path (relative to the case directory); a bare
/// name is looked up beside the launcher, then on PATH.
pub fn resolve_program(name: &str, case_dir: &Path) -> Result<PathBuf, String> {
    if name.contains('/') {
        let p = if Path::new(name).is_absolute() {
            PathBuf::from(name)
        } else {
            case_dir.join(name)
        };
        return if is_executable(&p) {
            Ok(p)
        } else if p.exists() {
            Err(format!(
                "{} exists but is not an executable file",
                p.display()
            ))
        } else {
            Err(format!("{} does not exist", p.display()))
        };
    }
    let mut looked = Vec::new();
    if let Ok(exe) = std::env::current_exe()
        && let Some(dir) = exe.parent()
    {
        let p = dir.join(name);
        if is_executable(&p) {
            return Ok(p);
        }
        looked.push(dir.display().to_string());
    }
    if let Some(path) = std::env::var_os("PATH") {
        for dir in std::env::split_paths(&path) {
            let p = dir.join(name);
            if is_executable(&p) {
                return Ok(p);
            }
        }
        looked.push("$PATH".into());
    }
    Err(format!("no executable {name:?} in {}", looked.join(", ")))
}

/// Loads and checks the case in `case_dir`; `Err` lists every problem found.
pub fn check(case_dir: &Path) -> Result<Checked, String> {
    if case_dir.is_file() {
        let parent = case_dir
            .parent()
            .filter(|p| !p.as_os_str().is_empty())
            .unwrap_or(Path::new("."));
        return Err(format!(
            "{} is a file: a case is a directory holding case.toml (the solvers read \
             CASE_DIR/case.toml), so name the directory, e.g. `{}` for {}",
            case_dir.display(),
            parent.display(),
            parent.join(coupler_proto::case::CASE_FILE).display()
        ));
    }
    if !case_dir.is_dir() {
        return Err(format!("{}: no such case directory", case_dir.display()));
    }
    let (case, case_path) = RawCase::load_unvalidated(case_dir).map_err(|e| e.to_string())?;
    let case_dir = case_path
        .parent()
        .map(Path::to_path_buf)
        .unwrap_or_else(|| PathBuf::from("."));
    let mut p = Problems::default();
    case.validate("", &mut p);
    let mut programs: [Option<PathBuf>; 2] = [None, None];
    match &case.coupling {
        None => p.push(
            "coupling",
            "absent",
            "a [coupling] table: the launcher runs coupled cases only",
        ),
        Some(c) => {
            match resolve_program(&c.solid_program, &case_dir) {
                Ok(path) => programs[0] = Some(path),
                Err(why) => p.push(
                    "coupling.solid_program",
                    format!("{:?}", c.solid_program),
                    format!(
                        "an executable (a path, absolute or relative to the case directory, or \
                         a name on PATH): {why}"
                    ),
                ),
            }
            let fluid = c.fluid_program.as_deref().unwrap_or("fluid-solver");
            match resolve_program(fluid, &case_dir) {
                Ok(path) => programs[1] = Some(path),
                Err(why) => p.push(
                    "coupling.fluid_program",
                    format!("{fluid:?}"),
                    format!("the fluid executable: {why}"),
                ),
            }
        }
    }
    // Each program checks its own section; the two checks run side by side.
    let deadline = Duration::from_secs_f64(
        case.coupling
            .as_ref()
            .map_or(120.0, |c| c.startup_deadline_s)
            .clamp(1.0, 600.0),
    );
    let started = [("solid", &programs[0]), ("fluid", &programs[1])]
        .map(|(role, prog)| (role, prog.as_ref().map(|p| start_check(p, &case_dir, role))));
    let until = Instant::now() + deadline;
    let [solid, fluid] =
        started.map(
            |(role, check)| match check?.and_then(|c| c.finish(until, deadline)) {
                Ok(f) => Some(f),
                Err((value, expected)) => {
                    p.push(role, value, expected);
                    None
                }
            },
        );
    if let (Some(c), Some(f), Some(s)) = (&case.coupling, &fluid, &solid) {
        check_across(c, f, s, &mut p);
        check_memory(f, s, &mut p);
        warn_threads(&[f, s]);
    }
    if let Err(why) = transport::check_shm(transport::shm_estimate(1 << 16)) {
        p.push("/dev/shm", "too small", why);
    }
    if !p.is_empty() {
        return Err(CaseError::Invalid {
            path: case_path,
            problems: p.0,
        }
        .to_string());
    }
    let [Some(solid_program), Some(fluid_program)] = programs else {
        unreachable!("no problem, so both programs resolved")
    };
    Ok(Checked {
        case_dir,
        case_path,
        case,
        solid_program,
        fluid_program,
        solid: solid.expect("no problem, so the solid's facts"),
        fluid: fluid.expect("no problem, so the fluid's facts"),
    })
}

/// A problem's value and what was expected.
type Refusal = (String, String);

/// A program's `check CASE_DIR --facts` under way: its output is collected by a waiter thread.
struct Check {
    what: String,
    role: &'static str,
    pid: i32,
    done: std::sync::mpsc::Receiver<std::io::Result<std::process::Output>>,
}

/// Starts `PROGRAM check CASE_DIR --facts`.
fn start_check(prog: &Path, case_dir: &Path, role: &'static str) -> Result<Check, Refusal> {
    use std::process::{Command, Stdio};
    let what = format!("`{} check {} --facts`", prog.display(), case_dir.display());
    let child = Command::new(prog)
        .args(coupler_proto::cli::check_facts_argv(case_dir))
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .map_err(|e| {
            (
                format!("{what} did not start"),
                format!("a program that runs: {e}"),
            )
        })?;
    let pid = child.id() as i32;
    let (tx, done) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let _ = tx.send(child.wait_with_output());
    });
    Ok(Check {
        what,
        role,
        pid,
        done,
    })
}

impl Check {
    /// Reads the facts the program printed by `until`. A refusal (any exit status but 0) is a
    /// problem under the role's key, with the program's message; so are facts that do not
    /// parse, of another role or protocol, and a check still running at `until` (`deadline`
    /// after the start), which is killed.
    fn finish(self, until: Instant, deadline: Duration) -> Result<Facts, Refusal> {
        let (what, role) = (&self.what, self.role);
        let out = match self
            .done
            .recv_timeout(until.saturating_duration_since(Instant::now()))
        {
            Ok(out) => out,
            Err(_) => {
                // SAFETY: kill(2) on the child `start_check` started (not yet reaped: its
                // waiter still holds it).
                unsafe { libc::kill(self.pid, libc::SIGKILL) };
                let _ = self.done.recv();
                return Err((
                    format!("{what} still running after {:.0} s", deadline.as_secs_f64()),
                    "a check that finishes within coupling.startup_deadline_s".into(),
                ));
            }
        }
        .map_err(|e| (format!("{what} failed"), e.to_string()))?;
        let text = String::from_utf8_lossy(&out.stderr);
        let stderr = crate::drive::telling_lines(&text).join("\n");
        if !out.status.success() {
            return Err((
                format!("refused by {what} ({})", out.status),
                format!(
                    "a [{role}] table its program accepts; it said:\n{}",
                    indent(stderr.trim_end())
                ),
            ));
        }
        let facts = Facts::from_toml(&String::from_utf8_lossy(&out.stdout)).map_err(|e| {
            (
                format!("{what} printed no facts"),
                format!(
                    "the facts of docs/coupling.md (\"Swapping in another solid solver\") on stdout: {}",
                    e.trim_end()
                ),
            )
        })?;
        if facts.role != role || facts.protocol != PROTOCOL_VERSION {
            return Err((
                format!(
                    "{what} reports role {:?}, protocol {}",
                    facts.role, facts.protocol
                ),
                format!("role \"{role}\", protocol {PROTOCOL_VERSION}"),
            ));
        }
        Ok(facts)
    }
}

fn indent(text: &str) -> String {
    text.lines()
        .map(|l| format!("      {l}"))
        .collect::<Vec<_>>()
        .join("\n")
}

/// The memory this machine has available (`MemAvailable` of /proc/meminfo), in bytes.
fn available_memory() -> Option<f64> {
    let text = std::fs::read_to_string("/proc/meminfo").ok()?;
    let line = text.lines().find(|l| l.starts_with("MemAvailable:"))?;
    let kb: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb * 1024.0)
}

fn gib(b: f64) -> String {
    format!("{:.3} GiB", b / (1u64 << 30) as f64)
}

/// Refuses a case whose fluid grid or solid (as their programs estimate them, before anything
/// is allocated) would not fit in the memory this machine has available.
fn check_memory(fluid: &Facts, solid: &Facts, p: &mut Problems) {
    let Some(avail) = available_memory() else {
        return;
    };
    let (f, s) = (fluid.memory_bytes, solid.memory_bytes);
    if f + s > avail {
        let big = if f >= s { fluid } else { solid };
        let (key, value) = big.key_of("memory_bytes", || format!("{} bytes", big.memory_bytes));
        p.push(
            key,
            value,
            format!(
                "a case that fits in memory: the fluid needs about {} and the solid at most {} \
                 ({} in all), this machine has {} available",
                gib(f),
                gib(s),
                gib(f + s),
                gib(avail)
            ),
        );
    }
}

/// Warns (it does not refuse) about thread counts above this machine's cores. (The two
/// solvers take turns, each waiting while the other computes, so each may use every core.)
fn warn_threads(facts: &[&Facts]) {
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    for f in facts {
        if f.threads > cores {
            let (key, _) = f.key_of("threads", String::new);
            eprintln!(
                "launcher: warning: {key} = {} is more than the {cores} cores of this machine \
                 (each extra thread only adds switching)",
                f.threads
            );
        }
    }
}
