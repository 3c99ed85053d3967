//! Immersed-boundary flows with the full solver: a channel whose walls are IBM planes
//! (Poiseuille, Couette) and a sphere seen from two frames.

use fluid_solver::boundary::{Boundary, FaceBc};
use fluid_solver::field::{Field, Velocity};
use fluid_solver::grid::{Grid, Location};
use fluid_solver::ibm::Ibm;
use fluid_solver::ibm::body::{Motion, RigidBody, Shape};
use fluid_solver::probe::{WallGradient, WallPressure};
use fluid_solver::rk3::{Drive, Params, Solver};

fn params(nu: f64, drive: Drive, dt_fixed: Option<f64>) -> Params {
    Params {
        nu,
        drive,
        cfl: 0.5,
        dt_fixed,
        dt_max: 1.0,
        dt_every: 1,
        dt_min: 1e-12,
        div_tol: 1e-8,
        u_ref: 1.0,
        check_every: 100,
        threads: 2,
        implicit: false,
    }
}

/// Lower plane offset in cells (a generic position relative to the grid, the same at every
/// resolution), cells between the planes = `n`, cells of solid beyond each plane = 4.
const OFFSET: f64 = 4.3;

/// A periodic-x/y, walled-z box holding a channel of height 1 between two IBM planes at
/// z_lo = `offset` dx and z_lo + 1. Returns (grid, lower-plane z).
fn channel_grid(n: usize, offset: f64) -> (Grid, f64) {
    let dx = 1.0 / n as f64;
    let nz = n + 9;
    let g = Grid::new(
        [2, 2, nz],
        [2.0 * dx, 2.0 * dx, nz as f64 * dx],
        [true, true, false],
    );
    (g, offset * dx)
}

fn planes(g: &Grid, z_lo: f64, top_velocity: f64, retraction: f64) -> Vec<RigidBody> {
    let lower = RigidBody::new(
        "lower".into(),
        Shape::Plane {
            normal: [0.0, 0.0, -1.0],
        },
        [0.0, 0.0, z_lo],
        Motion::Fixed,
        [0.0; 3],
        g,
        retraction,
    );
    let upper = RigidBody::new(
        "upper".into(),
        Shape::Plane {
            normal: [0.0, 0.0, 1.0],
        },
        [0.0, 0.0, z_lo + 1.0],
        Motion::Fixed,
        [top_velocity, 0.0, 0.0],
        g,
        retraction,
    );
    vec![lower, upper]
}

/// Domain walls in z; the upper one moves with the upper plane so that the fluid on the solid
/// side of each plane moves with that plane, as the fluid inside a rigid body does.
fn walls(top_velocity: f64) -> Boundary {
    let lower = FaceBc::Wall { velocity: [0.0; 3] };
    let upper = FaceBc::Wall {
        velocity: [top_velocity, 0.0, 0.0],
    };
    Boundary::new([[FaceBc::Periodic; 2], [FaceBc::Periodic; 2], [lower, upper]])
}

/// Runs the channel to t nu / H^2 = `t_visc` with N_s = 2; returns (solver, ibm).
fn run_channel(
    n: usize,
    offset: f64,
    retraction: f64,
    gradient: f64,
    top_velocity: f64,
    init: impl Fn(f64) -> f64,
    t_visc: f64,
) -> (Solver, Ibm, f64) {
    run_channel_ns(
        n,
        offset,
        retraction,
        2,
        gradient,
        top_velocity,
        init,
        t_visc,
    )
}

/// [`run_channel`] with `iterations` forcing iterations per substep.
fn run_channel_ns(
    n: usize,
    offset: f64,
    retraction: f64,
    iterations: usize,
    gradient: f64,
    top_velocity: f64,
    init: impl Fn(f64) -> f64,
    t_visc: f64,
) -> (Solver, Ibm, f64) {
    let nu = 1.0;
    let (g, z_lo) = channel_grid(n, offset);
    let mut ibm = Ibm::with_bodies(
        &g,
        planes(&g, z_lo, top_velocity, retraction),
        iterations,
        retraction,
        2.0,
        nu,
    );
    let mut s = Solver::new(
        g.clone(),
        walls(top_velocity),
        params(nu, Drive::PressureGradient([gradient, 0.0, 0.0]), None),
    )
    .unwrap();
    let mut vel = Velocity::zeros(&g);
    for k in 0..g.n[2] as isize {
        for j in 0..2 {
            for i in 0..2 {
                let z = g.position(Location::FaceX, i, j, k)[2];
                vel.0[0].data[g.idx(i, j, k)] = init(z - z_lo);
            }
        }
    }
    s.set_state(vel, Field::zeros(&g, Location::Center));
    while s.time() < t_visc {
        s.step(&mut ibm).unwrap();
    }
    (s, ibm, z_lo)
}

