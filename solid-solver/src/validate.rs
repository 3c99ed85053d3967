//! Validation problems with analytic answers (SPEC §5): the bar wave speed, uniaxial tension
//! of a block, and a clamped fibre's bending against beam theory. Used by `solid-solver validate NAME` (series over m and Δs) and by the tests
//! (one small resolution each).

use crate::bench;
use crate::schema::*;
use crate::solid::Solid;

/// A box [0, n Δs] with E = ρ = 1 and no fracture.
pub fn block_section(n: [usize; 3], m: f64, model: Model, nu: f64) -> SolidSection {
    let mut s = bench::section(1, m, 0);
    s.family = FamilyConvention::PartialVolume;
    s.geometry = vec![Shape::Box {
        min: [0.0; 3],
        max: n.map(|v| v as f64),
        op: ShapeOp::Add,
    }];
    s.material.model = model;
    s.material.nu = nu;
    s.material.fracture = false;
    s.material.s0 = Some(1.0);
    s.threads = 0;
    s
}

/// Bar wave: measured bar velocity over sqrt(E/ρ) for a free-free bar of `nx × w × w`
/// particles in its first longitudinal mode u_x = A cos(π x / L); the period T comes from two
/// zero crossings of the end-to-end displacement difference, c = 2L/T.
pub fn bar_wave(nx: usize, w: usize, m: f64, model: Model) -> f64 {
    let mut sec = block_section([nx, w, w], m, model, 0.25);
    // CFL 0.3 (the PD bound is near 0.8 here): Verlet's phase error (ω dt)²/24 stays ~1e-6.
    sec.time.cfl = 0.3;
    let mut s = Solid::new(&sec).expect("bar set-up");
    let l = nx as f64;
    let a = 1e-4;
    for c in 0..s.len() {
        let x = s.reference_position(c)[0];
        s.set_state(
            c,
            [a * (std::f64::consts::PI * x / l).cos(), 0.0, 0.0],
            [0.0; 3],
        );
    }
    let (left, right): (Vec<usize>, Vec<usize>) = {
        let l4: Vec<usize> = (0..s.len())
            .filter(|&c| s.reference_position(c)[0] < 0.25 * l)
            .collect();
        let r4: Vec<usize> = (0..s.len())
            .filter(|&c| s.reference_position(c)[0] > 0.75 * l)
            .collect();
        (l4, r4)
    };
    let diff = |s: &Solid| {
        let m = |v: &[usize]| v.iter().map(|&c| s.displacement(c)[0]).sum::<f64>() / v.len() as f64;
        m(&left) - m(&right)
    };
    let dt = s.stable_dt();
    let mut prev = diff(&s);
    let mut crossings = Vec::new();
    let max_steps = (4.0 * l / dt) as usize;
    for _ in 0..max_steps {
        let t0 = s.time();
        s.advance(dt).expect("bar step");
        let d = diff(&s);
        if prev > 0.0 && d <= 0.0 || prev < 0.0 && d >= 0.0 {
            crossings.push(t0 + dt * prev / (prev - d));
            if crossings.len() == 2 {
                break;
            }
        }
        prev = d;
    }
    assert_eq!(crossings.len(), 2, "bar wave: no full half period observed");
    let period = 2.0 * (crossings[1] - crossings[0]);
    2.0 * l / period
}

/// Result of [`block_tension`].
#[derive(Debug, Clone, Copy)]
pub struct Tension {
    /// Axial strain over σ/E.
    pub axial_ratio: f64,
    /// −ε_lateral / ε_axial (the measured Poisson ratio).
    pub poisson: f64,
}

/// Uniaxial tension σ = 1e-4 E of an `n` block by tractions on its two x-end layers, relaxed to
/// rest with critical global damping; strains are measured in the middle half.
pub fn block_tension(
    n: [usize; 3],
    m: f64,
    model: Model,
    nu: f64,
    surface_correction: bool,
) -> Tension {
    let mut sec = block_section(n, m, model, nu);
    sec.material.surface_correction = surface_correction;
    let l = n[0] as f64;
    let sigma = 1e-4;
    let big = 1e3;
    sec.loads.traction = vec![
        TractionLoad {
            min: [-1.0, -big, -big],
            max: [1.0, big, big],
            traction: [-sigma, 0.0, 0.0],
            ramp_time: 0.0,
        },
        TractionLoad {
            min: [l - 1.0, -big, -big],
            max: [l + 1.0, big, big],
            traction: [sigma, 0.0, 0.0],
            ramp_time: 0.0,
        },
    ];
    let omega1 = std::f64::consts::PI / l; // c = 1
    sec.damping.global = 2.0 * omega1;
    // Only the end state matters: CFL 0.5, within the PD bound (about 0.8 on this lattice).
    sec.time.cfl = 0.5;
    let mut s = Solid::new(&sec).expect("block set-up");
    let dt = s.stable_dt();
    let steps = (14.0 / omega1 / dt).ceil() as usize;
    for _ in 0..steps {
        s.advance(dt).expect("tension step");
    }
    let (ia, ib) = ((n[0] / 4) as i64, (3 * n[0] / 4) as i64);
    let plane = |i: i64| {
        let v: Vec<usize> = (0..s.len()).filter(|&c| s.site(c)[0] == i).collect();
        v.iter().map(|&c| s.displacement(c)[0]).sum::<f64>() / v.len() as f64
    };
    let eps_x = (plane(ib) - plane(ia)) / (ib - ia) as f64;
    // Lateral strain: least-squares slope of u_y against y (and u_z against z) in the middle half.
    // Only the core, at least one horizon inside the lateral faces (the skin's own strain
    // differs; the core's is the continuum's uniaxial state).
    let core = |c: usize, d: usize| {
        let x = s.reference_position(c)[d];
        x > m && x < n[d] as f64 - m
    };
    let mid: Vec<usize> = (0..s.len())
        .filter(|&c| (ia..=ib).contains(&s.site(c)[0]) && core(c, 1) && core(c, 2))
        .collect();
    let slope = |d: usize| {
        let (mut sx, mut sy, mut sxx, mut sxy) = (0.0, 0.0, 0.0, 0.0);
        for &c in &mid {
            let (x, y) = (s.reference_position(c)[d], s.displacement(c)[d]);
            sx += x;
            sy += y;
            sxx += x * x;
            sxy += x * y;
        }
        let k = mid.len() as f64;
        (k * sxy - sx * sy) / (k * sxx - sx * sx)
    };
    let eps_lat = 0.5 * (slope(1) + slope(2));
    Tension {
        axial_ratio: eps_x / sigma,
        poisson: -eps_lat / eps_x,
    }
}

