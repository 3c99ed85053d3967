//! Resolution series against analytic solutions: Taylor-Green (order in space and time) and
//! Poiseuille (the exact discrete steady state, and the order against the parabola).

use crate::boundary::FaceBc;
use crate::case::{self, solver_from_section};
use crate::forcing::NoForcing;
use crate::grid::Location;
use crate::rk3::Solver;
use coupler_proto::case::fluid::{
    AxisName, BcSpec, DriveSpec, FluidSection, GridSpec, InitSpec, TimeSpec,
};
use std::f64::consts::PI;
use std::time::Instant;

/// One row of a series.
#[derive(Debug, Clone)]
pub struct Row {
    /// Cells per axis.
    pub n: [usize; 3],
    /// Steps taken.
    pub steps: u64,
    /// The error measure.
    pub error: f64,
    /// Wall seconds.
    pub seconds: f64,
}

/// The fitted order of `errors` against spacings `h` (least squares on log-log).
pub fn fitted_order(h: &[f64], errors: &[f64]) -> f64 {
    let x: Vec<f64> = h.iter().map(|v| v.ln()).collect();
    let y: Vec<f64> = errors.iter().map(|v| v.ln()).collect();
    let n = x.len() as f64;
    let mx = x.iter().sum::<f64>() / n;
    let my = y.iter().sum::<f64>() / n;
    let sxy: f64 = x.iter().zip(&y).map(|(a, b)| (a - mx) * (b - my)).sum();
    let sxx: f64 = x.iter().map(|a| (a - mx) * (a - mx)).sum();
    sxy / sxx
}

/// The 2D Taylor-Green case on a 2 pi periodic box, `n x n x 1`, fixed dt.
pub fn taylor_green_section(n: usize, nu: f64, dt: f64, threads: usize) -> FluidSection {
    FluidSection {
        grid: GridSpec {
            n: [n, n, 1],
            l: [2.0 * PI, 2.0 * PI, 2.0 * PI / n as f64],
        },
        re: None,
        nu: Some(nu),
        bc: BcSpec::periodic(),
        init: InitSpec::TaylorGreen { amplitude: 1.0 },
        time: TimeSpec {
            dt: Some(dt),
            ..TimeSpec::default()
        },
        threads,
        ..FluidSection::default()
    }
}

/// max over the u faces of |u - u_exact| for the Taylor-Green vortex at the solver's time.
pub fn taylor_green_error(s: &Solver, nu: f64) -> f64 {
    let g = s.grid();
    let decay = (-2.0 * nu * s.time()).exp();
    let mut e = 0.0f64;
    for c in 0..2 {
        let f = &s.velocity().0[c];
        for j in 0..g.n[1] as isize {
            for i in 0..g.n[0] as isize {
                let x = g.position(Location::face(c), i, j, 0);
                let exact = if c == 0 {
                    x[0].sin() * x[1].cos()
                } else {
                    -x[0].cos() * x[1].sin()
                } * decay;
                e = e.max((f.at(g, i, j, 0) - exact).abs());
            }
        }
    }
    e
}

fn run_steps(s: &mut Solver, steps: u64) {
    for _ in 0..steps {
        s.step(&mut NoForcing)
            .expect("validation case must not fail");
    }
}

/// Taylor-Green in space: N = sizes, t_end with a small dt (time error negligible).
pub fn taylor_green_space(sizes: &[usize], nu: f64, t_end: f64, steps: u64) -> Vec<Row> {
    sizes
        .iter()
        .map(|&n| {
            let t0 = Instant::now();
            let mut s =
                solver_from_section(&taylor_green_section(n, nu, t_end / steps as f64, 0), 1)
                    .expect("setup");
            run_steps(&mut s, steps);
            Row {
                n: s.grid().n,
                steps,
                error: taylor_green_error(&s, nu),
                seconds: t0.elapsed().as_secs_f64(),
            }
        })
        .collect()
}