/// Max |u - u_exact| / max u_exact over the u points strictly between the planes.
fn channel_error(s: &Solver, z_lo: f64, exact: impl Fn(f64) -> f64, umax: f64) -> f64 {
    let g = s.grid();
    let u = &s.velocity().0[0];
    let mut e: f64 = 0.0;
    for k in 0..g.n[2] as isize {
        let z = g.position(Location::FaceX, 0, 0, k)[2] - z_lo;
        if z > 0.0 && z < 1.0 {
            e = e.max((u.at(g, 0, 0, k) - exact(z)).abs());
        }
    }
    e / umax
}

fn slope(n: &[usize], e: &[f64]) -> f64 {
    let k = n.len() - 1;
    -(e[k] / e[0]).ln() / (n[k] as f64 / n[0] as f64).ln()
}

/// Poiseuille between IBM planes, G = 8 nu so that u_max = 1: u = 4 z (1 - z).
#[test]
fn ibm_plane_channel_converges_to_poiseuille() {
    let exact = |z: f64| 4.0 * z * (1.0 - z);
    let ns = [8, 16, 32];
    for (retraction, lo, hi) in [(0.0, 0.9, 1.4), (0.3, 1.5, 2.8)] {
        let errs: Vec<f64> = ns
            .iter()
            .map(|&n| {
                let (s, _, z_lo) = run_channel(n, OFFSET, retraction, 8.0, 0.0, exact, 0.8);
                channel_error(&s, z_lo, exact, 1.0)
            })
            .collect();
        let p = slope(&ns, &errs);
        println!("retraction {retraction}: errors {errs:?}, order {p:.2}");
        assert!(p > lo && p < hi, "order {p} not in ({lo}, {hi}): {errs:?}");
    }
}

/// The interior Couette profile is linear: its slope (from two points at mid-height) and where
/// it reaches 0 and 1, the flow's effective walls, as distances beyond the lower and the upper
/// plane in dx.
fn effective_walls(s: &Solver, z_lo: f64) -> (f64, [f64; 2]) {
    let g = s.grid();
    let u = &s.velocity().0[0];
    let k0 = (g.n[2] / 2) as isize;
    let slope = (u.at(g, 0, 0, k0 + 1) - u.at(g, 0, 0, k0)) * g.inv_d[2];
    let zmid = g.position(Location::FaceX, 0, 0, k0)[2] - z_lo;
    let delta = [
        (u.at(g, 0, 0, k0) / slope - zmid) / g.d[2],
        (zmid + (1.0 - u.at(g, 0, 0, k0)) / slope - 1.0) / g.d[2],
    ];
    (slope, delta)
}

