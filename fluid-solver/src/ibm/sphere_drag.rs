//! `fluid-solver validate sphere-drag`: a fixed sphere in uniform inflow, drag coefficient from
//! the normal probes and from the forcing against the references of [`super::reference`], over
//! Re = 20, 50, 100 and D/dx = 8, 12, 16, with a domain-size (blockage) study.
//!
//! Set-up: D = 1, U = 1, inflow at x = 0, outflow at x = L_x, free-slip side faces, the sphere
//! `upstream` diameters from the inflow, retraction 0.3 dx, N_s = 2, probe length 2 dx; the flow
//! starts uniform and runs until Cd (forcing) changes by less than `tol` over one D/U, or to
//! `t_max`. Cd = F_x / (U^2/2 pi D^2/4).
//!
//! Domain size (blockage, and the inflow and outflow distances): at the resolution the goal is
//! judged at (D/dx 16, or `Options::blockage_res`) each
//! Re is also run in the domain scaled by 1.5 and 2 (side width, length and the sphere's distance
//! from the inflow together); Cd(s) = Cd_inf + c s^-p is fitted through the three and the factor
//! Cd_inf / Cd(1) is applied to every resolution (which are run in the base domain only).
//! Both the raw and the corrected values are printed; the error is that of the corrected
//! Cd (forcing).

use super::Ibm;
use super::body::{Motion, RigidBody, Shape};
use super::reference::{band_error, sphere_cd_band};
use crate::boundary::{Boundary, FaceBc};
use crate::field::{Field, Velocity};
use crate::grid::{Grid, Location};
use crate::probe::{self, ProbeRule, WallGradient, WallPressure};
use crate::rk3::{Drive, Params, Solver};
use coupler_proto::messages::Traction;
use std::time::Instant;

/// What to run.
#[derive(Debug, Clone)]
pub struct Options {
    /// Reynolds numbers.
    pub re: Vec<f64>,
    /// Resolutions D/dx (the first one also runs the blockage study).
    pub resolutions: Vec<usize>,
    /// Side width W of the main runs, in D.
    pub width: f64,
    /// Domain length, in D.
    pub length: f64,
    /// Sphere centre distance from the inflow, in D.
    pub upstream: f64,
    /// Run the blockage study.
    pub blockage: bool,
    /// The D/dx of the blockage study (None: the resolution the goal is judged at, 16). The
    /// factor drifts with D/dx (Re 50: 0.9430 at 8, 0.9445 at 12, 0.9449 at 16), so a study at
    /// 8 is quicker but 0.2 % optimistic at 16.
    pub blockage_res: Option<usize>,
    /// Steady when Cd changes by less than this over one D/U.
    pub tol: f64,
    /// Longest run, in D/U.
    pub t_max: f64,
    /// CFL number.
    pub cfl: f64,
    /// Fluid threads (0: all cores).
    pub threads: usize,
    /// Marker retraction, in dx.
    pub retraction: f64,
    /// Forcing iterations N_s.
    pub iterations: usize,
}

impl Default for Options {
    fn default() -> Self {
        Options {
            re: vec![20.0, 50.0, 100.0],
            resolutions: vec![8, 12, 16],
            width: 5.0,
            length: 10.0,
            upstream: 3.0,
            blockage: true,
            blockage_res: None,
            tol: 1e-4,
            t_max: 30.0,
            cfl: 0.5,
            threads: 0,
            retraction: 0.3,
            iterations: 2,
        }
    }
}

/// The outcome of one run.
#[derive(Debug, Clone)]
pub struct Run {
    /// Reynolds number.
    pub re: f64,
    /// D/dx.
    pub res: usize,
    /// Side width, in D.
    pub width: f64,
    /// Sphere centre distance from the inflow, in D.
    pub upstream: f64,
    /// Cells.
    pub n: [usize; 3],
    /// Steps taken.
    pub steps: u64,
    /// Final time.
    pub time: f64,
    /// Cd from the probes (SPEC's tip gradient).
    pub cd_probe: f64,
    /// Cd from the probes with the default rule (quadratic wall gradient, viscous wall
    /// pressure gradient; docs/ibm.md).
    pub cd_probe_default: f64,
    /// Every probe rule: (rule, Cd, its pressure part, its viscous part).
    pub rules: Vec<(ProbeRule, f64, f64, f64)>,
    /// Cd from the forcing integral (+ inner momentum rate).
    pub cd_forcing: f64,
    /// Wall-clock seconds.
    pub wall: f64,
}

