//! `launcher validate NAME`: coupled cases with known answers, each run through the launcher and
//! two processes (docs/ibm.md, "What the solid receives").
//!
//! - `load-transfer`: a peridynamic sphere (D = 1, Δs = Δf) held fixed in uniform flow, Re 20
//!   and 100, D/dx 8 / 12 / 16, in the sphere-drag base domain (10 x 5 x 5 D, 3 D from the
//!   inflow, free-slip sides). The total force the solid receives (sum of F_h dV, by the
//!   `[fluid.ibm] load` rule) against the fluid's forcing integral on the same markers (goal:
//!   within 3 % at D/dx 16; the default forcing rule returns that integral, so this line checks
//!   that it crosses the two processes whole), and against the reference Cd (goal 4 %) once
//!   corrected for the domain with the factors that `fluid-solver validate sphere-drag`
//!   measured at D/dx 16; the forcing drag's corrected Cd and its error are printed beside it.
//!
//! - `settling`: a free PD sphere settling under gravity (see [`settling`]).
//! - `cantilever`: a PD fibre clamped on the floor in a slow steady flow (see [`cantilever`]).
//!
//! Environment of `load-transfer`: `LOAD_TRANSFER_RE` (default `20,100`), `LOAD_TRANSFER_RES` (default `8,12,16`),
//! `LOAD_TRANSFER_T` (simulated time in D/U, default 15), `LOAD_TRANSFER_LOAD` (`forcing`, the
//! default, or `probes`). The last line reads `load-transfer: error=<e> goal=0.03 pass|fail`.

use coupler_proto::reference::{
    aitken, band_error, clift_grace_weber, di_felice_wall_factor, schiller_naumann, sphere_cd_band,
    terminal_velocity,
};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Cd(domain -> infinity) / Cd(base domain) at D/dx 16, from the domain study of
/// `fluid-solver validate sphere-drag` (docs/ibm.md).
fn domain_factor(re: f64) -> f64 {
    match re as i64 {
        20 => 0.9326,
        50 => 0.9449,
        100 => 0.9498,
        _ => 1.0,
    }
}

/// The fixed dt of a validation run: CFL 0.4 at the largest velocity `u_max`, and 0.9 of the
/// RK3 viscous limit 1.65 dx^2 Re / 12.
fn fixed_dt(dx: f64, u_max: f64, re: f64) -> f64 {
    (0.4 * dx / u_max).min(0.9 * 1.65 * dx * dx * re / 12.0)
}

fn list<T: std::str::FromStr + Clone>(name: &str, default: &[T]) -> Result<Vec<T>, String> {
    match std::env::var(name) {
        Ok(v) => v
            .split(',')
            .map(|x| {
                x.trim()
                    .parse()
                    .map_err(|_| format!("{name}: cannot read {x:?} as a number"))
            })
            .collect(),
        Err(_) => Ok(default.to_vec()),
    }
}

/// The case text of one load-transfer run.
fn case_text(re: f64, res: usize, t_end: f64, load: &str) -> (String, u64) {
    let dx = 1.0 / res as f64;
    let (nl, nw) = (10 * res, 5 * res);
    // CFL 0.4 at U = 1 (the flow past the sphere stays below 1.3 U).
    let dt = fixed_dt(dx, 1.0, re);
    let steps = (t_end / dt).ceil() as u64;
    let centre = [3.0, 2.5, 2.5];
    let origin = centre.map(|c| c - 0.5 * dx);
    let text = format!(
        r#"version = 1
description = "load-transfer: PD sphere held fixed in uniform flow, Re {re}, D/dx {res}"

[fluid]
re = {re}
threads = 0

[fluid.grid]
n = [{nl}, {nw}, {nw}]
l = [10.0, 5.0, 5.0]

[fluid.bc]
x_lo = {{ type = "inflow", velocity = [1.0, 0.0, 0.0] }}
x_hi = {{ type = "outflow" }}
y_lo = {{ type = "free-slip" }}
y_hi = {{ type = "free-slip" }}
z_lo = {{ type = "free-slip" }}
z_hi = {{ type = "free-slip" }}

[fluid.time]
dt = {dt:e}

[fluid.init]
type = "uniform"
velocity = [1.0, 0.0, 0.0]

[fluid.ibm]
load = "{load}"

[solid]
spacing = {dx:e}
origin = [{o0:e}, {o1:e}, {o2:e}]
threads = 0

[[solid.geometry]]
kind = "sphere"
centre = [{c0}, {c1}, {c2}]
radius = 0.5

[solid.material]
model = "pmb"
E = 1000.0
nu = 0.25
rho = 1000.0
s0 = 1.0
fracture = false

[solid.interface]
fluid_spacing = {dx:e}

[coupling]
solid_program = "solid-solver"
fixed_steps = {steps}
fracture_from = {steps}
startup_deadline_s = 600
step_deadline_s = 600

[run]
steps = {steps}
output_every = 0
log_every = {steps}
"#,
        o0 = origin[0],
        o1 = origin[1],
        o2 = origin[2],
        c0 = centre[0],
        c1 = centre[1],
        c2 = centre[2],
    );
    (text, steps)
}