/// Couette between a fixed and a sliding IBM plane (markers retracted 0.3 dx, H/dx = 16), with
/// the lower plane at six sub-cell positions (offsets 4.0 .. 4.5 dx; the upper plane sits at the
/// mirrored position, so together they cover a whole cell).
///
/// - SPEC's tip rule reads the wall shear mu U / H within 2 %, and so does the forcing integral
///   once the shear that the domain wall exerts on the fluid behind the plane is added back
///   (momentum balance of that fluid).
/// - The default (quadratic) rule anchors its parabola at the wall velocity on its root, which
///   sits on the measured effective wall ([`fluid_solver::ibm::effective_wall_offset`]); on a
///   linear profile it reads slope x (1 + 2 (delta - delta_model) / l), with delta the distance
///   of the flow's effective wall beyond the markers (measured here from the interior profile)
///   and delta_model = r - e(N_s). The test checks that this is its whole error (to 0.3 %), and
///   that the default is within 2 % at every position.
#[test]
fn ibm_couette_wall_shear_from_probes() {
    let exact = 1.0; // mu U / H with mu = 1, U = 1, H = 1
    for offset in [4.0, 4.1, 4.2, 4.3, 4.4, 4.5] {
        let (s, mut ibm, z_lo) = run_channel(16, offset, 0.3, 0.0, 1.0, |z| z.clamp(0.0, 1.0), 0.6);
        let g = s.grid();
        let dz = g.d[2];
        let area = g.l[0] * g.l[1];
        let u = &s.velocity().0[0];
        let nz = g.n[2] as isize;
        let (slope, delta) = effective_walls(&s, z_lo);
        // Shear of the domain walls on the fluid behind each plane (mu = 1).
        let behind = [
            u.at(g, 0, 0, 0) / (0.5 * dz),
            (1.0 - u.at(g, 0, 0, nz - 1)) / (0.5 * dz),
        ];
        let force_default: Vec<f64> = ibm.loads.iter().map(|l| l.force_probe[0]).collect();
        let force_forcing: Vec<f64> = ibm.loads.iter().map(|l| l.force_forcing[0]).collect();
        // SPEC's tip rule on the same state.
        ibm.wall_gradient = WallGradient::Tip;
        ibm.wall_pressure = WallPressure::Spec;
        ibm.evaluate_loads(g, s.velocity(), s.pressure(), s.time(), 1.0);
        for (b, sign) in [(0, 1.0), (1, -1.0)] {
            let tau_q = sign * force_default[b] / area;
            let tau = sign * ibm.loads[b].force_probe[0] / area;
            let tau_f = sign * force_forcing[b] / area + behind[b];
            // delta in dx, the probe length absolute; the root sits (r - e) dx beyond the markers.
            let root = (ibm.retraction - ibm.wall_offset) / dz;
            let predicted = slope * (1.0 + 2.0 * (delta[b] - root) * dz / ibm.probe_length);
            println!(
                "offset {offset} plane {b}: slope {slope:.5}, effective wall {:+.4} dx; wall shear: \
                 tip {tau:.5}, default {tau_q:.5} (offset model {predicted:.5}), \
                 forcing {tau_f:.5}",
                delta[b]
            );
            assert!(
                (tau - exact).abs() < 0.02 * exact,
                "offset {offset} plane {b}: tip probe shear {tau}"
            );
            assert!(
                (tau_f - exact).abs() < 0.02 * exact,
                "offset {offset} plane {b}: forcing shear {tau_f}"
            );
            assert!(
                delta[b].abs() < 0.05,
                "offset {offset} plane {b}: effective wall {} dx from the markers",
                delta[b]
            );
            assert!(
                (tau_q - predicted).abs() < 0.003 * exact,
                "offset {offset} plane {b}: default shear {tau_q}, offset model {predicted}"
            );
            assert!(
                (tau_q - exact).abs() < 0.02 * exact,
                "offset {offset} plane {b}: default probe shear {tau_q}"
            );
        }
    }
}