/// Result of [`beam_bending`].
#[derive(Debug, Clone, Copy)]
pub struct Bending {
    /// Tip deflection over beam theory's (Euler-Bernoulli bending plus Timoshenko shear).
    pub ratio: f64,
    /// Tip deflection over Euler-Bernoulli's alone.
    pub ratio_bending: f64,
    /// Relative change of the tip over the last fifth of the run, before the extrapolation (how
    /// settled it is).
    pub settle: f64,
}

/// A square fibre, `n` x `n` particles (Δs = 1, so its side is D = n), free length 10 D above
/// three clamped layers (`[[solid.boundary]]`, displacement 0), under a uniform body force
/// q across its length, relaxed with global damping 2 omega_1 (omega_1 = 3.516 sqrt(E I /
/// (rho A L^4)), E = rho = 1) for 16 / omega_1. The tip is the mean x displacement of the top
/// layer, at s = L - 1/2 above the clamp, extrapolated from the run's last three fifths; beam theory's deflection there is
/// q s^2 (6 L^2 - 4 L s + s^2) / (24 E I) + q (L s - s^2 / 2) / (k G), I = D^4 / 12 (the
/// lattice's square section holds it exactly), k = 5/6, G = E / (2 (1 + nu)). q makes the tip
/// move about 2 % of L.
pub fn beam_bending(n: usize, m: f64, model: Model) -> Bending {
    let d = n as f64;
    let (l, clamp) = (10.0 * d, 3.0);
    let mut sec = block_section([n, n, 10 * n + 3], m, model, 0.25);
    sec.boundary = vec![BoundaryRegion {
        min: [-1.0, -1.0, -1.0],
        max: [d + 1.0, d + 1.0, clamp],
        displacement: Some([0.0; 3]),
        velocity: None,
        ramp_time: 0.0,
    }];
    let (ei, a) = (d.powi(4) / 12.0, d * d);
    // The tip at 2 % of L under Euler-Bernoulli: q A L^4 / (8 E I) = 0.02 L.
    let q = 0.02 * l * 8.0 * ei / (a * l.powi(4));
    sec.loads.body_force = [q, 0.0, 0.0];
    let omega1 = 3.516 * (ei / (a * l.powi(4))).sqrt();
    sec.damping.global = 2.0 * omega1;
    // Only the end state matters: CFL 0.5, within the PD bound (about 0.8 on this lattice).
    sec.time.cfl = 0.5;
    let mut s = Solid::new(&sec).expect("beam set-up");
    let dt = s.stable_dt();
    let steps = (16.0 / omega1 / dt / 5.0).ceil() as usize * 5;
    let z_top = (0..s.len())
        .map(|c| s.reference_position(c)[2])
        .fold(f64::NEG_INFINITY, f64::max);
    let top: Vec<usize> = (0..s.len())
        .filter(|&c| s.reference_position(c)[2] > z_top - 0.5)
        .collect();
    let tip = |s: &Solid| top.iter().map(|&c| s.displacement(c)[0]).sum::<f64>() / top.len() as f64;
    // The tip at 3/5, 4/5 and the end of the run.
    let mut samples = Vec::with_capacity(3);
    for i in 1..=steps {
        s.advance(dt).expect("beam step");
        if i % (steps / 5) == 0 && i >= 3 * steps / 5 {
            samples.push(tip(&s));
        }
    }
    let (a3, a4, a5) = (samples[0], samples[1], samples[2]);
    // The settled tip: Aitken's delta-squared of the three (the last where they do not
    // approach geometrically). The PD fibre is softer than beam theory, so 2 omega_1 damps it
    // a little over critical and it creeps up to its static deflection.
    let w = coupler_proto::reference::aitken(a3, a4, a5);
    let x = z_top - clamp;
    let bending = q * a * x * x * (6.0 * l * l - 4.0 * l * x + x * x) / (24.0 * ei);
    let shear = q * a * (l * x - 0.5 * x * x) / (5.0 / 6.0 * a / 2.5);
    Bending {
        ratio: w / (bending + shear),
        ratio_bending: w / bending,
        settle: (a5 - a4) / w,
    }
}