/// The named columns of every row of a CSV file with a header line, as numbers.
fn csv_columns(path: &Path, names: &[&str]) -> Result<Vec<Vec<f64>>, String> {
    let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
    let head: Vec<&str> = text.lines().next().unwrap_or("").split(',').collect();
    let cols = names
        .iter()
        .map(|name| {
            head.iter()
                .position(|h| h == name)
                .ok_or_else(|| format!("{}: no column {name}", path.display()))
        })
        .collect::<Result<Vec<usize>, String>>()?;
    text.lines()
        .skip(1)
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            cols.iter()
                .map(|&i| {
                    f.get(i)
                        .and_then(|x| x.parse::<f64>().ok())
                        .ok_or_else(|| format!("{}: unreadable row {l:?}", path.display()))
                })
                .collect()
        })
        .collect()
}

/// The last row's (load_x, forcing_x) of a run's `coupling-steps.csv`.
fn last_loads(out: &Path) -> Result<(f64, f64), String> {
    let path = out.join("coupling-steps.csv");
    let rows = csv_columns(&path, &["load_x", "forcing_x"])?;
    let last = rows
        .last()
        .ok_or_else(|| format!("{}: empty", path.display()))?;
    Ok((last[0], last[1]))
}

/// Writes `text` as the case of folder `dir`, checks it and runs it through the launcher (its
/// earlier output replaced); returns the output folder and the wall time in seconds.
fn run_case(dir: &Path, text: &str) -> Result<(PathBuf, f64), String> {
    std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    std::fs::write(dir.join("case.toml"), text).map_err(|e| format!("{}: {e}", dir.display()))?;
    let checked = crate::check::check(dir)?;
    let out_dir = checked.case_dir.join(&checked.case.run.output_dir);
    let t0 = Instant::now();
    let opts = crate::drive::StartOptions {
        replace: true,
        ..Default::default()
    };
    crate::drive::start(checked, opts).map_err(|e| e.message)?;
    Ok((out_dir, t0.elapsed().as_secs_f64()))
}

/// Runs the named validation with its output under `out`; returns whether it passed.
pub fn validate(name: &str, out: &Path) -> Result<bool, String> {
    match name {
        "load-transfer" => load_transfer(out),
        "settling" => settling(out),
        "cantilever" => cantilever(out),
        other => Err(format!(
            "unknown validation {other:?}: expected load-transfer, settling or cantilever"
        )),
    }
}

