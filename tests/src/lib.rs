//! End-to-end tests live in `tests/tests/`. This library holds the fake solvers (`fake-fluid`,
//! `fake-solid`, thin binaries in `src/bin/`) that speak the real protocol through
//! coupler-proto's [`Endpoint`], and helpers to find the workspace's binaries.
//!
//! The fakes take the arguments every coupled solver takes (`coupled CASE_DIR --run-id ID`)
//! and these test knobs: `--markers N` (solid), `--dt X` (fluid's dt limit, solid's dt_s),
//! `--work-ms M` (sleep per step), `--die-at-step N` (SIGKILL itself at the start of step N,
//! after writing `died-at-<role>` with the time), `--fail-at-step N` (report FAILED),
//! `--protocol V` (write another protocol version into every header).
//!
//! Each fake records every command it obeyed in `OUTPUT_DIR/fake-<role>-steps.txt` (one line
//! `STEP n t dt flags` or `OUTPUT k t`), rewritten atomically after every command, and writes
//! `OUTPUT_DIR/fake-<role>-NNNN.txt` on OUTPUT.
#![warn(missing_docs)]

use coupler_proto::case::Case;
use coupler_proto::coupling::Coupling;
use coupler_proto::messages::{
    Marker, PROTOCOL_VERSION, Status, Traction, command, control_flags, role,
};
use coupler_proto::transport::{Endpoint, EndpointOptions, RunId};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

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
    /// Report FAILED at this step.
    pub fail_at: Option<u64>,
    /// Protocol version written into headers.
    pub protocol: u32,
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
        fail_at: None,
        protocol: PROTOCOL_VERSION,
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
            "--fail-at-step" => a.fail_at = Some(v.parse().map_err(|e| bad(&e))?),
            "--protocol" => a.protocol = v.parse().map_err(|e| bad(&e))?,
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

/// Runs a fake solver of `role_` until STOP. Errors are reported to the launcher (FAILED)
/// and returned.
pub fn run_fake(role_: u32, a: &FakeArgs) -> Result<(), String> {
    let case = Case::load(&a.case_dir).map_err(|e| e.to_string())?;
    let cpl = case.coupling.clone().unwrap_or_default();
    let out = a.case_dir.join(&case.run.output_dir);
    std::fs::create_dir_all(&out).map_err(|e| e.to_string())?;
    let name = if role_ == role::FLUID {
        "fluid"
    } else {
        "solid"
    };
    let mut ep = Endpoint::connect(EndpointOptions {
        run: a.run,
        role: role_,
        deadline: Duration::from_secs_f64(cpl.step_deadline_s),
        expected_markers: a.markers,
        protocol: a.protocol,
    })
    .map_err(|e| e.to_string())?;
    let result = match fake_loop(role_, a, &mut ep, &out, name) {
        // A STOP while waiting for the peer (the peer died, or Ctrl-C) is a clean stop.
        Err(msg) if msg.starts_with("stopped by the launcher") => Ok(()),
        other => other,
    };
    if let Err(msg) = &result {
        let _ = ep.send_failed(msg);
    }
    result
}

