//! Resolution series against analytic solutions: Taylor-Green (order in space and time) and
//! Poiseuille (the exact discrete steady state, and the order against the parabola).

use crate::boundary::FaceBc;
use crate::case::{self, solver_from_section};
use crate::forcing::NoForcing;
use crate::grid::Location;
use crate::rk3::Solver;
use crate::schema::fluid::{
    AxisName, BcSpec, Diffusion, DriveSpec, FluidSection, GridSpec, InitSpec, TimeSpec,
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

/// max |u - u_ref| over the stored points (ghosts included) of the two in-plane components
/// u and v of two solvers on the same grid.
pub fn in_plane_difference(s: &Solver, reference: &Solver) -> f64 {
    (0..2)
        .flat_map(|c| {
            s.velocity().0[c]
                .data
                .iter()
                .zip(&reference.velocity().0[c].data)
                .map(|(a, b)| (a - b).abs())
        })
        .fold(0.0f64, f64::max)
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
            let e = in_plane_difference(&s, &reference);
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

/// Couette flow between the walls of [`poiseuille_section`]: no drive, the upper wall moving
/// at 1 along x, from rest; the exact discrete steady state is u = z.
pub fn couette_section(nz: usize, nu: f64) -> FluidSection {
    let mut f = poiseuille_section(nz, nu, false);
    f.drive = DriveSpec::None;
    f.bc.z_hi = FaceBc::Wall {
        velocity: [1.0, 0.0, 0.0],
    };
    f.init = InitSpec::Rest;
    f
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

/// The fitted orders (velocity, pressure at `t_end`, pressure at its time level) of a series.
pub fn time_orders(rows: &[TimeRow]) -> [f64; 3] {
    let h: Vec<f64> = rows.iter().map(|r| 1.0 / r.steps as f64).collect();
    let o = |f: fn(&TimeRow) -> f64| fitted_order(&h, &rows.iter().map(f).collect::<Vec<_>>());
    [o(|r| r.error_u), o(|r| r.error_p), o(|r| r.error_p_level)]
}

/// `fluid-solver validate taylor-green`: prints the series and returns the last line.
///
/// Series: space (dt small, N = 16, 32, 64), space and time together (dt proportional to dx),
/// and time on one 32 x 32 grid against fine-dt runs for three layouts: periodic, free-slip
/// planes and no-slip walls in x ([`TimeCase`]).
///
/// The temporal orders, measured (nu = 0.05, t = 1, 10..80 steps against 640): velocity 3.0
/// in all three layouts, pressure 2.0 at its time level and 1.0 against p(t_end). Why: the
/// scheme is fully explicit and the discrete projection P (exact Poisson, homogeneous
/// boundary data) is linear and fixed, so each substep is
/// `u^r = u^{r-1} + dt P(alpha_r RHS^{r-1} + beta_r RHS^{r-2})` — exactly Wray's RK3 on the
/// projected ODE du/dt = P RHS(u), with no splitting error for any boundary layout (walls
/// included): the velocity keeps RK3's third order. The pressure is the Lagrange multiplier
/// of the last substep, `(alpha_3 q(t + 2/3 dt) + beta_3 q(t + 8/15 dt)) / gamma_3`, a
/// linear extrapolation to `t_{n+1} - dt / 6`: second order at that level, first order as a
/// value at `t_{n+1}`. The pass needs order 2 +- 0.1 in space, in the joint series and for
/// the pressure at its level in time (walls: [1.9, 2.3], still pre-asymptotic at 10 steps),
/// and 3 +- 0.1 for the velocity in time in every layout.
pub fn validate_taylor_green(print: &mut dyn FnMut(String)) -> (String, bool) {
    let nu = 0.05;
    let rows = taylor_green_space(&[16, 32, 64], nu, 1.0, 200);
    print("# taylor-green, space: nu = 0.05, t = 1, dt = 5e-3".into());
    print_rows(print, &rows);
    let h: Vec<f64> = rows.iter().map(|r| 1.0 / r.n[0] as f64).collect();
    let e: Vec<f64> = rows.iter().map(|r| r.error).collect();
    let os = fitted_order(&h, &e);
    print(format!("taylor-green-space: order={os:.3} goal=2"));
    let jrows = taylor_green_joint(&[16, 32, 64], nu, 1.0, 10);
    print("# taylor-green, space and time together: dt = 0.1 * 16 / N".into());
    print_rows(print, &jrows);
    let hj: Vec<f64> = jrows.iter().map(|r| 1.0 / r.n[0] as f64).collect();
    let ej: Vec<f64> = jrows.iter().map(|r| r.error).collect();
    let oj = fitted_order(&hj, &ej);
    print(format!("taylor-green-space-time: order={oj:.3} goal=2"));
    let mut time_ok = true;
    let mut op_level = 0.0;
    for case in [TimeCase::Periodic, TimeCase::FreeSlip, TimeCase::Walls] {
        let trows = time_series(case, 32, nu, 1.0, &[10, 20, 40, 80], 640);
        print(format!(
            "# time, {case:?}: 32x32x1, t = 1, errors against 640-step runs (u; p at t; p at t - dt/6)"
        ));
        for r in &trows {
            print(format!(
                "grid=32x32x1 steps={} error_u={:.4e} error_p={:.4e} error_p_level={:.4e} wall_s={:.3}",
                r.steps, r.error_u, r.error_p, r.error_p_level, r.seconds
            ));
        }
        let [ou, op, opl] = time_orders(&trows);
        print(format!(
            "taylor-green-time-{case:?}: order_u={ou:.3} goal=3 order_p={op:.3} order_p_level={opl:.3} goal=2"
        ));
        // With walls the pressure's ratios approach 4 from above (5.0, 4.4, 4.2 here): held
        // to [1.9, 2.3] there, to 2 +- 0.1 in the clean layouts.
        let hi = if case == TimeCase::Walls { 2.3 } else { 2.1 };
        time_ok &= (ou - 3.0).abs() <= 0.1 && (1.9..=hi).contains(&opl);
        if case == TimeCase::Periodic {
            op_level = opl;
        }
    }
    let pass = (os - 2.0).abs() <= 0.1 && (oj - 2.0).abs() <= 0.1 && time_ok;
    let line = format!(
        "taylor-green: error={:.4e} order={:.3} order_time_p={:.3} goal=2 {}",
        rows.last().unwrap().error,
        os,
        op_level,
        if pass { "pass" } else { "fail" }
    );
    (line, pass)
}

/// `fluid-solver validate diffusion`: implicit diffusion (Crank-Nicolson per substep) against
/// the explicit scheme.
///
/// Order: the implicit velocity in time on 32 x 32 against 640-step runs of the same scheme,
/// in the three [`TimeCase`] layouts (periodic and free-slip: 2 +- 0.1; walls in x, where the
/// explicit convection's third-order error still dominates at 10-80 steps: [1.9, 2.8]).
/// Speed against error: Taylor-Green on 128 x 128 to t = 2, each scheme at its own dt rule
/// (CFL 0.9; the explicit one also under its viscous limit), error against the exact vortex.
/// Pass: the orders; at both viscosities an error within 10 % of the explicit one's; and
/// where the viscous limit cuts the explicit step to a third of the implicit one or less
/// (nu = 0.05), the implicit run faster per unit of simulated time. Where it binds less
/// (nu = 0.01: 1.4 times as many steps) the implicit step's extra cost (three Helmholtz
/// solves) is not repaid, and the line says so.
pub fn validate_diffusion(print: &mut dyn FnMut(String)) -> (String, bool) {
    let mut ok = true;
    let mut order_periodic = 0.0;
    for case in [TimeCase::Periodic, TimeCase::FreeSlip, TimeCase::Walls] {
        let rows = time_series_with(
            case,
            Diffusion::Implicit,
            32,
            0.05,
            1.0,
            &[10, 20, 40, 80],
            640,
        );
        print(format!(
            "# implicit, time, {case:?}: 32x32x1, nu = 0.05, t = 1, errors against 640-step runs"
        ));
        for r in &rows {
            print(format!(
                "grid=32x32x1 steps={} error_u={:.4e} error_p_level={:.4e} wall_s={:.3}",
                r.steps, r.error_u, r.error_p_level, r.seconds
            ));
        }
        let [ou, _, opl] = time_orders(&rows);
        print(format!(
            "diffusion-time-{case:?}: order_u={ou:.3} order_p_level={opl:.3} goal=2"
        ));
        let (lo, hi) = if case == TimeCase::Walls {
            (1.9, 2.8)
        } else {
            (1.9, 2.1)
        };
        ok &= (lo..=hi).contains(&ou) && (1.9..=2.2).contains(&opl);
        if case == TimeCase::Periodic {
            order_periodic = ou;
        }
    }
    print("# speed against error: taylor-green 128x128x1 to t = 2, cfl = 0.9, error against the exact vortex".into());
    let mut worst_ratio = 0.0f64;
    let mut speedup = f64::INFINITY;
    for nu in [0.01, 0.05] {
        let mut out = Vec::new();
        for diffusion in [Diffusion::Explicit, Diffusion::Implicit] {
            let mut f = taylor_green_section(128, nu, 1.0, 0);
            f.time.dt = None;
            f.time.diffusion = diffusion;
            let mut s = solver_from_section(&f, 1).expect("setup");
            let t0 = Instant::now();
            let mut steps = 0u64;
            let dt_first = s.stable_dt().0;
            while s.time() < 2.0 - 1e-12 {
                let (dt, _) = s.stable_dt();
                let left = 2.0 - s.time();
                let dt = if left < 1.5 * dt { left } else { dt };
                s.step_dt(dt, &mut NoForcing)
                    .expect("validation case must not fail");
                steps += 1;
            }
            let wall = t0.elapsed().as_secs_f64();
            let err = taylor_green_error(&s, nu);
            print(format!(
                "nu={nu} diffusion={diffusion:?} steps={steps} first_dt={dt_first:.4e} error={err:.4e} wall_s={wall:.3} wall_per_unit_time_s={:.3}",
                wall / s.time()
            ));
            out.push((steps, err, wall));
        }
        let (se, ee, we) = out[0];
        let (si, ei, wi) = out[1];
        let cost = (wi / si as f64) / (we / se as f64);
        print(format!(
            "nu={nu}: steps explicit / implicit = {:.2}, speed-up per unit time = {:.2}, implicit step cost / explicit = {cost:.2} (the break-even step ratio), error implicit / explicit = {:.4}",
            se as f64 / si as f64,
            we / wi,
            ei / ee
        ));
        worst_ratio = worst_ratio.max(ei / ee);
        // Judged where the viscous limit cuts the explicit step well below the CFL one.
        if se as f64 >= 3.0 * si as f64 {
            speedup = speedup.min(we / wi);
        }
    }
    let pass = ok && worst_ratio <= 1.1 && speedup > 1.0;
    let line = format!(
        "diffusion: order={order_periodic:.3} goal=2 error_ratio={worst_ratio:.4} goal<=1.1 speedup={speedup:.2} goal>1 {}",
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

/// The boundary layout of a temporal-order series (see [`time_series`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TimeCase {
    /// The Taylor-Green vortex on a periodic box.
    Periodic,
    /// The Taylor-Green vortex between free-slip planes at x = 0 and x = 2 pi (an exact
    /// solution there: u = 0 and dv/dx = 0 on the planes), periodic in y.
    FreeSlip,
    /// No-slip walls at x = 0 and x = 2 pi, periodic in y, from the smooth decaying field of
    /// stream function (1 - cos x)^2 sin y (both components and du/dx vanish on the walls, so
    /// there is no impulsive start), p = 0, projected. Not an exact solution: the reference
    /// is a fine-dt run on the same grid.
    Walls,
}

/// A solver for one [`TimeCase`] on `n x n x 1` cells with a fixed `dt`.
pub fn time_case_solver(case: TimeCase, n: usize, nu: f64, dt: f64) -> Solver {
    time_case_solver_with(case, n, nu, dt, Diffusion::Explicit)
}

/// [`time_case_solver`] with the viscous term advanced by `diffusion`.
pub fn time_case_solver_with(
    case: TimeCase,
    n: usize,
    nu: f64,
    dt: f64,
    diffusion: Diffusion,
) -> Solver {
    let mut sec = taylor_green_section(n, nu, dt, 1);
    sec.time.diffusion = diffusion;
    match case {
        TimeCase::Periodic => {}
        TimeCase::FreeSlip => {
            sec.bc.x_lo = FaceBc::FreeSlip;
            sec.bc.x_hi = FaceBc::FreeSlip;
        }
        TimeCase::Walls => {
            let wall = FaceBc::Wall { velocity: [0.0; 3] };
            sec.bc.x_lo = wall;
            sec.bc.x_hi = wall;
            sec.init = InitSpec::Rest;
        }
    }
    let mut s = solver_from_section(&sec, 1).expect("setup");
    if case == TimeCase::Walls {
        let g = s.grid().clone();
        let mut vel = s.velocity().clone();
        for (c, f) in vel.0.iter_mut().enumerate().take(2) {
            for j in 0..g.n[1] as isize {
                for i in -1..g.n[0] as isize {
                    let x = g.position(f.loc, i, j, 0);
                    let (cx, sx) = (x[0].cos(), x[0].sin());
                    *f.at_mut(&g, i, j, 0) = if c == 0 {
                        (1.0 - cx) * (1.0 - cx) * x[1].cos()
                    } else {
                        -2.0 * (1.0 - cx) * sx * x[1].sin()
                    };
                }
            }
        }
        let p = s.pressure().clone();
        s.set_state(vel, p);
        s.project();
    }
    s
}

/// One row of a temporal series: steps, velocity error, pressure error (max norms against
/// the reference run, the pressure with its mean removed), wall seconds.
#[derive(Debug, Clone)]
pub struct TimeRow {
    /// Steps to `t_end`.
    pub steps: u64,
    /// max |u - u_ref| over both in-plane components.
    pub error_u: f64,
    /// max |(p - mean p) - (p_ref - mean p_ref)| over the cells, p_ref at `t_end`.
    pub error_p: f64,
    /// The same with p_ref at `t_end - dt / 6`, the time level of the scheme's pressure (see
    /// [`validate_taylor_green`]): a reference run of `ref_steps` steps of
    /// `dt_ref = (t_end - dt / 6) / (ref_steps - 1 / 6)`, whose own pressure is at
    /// `t_end - dt / 6` exactly.
    pub error_p_level: f64,
    /// Wall seconds.
    pub seconds: f64,
}

/// Temporal errors of `case` on one grid against a `ref_steps` run to the same `t_end`.
pub fn time_series(
    case: TimeCase,
    n: usize,
    nu: f64,
    t_end: f64,
    steps: &[u64],
    ref_steps: u64,
) -> Vec<TimeRow> {
    time_series_with(case, Diffusion::Explicit, n, nu, t_end, steps, ref_steps)
}

/// [`time_series`] with the viscous term advanced by `diffusion` (the reference too).
pub fn time_series_with(
    case: TimeCase,
    diffusion: Diffusion,
    n: usize,
    nu: f64,
    t_end: f64,
    steps: &[u64],
    ref_steps: u64,
) -> Vec<TimeRow> {
    let run_dt = |m: u64, dt: f64| {
        let mut s = time_case_solver_with(case, n, nu, dt, diffusion);
        run_steps(&mut s, m);
        s
    };
    let run = |m: u64| run_dt(m, t_end / m as f64);
    let interior_p = |s: &Solver| {
        let g = s.grid();
        let mut v = Vec::with_capacity(g.n[0] * g.n[1]);
        for j in 0..g.n[1] as isize {
            for i in 0..g.n[0] as isize {
                v.push(s.pressure().at(g, i, j, 0));
            }
        }
        let mean = v.iter().sum::<f64>() / v.len() as f64;
        v.iter_mut().for_each(|x| *x -= mean);
        v
    };
    let reference = run(ref_steps);
    let pref = interior_p(&reference);
    steps
        .iter()
        .map(|&m| {
            let t0 = Instant::now();
            let s = run(m);
            let eu = in_plane_difference(&s, &reference);
            let ep = interior_p(&s)
                .iter()
                .zip(&pref)
                .fold(0.0f64, |e, (a, b)| e.max((a - b).abs()));
            let dt = t_end / m as f64;
            let level = run_dt(
                ref_steps,
                (t_end - dt / 6.0) / (ref_steps as f64 - 1.0 / 6.0),
            );
            let epl = interior_p(&s)
                .iter()
                .zip(&interior_p(&level))
                .fold(0.0f64, |e, (a, b)| e.max((a - b).abs()));
            TimeRow {
                steps: m,
                error_u: eu,
                error_p: ep,
                error_p_level: epl,
                seconds: t0.elapsed().as_secs_f64(),
            }
        })
        .collect()
}