fn load_transfer(out: &Path) -> Result<bool, String> {
    let res_list: Vec<usize> = list("LOAD_TRANSFER_RES", &[8, 12, 16])?;
    let re_list: Vec<f64> = list("LOAD_TRANSFER_RE", &[20.0, 100.0])?;
    let t_end = list("LOAD_TRANSFER_T", &[15.0])?[0];
    let load = std::env::var("LOAD_TRANSFER_LOAD").unwrap_or_else(|_| "forcing".into());
    if load != "forcing" && load != "probes" {
        return Err(format!(
            "LOAD_TRANSFER_LOAD: {load:?} is not a load rule: expected forcing or probes"
        ));
    }
    let judged = *res_list.iter().max().ok_or("LOAD_TRANSFER_RES is empty")?;
    let q = 0.5 * std::f64::consts::PI / 4.0;
    println!(
        "load-transfer: PD sphere (D = 1, Δs = Δf) held fixed in uniform flow, base domain \
         10 x 5 x 5 D, t = {t_end} D/U, load rule {load}; judged at D/dx {judged}"
    );
    println!(
        "| Re | D/dx | cells | steps | wall s | Cd received | Cd forcing | received / forcing | \
         reference | Cd received corrected (error) | Cd forcing corrected (error) |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|---|");
    let (mut worst_ratio, mut worst_cd) = (0.0f64, 0.0f64);
    for &re in &re_list {
        for &res in &res_list {
            let (text, steps) = case_text(re, res, t_end, &load);
            let (out_dir, wall) = run_case(&out.join(format!("re{re}_d{res}")), &text)?;
            let (load, forcing) = last_loads(&out_dir)?;
            let (cd_l, cd_f) = (load / q, forcing / q);
            let ratio = load / forcing;
            let (corr_l, corr_f) = (cd_l * domain_factor(re), cd_f * domain_factor(re));
            let band = sphere_cd_band(re);
            let (err, err_f) = (band_error(corr_l, band), band_error(corr_f, band));
            let cells = 10 * 25 * res * res * res;
            println!(
                "| {re} | {res} | {cells} | {steps} | {wall:.1} | {cd_l:.4} | {cd_f:.4} | \
                 {ratio:.4} | {}-{} | {corr_l:.4} ({err:.4}) | {corr_f:.4} ({err_f:.4}) |",
                band.0, band.1
            );
            if res == judged {
                worst_ratio = worst_ratio.max((ratio - 1.0).abs());
                worst_cd = worst_cd.max(err);
            }
        }
    }
    let pass_cd = worst_cd <= 0.04;
    let pass = worst_ratio <= 0.03;
    println!(
        "load-transfer-cd: error={worst_cd:.4} goal=0.04 {}",
        if pass_cd { "pass" } else { "fail" }
    );
    println!(
        "load-transfer: error={worst_ratio:.4} goal=0.03 {}",
        if pass { "pass" } else { "fail" }
    );
    Ok(pass && pass_cd)
}

/// The settling sphere: rho_s / rho_f, nu, g (chosen so that the terminal Reynolds number in
/// unbounded fluid is about 20 with U about 1), the box height, the start height of the centre.
const SETTLING_RHO: f64 = 8.0;
const SETTLING_NU: f64 = 0.05;
const SETTLING_G: f64 = 0.28;
const SETTLING_HEIGHT: f64 = 18.0;
/// The box's width in D: 12, where Di Felice's factor and the measured width dependence agree
/// (in the 8 D box the factor over-corrects by about 5 %, docs/ibm.md).
const SETTLING_WIDTH: f64 = 12.0;
const SETTLING_START: f64 = 16.5;
/// `[solid.damping] pair` of the settling sphere (environment `SETTLING_PAIR`): without it the
/// run blows up at D/dx 12 (docs/ibm.md).
const SETTLING_PAIR: f64 = 3.0;
/// The solid's CFL number: only the sphere's slow motion matters, and 0.3 is well inside the PD
/// bound (about 0.8 on this lattice).
const SETTLING_CFL: f64 = 0.3;

/// The case text of one settling run: a PD sphere (D = 1, Δs = Δf) at rest in a closed box
/// `width` x `width` x 18 D of fluid at rest, gravity -g e_z, free from step 0.
/// How the settling case advances its fluid: the viscous term (`explicit` or `implicit`) and
/// the CFL number at 1.3 U (U about 1) of its fixed dt.
#[derive(Debug, Clone, Copy)]
struct SettlingFluid {
    implicit: bool,
    cfl: f64,
}