fn cd_of(force: f64) -> f64 {
    force / (0.5 * std::f64::consts::PI / 4.0)
}

/// The flow of a sphere-drag run before the sphere is put in: the base domain scaled by `scale`
/// at D/dx = `res` (D = 1), uniform inflow U = 1 at x_lo, outflow at x_hi, free-slip sides,
/// started from u = U e_x. Returns the solver and the sphere's centre (`upstream` from the
/// inflow, mid-width). The PD-sphere tests of the coupled loads build their flow here too.
pub fn uniform_flow(
    re: f64,
    res: usize,
    scale: f64,
    o: &Options,
) -> Result<(Solver, [f64; 3]), String> {
    let dx = 1.0 / res as f64;
    let width = o.width * scale;
    let nw = (width * res as f64).round() as usize;
    let nl = (o.length * scale * res as f64).round() as usize;
    let n = [nl, nw, nw];
    let l = [nl as f64 * dx, nw as f64 * dx, nw as f64 * dx];
    let grid = Grid::new(n, l, [false; 3]);
    let bc = Boundary::new([
        [
            FaceBc::Inflow {
                velocity: [1.0, 0.0, 0.0],
            },
            FaceBc::Outflow,
        ],
        [FaceBc::FreeSlip; 2],
        [FaceBc::FreeSlip; 2],
    ]);
    let params = Params {
        nu: 1.0 / re,
        drive: Drive::None,
        cfl: o.cfl,
        dt_fixed: None,
        dt_max: 1.0,
        dt_every: 1,
        dt_min: 1e-9,
        div_tol: 1e-8,
        u_ref: 1.0,
        check_every: 50,
        threads: o.threads,
        implicit: false,
    };
    let mut solver = Solver::new(grid.clone(), bc, params).map_err(|e| e.to_string())?;
    let mut vel = Velocity::zeros(&grid);
    vel.0[0].data.iter_mut().for_each(|u| *u = 1.0);
    solver.set_state(vel, Field::zeros(&grid, Location::Center));
    Ok((solver, [o.upstream * scale, 0.5 * l[1], 0.5 * l[2]]))
}

/// Steps until the forcing drag of body 0 changes by less than `tol` of itself over one D/U
/// (judged from t = 6 D/U on), or until t >= `t_max`. Returns the history (t, Cd forcing).
pub fn run_to_steady(
    solver: &mut Solver,
    ibm: &mut Ibm,
    tol: f64,
    t_max: f64,
) -> Result<Vec<(f64, f64)>, String> {
    let mut history: Vec<(f64, f64)> = Vec::with_capacity(100_000);
    loop {
        solver.step(ibm).map_err(|e| e.to_string())?;
        let t = solver.time();
        let cd = cd_of(ibm.loads[0].force_forcing[0]);
        history.push((t, cd));
        // Compare with the value one D/U earlier.
        let steady = t > 6.0 && {
            let back = history
                .iter()
                .rev()
                .find(|(tb, _)| t - tb >= 1.0)
                .map(|h| h.1);
            back.is_some_and(|b| ((cd - b) / cd).abs() < tol)
        };
        if steady || t >= t_max {
            return Ok(history);
        }
    }
}

