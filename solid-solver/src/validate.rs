//! Validation problems with analytic answers (SPEC §5): the bar wave speed, uniaxial tension
//! of a block, a clamped fibre's bending against beam theory, and crack growth in a
//! pre-cracked plate against LEFM. Used by `solid-solver validate NAME` (series over m and Δs) and by the tests
//! (one small resolution each).

use crate::bench;
use crate::schema::*;
use crate::solid::Solid;
use coupler_proto::messages::Traction;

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

/// Result of [`fracture_toughness`].
#[derive(Debug, Clone, Copy)]
pub struct Toughness {
    /// The applied stress at which the crack grows, over E: the first load level of the
    /// quasi-static staircase after which the crack has advanced by more than δ / 2.
    pub sigma_growth: f64,
    /// The level below it (the crack held there): the measurement's bracket.
    pub sigma_held: f64,
    /// The applied stress at which the first bond at a tip reaches s0, over E.
    pub sigma_first: f64,
    /// LEFM's critical stress K_IC / (Y sqrt(π a)) over E, K_IC = sqrt(E G0) (plane stress).
    pub sigma_lefm: f64,
    /// Feddersen's finite-width factor Y = sqrt(sec(π a / 2W)).
    pub y: f64,
    /// a / δ.
    pub a_over_delta: f64,
    /// The crack's advance (spacings, each tip) at the end of the level it grew at.
    pub advance: f64,
    /// Particles.
    pub particles: usize,
    /// Whether the largest stretch of the whole plate lay at a crack tip in the elastic solve
    /// (else the plate would break elsewhere first).
    pub at_tip: bool,
}

/// G0 of the cracked plate (E = 1, Δs = 1): s0 of order 1e-3. The comparison does not
/// depend on it (σ_c and the PD plate's response both scale with sqrt(G0)).
pub const PLATE_G0: f64 = 1e-5;

/// A plate 2W wide (x), t thick (y; t = W / 10, at least 2 spacings) and 3W long (z) with a
/// central through pre-crack of half-length a along x on the plane z = 1.5 W, pulled along z
/// by tractions σ on its two end layers (set through [`Solid::set_external_forces`], so the
/// level can change), with global damping 2 ω_1 (ω_1 = π c / 3W, its first mode along the
/// load). The long axis is z because the solid's work is cut into z-slabs.
pub struct CrackedPlate {
    /// The plate.
    pub solid: Solid,
    /// Half-width W (spacings).
    pub w: f64,
    /// Crack half-length a (spacings).
    pub a: f64,
    /// The crack's plane, z = H.
    pub h: f64,
    /// The plate's mid-thickness (y).
    yc: f64,
    /// The applied traction over E.
    pub sigma: f64,
    /// ω_1.
    pub omega1: f64,
    /// Particles within 2 δ of either crack tip.
    pub tips: Vec<usize>,
    /// The end layers' particles and the sign of their traction.
    ends: Vec<(usize, f64)>,
    /// Each particle's damage after the pre-crack.
    damage0: Vec<f64>,
}

impl CrackedPlate {
    /// The plate of half-width `w` spacings, crack half-length `a_over_w` W, horizon `m`
    /// spacings; fracture off, at rest, unloaded.
    pub fn new(w: usize, a_over_w: f64, m: f64, model: Model) -> CrackedPlate {
        let nu = if model == Model::Pmb { 0.25 } else { 0.3 };
        let wf = w as f64;
        let (nx, ny, nz) = (2 * w, (w / 10).max(2), 3 * w);
        let (h, a) = (1.5 * wf, a_over_w * wf);
        let mut sec = block_section([nx, ny, nz], m, model, nu);
        let omega1 = std::f64::consts::PI / nz as f64;
        sec.damping.global = 2.0 * omega1;
        // Only the equilibria matter: CFL 0.5, within the PD bound (about 0.8 on this lattice).
        sec.time.cfl = 0.5;
        sec.material.fracture = false;
        sec.material.s0 = None;
        sec.material.g0 = Some(PLATE_G0);
        let big = 1e6;
        sec.precrack = vec![PreCrack {
            axis: 2,
            at: h,
            min: [wf - a, -big, -big],
            max: [wf + a, big, big],
        }];
        let solid = Solid::new(&sec).expect("plate set-up");
        let tips = (0..solid.len())
            .filter(|&c| {
                let x = solid.reference_position(c);
                let r = |xt: f64| ((x[0] - xt).powi(2) + (x[2] - h).powi(2)).sqrt();
                r(wf - a).min(r(wf + a)) < 2.0 * m
            })
            .collect();
        let ends = (0..solid.len())
            .filter_map(|c| {
                let z = solid.reference_position(c)[2];
                (z < 1.0)
                    .then_some((c, -1.0))
                    .or((z > nz as f64 - 1.0).then_some((c, 1.0)))
            })
            .collect();
        let damage0 = (0..solid.len()).map(|c| solid.damage(c)).collect();
        CrackedPlate {
            solid,
            w: wf,
            a,
            h,
            yc: 0.5 * ny as f64,
            sigma: 0.0,
            omega1,
            tips,
            ends,
            damage0,
        }
    }

    /// Applies the traction `sigma` (over E) on the end layers: a force σ Δs² on each of
    /// their particles.
    pub fn load(&mut self, sigma: f64) {
        let ds = self.solid.spacing();
        let t: Vec<Traction> = self
            .ends
            .iter()
            .map(|&(c, sign)| Traction {
                force: [0.0, 0.0, sign * sigma * ds * ds],
                id: c as u64,
                ..Default::default()
            })
            .collect();
        self.solid.set_external_forces(&t);
        self.sigma = sigma;
    }

