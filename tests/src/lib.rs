//! End-to-end tests live in `tests/tests/`. This library holds the fake solvers (`fake-fluid`,
//! `fake-solid`, thin binaries in `src/bin/`) that speak the real protocol through
//! coupler-proto's [`Endpoint`], and helpers to find the workspace's binaries.
//!
//! The fakes take the arguments every coupled solver takes (`coupled CASE_DIR --run-id ID`)
//! and these test knobs: `--markers N` (solid), `--dt X` (fluid's dt limit, solid's dt_s),
//! `--work-ms M` (sleep per step), `--die-at-step N` (SIGKILL itself at the start of step N,
//! after writing `died-at-<role>` with the time), `--freeze-at-step N` (SIGSTOP itself at the
//! start of step N: a frozen process), `--fail-at-step N` (report FAILED),
//! `--protocol V` (write another protocol version into every header), `--restore DIR` (a
//! checkpoint folder to start from, as `launcher resume` passes), `--startup-ms M` (sleep
//! before connecting: a slow set-up).
//!
//! Each fake records every command it obeyed in `OUTPUT_DIR/fake-<role>-steps.txt` (one line
//! `STEP n t dt flags`, `OUTPUT k t` or `CHECKPOINT n t`), rewritten atomically after every command, and writes
//! `OUTPUT_DIR/fake-<role>-NNNN.txt` on OUTPUT and `OUTPUT_DIR/fake-<role>.pid` at start.
#![warn(missing_docs)]

use coupler_proto::case::{CaseOf, RawCase};
use coupler_proto::checkpoint;
use coupler_proto::coupling::Coupling;
use coupler_proto::messages::{Marker, PROTOCOL_VERSION, Status, Traction, control_flags, role};
use coupler_proto::participant::{Command, Participant, serve};
use coupler_proto::transport::{Endpoint, EndpointOptions, RunId};
use std::path::{Path, PathBuf};
use std::time::Duration;

/// A case read by both solvers' schemas (for drivers that hold both in one process).
pub type Case =
    CaseOf<fluid_solver::schema::fluid::FluidSection, solid_solver::schema::SolidSection>;

/// The knobs of a fake solver.
#[derive(Debug, Clone)]
pub struct FakeArgs {
    /// The case directory.
    pub case_dir: PathBuf,
    /// The run id.
    pub run: RunId,
    /// Interface markers of the fake solid.
    pub markers: usize,
    /// The fluid's dt limit / the solid's dt_s.
    pub dt: f64,
    /// Sleep per step.
    pub work: Duration,
    /// SIGKILL itself at the start of this step.
    pub die_at: Option<u64>,
    /// SIGSTOP itself at the start of this step.
    pub freeze_at: Option<u64>,
    /// Report FAILED at this step.
    pub fail_at: Option<u64>,
    /// Protocol version written into headers.
    pub protocol: u32,
    /// A checkpoint folder to restore from (`--restore DIR`).
    pub restore: Option<PathBuf>,
    /// Sleep before connecting (a slow set-up).
    pub startup: Duration,
}

/// Parses `coupled CASE_DIR --run-id ID [knobs]`.
pub fn parse_args(args: &[String]) -> Result<FakeArgs, String> {
    let mut it = args.iter();
    if it.next().map(String::as_str) != Some("coupled") {
        return Err("usage: fake-xxx coupled CASE_DIR --run-id ID [knobs]".into());
    }
    let case_dir = PathBuf::from(it.next().ok_or("missing CASE_DIR")?);
    let mut a = FakeArgs {
        case_dir,
        run: RunId(0),
        markers: 64,
        dt: 1e-3,
        work: Duration::ZERO,
        die_at: None,
        freeze_at: None,
        fail_at: None,
        protocol: PROTOCOL_VERSION,
        restore: None,
        startup: Duration::ZERO,
    };
    let mut have_run = false;
    while let Some(k) = it.next() {
        let v = it.next().ok_or_else(|| format!("{k}: missing value"))?;
        let bad = |e: &dyn std::fmt::Display| format!("{k} {v}: {e}");
        match k.as_str() {
            "--run-id" => {
                a.run = RunId::parse(v)?;
                have_run = true;
            }
            "--markers" => a.markers = v.parse().map_err(|e| bad(&e))?,
            "--dt" => a.dt = v.parse().map_err(|e| bad(&e))?,
            "--work-ms" => a.work = Duration::from_millis(v.parse().map_err(|e| bad(&e))?),
            "--die-at-step" => a.die_at = Some(v.parse().map_err(|e| bad(&e))?),
            "--freeze-at-step" => a.freeze_at = Some(v.parse().map_err(|e| bad(&e))?),
            "--fail-at-step" => a.fail_at = Some(v.parse().map_err(|e| bad(&e))?),
            "--protocol" => a.protocol = v.parse().map_err(|e| bad(&e))?,
            "--restore" => a.restore = Some(PathBuf::from(v)),
            "--startup-ms" => a.startup = Duration::from_millis(v.parse().map_err(|e| bad(&e))?),
            _ => return Err(format!("unknown argument {k}")),
        }
    }
    if !have_run {
        return Err("missing --run-id".into());
    }
    Ok(a)
}