fn settling_case(
    res: usize,
    width: f64,
    t_end: f64,
    load: &str,
    pair: f64,
    fluid: SettlingFluid,
) -> (String, u64) {
    let dx = 1.0 / res as f64;
    let nw = (width * res as f64).round() as usize;
    let nh = (SETTLING_HEIGHT * res as f64).round() as usize;
    // CFL `fluid.cfl` at 1.3 U; explicit diffusion also under its viscous limit.
    let conv = fluid.cfl * dx / 1.3;
    let dt = if fluid.implicit {
        conv
    } else {
        conv.min(fixed_dt(dx, 1.3, 1.0 / SETTLING_NU))
    };
    let steps = (t_end / dt).ceil() as u64;
    let centre = [0.5 * width, 0.5 * width, SETTLING_START];
    let origin = centre.map(|c| c - 0.5 * dx);
    let text = format!(
        r#"version = 1
description = "settling: a PD sphere rho_s / rho_f = {rho} settling from rest in a closed box, D/dx {res}"

[fluid]
re = {re}
threads = 0

[fluid.grid]
n = [{nw}, {nw}, {nh}]
l = [{width}, {width}, {h}]

[fluid.bc]
x_lo = {{ type = "wall" }}
x_hi = {{ type = "wall" }}
y_lo = {{ type = "wall" }}
y_hi = {{ type = "wall" }}
z_lo = {{ type = "wall" }}
z_hi = {{ type = "wall" }}

[fluid.time]
dt = {dt:e}
diffusion = "{diffusion}"

[fluid.ibm]
load = "{load}"

[solid]
spacing = {dx:e}
origin = [{o0:e}, {o1:e}, {o2:e}]
threads = 0

[[solid.geometry]]
kind = "sphere"
centre = [{c0}, {c1}, {c2}]
radius = 0.5

# Stiff (E = 2e5), and pair damping: the forcing rule answers the markers one step late, which
# feeds the deformation modes of omega dt about 2-4.5 of a light free body (docs/ibm.md, "Which
# mode grows, and why"); pair damping, which leaves the rigid motion alone, holds them.
[solid.material]
model = "pmb"
E = 200000.0
nu = 0.25
rho = {rho}
s0 = 1.0
fracture = false

[solid.damping]
pair = {pair}

[solid.time]
cfl = {cfl}

[solid.interface]
fluid_spacing = {dx:e}

[coupling]
solid_program = "solid-solver"
fixed_steps = 0
fracture_from = {steps}
gravity = [0.0, 0.0, {mg}]
startup_deadline_s = 600
step_deadline_s = 600

[run]
steps = {steps}
output_every = 0
log_every = {log}
"#,
        rho = SETTLING_RHO,
        cfl = SETTLING_CFL,
        re = 1.0 / SETTLING_NU,
        h = SETTLING_HEIGHT,
        mg = -SETTLING_G,
        o0 = origin[0],
        o1 = origin[1],
        o2 = origin[2],
        c0 = centre[0],
        c1 = centre[1],
        c2 = centre[2],
        log = (steps / 10).max(1),
        diffusion = if fluid.implicit {
            "implicit"
        } else {
            "explicit"
        },
    );
    (text, steps)
}

/// The solid's particle count, from the first line of its coupled log.
fn particles_of(out: &Path) -> Result<usize, String> {
    let path = out.join("solid.log");
    let text = std::fs::read_to_string(&path).map_err(|e| format!("{}: {e}", path.display()))?;
    text.split_whitespace()
        .find_map(|w| w.strip_prefix("particles="))
        .and_then(|n| n.parse().ok())
        .ok_or_else(|| format!("{}: no particles=N", path.display()))
}

/// (time, u_z, z_c) of every row of the solid's `broken_bonds.csv`.
fn settling_history(out: &Path) -> Result<Vec<(f64, f64, f64)>, String> {
    let rows = csv_columns(&out.join("broken_bonds.csv"), &["time", "u_z", "z_c"])?;
    Ok(rows.iter().map(|r| (r[0], r[1], r[2])).collect())
}