    /// Sets every particle to the uncracked plate's uniform plane stress under `sigma`, at
    /// rest, and loads it so: only the crack's disturbance is left to relax.
    pub fn set_uniform(&mut self, sigma: f64) {
        let nu = self.solid.constants().nu;
        for c in 0..self.solid.len() {
            let x = self.solid.reference_position(c);
            let u =
                [-nu * (x[0] - self.w), -nu * (x[1] - self.yc), x[2] - self.h].map(|v| sigma * v);
            self.solid.set_state(c, u, [0.0; 3]);
        }
        self.load(sigma);
    }

    /// Scales the displacements (at rest) and the load by `f`: the same equilibrium under a
    /// load f times larger, as long as no bond breaks.
    pub fn scale(&mut self, f: f64) {
        for c in 0..self.solid.len() {
            let u = self.solid.displacement(c).map(|v| v * f);
            self.solid.set_state(c, u, [0.0; 3]);
        }
        self.load(self.sigma * f);
    }

    /// Advances `periods` / ω_1 in time.
    pub fn relax(&mut self, periods: f64) {
        let dt = self.solid.stable_dt();
        let steps = (periods / self.omega1 / dt).ceil() as usize;
        for _ in 0..steps {
            self.solid.advance(dt).expect("plate step");
        }
    }

    /// The largest bond stretch near the tips.
    pub fn tip_stretch(&self) -> f64 {
        let s = &self.solid;
        self.tips
            .iter()
            .map(|&c| s.max_stretch(c))
            .fold(0.0, f64::max)
    }

    /// How far the crack has grown past its tips: the largest |x − W| − a among the particles
    /// that lost a bond since the pre-crack (0 when none did). A bond broken at a tip reaches
    /// at most δ / 2 past it, so an advance beyond δ means broken bonds whose midpoints lie
    /// past the tip.
    pub fn advance(&self) -> f64 {
        let s = &self.solid;
        (0..s.len())
            .filter(|&c| s.damage(c) > self.damage0[c] + 1e-12)
            .map(|c| (s.reference_position(c)[0] - self.w).abs() - self.a)
            .fold(0.0, f64::max)
    }
}

/// Crack growth in the plate of [`CrackedPlate`] against LEFM, horizon `m` = 3 spacings.
///
/// 1. Elastic solve (fracture off) under σ = 1e-4 E from the uniform state, 12 / ω_1: the
///    tip stretch s_tip gives the first break's load σ_first = σ s0 / s_tip (linear until a
///    bond breaks).
/// 2. Fracture on, from 0.99 σ_first (the solve scaled), a quasi-static staircase: levels 4 %
///    apart, each held 3 / ω_1 (a step's disturbance decays to e⁻³ of 4 %); once the crack has
///    advanced beyond δ, the level before is restored (a snapshot) and climbed again 1 % at a
///    time. σ_growth is the first 1 % level the crack grows at.
///
/// LEFM: σ_c = K_IC / (Y sqrt(π a)), K_IC = sqrt(E G0) in plane stress (the plate is W / 10
/// thick), Y = sqrt(sec(π a / 2W)) (Feddersen; within 0.3 % of the exact strip solution for
/// a / W ≤ 0.7, Tada's handbook, for an infinite strip; the plate reaches 1.5 W beyond the
/// crack on each side). s0 comes from G0 by
/// SPEC §2's formula of the model.
pub fn fracture_toughness(w: usize, a_over_w: f64, model: Model) -> Toughness {
    let m = 3.0;
    let mut p = CrackedPlate::new(w, a_over_w, m, model);
    let sigma0 = 1e-4;
    p.set_uniform(sigma0);
    p.relax(12.0);
    let s_tip = p.tip_stretch();
    let s_all = (0..p.solid.len())
        .map(|c| p.solid.max_stretch(c))
        .fold(0.0, f64::max);
    let k = *p.solid.constants();
    let sigma_first = sigma0 * k.s0 / s_tip;
    p.scale(0.99 * sigma_first / sigma0);
    p.solid.set_fracture(true);
    let grown = |p: &CrackedPlate| p.advance() > 0.5 * m;
    let mut held = p.sigma;
    for inc in [0.04, 0.01] {
        loop {
            let before = p.solid.snapshot();
            p.load(held * (1.0 + inc));
            p.relax(3.0);
            if grown(&p) {
                if inc > 0.01 {
                    p.solid.restore(before).expect("same plate");
                    p.load(held);
                }
                break;
            }
            held = p.sigma;
            assert!(
                held < 10.0 * sigma_first,
                "cracked plate: no growth up to ten times the first break's load"
            );
        }
    }
    let y = (1.0 / (std::f64::consts::FRAC_PI_2 * a_over_w).cos()).sqrt();
    Toughness {
        sigma_growth: p.sigma,
        sigma_held: held,
        sigma_first,
        sigma_lefm: (k.e * PLATE_G0).sqrt() / (y * (std::f64::consts::PI * p.a).sqrt()),
        y,
        a_over_delta: p.a / m,
        advance: p.advance(),
        particles: p.solid.len(),
        at_tip: s_all <= s_tip * (1.0 + 1e-12),
    }
}