fn write_atomic(path: &Path, text: &str) -> std::io::Result<()> {
    coupler_proto::files::write_atomic(path, text.as_bytes())
        .map_err(|e| coupler_proto::files::named(path, e))
}

fn now_ns() -> u128 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_nanos())
        .unwrap_or(0)
}

/// The fake force law of the fake fluid: a spring towards x = 0.5 and a damper.
pub fn fake_force(m: &Marker) -> [f64; 3] {
    [
        -(m.position[0] - 0.5) - 0.1 * m.velocity[0],
        -0.1 * m.velocity[1],
        -0.1 * m.velocity[2],
    ]
}

/// Runs a fake solver of `role_` until STOP, through the same command loop as the real
/// solvers ([`serve`]). Errors are reported to the launcher (FAILED) and returned.
pub fn run_fake(role_: u32, a: &FakeArgs) -> Result<(), String> {
    // The fakes read no section by schema: the case hash covers the tables as written.
    let case = RawCase::load(&a.case_dir).map_err(|e| e.to_string())?;
    let cpl = case.coupling.clone().unwrap_or_default();
    let out = a.case_dir.join(&case.run.output_dir);
    std::fs::create_dir_all(&out).map_err(|e| e.to_string())?;
    let name = if role_ == role::FLUID {
        "fluid"
    } else {
        "solid"
    };
    write_atomic(
        &out.join(format!("fake-{name}.pid")),
        &std::process::id().to_string(),
    )
    .map_err(|e| e.to_string())?;
    std::thread::sleep(a.startup);
    let mut ep = Endpoint::connect(EndpointOptions {
        run: a.run,
        role: role_,
        deadline: Duration::from_secs_f64(cpl.step_deadline_s),
        expected_markers: a.markers,
        protocol: a.protocol,
    })
    .map_err(|e| e.to_string())?;
    let mut fake = Fake::new(role_, a, &out, checkpoint::case_hash(&case));
    serve(&mut ep, &mut fake, &out, a.restore.as_deref()).map_err(|e| format!("{e:#}"))
}

/// A fake's checkpoint: t, each marker's position, velocity and acceleration, the log.
type FakeState = (f64, Vec<[[f64; 3]; 3]>, String);

/// A fake solver: the solid moves its markers under the tractions, the fluid answers
/// [`fake_force`].
struct Fake {
    role: u32,
    a: FakeArgs,
    name: &'static str,
    out: PathBuf,
    markers: Vec<Marker>,
    tractions: Vec<Traction>,
    log: String,
    time: f64,
    case_hash: u64,
}

impl Fake {
    fn new(role_: u32, a: &FakeArgs, out: &Path, case_hash: u64) -> Fake {
        let n = a.markers;
        Fake {
            role: role_,
            a: a.clone(),
            name: if role_ == role::FLUID {
                "fluid"
            } else {
                "solid"
            },
            out: out.to_path_buf(),
            markers: (0..n)
                .map(|i| Marker {
                    position: [i as f64 / n as f64, 0.1, 0.05],
                    normal: [0.0, 0.0, -1.0],
                    tangent: [1.0, 0.0, 0.0],
                    binormal: [0.0, 1.0, 0.0],
                    area: 1e-4,
                    volume: 1e-6,
                    id: i as u64,
                    flags: coupler_proto::messages::MARKER_FORCED,
                    ..Default::default()
                })
                .collect(),
            tractions: Vec::with_capacity(n),
            log: String::new(),
            time: 0.0,
            case_hash,
        }
    }

    fn record(&mut self, line: String) -> anyhow::Result<()> {
        self.log.push_str(&line);
        let steps_file = self.out.join(format!("fake-{}-steps.txt", self.name));
        write_atomic(&steps_file, &self.log)?;
        Ok(())
    }
}