/// `settling`: a stiff free PD sphere (D = 1, rho_s / rho_f = 8) settling from rest under
/// gravity in a closed box 12 x 12 x 18 D (walls on every side), D/dx 8 and 16. The terminal
/// velocity (the mean velocity of the particles, extrapolated from t = T/2, 3T/4 and T with Aitken's
/// delta-squared, T = 16 D/U, the centre still 2 D or more above the floor) against the drag-law
/// prediction: the velocity at which (rho_s - rho_f) V_s g balances the drag of Schiller-Naumann
/// or of Clift, Grace & Weber for the sphere of the particles' volume, times Di Felice's (1996)
/// wall factor for a tube of the box's cross-section area. Goal: within 5 % of that band at
/// D/dx 16. The sphere has `[solid.damping] pair = 3`: without it the forcing rule feeds its
/// deformation modes of omega dt 2-4.5 and the run blows up at D/dx 12 (docs/ibm.md).
/// Environment: `SETTLING_RES` (default `8,16`: about 26 minutes on 2 cores), `SETTLING_WIDTH`
/// (box width in D, default 12), `SETTLING_T` (default 16), `SETTLING_LOAD` (`forcing`, the
/// default, or `probes`),
/// `SETTLING_PAIR` (default 3), `SETTLING_DIFFUSION` (`explicit`, the default, or `implicit`),
/// `SETTLING_FLUID_CFL` (the fixed dt's CFL number at 1.3 U, default 0.4; the explicit dt is
/// also held under its viscous limit). The last line reads `settling: error=<e> goal=0.05 pass|fail`;
/// a run that blows up stops the validation with the launcher's message.
fn settling(out: &Path) -> Result<bool, String> {
    let res_list: Vec<usize> = list("SETTLING_RES", &[8, 16])?;
    let width = list("SETTLING_WIDTH", &[SETTLING_WIDTH])?[0];
    let t_end = list("SETTLING_T", &[16.0])?[0];
    let pair = list("SETTLING_PAIR", &[SETTLING_PAIR])?[0];
    let load = std::env::var("SETTLING_LOAD").unwrap_or_else(|_| "forcing".into());
    if load != "forcing" && load != "probes" {
        return Err(format!(
            "SETTLING_LOAD: {load:?} is not a load rule: expected forcing or probes"
        ));
    }
    let diffusion = std::env::var("SETTLING_DIFFUSION").unwrap_or_else(|_| "explicit".into());
    let implicit = match diffusion.as_str() {
        "explicit" => false,
        "implicit" => true,
        other => {
            return Err(format!(
                "SETTLING_DIFFUSION: {other:?}: expected explicit or implicit"
            ));
        }
    };
    let cfl = list("SETTLING_FLUID_CFL", &[0.4])?[0];
    if !(cfl > 0.0 && cfl <= 1.0) {
        return Err(format!(
            "SETTLING_FLUID_CFL: {cfl}: expected a number in (0, 1]"
        ));
    }
    let fluid = SettlingFluid { implicit, cfl };
    let judged = *res_list.iter().max().ok_or("SETTLING_RES is empty")?;
    println!(
        "settling: PD sphere (D = 1, Δs = Δf, rho_s / rho_f = {SETTLING_RHO}), closed box \
         {width} x {width} x {SETTLING_HEIGHT} D, nu = {SETTLING_NU}, g = {SETTLING_G}, \
         t = {t_end}, load rule {load}, pair damping {pair}, solid CFL {SETTLING_CFL}, {diffusion} \
         diffusion at fluid CFL {cfl} (1.3 U); judged at D/dx {judged}"
    );
    println!(
        "| D/dx | cells | steps | wall s | U(T) | U terminal (extrapolated) | Re_t | D_v | \
         U_inf drag laws | wall factor | predicted | error | lowest centre |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|---|---|---|");
    let mut worst = 0.0f64;
    for &res in &res_list {
        let (text, steps) = settling_case(res, width, t_end, &load, pair, fluid);
        let (out_dir, wall) = run_case(&out.join(format!("d{res}")), &text)?;
        let hist = settling_history(&out_dir)?;
        let t_last = hist.last().ok_or("no steps")?.0;
        let at = |t: f64| {
            hist.iter()
                .min_by(|a, b| (a.0 - t).abs().total_cmp(&(b.0 - t).abs()))
                .map(|r| -r.1)
                .unwrap_or(f64::NAN)
        };
        let (u1, u2, u3) = (at(0.5 * t_last), at(0.75 * t_last), at(t_last));
        let u_t = aitken(u1, u2, u3);
        let lowest = hist.iter().map(|r| r.2).fold(f64::INFINITY, f64::min);
        let dx = 1.0 / res as f64;
        let v_s = particles_of(&out_dir)? as f64 * dx * dx * dx;
        let d_v = (6.0 * v_s / std::f64::consts::PI).cbrt();
        let w = (SETTLING_RHO - 1.0) * v_s * SETTLING_G;
        let u_sn = terminal_velocity(w, d_v, SETTLING_NU, schiller_naumann);
        let u_cgw = terminal_velocity(w, d_v, SETTLING_NU, clift_grace_weber);
        // The tube of the box's cross-section: D_t = width sqrt(4 / pi).
        let lambda = d_v / (width * (4.0 / std::f64::consts::PI).sqrt());
        let re_t = u_t * d_v / SETTLING_NU;
        let k = di_felice_wall_factor(lambda, re_t);
        let band = (k * u_sn.min(u_cgw), k * u_sn.max(u_cgw));
        let err = band_error(u_t, band);
        let cells = (width * res as f64).powi(2) * SETTLING_HEIGHT * res as f64;
        println!(
            "| {res} | {cells:.0} | {steps} | {wall:.1} | {u3:.4} | {u_t:.4} | {re_t:.1} | \
             {d_v:.4} | {:.4}-{:.4} | {k:.4} | {:.4}-{:.4} | {err:.4} | {lowest:.2} |",
            u_sn.min(u_cgw),
            u_sn.max(u_cgw),
            band.0,
            band.1
        );
        if res == judged {
            worst = worst.max(err);
        }
    }
    let pass = worst <= 0.05;
    println!(
        "settling: error={worst:.4} goal=0.05 {}",
        if pass { "pass" } else { "fail" }
    );
    Ok(pass)
}