fn fake_loop(
    role_: u32,
    a: &FakeArgs,
    ep: &mut Endpoint,
    out: &Path,
    name: &str,
) -> Result<(), String> {
    let n = a.markers;
    let mut markers: Vec<Marker> = (0..n)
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
        .collect();
    let mut tractions: Vec<Traction> = Vec::with_capacity(n);
    let mut log = String::new();
    let steps_file = out.join(format!("fake-{name}-steps.txt"));
    ep.send_ready(Status {
        dt_limit: a.dt,
        markers: if role_ == role::SOLID { n as u64 } else { 0 },
        ..Default::default()
    })
    .map_err(|e| e.to_string())?;
    loop {
        let c = ep.next_command().map_err(|e| e.to_string())?;
        let t_cmd = Instant::now();
        let _ = ep.take_wait_s();
        let s = ep.current;
        match c.command {
            command::STEP => {
                if a.die_at == Some(s.step) {
                    let _ =
                        write_atomic(&out.join(format!("died-at-{name}")), &now_ns().to_string());
                    // SAFETY: kill(2) on our own pid.
                    unsafe { libc::kill(libc::getpid(), libc::SIGKILL) };
                }
                if a.fail_at == Some(s.step) {
                    return Err(format!("fake {name} fails at step {} as asked", s.step));
                }
                let t0 = Instant::now();
                let mut status = Status::default();
                if role_ == role::SOLID {
                    ep.send_markers(&s, &markers).map_err(|e| e.to_string())?;
                    ep.recv_tractions(&s, &mut tractions)
                        .map_err(|e| e.to_string())?;
                    let c0 = Instant::now();
                    if tractions.len() != markers.len()
                        || tractions.iter().zip(&markers).any(|(t, m)| t.id != m.id)
                    {
                        return Err("tractions do not match the markers".into());
                    }
                    let r = (s.dt / a.dt).ceil().max(1.0) as u64;
                    if c.flags & control_flags::SOLID_FIXED == 0 {
                        let h = s.dt / r as f64;
                        for _ in 0..r {
                            for (m, t) in markers.iter_mut().zip(&tractions) {
                                for d in 0..3 {
                                    m.acceleration[d] = t.force[d];
                                    m.velocity[d] += h * t.force[d];
                                    m.position[d] += h * m.velocity[d];
                                }
                            }
                        }
                    }
                    std::thread::sleep(a.work);
                    status.compute_s = c0.elapsed().as_secs_f64();
                    status.substeps = r;
                    status.markers = n as u64;
                    status.broken_bonds = if c.flags & control_flags::FRACTURE != 0 {
                        s.step
                    } else {
                        0
                    };
                    status.dt_limit = a.dt;
                    status.health[0] = markers
                        .iter()
                        .map(|m| m.velocity[0].abs())
                        .fold(0.0, f64::max);
                } else {
                    ep.recv_markers(&s, &mut markers)
                        .map_err(|e| e.to_string())?;
                    let c0 = Instant::now();
                    tractions.clear();
                    tractions.extend(markers.iter().map(|m| Traction {
                        force: fake_force(m),
                        id: m.id,
                        ..Default::default()
                    }));
                    std::thread::sleep(a.work);
                    log.push_str(&format!(
                        "STEP {} {:e} {:e} {}\n",
                        s.step, s.time, s.dt, c.flags
                    ));
                    write_atomic(&steps_file, &log).map_err(|e| e.to_string())?;
                    // The fluid's work lies between the markers and the tractions.
                    status.compute_s = c0.elapsed().as_secs_f64();
                    ep.send_tractions(&s, &tractions)
                        .map_err(|e| e.to_string())?;
                    status.wait_s = ep.take_wait_s();
                    status.markers = markers.len() as u64;
                    status.dt_limit = a.dt;
                }
                let _ = t0;
                if role_ == role::SOLID {
                    log.push_str(&format!(
                        "STEP {} {:e} {:e} {}\n",
                        s.step, s.time, s.dt, c.flags
                    ));
                    write_atomic(&steps_file, &log).map_err(|e| e.to_string())?;
                    // Everything but the waits is the solid's own work (file writes included),
                    // so that the launcher's "exchange" is the transport alone.
                    status.wait_s = ep.take_wait_s();
                    status.compute_s = t_cmd.elapsed().as_secs_f64() - status.wait_s;
                }
                ep.send_done(command::STEP, status)
                    .map_err(|e| e.to_string())?;
            }
            command::OUTPUT => {
                let sum: f64 = markers.iter().map(|m| m.position[0]).sum();
                write_atomic(
                    &out.join(format!("fake-{name}-{:04}.txt", c.output_index)),
                    &format!("step {} time {:e} sum_x {sum:e}\n", s.step, s.time),
                )
                .map_err(|e| e.to_string())?;
                log.push_str(&format!("OUTPUT {} {:e}\n", c.output_index, s.time));
                write_atomic(&steps_file, &log).map_err(|e| e.to_string())?;
                ep.send_done(command::OUTPUT, Status::default())
                    .map_err(|e| e.to_string())?;
            }
            command::CHECKPOINT => {
                ep.send_done(command::CHECKPOINT, Status::default())
                    .map_err(|e| e.to_string())?;
            }
            command::STOP => return Ok(()),
            other => return Err(format!("unknown command {other}")),
        }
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

/// The `main` of a program that runs one solver's coupled end with the CLI of the real
/// binaries' `coupled` subcommand: `NAME coupled CASE_DIR --run-id ID`.
pub fn coupled_main(
    name: &str,
    run_coupled: fn(&Path, &str) -> anyhow::Result<()>,
) -> std::process::ExitCode {
    use std::process::ExitCode;
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .with_writer(std::io::stderr)
        .init();
    let args: Vec<String> = std::env::args().skip(1).collect();
    let (Some("coupled"), Some(dir), Some("--run-id"), Some(id), None) = (
        args.first().map(String::as_str),
        args.get(1),
        args.get(2).map(String::as_str),
        args.get(3),
        args.get(4),
    ) else {
        eprintln!("usage: {name} coupled CASE_DIR --run-id ID");
        return ExitCode::from(2);
    };
    match run_coupled(Path::new(dir), id) {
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
