//! `fluid-solver bench`: the channel configuration (periodic x and y, wall at z = 0,
//! free-slip at z = 1, constant bulk velocity, no output), timed per step.

use crate::boundary::FaceBc;
use crate::case::solver_from_section;
use crate::forcing::NoForcing;
use crate::schema::fluid::{
    AxisName, BcSpec, Diffusion, DriveSpec, FluidSection, GridSpec, InitSpec, TimeSpec,
};
use std::time::Instant;

/// The bench's case on `n` cells with `threads` workers. Like CaNS's default input (icheck =
/// 10), dt and the health checks are evaluated every 10 steps.
pub fn channel_section(n: [usize; 3], threads: usize) -> FluidSection {
    FluidSection {
        grid: GridSpec {
            n,
            l: [1.0, 0.5, 1.0],
        },
        re: Some(500.0),
        nu: None,
        bc: BcSpec {
            z_lo: FaceBc::Wall { velocity: [0.0; 3] },
            z_hi: FaceBc::FreeSlip,
            ..BcSpec::periodic()
        },
        drive: DriveSpec::BulkVelocity {
            axis: AxisName::X,
            velocity: 1.0,
        },
        init: InitSpec::Laminar {
            axis: AxisName::X,
            wall_axis: AxisName::Z,
            velocity: 1.0,
            noise: 0.05,
        },
        time: TimeSpec {
            dt_every: 10,
            ..TimeSpec::default()
        },
        threads,
        ..FluidSection::default()
    }
}

/// Resident-set figures of this process in bytes: (current, peak), from /proc (0 elsewhere).
pub fn memory() -> (u64, u64) {
    let s = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    let get = |k: &str| {
        s.lines()
            .find(|l| l.starts_with(k))
            .and_then(|l| l.split_whitespace().nth(1))
            .and_then(|v| v.parse::<u64>().ok())
            .unwrap_or(0)
            * 1024
    };
    (get("VmRSS:"), get("VmHWM:"))
}

/// CPU seconds used so far by this process, all threads (utime + stime from /proc; 0 where
/// unavailable). Less sensitive than wall time to other processes sharing the cores.
pub fn cpu_seconds() -> f64 {
    let s = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
    // Fields after the parenthesised command name: state is field 3; utime, stime are 14, 15.
    let rest = s.rsplit_once(')').map(|(_, r)| r).unwrap_or("");
    let f: Vec<&str> = rest.split_whitespace().collect();
    let tick = |i: usize| f.get(i).and_then(|v| v.parse::<f64>().ok()).unwrap_or(0.0);
    (tick(11) + tick(12)) / 100.0
}

/// Result of a bench run.
#[derive(Debug, Clone)]
pub struct BenchResult {
    /// Median ns per cell per step.
    pub ns_per_cell_step: f64,
    /// Threads used.
    pub threads: usize,
    /// Peak resident memory growth over the run divided by the cells.
    pub bytes_per_cell: f64,
    /// Per-step seconds.
    pub step_seconds: Vec<f64>,
    /// CPU time per cell per step, summed over threads (ns).
    pub cpu_ns_per_cell_step: f64,
    /// The dt of the last timed step (the solver's own rule: CFL 0.9, and the viscous limit
    /// with explicit diffusion).
    pub dt: f64,
}

/// Times `steps` steps (after one warm-up step) of the channel on `n` cells.
pub fn run(n: [usize; 3], steps: u64, threads: usize) -> BenchResult {
    run_with(n, steps, threads, Diffusion::Explicit)
}

/// [`run`] with the viscous term advanced by `diffusion`.
pub fn run_with(n: [usize; 3], steps: u64, threads: usize, diffusion: Diffusion) -> BenchResult {
    let (rss0, _) = memory();
    let mut f = channel_section(n, threads);
    f.time.diffusion = diffusion;
    let mut s = solver_from_section(&f, 10).unwrap();
    s.step(&mut NoForcing).unwrap();
    let mut times = Vec::with_capacity(steps as usize);
    let cpu0 = cpu_seconds();
    for _ in 0..steps {
        let t0 = Instant::now();
        s.step(&mut NoForcing).unwrap();
        times.push(t0.elapsed().as_secs_f64());
    }
    let cpu = cpu_seconds() - cpu0;
    let (_, peak) = memory();
    let mut sorted = times.clone();
    sorted.sort_by(|a, b| a.partial_cmp(b).unwrap());
    let median = sorted[sorted.len() / 2];
    let cells = s.grid().cells() as f64;
    BenchResult {
        ns_per_cell_step: median * 1e9 / cells,
        threads: s.threads(),
        bytes_per_cell: peak.saturating_sub(rss0) as f64 / cells,
        step_seconds: times,
        cpu_ns_per_cell_step: cpu * 1e9 / cells / steps as f64,
        dt: s.dt(),
    }
}