/// One run of a fixed sphere in uniform inflow, in the base domain scaled by `scale`.
pub fn run_one(re: f64, res: usize, scale: f64, o: &Options) -> Result<Run, String> {
    let nu = 1.0 / re;
    let (mut solver, centre) = uniform_flow(re, res, scale, o)?;
    let grid = solver.grid().clone();
    let n = grid.n;
    let body = RigidBody::new(
        "sphere".into(),
        Shape::Sphere { diameter: 1.0 },
        centre,
        Motion::Fixed,
        [0.0; 3],
        &grid,
        o.retraction,
    );
    let mut ibm = Ibm::with_bodies(&grid, vec![body], o.iterations, o.retraction, 2.0, nu);
    let start = Instant::now();
    let history = run_to_steady(&mut solver, &mut ibm, o.tol, o.t_max)?;
    let wall = start.elapsed().as_secs_f64();
    // Probes on the final state, every rule: (rule, Cd, pressure part, viscous part).
    let mut tr = vec![Traction::default(); ibm.markers.len()];
    let mut rules = Vec::new();
    for pressure in [WallPressure::Spec, WallPressure::Viscous] {
        for gradient in [
            WallGradient::Tip,
            WallGradient::OneSided,
            WallGradient::Quadratic,
        ] {
            let rule = ProbeRule { gradient, pressure };
            let mut probe = ibm.probe();
            probe.rule = rule;
            probe::probe_tractions(
                &grid,
                solver.velocity(),
                solver.pressure(),
                &ibm.markers,
                &probe,
                true,
                &mut tr,
            );
            let (mut f, mut fp) = (0.0, 0.0);
            for (m, t) in ibm.markers.iter().zip(&tr) {
                f += t.traction[0] * m.area;
                fp += t.pressure * m.normal[0] * m.area;
            }
            rules.push((rule, cd_of(f), cd_of(fp), cd_of(f - fp)));
        }
    }
    let cd_rule = |g: WallGradient, p: WallPressure| {
        rules
            .iter()
            .find(|r| r.0.gradient == g && r.0.pressure == p)
            .map_or(f64::NAN, |r| r.1)
    };
    let cd_probe = [
        cd_rule(WallGradient::Tip, WallPressure::Spec),
        cd_rule(WallGradient::default(), WallPressure::default()),
    ];
    Ok(Run {
        re,
        res,
        width: o.width * scale,
        upstream: o.upstream * scale,
        n,
        steps: solver.steps(),
        time: solver.time(),
        cd_probe: cd_probe[0],
        cd_probe_default: cd_probe[1],
        rules,
        cd_forcing: history.last().map(|h| h.1).unwrap_or(f64::NAN),
        wall,
    })
}