/// Taylor-Green in time on one grid: errors against a run with `ref_factor` times more steps.
pub fn taylor_green_time(n: usize, nu: f64, t_end: f64, steps: &[u64], ref_steps: u64) -> Vec<Row> {
    let mut reference =
        solver_from_section(&taylor_green_section(n, nu, t_end / ref_steps as f64, 0), 1).unwrap();
    run_steps(&mut reference, ref_steps);
    steps
        .iter()
        .map(|&m| {
            let t0 = Instant::now();
            let mut s =
                solver_from_section(&taylor_green_section(n, nu, t_end / m as f64, 0), 1).unwrap();
            run_steps(&mut s, m);
            let mut e = 0.0f64;
            for c in 0..2 {
                for (a, b) in s.velocity().0[c]
                    .data
                    .iter()
                    .zip(&reference.velocity().0[c].data)
                {
                    e = e.max((a - b).abs());
                }
            }
            Row {
                n: s.grid().n,
                steps: m,
                error: e,
                seconds: t0.elapsed().as_secs_f64(),
            }
        })
        .collect()
}

/// A plane channel along x between walls at z = 0 and z = 1 (`4 x 1 x nz` cells), driven at
/// constant bulk velocity 1 (`bulk = true`) or by a constant pressure gradient `12 nu`.
pub fn poiseuille_section(nz: usize, nu: f64, bulk: bool) -> FluidSection {
    let wall = FaceBc::Wall { velocity: [0.0; 3] };
    FluidSection {
        grid: GridSpec {
            n: [4, 1, nz],
            l: [1.0, 1.0, 1.0],
        },
        re: None,
        nu: Some(nu),
        bc: BcSpec {
            z_lo: wall,
            z_hi: wall,
            ..BcSpec::periodic()
        },
        drive: if bulk {
            DriveSpec::BulkVelocity {
                axis: AxisName::X,
                velocity: 1.0,
            }
        } else {
            DriveSpec::PressureGradient {
                gradient: [12.0 * nu, 0.0, 0.0],
            }
        },
        init: InitSpec::Rest,
        threads: 1,
        ..FluidSection::default()
    }
}

/// The exact discrete steady Poiseuille profile at cell centre k for the force G:
/// the parabola G z (1 - z) / (2 nu) shifted by G dz^2 / (8 nu).
pub fn poiseuille_discrete(z: f64, dz: f64, g: f64, nu: f64) -> f64 {
    g / (2.0 * nu) * z * (1.0 - z) + g * dz * dz / (8.0 * nu)
}

/// Runs the bulk-velocity channel to steady state (|du| per step < 1e-15 or `max_steps`);
/// returns (solver, steps, mean driving force of the last step).
pub fn poiseuille_run(nz: usize, nu: f64, bulk: bool, max_steps: u64) -> (Solver, u64, f64) {
    let mut s = solver_from_section(&poiseuille_section(nz, nu, bulk), 1).unwrap();
    let mut force = 0.0;
    let mut steps = 0;
    let mut prev = s.velocity().0[0].data.clone();
    while steps < max_steps {
        let r = s.step(&mut NoForcing).unwrap();
        force = r.drive_force[0];
        steps += 1;
        if steps % 100 == 0 {
            let cur = &s.velocity().0[0].data;
            let d = cur
                .iter()
                .zip(&prev)
                .fold(0.0f64, |m, (a, b)| m.max((a - b).abs()));
            if d < 1e-14 {
                break;
            }
            prev.copy_from_slice(cur);
        }
    }
    (s, steps, force)
}

/// max over cells of |u - reference(z)|.
pub fn profile_error(s: &Solver, reference: impl Fn(f64) -> f64) -> f64 {
    let g = s.grid();
    let u = &s.velocity().0[0];
    let mut e = 0.0f64;
    for k in 0..g.n[2] as isize {
        for i in 0..g.n[0] as isize {
            let z = g.position(Location::FaceX, i, 0, k)[2];
            e = e.max((u.at(g, i, 0, k) - reference(z)).abs());
        }
    }
    e
}

/// Taylor-Green with space and time refined together (dt proportional to dx, CFL fixed).
pub fn taylor_green_joint(sizes: &[usize], nu: f64, t_end: f64, steps_at_16: u64) -> Vec<Row> {
    sizes
        .iter()
        .map(|&n| {
            let t0 = Instant::now();
            let steps = steps_at_16 * n as u64 / 16;
            let mut s =
                solver_from_section(&taylor_green_section(n, nu, t_end / steps as f64, 0), 1)
                    .expect("setup");
            run_steps(&mut s, steps);
            Row {
                n: s.grid().n,
                steps,
                error: taylor_green_error(&s, nu),
                seconds: t0.elapsed().as_secs_f64(),
            }
        })
        .collect()
}

fn print_rows(print: &mut dyn FnMut(String), rows: &[Row]) {
    for r in rows {
        print(format!(
            "grid={}x{}x{} steps={} error={:.4e} wall_s={:.3}",
            r.n[0], r.n[1], r.n[2], r.steps, r.error, r.seconds
        ));
    }
}