/// A sphere (D = 1, D/dx = 8, Re = 20) in a periodic box: fixed in a fluid moving at U = 1, and
/// moving at -U through fluid at rest, from the same impulsive start. The two are the same flow
/// in frames a constant velocity apart, so the drag histories must agree.
#[test]
fn moving_sphere_and_fixed_sphere_give_the_same_drag() {
    let n = [32, 24, 24];
    let l = [4.0, 3.0, 3.0];
    let nu = 1.0 / 20.0;
    let dt = 0.02;
    let steps = 50;
    let run = |fluid: f64, sphere: f64| -> (Vec<f64>, Vec<f64>) {
        let g = Grid::new(n, l, [true; 3]);
        let motion = if sphere == 0.0 {
            Motion::Fixed
        } else {
            Motion::Translate([sphere, 0.0, 0.0])
        };
        let body = RigidBody::new(
            "sphere".into(),
            Shape::Sphere { diameter: 1.0 },
            [2.0, 1.5, 1.5],
            motion,
            [0.0; 3],
            &g,
            0.3,
        );
        let mut ibm = Ibm::with_bodies(&g, vec![body], 2, 0.3, 2.0, nu);
        let bc = Boundary::new([[FaceBc::Periodic; 2]; 3]);
        let mut s = Solver::new(g.clone(), bc, params(nu, Drive::None, Some(dt))).unwrap();
        let mut vel = Velocity::zeros(&g);
        vel.0[0].data.iter_mut().for_each(|u| *u = fluid);
        s.set_state(vel, Field::zeros(&g, Location::Center));
        let (mut probe, mut forcing) = (Vec::new(), Vec::new());
        for _ in 0..steps {
            s.step(&mut ibm).unwrap();
            // Drag along the relative flow (+x for the fluid past the sphere).
            probe.push(ibm.loads[0].force_probe[0]);
            forcing.push(ibm.loads[0].force_forcing[0]);
        }
        (probe, forcing)
    };
    let (fixed_p, fixed_f) = run(1.0, 0.0);
    let (moving_p, moving_f) = run(0.0, -1.0);
    // Mean over the second half (t = 0.5 .. 1), past the impulsive start; the moving sphere
    // crosses the grid, which makes its drag fluctuate a little.
    let mean = |v: &[f64]| v[steps / 2..].iter().sum::<f64>() / (steps - steps / 2) as f64;
    let (a, b) = (mean(&fixed_p), mean(&moving_p));
    let (c, d) = (mean(&fixed_f), mean(&moving_f));
    println!("drag, probes: fixed {a:.4}, moving {b:.4}; forcing: fixed {c:.4}, moving {d:.4}");
    assert!(a > 0.0 && b > 0.0);
    assert!(
        (a - b).abs() < 0.02 * a,
        "probe drag: fixed {a}, moving {b}"
    );
    assert!(
        (c - d).abs() < 0.02 * c,
        "forcing drag: fixed {c}, moving {d}"
    );
}

/// Prints the effective wall position and the wall shears for several retractions (not a check).
#[test]
#[ignore]
fn explore_couette() {
    for r in [0.0, 0.3, 0.5, 0.7] {
        for n in [16, 32, 64] {
            let (s, ibm, z_lo) = run_channel(n, OFFSET, r, 0.0, 1.0, |z| z.clamp(0.0, 1.0), 0.5);
            let g = s.grid();
            let (slope, delta) = effective_walls(&s, z_lo);
            let area = g.l[0] * g.l[1];
            println!(
                "r {r} n {n}: slope {slope:.5} eff lower wall {:+.3} dx beyond the plane probe {:.5} {:.5} forcing {:.5} {:.5}",
                delta[0],
                ibm.loads[0].force_probe[0] / area,
                -ibm.loads[1].force_probe[0] / area,
                ibm.loads[0].force_forcing[0] / area,
                -ibm.loads[1].force_forcing[0] / area
            );
        }
    }
}

/// Measures the effective wall of a flat IBM wall (Couette, the distance from the forcing
/// points to where the interior profile reaches the wall velocity, towards the fluid) per N_s,
/// retraction, resolution and sub-cell position: the table behind `ibm::effective_wall_offset`
/// (docs/ibm.md, "Where the wall is"). Prints; not a check.
#[test]
#[ignore]
fn explore_effective_wall() {
    for ns in [1, 2, 3, 4] {
        for r in [0.0, 0.3] {
            for n in [16, 32] {
                let mut e = Vec::new();
                for offset in [4.0, 4.1, 4.2, 4.3, 4.4, 4.5] {
                    let (s, _, z_lo) =
                        run_channel_ns(n, offset, r, ns, 0.0, 1.0, |z| z.clamp(0.0, 1.0), 0.6);
                    let (_, delta) = effective_walls(&s, z_lo);
                    // delta > 0: the wall lies beyond the markers (into the solid); the forcing
                    // points sit r dx into the solid, so the wall is (r - delta) dx from them.
                    e.push(r - delta[0]);
                    e.push(r - delta[1]);
                }
                let mean = e.iter().sum::<f64>() / e.len() as f64;
                let (lo, hi) = e
                    .iter()
                    .fold((f64::MAX, f64::MIN), |(a, b), &x| (a.min(x), b.max(x)));
                println!(
                    "N_s {ns} r {r} H/dx {n}: wall {mean:.4} dx from the forcing points \
                     (range {lo:.4} .. {hi:.4})"
                );
            }
        }
    }
}