/// The cantilever: a square PD fibre of side D = 1 standing on the floor, its first three
/// particle layers clamped, free length 10 D above them; Re_D 20 (nu = 0.05), inflow U = 1.
const CANTILEVER_RE: f64 = 20.0;
const CANTILEVER_LENGTH: f64 = 10.0;
/// E and rho_s: the tip moves about 1.2 % of L under this flow's load; rho_s / rho_f is the
/// thesis's 800. At rho_s / rho_f = 50 the fibre's cross-section modes (omega dt about 3.8 at
/// D/dx 10) grew under the forcing rule despite the damping (docs/ibm.md, "Which mode grows").
const CANTILEVER_E: f64 = 240000.0;
/// The global damping rate over omega_1: a little under critical for beam theory's omega_1, so
/// about critical for the softer PD fibre at the coarsest resolution.
const CANTILEVER_DAMPING: f64 = 1.6;
const CANTILEVER_RHO: f64 = 800.0;
/// The clamped layers at the fibre's foot (at least the horizon, m = 3, deep).
const CANTILEVER_CLAMP_LAYERS: f64 = 3.0;
/// Simulated time with the fibre held rigid (the flow settles), then free (the fibre settles).
const CANTILEVER_T_FIXED: f64 = 15.0;
const CANTILEVER_T_FREE: f64 = 60.0;

/// The steps of a cantilever run at `res`: (dt, output interval, fixed steps, total steps),
/// with outputs at the end of the fixed phase and at every fifth of the free phase.
fn cantilever_steps(res: usize) -> (f64, u64, u64, u64) {
    let dx = 1.0 / res as f64;
    let dt = fixed_dt(dx, 1.3, CANTILEVER_RE);
    let every = (CANTILEVER_T_FIXED / dt / 6.0).ceil() as u64;
    let free = ((CANTILEVER_T_FREE / dt / every as f64).ceil() as u64).div_ceil(5) * 5;
    (dt, every, 6 * every, 6 * every + free * every)
}

/// omega_1 = 3.516 sqrt(E I / (rho A L^4)) of the clamped fibre (I = D^4 / 12, A = D^2).
fn cantilever_omega1() -> f64 {
    3.516 * (CANTILEVER_E / 12.0 / (CANTILEVER_RHO * CANTILEVER_LENGTH.powi(4))).sqrt()
}

/// The case text of one cantilever run: the fibre (D/dx = `res`, Δs = Δf) on the floor of a
/// 8 x 5 x 13 D box, 2 D from the inflow, free-slip sides and top; held rigid for
/// `CANTILEVER_T_FIXED`, then free under global damping (it settles to the static
/// deflection, which the damping does not change).
fn cantilever_case(res: usize) -> (String, u64, u64) {
    let dx = 1.0 / res as f64;
    let (dt, every, fixed, steps) = cantilever_steps(res);
    let top = CANTILEVER_LENGTH + CANTILEVER_CLAMP_LAYERS * dx;
    let text = format!(
        r#"version = 1
description = "cantilever: a PD fibre clamped on the floor in a slow steady flow, D/dx {res}"

[fluid]
re = {re}
threads = 0

[fluid.grid]
n = [{nx}, {ny}, {nz}]
l = [8.0, 5.0, 13.0]

[fluid.bc]
x_lo = {{ type = "inflow", velocity = [1.0, 0.0, 0.0] }}
x_hi = {{ type = "outflow" }}
y_lo = {{ type = "free-slip" }}
y_hi = {{ type = "free-slip" }}
z_lo = {{ type = "wall" }}
z_hi = {{ type = "free-slip" }}

[fluid.time]
dt = {dt:e}

[fluid.init]
type = "uniform"
velocity = [1.0, 0.0, 0.0]

[solid]
spacing = {dx:e}
threads = 0

[[solid.geometry]]
kind = "box"
min = [2.0, 2.0, 0.0]
max = [3.0, 3.0, {top:e}]

[[solid.boundary]]
min = [1.5, 1.5, -1.0]
max = [3.5, 3.5, {clamp:e}]
displacement = [0.0, 0.0, 0.0]

[solid.material]
model = "pmb"
E = {e}
nu = 0.25
rho = {rho}
s0 = 1.0
fracture = false

[solid.damping]
global = {global:e}

[solid.interface]
fluid_spacing = {dx:e}

[coupling]
solid_program = "solid-solver"
fixed_steps = {fixed}
fracture_from = {steps}
startup_deadline_s = 600
step_deadline_s = 600

[run]
steps = {steps}
output_every = {every}
log_every = {every}
"#,
        re = CANTILEVER_RE,
        nx = 8 * res,
        ny = 5 * res,
        nz = 13 * res,
        clamp = CANTILEVER_CLAMP_LAYERS * dx,
        e = CANTILEVER_E,
        rho = CANTILEVER_RHO,
        global = CANTILEVER_DAMPING * cantilever_omega1(),
    );
    (text, fixed, steps)
}