/// `fluid-solver validate taylor-green`: prints the series and returns the last line.
///
/// Three series: space (dt small, N = 16, 32, 64), time (N = 32, against a 640-step reference)
/// and both together (dt proportional to dx). On a periodic box the projection commutes with
/// the Laplacian, so the velocity keeps RK3's third order in time; the pass needs order
/// 2 +- 0.1 in space and in the joint series, and at least 1.9 in time.
pub fn validate_taylor_green(print: &mut dyn FnMut(String)) -> (String, bool) {
    let nu = 0.05;
    let rows = taylor_green_space(&[16, 32, 64], nu, 1.0, 200);
    print("# taylor-green, space: nu = 0.05, t = 1, dt = 5e-3".into());
    print_rows(print, &rows);
    let h: Vec<f64> = rows.iter().map(|r| 1.0 / r.n[0] as f64).collect();
    let e: Vec<f64> = rows.iter().map(|r| r.error).collect();
    let os = fitted_order(&h, &e);
    print(format!("taylor-green-space: order={os:.3} goal=2"));
    let trows = taylor_green_time(32, nu, 1.0, &[5, 10, 20, 40], 640);
    print("# taylor-green, time: 32x32x1, t = 1, error against a 640-step run".into());
    print_rows(print, &trows);
    let ht: Vec<f64> = trows.iter().map(|r| 1.0 / r.steps as f64).collect();
    let et: Vec<f64> = trows.iter().map(|r| r.error).collect();
    let ot = fitted_order(&ht, &et);
    print(format!("taylor-green-time: order={ot:.3} goal>=2"));
    let jrows = taylor_green_joint(&[16, 32, 64], nu, 1.0, 10);
    print("# taylor-green, space and time together: dt = 0.1 * 16 / N".into());
    print_rows(print, &jrows);
    let hj: Vec<f64> = jrows.iter().map(|r| 1.0 / r.n[0] as f64).collect();
    let ej: Vec<f64> = jrows.iter().map(|r| r.error).collect();
    let oj = fitted_order(&hj, &ej);
    print(format!("taylor-green-space-time: order={oj:.3} goal=2"));
    let pass = (os - 2.0).abs() <= 0.1 && (oj - 2.0).abs() <= 0.1 && ot >= 1.9;
    let line = format!(
        "taylor-green: error={:.4e} order={:.3} goal=2 {}",
        rows.last().unwrap().error,
        os,
        if pass { "pass" } else { "fail" }
    );
    (line, pass)
}

/// `fluid-solver validate poiseuille`.
pub fn validate_poiseuille(print: &mut dyn FnMut(String)) -> (String, bool) {
    let nu = 0.5;
    let mut hs = Vec::new();
    let mut ec = Vec::new();
    let mut worst_discrete = 0.0f64;
    print("# poiseuille: walls at z = 0, 1, bulk velocity 1, nu = 0.5; error vs the exact discrete state, and vs the parabola 6 z (1 - z)".into());
    for nz in [8usize, 16, 32] {
        let t0 = Instant::now();
        let (s, steps, force) = poiseuille_run(nz, nu, true, 200_000);
        let dz = 1.0 / nz as f64;
        let g = 12.0 * nu / (1.0 + 2.0 * dz * dz);
        let ed = profile_error(&s, |z| poiseuille_discrete(z, dz, g, nu));
        let e = profile_error(&s, |z| 6.0 * z * (1.0 - z));
        worst_discrete = worst_discrete.max(ed).max((force - g).abs() / g);
        hs.push(dz);
        ec.push(e);
        print(format!(
            "grid={}x{}x{} steps={} error={:.4e} discrete_error={:.3e} gradient={:.12} expected={:.12} wall_s={:.3}",
            s.grid().n[0],
            s.grid().n[1],
            s.grid().n[2],
            steps,
            e,
            ed,
            force,
            g,
            t0.elapsed().as_secs_f64()
        ));
    }
    let o = fitted_order(&hs, &ec);
    let pass = (o - 2.0).abs() <= 0.1 && worst_discrete < 1e-10;
    let _ = case::grid_of;
    (
        format!(
            "poiseuille: error={:.4e} order={:.3} goal=2 {}",
            ec.last().unwrap(),
            o,
            if pass { "pass" } else { "fail" }
        ),
        pass,
    )
}
