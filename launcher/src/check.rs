//! Whole-case validation before any process starts: the case's own checks, the programs, and
//! /dev/shm. Every problem is listed at once.

use coupler_proto::case::{Case, CaseError, Problems, Validate};
use coupler_proto::transport;
use std::path::{Path, PathBuf};

/// A case that passed every check, with its programs resolved.
pub struct Checked {
    /// The case directory.
    pub case_dir: PathBuf,
    /// Its case.toml.
    pub case_path: PathBuf,
    /// The case.
    pub case: Case,
    /// The solid executable.
    pub solid_program: PathBuf,
    /// The fluid executable.
    pub fluid_program: PathBuf,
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
    let (case, case_path) = Case::load_unvalidated(case_dir).map_err(|e| e.to_string())?;
    let case_dir = case_path
        .parent()
        .map(Path::to_path_buf)
        .unwrap_or_else(|| PathBuf::from("."));
    let mut p = Problems::default();
    case.validate("", &mut p);
    let mut solid_program = PathBuf::new();
    let mut fluid_program = PathBuf::new();
    match &case.coupling {
        None => p.push(
            "coupling",
            "absent",
            "a [coupling] table: the launcher runs coupled cases only",
        ),
        Some(c) => {
            match resolve_program(&c.solid_program, &case_dir) {
                Ok(path) => solid_program = path,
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
                Ok(path) => fluid_program = path,
                Err(why) => p.push(
                    "coupling.fluid_program",
                    format!("{fluid:?}"),
                    format!("the fluid executable: {why}"),
                ),
            }
        }
    }
    if let Err(why) = transport::check_shm(transport::shm_estimate(1 << 16)) {
        p.push("/dev/shm", "too small", why);
    }
    check_memory(&case, &mut p);
    warn_threads(&case);
    if !p.is_empty() {
        return Err(CaseError::Invalid {
            path: case_path,
            problems: p.0,
        }
        .to_string());
    }
    Ok(Checked {
        case_dir,
        case_path,
        case,
        solid_program,
        fluid_program,
    })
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

/// Refuses a case whose fluid grid or solid (estimated from the case, before anything is
/// allocated) would not fit in the memory this machine has available.
fn check_memory(case: &Case, p: &mut Problems) {
    use coupler_proto::case::coupling::{fluid_bytes, solid_bytes};
    let Some(avail) = available_memory() else {
        return;
    };
    let fluid = case.fluid.as_ref().map(fluid_bytes).unwrap_or(0.0);
    let solid = solid_bytes(case).unwrap_or(0.0);
    if fluid + solid > avail {
        let (key, value) = if fluid >= solid {
            let n = case.fluid.as_ref().map(|f| f.grid.n).unwrap_or_default();
            ("fluid.grid.n", format!("{n:?}"))
        } else {
            let m = case.solid.as_ref().map(|s| s.horizon).unwrap_or(0.0);
            ("solid", format!("horizon {m}"))
        };
        p.push(
            key,
            value,
            format!(
                "a case that fits in memory: the fluid needs about {} and the solid at most {} \
                 ({} in all), this machine has {} available",
                gib(fluid),
                gib(solid),
                gib(fluid + solid),
                gib(avail)
            ),
        );
    }
}

/// Warns (it does not refuse) about thread counts above this machine's cores. (The two
/// solvers take turns, each waiting while the other computes, so each may use every core.)
fn warn_threads(case: &Case) {
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let mut asked = Vec::new();
    if let Some(f) = &case.fluid {
        asked.push(("fluid.threads", f.threads));
    }
    if let Some(s) = &case.solid {
        asked.push(("solid.threads", s.threads));
    }
    for (key, t) in asked {
        if t > cores {
            eprintln!(
                "launcher: warning: {key} = {t} is more than the {cores} cores of this machine \
                 (each extra thread only adds switching)"
            );
        }
    }
}