/// Cd_inf from Cd at widths w, 1.5 w, 2 w assuming Cd(W) = Cd_inf + c W^-p (p fitted, kept
/// in [1, 4]; with non-monotone data the widest value is returned).
pub fn blockage_limit(w: [f64; 3], cd: [f64; 3]) -> (f64, f64) {
    let (d1, d2) = (cd[0] - cd[1], cd[1] - cd[2]);
    if d1 == 0.0 || d2 == 0.0 || d1.signum() != d2.signum() {
        return (cd[2], f64::NAN);
    }
    let target = d1 / d2;
    let f = |p: f64| (w[0].powf(-p) - w[1].powf(-p)) / (w[1].powf(-p) - w[2].powf(-p));
    let (mut lo, mut hi) = (1.0, 4.0);
    let p = if target <= f(lo) {
        lo
    } else if target >= f(hi) {
        hi
    } else {
        for _ in 0..60 {
            let mid = 0.5 * (lo + hi);
            if f(mid) < target {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        0.5 * (lo + hi)
    };
    let c = d2 / (w[1].powf(-p) - w[2].powf(-p));
    (cd[2] - c * w[2].powf(-p), p)
}

/// Order p of the convergence of three values at resolutions r0 < r1 < r2 (self-convergence,
/// C(r) = C_inf + c r^-p), by bisection on p in [0.2, 4]; NaN if not monotone.
pub fn convergence_order(r: [f64; 3], c: [f64; 3]) -> f64 {
    let (d1, d2) = (c[0] - c[1], c[1] - c[2]);
    if d1 == 0.0 || d2 == 0.0 || d1.signum() != d2.signum() {
        return f64::NAN;
    }
    let target = d1 / d2;
    let f = |p: f64| (r[0].powf(-p) - r[1].powf(-p)) / (r[1].powf(-p) - r[2].powf(-p));
    let (mut lo, mut hi) = (0.2, 4.0);
    if target <= f(lo) || target >= f(hi) {
        return f64::NAN;
    }
    for _ in 0..60 {
        let mid = 0.5 * (lo + hi);
        if f(mid) < target {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi)
}

/// Prints one run; returns the errors of the corrected Cd (forcing) and Cd (probe, default).
fn print_run(print: &mut dyn FnMut(String), r: &Run, factor: f64) -> (f64, f64) {
    let band = sphere_cd_band(r.re);
    let cd = r.cd_forcing * factor;
    let err = band_error(cd, band);
    let err_probe = band_error(r.cd_probe_default * factor, band);
    print(format!(
        "Re={:<5} D/dx={:<3} domain={}x{}x{} D, sphere {} D from inflow ({}x{}x{} cells) steps={:<6} t={:<6.2} \
         Cd(probe)={:.4} Cd(probe,default)={:.4} Cd(forcing)={:.4} domain-corrected={:.4} \
         ref={} error={:.4} probe-default-error={:.4} wall={:.1}s",
        r.re,
        r.res,
        r.n[0] as f64 / r.res as f64,
        r.width,
        r.width,
        r.upstream,
        r.n[0],
        r.n[1],
        r.n[2],
        r.steps,
        r.time,
        r.cd_probe,
        r.cd_probe_default,
        r.cd_forcing,
        cd,
        if band.0 == band.1 {
            format!("{:.2}", band.0)
        } else {
            format!("{:.2}-{:.2}", band.0, band.1)
        },
        err,
        err_probe,
        r.wall
    ));
    for (rule, cd, cp, cv) in &r.rules {
        print(format!(
            "  probe rule gradient={:?} pressure={:?}: Cd={:.4} (pressure {:.4}, viscous {:.4}) probe/forcing={:.4}",
            rule.gradient,
            rule.pressure,
            cd,
            cp,
            cv,
            cd / r.cd_forcing
        ));
    }
    (err, err_probe)
}

impl Options {
    /// The defaults, changed by the environment: `SPHERE_DRAG_RE=20,50,100`,
    /// `SPHERE_DRAG_RES=8,12,16`, `SPHERE_DRAG_WIDTH=5`, `SPHERE_DRAG_BLOCKAGE=0`,
    /// `SPHERE_DRAG_BLOCKAGE_RES=8` (the D/dx of the domain study; default 16, the judged one),
    /// `SPHERE_DRAG_TMAX=30`, `SPHERE_DRAG_TOL=0.0001`, `SPHERE_DRAG_RETRACTION=0.3`, `SPHERE_DRAG_THREADS=0`.
    pub fn from_env() -> Result<Options, String> {
        fn list<T: std::str::FromStr>(name: &str) -> Result<Option<Vec<T>>, String> {
            match std::env::var(name) {
                Err(_) => Ok(None),
                Ok(v) => v
                    .split(',')
                    .map(|x| {
                        x.trim().parse().map_err(|_| {
                            format!("{name} = {v:?}: expected comma-separated numbers")
                        })
                    })
                    .collect::<Result<Vec<T>, String>>()
                    .map(Some),
            }
        }
        let mut o = Options::default();
        if let Some(v) = list("SPHERE_DRAG_RE")? {
            o.re = v;
        }
        if let Some(v) = list("SPHERE_DRAG_RES")? {
            o.resolutions = v;
        }
        if let Some(v) = list::<f64>("SPHERE_DRAG_WIDTH")? {
            o.width = v[0];
        }
        if let Some(v) = list::<f64>("SPHERE_DRAG_LENGTH")? {
            o.length = v[0];
        }
        if let Some(v) = list::<f64>("SPHERE_DRAG_UPSTREAM")? {
            o.upstream = v[0];
        }
        if let Some(v) = list::<f64>("SPHERE_DRAG_TMAX")? {
            o.t_max = v[0];
        }
        if let Some(v) = list::<f64>("SPHERE_DRAG_TOL")? {
            o.tol = v[0];
        }
        if let Some(v) = list::<f64>("SPHERE_DRAG_RETRACTION")? {
            o.retraction = v[0];
        }
        if let Some(v) = list::<usize>("SPHERE_DRAG_NS")? {
            o.iterations = v[0];
        }
        if let Some(v) = list::<usize>("SPHERE_DRAG_THREADS")? {
            o.threads = v[0];
        }
        if let Some(v) = list::<usize>("SPHERE_DRAG_BLOCKAGE_RES")? {
            o.blockage_res = Some(v[0]);
        }
        if let Some(v) = list::<u8>("SPHERE_DRAG_BLOCKAGE")? {
            o.blockage = v[0] != 0;
        }
        if o.re.is_empty() || o.resolutions.is_empty() {
            return Err("SPHERE_DRAG_RE and SPHERE_DRAG_RES need at least one value".into());
        }
        Ok(o)
    }
}

/// `fluid-solver validate sphere-drag`: [`validate`] with [`Options::from_env`]; returns the
/// last line and whether it passed.
pub fn validate_cli(print: &mut dyn FnMut(String)) -> (String, bool) {
    let o = match Options::from_env() {
        Ok(o) => o,
        Err(e) => return (format!("sphere-drag: {e}"), false),
    };
    match validate(&o, print) {
        Ok(r) => r,
        Err(e) => (format!("sphere-drag: {e}"), false),
    }
}

/// Runs the validation, prints one line per run through `print` and returns the summary line
/// `sphere-drag: error=<e> goal=0.03 pass|fail` and whether it passed.
pub fn validate(o: &Options, print: &mut dyn FnMut(String)) -> Result<(String, bool), String> {
    let goal = 0.03;
    // The goal is judged at D/dx = 16 (the issue's); without 16 in the list, at the finest.
    let finest = o
        .resolutions
        .iter()
        .copied()
        .max()
        .ok_or("no resolutions")?;
    let judged = if o.resolutions.contains(&16) {
        16
    } else {
        finest
    };
    let mut worst: f64 = 0.0;
    let mut worst_probe: f64 = 0.0;
    let mut have_judged = false;
    let study = o.blockage_res.unwrap_or(judged);
    for &re in &o.re {
        let mut factor = 1.0;
        let mut study_base = None;
        if o.blockage {
            let base = run_one(re, study, 1.0, o)?;
            let wide = run_one(re, study, 1.5, o)?;
            let wider = run_one(re, study, 2.0, o)?;
            let w = [1.0, 1.5, 2.0];
            let cds = [base.cd_forcing, wide.cd_forcing, wider.cd_forcing];
            let (inf, p) = blockage_limit(w, cds);
            factor = inf / base.cd_forcing;
            print(format!(
                "domain Re={re} D/dx={study}: Cd(scale 1)={:.4} Cd(scale 1.5)={:.4} Cd(scale 2)={:.4} \
                 -> Cd(scale inf)={inf:.4} (exponent {p:.2}), correction factor {factor:.4}",
                cds[0], cds[1], cds[2]
            ));
            for r in [&wide, &wider] {
                print_run(print, r, 1.0);
            }
            study_base = Some(base);
        }
        let mut cds = Vec::new();
        for &res in &o.resolutions {
            let r = match &study_base {
                Some(b) if b.res == res => b.clone(),
                _ => run_one(re, res, 1.0, o)?,
            };
            let (e, ep) = print_run(print, &r, factor);
            cds.push((res, r.cd_forcing * factor, r.cd_probe_default * factor));
            if res == judged {
                worst = worst.max(e);
                worst_probe = worst_probe.max(ep);
                have_judged = true;
            }
        }
        for w in cds.windows(3) {
            let rr = [w[0].0 as f64, w[1].0 as f64, w[2].0 as f64];
            let pf = convergence_order(rr, [w[0].1, w[1].1, w[2].1]);
            let pp = convergence_order(rr, [w[0].2, w[1].2, w[2].2]);
            // Richardson: C_inf = C2 - (C1 - C2) / ((r2 / r1)^p - 1).
            let extrap =
                |c1: f64, c2: f64, p: f64| c2 - (c1 - c2) / ((rr[2] / rr[1]).powf(p) - 1.0);
            print(format!(
                "order Re={re}: Cd(forcing) converges in D/dx at order {pf:.2} (extrapolated {:.4}), \
                 Cd(probe,default) at {pp:.2} (extrapolated {:.4}) (D/dx {}, {}, {})",
                extrap(w[1].1, w[2].1, pf),
                extrap(w[1].2, w[2].2, pp),
                rr[0],
                rr[1],
                rr[2]
            ));
        }
    }
    print(format!(
        "probe (default rule) at D/dx={judged}: max error {worst_probe:.4} (not part of the goal, docs/ibm.md)"
    ));
    let pass = have_judged && worst <= goal;
    let line = format!(
        "sphere-drag: error={worst:.4} goal={goal} {}",
        if pass { "pass" } else { "fail" }
    );
    Ok((line, pass))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fits_recover_their_model() {
        let cd = |w: f64| 1.1 + 0.7 * w.powf(-2.3);
        let (inf, p) = blockage_limit([4.0, 6.0, 8.0], [cd(4.0), cd(6.0), cd(8.0)]);
        assert!((inf - 1.1).abs() < 1e-9 && (p - 2.3).abs() < 1e-6);
        let c = |r: f64| 2.0 - 3.0 * r.powf(-1.4);
        let p = convergence_order([8.0, 12.0, 16.0], [c(8.0), c(12.0), c(16.0)]);
        assert!((p - 1.4).abs() < 1e-6);
    }
}