impl Participant for Fake {
    fn role(&self) -> u32 {
        self.role
    }

    fn time(&self) -> f64 {
        self.time
    }

    fn ready(&mut self) -> anyhow::Result<Status> {
        Ok(Status {
            dt_limit: self.a.dt,
            markers: if self.role == role::SOLID {
                self.markers.len() as u64
            } else {
                0
            },
            ..Default::default()
        })
    }

    fn step(&mut self, c: &Command, edge: &mut dyn Coupling) -> anyhow::Result<Status> {
        let (s, name) = (c.info, self.name);
        if self.a.die_at == Some(s.step) {
            let _ = write_atomic(
                &self.out.join(format!("died-at-{name}")),
                &now_ns().to_string(),
            );
            // SAFETY: kill(2) on our own pid.
            unsafe { libc::kill(libc::getpid(), libc::SIGKILL) };
        }
        if self.a.freeze_at == Some(s.step) {
            // SAFETY: raise(3) in our own process; it stays stopped until killed.
            unsafe { libc::raise(libc::SIGSTOP) };
        }
        if self.a.fail_at == Some(s.step) {
            anyhow::bail!("fake {name} fails at step {} as asked", s.step);
        }
        let mut status = Status {
            dt_limit: self.a.dt,
            ..Default::default()
        };
        if self.role == role::SOLID {
            edge.send_markers(&s, &self.markers)?;
            edge.recv_tractions(&s, &mut self.tractions)?;
            if self.tractions.len() != self.markers.len()
                || self
                    .tractions
                    .iter()
                    .zip(&self.markers)
                    .any(|(t, m)| t.id != m.id)
            {
                anyhow::bail!("tractions do not match the markers");
            }
            let r = coupler_proto::plan::substeps(s.dt, self.a.dt);
            if c.flags & control_flags::SOLID_FIXED == 0 {
                let h = s.dt / r as f64;
                for _ in 0..r {
                    for (m, t) in self.markers.iter_mut().zip(&self.tractions) {
                        for d in 0..3 {
                            m.acceleration[d] = t.force[d];
                            m.velocity[d] += h * t.force[d];
                            m.position[d] += h * m.velocity[d];
                        }
                    }
                }
            }
            std::thread::sleep(self.a.work);
            status.substeps = r;
            status.markers = self.markers.len() as u64;
            status.broken_bonds = if c.flags & control_flags::FRACTURE != 0 {
                s.step
            } else {
                0
            };
            status.health[0] = self
                .markers
                .iter()
                .map(|m| m.velocity[0].abs())
                .fold(0.0, f64::max);
        } else {
            edge.recv_markers(&s, &mut self.markers)?;
            self.tractions.clear();
            self.tractions.extend(self.markers.iter().map(|m| Traction {
                force: fake_force(m),
                id: m.id,
                ..Default::default()
            }));
            std::thread::sleep(self.a.work);
            // The fluid's log is written between the markers and the tractions, as its work.
            self.record(format!(
                "STEP {} {:e} {:e} {}\n",
                s.step, s.time, s.dt, c.flags
            ))?;
            edge.send_tractions(&s, &self.tractions)?;
            status.markers = self.markers.len() as u64;
        }
        if self.role == role::SOLID {
            self.record(format!(
                "STEP {} {:e} {:e} {}\n",
                s.step, s.time, s.dt, c.flags
            ))?;
        }
        self.time = s.time + s.dt;
        Ok(status)
    }

    fn output(&mut self, c: &Command) -> anyhow::Result<Status> {
        let sum: f64 = self.markers.iter().map(|m| m.position[0]).sum();
        write_atomic(
            &self
                .out
                .join(format!("fake-{}-{:04}.txt", self.name, c.index)),
            &format!(
                "step {} time {:e} sum_x {sum:e}\n",
                c.info.step, c.info.time
            ),
        )?;
        self.record(format!("OUTPUT {} {:e}\n", c.index, c.info.time))?;
        Ok(Status::default())
    }

    fn checkpoint(&mut self, c: &Command, file: &Path) -> anyhow::Result<Status> {
        // Logged first, so that a run resumed from here logs what the run that went on did.
        self.record(format!("CHECKPOINT {} {:e}\n", c.info.step, c.info.time))?;
        let state: FakeState = (
            self.time,
            self.markers
                .iter()
                .map(|m| [m.position, m.velocity, m.acceleration])
                .collect(),
            self.log.clone(),
        );
        checkpoint::write(file, self.role, self.case_hash, c.info.step, &state)?;
        Ok(Status::default())
    }