/// The deflection at s of a cantilever clamped at s = 0 under a point force P at a: bending
/// (Euler-Bernoulli) and shear (Timoshenko, k G A), per unit P.
fn beam_influence(s: f64, a: f64, ei: f64, kga: f64) -> (f64, f64) {
    let bending = if s <= a {
        s * s * (3.0 * a - s) / (6.0 * ei)
    } else {
        a * a * (3.0 * s - a) / (6.0 * ei)
    };
    (bending, s.min(a) / kga)
}

/// Per-particle 3-vectors.
type Vectors = Vec<[f64; 3]>;

/// One solid output: reference positions and the named vector array.
fn solid_output(out: &Path, step: u64, array: &str) -> Result<(Vectors, Vectors), String> {
    let path = out.join(coupler_proto::files::step_file_name("solid", step, "vtp"));
    let [points, u, a]: [coupler_proto::files::VtkArray; 3] =
        coupler_proto::files::read_vtk_arrays(&path, &["Points", "displacement", array])?
            .try_into()
            .expect("three arrays asked, three read");
    let reference = (0..points.len())
        .map(|i| {
            let (x, d) = (points.get::<3>(i), u.get::<3>(i));
            std::array::from_fn(|k| x[k] - d[k])
        })
        .collect();
    Ok((reference, (0..a.len()).map(|i| a.get::<3>(i)).collect()))
}