    fn restore(&mut self, file: &Path) -> anyhow::Result<u64> {
        let (step, (time, pva, log)): (u64, FakeState) =
            checkpoint::read(file, self.role, self.case_hash)?;
        if pva.len() != self.markers.len() {
            anyhow::bail!("{} markers saved, {} now", pva.len(), self.markers.len());
        }
        for (m, [p, v, a]) in self.markers.iter_mut().zip(pva) {
            (m.position, m.velocity, m.acceleration) = (p, v, a);
        }
        self.time = time;
        self.log = log;
        Ok(step)
    }

    fn finish(&mut self) -> anyhow::Result<()> {
        Ok(())
    }
}

/// The folder of the workspace's binaries built with the profile of the running test.
pub fn bin_dir() -> PathBuf {
    let exe = std::env::current_exe().expect("the test's path");
    // target/<profile>/deps/<test> -> target/<profile>
    exe.parent()
        .and_then(Path::parent)
        .expect("target/<profile>/deps")
        .to_path_buf()
}

/// A solver's `check CASE_DIR --facts`.
pub type CheckFacts = fn(&Path) -> anyhow::Result<coupler_proto::facts::Facts>;

/// `NAME check CASE_DIR --facts` for a test program: prints `check`'s facts, or the error
/// with exit status 2. `None` when `args` ask for something else.
pub fn check_main(
    name: &str,
    args: &[String],
    check: CheckFacts,
) -> Option<std::process::ExitCode> {
    use clap::Parser;
    use coupler_proto::cli::{CheckArgs, ParticipantCommand};
    let argv = std::iter::once(name).chain(args.iter().map(String::as_str));
    let Ok(ParticipantCommand::Check(CheckArgs { case, facts: true })) =
        ParticipantCommand::try_parse_from(argv)
    else {
        return None;
    };
    Some(match check(&case) {
        Ok(f) => {
            print!("{}", f.to_toml());
            std::process::ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("{name}: {e:#}");
            std::process::ExitCode::from(2)
        }
    })
}

/// The `main` of a program that runs one solver's coupled end with the CLI of the real
/// binaries ([`coupler_proto::cli`]): `NAME coupled CASE_DIR --run-id ID [--restore DIR]`, and
/// `check CASE_DIR --facts`.
pub fn coupled_main(
    name: &str,
    run_coupled: fn(&Path, &str, Option<&Path>) -> anyhow::Result<()>,
    check: CheckFacts,
) -> std::process::ExitCode {
    use clap::Parser;
    use coupler_proto::cli::{CoupledArgs, ParticipantCommand};
    use std::process::ExitCode;
    coupler_proto::logging::init();
    let args: Vec<String> = std::env::args().skip(1).collect();
    if let Some(code) = check_main(name, &args, check) {
        return code;
    }
    let argv = std::iter::once(name).chain(args.iter().map(String::as_str));
    let CoupledArgs {
        case,
        run_id,
        restore,
    } = match ParticipantCommand::try_parse_from(argv) {
        Ok(ParticipantCommand::Coupled(a)) => a,
        Ok(ParticipantCommand::Check(_)) => {
            eprintln!("usage: {name} check CASE_DIR --facts");
            return ExitCode::from(2);
        }
        Err(e) => {
            eprintln!("{e}");
            return ExitCode::from(2);
        }
    };
    match run_coupled(&case, &run_id, restore.as_deref()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("{name}: {e:#}");
            ExitCode::FAILURE
        }
    }
}

/// Builds the launcher (once per test binary) with this test's profile and returns its path.
pub fn launcher() -> PathBuf {
    static BUILT: std::sync::OnceLock<PathBuf> = std::sync::OnceLock::new();
    BUILT
        .get_or_init(|| {
            let dir = bin_dir();
            let profile = if dir.ends_with("release") {
                vec!["--release"]
            } else {
                vec!["--profile", "test"]
            };
            let st = std::process::Command::new(env!("CARGO"))
                .args(["build", "-q", "-p", "launcher"])
                .args(profile)
                .current_dir(env!("CARGO_MANIFEST_DIR"))
                .status()
                .expect("cargo runs");
            assert!(st.success(), "building the launcher failed");
            dir.join("launcher")
        })
        .clone()
}