/// `cantilever`: a slender PD fibre (square, side D = 1, free length L = 10 D above three
/// clamped layers) standing on the floor in a slow steady flow (Re_D 20, uniform inflow, the
/// floor's boundary layer growing from the inflow), D/dx 4 / 6 / 8 / 10 (Δs = Δf). Each run
/// holds the fibre rigid for 15 D/U (the flow settles; the solid's `load` output at the end of
/// that phase is the distribution on the rigid fibre), then frees it under global
/// damping for 60 D/U (it settles on its static deflection). The tip deflection (mean x
/// displacement of the top layer of particles, extrapolated from the outputs at 3/5, 4/5 and
/// the end of the free phase with Aitken's delta-squared) against the beam theory deflection at the same
/// height under the rigid fibre's load, particle by particle: Euler-Bernoulli bending, E I
/// with I = D^4 / 12 (the lattice's square section holds it exactly), plus Timoshenko's shear
/// term (k = 5/6, G = E / 2.5: about 1 % here). Goal: within 5 % at the finest resolution,
/// and the error falling with resolution. Environment: `CANTILEVER_RES` (default
/// `4,6,8,10`). The last line reads `cantilever: error=<e> goal=0.05 pass|fail`.
fn cantilever(out: &Path) -> Result<bool, String> {
    let res_list: Vec<usize> = list("CANTILEVER_RES", &[4, 6, 8, 10])?;
    if res_list.is_empty() {
        return Err("CANTILEVER_RES is empty".into());
    }
    let ei = CANTILEVER_E / 12.0;
    let kga = 5.0 / 6.0 * CANTILEVER_E / 2.5;
    println!(
        "cantilever: PD fibre D = 1, L = {CANTILEVER_LENGTH} D above {CANTILEVER_CLAMP_LAYERS} \
         clamped layers, E = {CANTILEVER_E}, rho_s / rho_f = {CANTILEVER_RHO}, Re_D \
         {CANTILEVER_RE}, box 8 x 5 x 13 D; rigid for {CANTILEVER_T_FIXED} D/U, then free for \
         {CANTILEVER_T_FREE} D/U (global damping {:.4}, omega_1 = {:.4})",
        CANTILEVER_DAMPING * cantilever_omega1(),
        cantilever_omega1()
    );
    println!(
        "| D/dx | cells | steps | wall s | drag on the free length | tip / L | beam: bending | \
         + shear | tip / beam | error | tip change over the last 1/5 of the free phase / tip |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|---|");
    let mut errors = Vec::new();
    for &res in &res_list {
        let dx = 1.0 / res as f64;
        let (text, fixed, steps) = cantilever_case(res);
        let (out_dir, wall) = run_case(&out.join(format!("d{res}")), &text)?;
        let clamp = CANTILEVER_CLAMP_LAYERS * dx;
        let (x_rigid, load) = solid_output(&out_dir, fixed, "load")?;
        let (x_end, u_end) = solid_output(&out_dir, steps, "displacement")?;
        let free_steps = steps - fixed;
        let (_, u_3) = solid_output(&out_dir, fixed + free_steps * 3 / 5, "displacement")?;
        let (_, u_4) = solid_output(&out_dir, fixed + free_steps * 4 / 5, "displacement")?;
        if x_rigid.len() != x_end.len() {
            return Err(format!(
                "d{res}: the solid outputs hold different particle counts"
            ));
        }
        let z_top = x_end.iter().map(|x| x[2]).fold(f64::NEG_INFINITY, f64::max);
        let top: Vec<usize> = (0..x_end.len())
            .filter(|&i| x_end[i][2] > z_top - 0.5 * dx)
            .collect();
        let mean_x = |u: &[[f64; 3]]| top.iter().map(|&i| u[i][0]).sum::<f64>() / top.len() as f64;
        // The settled tip: Aitken's extrapolation of the last three outputs (their last value
        // where they do not approach geometrically).
        let (tip_4, tip_end) = (mean_x(&u_4), mean_x(&u_end));
        let tip = aitken(mean_x(&u_3), tip_4, tip_end);
        let s_top = z_top - clamp;
        let (mut bend, mut shear, mut drag) = (0.0, 0.0, 0.0);
        for (x, f) in x_rigid.iter().zip(&load) {
            if x[2] > clamp {
                let (b, s) = beam_influence(s_top, x[2] - clamp, ei, kga);
                bend += f[0] * b;
                shear += f[0] * s;
                drag += f[0];
            }
        }
        let beam = bend + shear;
        let err = (tip / beam - 1.0).abs();
        let cells = 8 * 5 * 13 * res * res * res;
        println!(
            "| {res} | {cells} | {steps} | {wall:.1} | {drag:.4} | {:.4} | {bend:.5} | \
             {beam:.5} | {:.4} | {err:.4} | {:.2e} |",
            tip / CANTILEVER_LENGTH,
            tip / beam,
            (tip_end - tip_4) / tip
        );
        errors.push(err);
    }
    let finest = *errors.last().expect("one resolution at least");
    let falling = errors.windows(2).all(|w| w[1] <= w[0]);
    let pass = finest <= 0.05 && falling;
    println!(
        "cantilever: error={finest:.4} goal=0.05 (error falling with resolution: {}) {}",
        if falling { "yes" } else { "no" },
        if pass { "pass" } else { "fail" }
    );
    Ok(pass)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_beam_influence_gives_the_textbook_tip_deflections() {
        // A tip load P at a = L: P L^3 / (3 E I); bending is symmetric (Maxwell-Betti).
        let (ei, kga, l) = (2.0, 5.0, 3.0);
        let (b, s) = beam_influence(l, l, ei, kga);
        assert!((b - l.powi(3) / (3.0 * ei)).abs() < 1e-12 && (s - l / kga).abs() < 1e-12);
        let (b1, _) = beam_influence(1.0, 2.5, ei, kga);
        let (b2, _) = beam_influence(2.5, 1.0, ei, kga);
        assert!((b1 - b2).abs() < 1e-12);
        // A uniform load q over [0, L], summed: q L^4 / (8 E I).
        let n = 20000;
        let tip: f64 = (0..n)
            .map(|i| beam_influence(l, (i as f64 + 0.5) * l / n as f64, ei, kga).0 * l / n as f64)
            .sum();
        assert!((tip / (l.powi(4) / (8.0 * ei)) - 1.0).abs() < 1e-6, "{tip}");
    }

    #[test]
    fn cantilever_runs_hold_the_fibre_then_free_it_with_outputs_where_they_are_read() {
        for res in [4, 6, 8, 10] {
            let (dt, every, fixed, steps) = cantilever_steps(res);
            assert_eq!(fixed % every, 0);
            assert_eq!((steps - fixed) % (5 * every), 0);
            assert!(fixed as f64 * dt >= CANTILEVER_T_FIXED);
            assert!((steps - fixed) as f64 * dt >= CANTILEVER_T_FREE);
        }
        // The free phase lasts long enough for the critically damped first mode to settle.
        assert!(cantilever_omega1() * CANTILEVER_T_FREE > 10.0);
    }
}
