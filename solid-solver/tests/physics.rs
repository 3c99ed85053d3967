//! Invariants and validations of the peridynamic solid (issue 3's default-suite tests).

use coupler_proto::messages::{MARKER_CRACK_SURFACE, MARKER_FORCED, Marker};
use solid_solver::schema::SolidCase;
use solid_solver::schema::{Model, SolidSection};
use solid_solver::{Solid, validate};

/// A `[solid]` section from TOML (the table's body, without the header).
fn section(body: &str) -> SolidSection {
    let text = format!("version = 1\n[solid]\n{body}");
    SolidCase::from_toml_str(&text, "test.toml".as_ref())
        .unwrap()
        .solid
        .unwrap()
}

fn block(n: [usize; 3], model: &str, extra: &str) -> SolidSection {
    let nu = if model == "lps" { 0.3 } else { 0.25 };
    section(&format!(
        "spacing = 1.0\n{extra}\n[[solid.geometry]]\nkind = \"box\"\nmin = [0.0, 0.0, 0.0]\nmax = [{}, {}, {}]\n[solid.material]\nmodel = \"{model}\"\nE = 1.0\nnu = {nu}\nrho = 1.0\ns0 = 1.0\nfracture = false\n",
        n[0] as f64, n[1] as f64, n[2] as f64
    ))
}

/// A smooth displacement field with all gradients non-zero.
fn smooth(x: [f64; 3], a: f64) -> [f64; 3] {
    [
        a * (0.3 * x[1]).sin() + a * 0.1 * x[0],
        a * (0.2 * x[2] + 0.1 * x[0]).cos(),
        a * (0.25 * x[0] * x[1] / 5.0).sin(),
    ]
}

#[test]
fn internal_forces_sum_to_zero_and_vanish_under_rigid_motion() {
    for model in ["pmb", "lps"] {
        let mut s = Solid::new(&block([7, 5, 4], model, "")).unwrap();
        for c in 0..s.len() {
            let x = s.reference_position(c);
            s.set_state(c, smooth(x, 1e-3), [0.0; 3]);
        }
        s.evaluate_forces();
        let (mut sum, mut scale) = ([0.0f64; 3], 0.0f64);
        for c in 0..s.len() {
            let f = s.force_density(c);
            for d in 0..3 {
                sum[d] += f[d] * s.volume();
                scale += f[d].abs() * s.volume();
            }
        }
        let tol = f64::EPSILON * 200.0 * scale;
        assert!(
            scale > 0.0 && sum.iter().all(|v| v.abs() < tol),
            "{model}: sum {sum:?} scale {scale}"
        );
        // Rigid translation plus a finite rotation (0.3 rad about a tilted axis).
        let (ang, ax) = (0.3f64, [0.48f64, 0.6, 0.64]);
        let (c_, s_) = (ang.cos(), ang.sin());
        for c in 0..s.len() {
            let x = s.reference_position(c);
            let dot = ax[0] * x[0] + ax[1] * x[1] + ax[2] * x[2];
            let cr = [
                ax[1] * x[2] - ax[2] * x[1],
                ax[2] * x[0] - ax[0] * x[2],
                ax[0] * x[1] - ax[1] * x[0],
            ];
            let rx: [f64; 3] =
                std::array::from_fn(|d| x[d] * c_ + cr[d] * s_ + ax[d] * dot * (1.0 - c_));
            s.set_state(
                c,
                std::array::from_fn(|d| rx[d] - x[d] + [0.7, -1.3, 2.1][d]),
                [0.0; 3],
            );
        }
        s.evaluate_forces();
        // A unit stretch of one bond gives a force density of order c0 Γ dV; round-off in |ζ| is
        // ~1e-16 |ξ| per bond, summed over ~200 bonds.
        let unit = s.constants().c0 * s.volume();
        for c in 0..s.len() {
            let f = s.force_density(c);
            assert!(
                f.iter().all(|v| v.abs() < 1e-12 * unit),
                "{model}: rigid motion force {f:?} at {c}"
            );
        }
    }
}

#[test]
fn energy_is_conserved_over_ten_thousand_steps() {
    for model in ["pmb", "lps"] {
        // Verlet's energy error is a bounded O((ω dt)²) oscillation: measured 7.5e-4 at
        // CFL 0.1 and 2.0e-4 at CFL 0.05 (the dt² ratio, 3.8); CFL 0.025 keeps it below 1e-4.
        let mut s = Solid::new(&block([6, 6, 6], model, "[solid.time]\ncfl = 0.025")).unwrap();
        for c in 0..s.len() {
            let x = s.reference_position(c);
            s.set_state(c, smooth(x, 1e-4), [0.0; 3]);
        }
        s.evaluate_forces();
        let e0 = s.kinetic_energy() + s.elastic_energy();
        let dt = s.stable_dt();
        let mut worst = 0.0f64;
        for k in 0..10_000 {
            s.advance(dt).unwrap();
            if k % 50 == 0 {
                let e = s.kinetic_energy() + s.elastic_energy();
                worst = worst.max((e - e0).abs() / e0);
            }
        }
        assert!(
            s.kinetic_energy() > 1e-3 * e0,
            "{model}: the block should vibrate"
        );
        assert!(worst < 1e-4, "{model}: relative energy drift {worst:e}");
    }
}

#[test]
fn rk3_also_conserves_energy_closely() {
    let mut s = Solid::new(&block(
        [5, 5, 5],
        "pmb",
        "[solid.time]\nintegrator = \"rk3\"",
    ))
    .unwrap();
    for c in 0..s.len() {
        let x = s.reference_position(c);
        s.set_state(c, smooth(x, 1e-4), [0.0; 3]);
    }
    s.evaluate_forces();
    let e0 = s.kinetic_energy() + s.elastic_energy();
    let dt = s.stable_dt();
    for _ in 0..2000 {
        s.advance(dt).unwrap();
    }
    let e = s.kinetic_energy() + s.elastic_energy();
    // RK3 is dissipative at O(dt^4) per unit time: a small loss, no gain.
    assert!(e <= e0 * (1.0 + 1e-6) && e > 0.99 * e0, "{e} vs {e0}");
}

#[test]
fn bar_wave_speed_within_two_percent() {
    // Free-free bar 48 x 12 x 12, m = 3: measured 1.7 % (validate prints the series).
    let c = validate::bar_wave(48, 12, 3.0, Model::Pmb);
    assert!((c - 1.0).abs() < 0.02, "bar velocity {c}");
}

#[test]
fn interior_bulk_modulus_matches_continuum() {
    // Before correction, an interior particle's dilatational energy with partial volumes is
    // within 3 % of 9Kε²/2 (measured 1.6 %); corrected, within 0.5 % (measured 0.14 %).
    let s = Solid::new(&block([11, 11, 11], "pmb", "")).unwrap();
    let c = s.particle_at([5, 5, 5]).unwrap();
    let (raw, corrected) = s.dilatation_energy_ratio(c);
    assert!((raw - 1.0).abs() < 0.03, "raw {raw}");
    // The correction matches the uniaxial-stress energy along each axis exactly; the
    // dilatational energy then agrees up to the lattice stencil's angular-moment error.
    assert!(
        (corrected - 1.0).abs() < 5e-3,
        "corrected {corrected} raw {raw}"
    );
}

#[test]
fn notched_plate_cracks_from_the_notch_tip_along_its_plane() {
    // 30 x 30 x 3 plate, a pre-crack (zero-width notch) along y = 15 from x = 0 to x = 9,
    // pulled apart by tractions on its top and bottom layers, ramped up over 150 time units
    // (light global damping keeps the loading near quasi-static).
    let sec = section(
        r#"spacing = 1.0
horizon = 3.0
[[solid.geometry]]
kind = "box"
min = [0.0, 0.0, 0.0]
max = [30.0, 30.0, 3.0]
[solid.material]
E = 1.0
rho = 1.0
s0 = 0.01
[solid.damping]
global = 0.05
[[solid.loads.traction]]
min = [-1.0, -1.0, -1.0]
max = [31.0, 1.0, 4.0]
traction = [0.0, -0.006, 0.0]
ramp_time = 150.0
[[solid.loads.traction]]
min = [-1.0, 29.0, -1.0]
max = [31.0, 31.0, 4.0]
traction = [0.0, 0.006, 0.0]
ramp_time = 150.0
"#,
    );
    let mut s = Solid::new(&sec).unwrap();
    assert!(s.pre_crack(1, 15.0, [-1.0, -1.0, -1.0], [9.0, 31.0, 4.0]) > 0);
    let broken0 = s.broken_total();
    let dt = s.stable_dt();
    let mut steps = 0;
    while s.broken_total() == broken0 {
        s.advance(dt).unwrap();
        steps += 1;
        assert!(steps < 1500, "no crack before the end of the ramp");
    }
    // The first broken bonds are at the notch tip.
    let first: Vec<usize> = (0..s.len())
        .filter(|&c| s.damage(c) > 0.0 && s.reference_position(c)[0] > 9.0)
        .collect();
    for &c in &first {
        let x = s.reference_position(c);
        assert!(
            (x[0] - 9.0).abs() < 4.0 && (x[1] - 15.0).abs() < 4.0,
            "first damage away from the tip at {x:?}"
        );
    }
    // Let it grow until it has run 9 spacings past the tip (at most 1000 more steps).
    let reach = |s: &Solid| {
        (0..s.len())
            .filter(|&c| s.damage(c) > 0.3)
            .map(|c| s.reference_position(c)[0])
            .fold(0.0, f64::max)
    };
    let mut more = 0;
    while reach(&s) < 18.0 {
        for _ in 0..20 {
            s.advance(dt).unwrap();
        }
        more += 20;
        assert!(
            more < 1000,
            "crack did not grow beyond the tip: {}",
            reach(&s)
        );
    }
    // It runs along the notch plane (no branching, no damage elsewhere): a bond crossing the
    // plane only reaches particles within δ = 3 of it, and the heavily damaged ones are next to it.
    for c in 0..s.len() {
        let (x, d) = (s.reference_position(c), s.damage(c));
        let off = (x[1] - 15.0).abs();
        assert!(
            d == 0.0 || off < 3.0,
            "damage {d} off the notch plane at {x:?}"
        );
        assert!(
            d < 0.3 || off < 2.0,
            "heavy damage {d} off the notch plane at {x:?}"
        );
    }
}

fn markers(s: &mut Solid) -> Vec<Marker> {
    let mut m = Vec::new();
    s.interface_markers(&mut m);
    m
}

/// After bonds break, the interface detection re-examines only the chunks of bond states that
/// changed since the last one. A block of three chunks (24 x 10 x 10, 2400 particles) expands
/// along x and is cut across at x = 12, then 6, then 18, twenty steps apart: at every step a
/// full detection (a restored copy of the same solid scans every particle) gives the same
/// markers, the later cuts' crack faces included, and 1 and 2 threads give the same bits.
#[test]
fn the_incremental_interface_detection_matches_a_full_one() {
    let mut per_threads = Vec::new();
    for threads in [1, 2] {
        let sec = block([24, 10, 10], "pmb", &format!("threads = {threads}"));
        let mut s = Solid::new(&sec).unwrap();
        let mut check = Solid::new(&sec).unwrap();
        for c in 0..s.len() {
            let x = s.reference_position(c);
            s.set_state(c, [0.0; 3], [0.05 * (x[0] - 12.0) / 12.0, 0.0, 0.0]);
        }
        let dt = s.stable_dt();
        let mut crack_markers = Vec::new();
        let mut last = Vec::new();
        for step in 0..60 {
            if step % 20 == 0 {
                assert!(s.cut(0, [12.0, 6.0, 18.0][step / 20]) > 0);
            }
            s.advance(dt).unwrap();
            let incremental = markers(&mut s);
            check.restore(s.snapshot()).unwrap();
            assert_eq!(
                check.cut(0, -100.0),
                0,
                "a cut outside the body breaks nothing"
            );
            let full = markers(&mut check);
            assert!(incremental == full, "step {step}: the detections differ");
            if step % 20 == 19 {
                crack_markers.push(
                    incremental
                        .iter()
                        .filter(|m| m.flags & MARKER_CRACK_SURFACE != 0)
                        .count(),
                );
            }
            last = incremental;
        }
        // Each cut's faces open and join the interface.
        assert!(
            crack_markers[0] > 0
                && crack_markers[1] > crack_markers[0]
                && crack_markers[2] > crack_markers[1],
            "crack-face markers after each cut: {crack_markers:?}"
        );
        per_threads.push(last);
    }
    assert!(per_threads[0] == per_threads[1], "1 and 2 threads differ");
}

/// A solid held fixed does not change: after steps under a load, with fracture switched on,
/// its markers are bit for bit those it had when it was first held. The coupled solid relies
/// on it to send a held solid's markers again without building them.
#[test]
fn a_held_solid_keeps_its_markers_bit_for_bit() {
    let mut sec = block([10, 6, 5], "pmb", "");
    sec.material.s0 = Some(1e-3);
    let mut s = Solid::new(&sec).unwrap();
    s.track_step_means();
    for c in 0..s.len() {
        let x = s.reference_position(c);
        s.set_state(c, [0.0; 3], [0.01 * x[1], -0.02 * x[0], 0.005]);
    }
    let dt = s.stable_dt();
    for _ in 0..5 {
        s.advance(dt).unwrap();
    }
    s.set_fixed(true);
    let held = markers(&mut s);
    let load: Vec<coupler_proto::messages::Traction> = held
        .iter()
        .map(|m| coupler_proto::messages::Traction {
            force: [1.0, -0.5, 0.25],
            id: m.id,
            ..Default::default()
        })
        .collect();
    s.set_external_forces(&load);
    s.advance(dt).unwrap();
    s.set_fracture(true);
    s.advance(3.0 * dt).unwrap();
    assert!(markers(&mut s) == held);
}

#[test]
fn interface_particles_of_a_cube_and_a_sphere() {
    // Cube 10^3: interface = the outer layer exactly.
    let mut s = Solid::new(&block([10, 10, 10], "pmb", "")).unwrap();
    let m = markers(&mut s);
    assert_eq!(m.len(), 1000 - 512);
    for mk in &m {
        let site = s.site(mk.id as usize);
        assert!(
            site.iter().any(|&v| v == 0 || v == 9),
            "interior particle {site:?} flagged"
        );
        assert!(mk.flags & MARKER_FORCED != 0 && mk.flags & MARKER_CRACK_SURFACE == 0);
    }
    // Sphere of radius 8: every particle missing a face neighbour is found, none at depth >= 2,
    // and normals within 10 degrees of the inward radial direction.
    let sec = section(
        "spacing = 1.0\n[[solid.geometry]]\nkind = \"sphere\"\ncentre = [0.0, 0.0, 0.0]\nradius = 8.0\n[solid.material]\nE = 1.0\nrho = 1.0\ns0 = 1.0\n",
    );
    let mut s = Solid::new(&sec).unwrap();
    let m = markers(&mut s);
    let on: std::collections::HashSet<usize> = m.iter().map(|mk| mk.id as usize).collect();
    let present = |s: &Solid, site: [i64; 3], d: [i64; 3]| {
        s.particle_at([site[0] + d[0], site[1] + d[1], site[2] + d[2]])
            .is_some()
    };
    let faces = [
        [1, 0, 0],
        [-1, 0, 0],
        [0, 1, 0],
        [0, -1, 0],
        [0, 0, 1],
        [0, 0, -1],
    ];
    for c in 0..s.len() {
        let site = s.site(c);
        let surface = faces.iter().any(|&d| !present(&s, site, d));
        let deep =
            (-2..=2).all(|i| (-2..=2).all(|j| (-2..=2).all(|k| present(&s, site, [i, j, k]))));
        if surface {
            assert!(on.contains(&c), "surface particle {site:?} missed");
        }
        if deep {
            assert!(!on.contains(&c), "interior particle {site:?} flagged");
        }
    }
    let mut dev = Vec::new();
    for mk in &m {
        let x = mk.position;
        let r = (x[0] * x[0] + x[1] * x[1] + x[2] * x[2]).sqrt();
        let cos = -(mk.normal[0] * x[0] + mk.normal[1] * x[1] + mk.normal[2] * x[2]) / r;
        assert!(
            cos > 10f64.to_radians().cos(),
            "normal {:?} at {x:?}: {} deg",
            mk.normal,
            cos.acos().to_degrees()
        );
        // Orthonormal frame.
        let dot = |a: [f64; 3], b: [f64; 3]| a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
        assert!(
            dot(mk.normal, mk.tangent).abs() < 1e-12
                && (dot(mk.tangent, mk.tangent) - 1.0).abs() < 1e-12
        );
        assert!(
            dot(mk.binormal, mk.normal).abs() < 1e-12 && dot(mk.binormal, mk.tangent).abs() < 1e-12
        );
        // A particle found by the sector rule with all six face neighbours present has no
        // exposed face and no area.
        assert!(mk.area >= 0.0 && mk.area < 3.0, "A_h {}", mk.area);
        assert_eq!(mk.volume, mk.area, "dV_h = A_h Δf with Δf = Δs = 1");
        // The material surface X_h + s n_out lies on the smooth sphere of the particles' volume
        // (the 1/2 level of the smoothed occupancy), not on the staircase.
        let r_v = (3.0 * s.len() as f64 / (4.0 * std::f64::consts::PI)).cbrt();
        let root: [f64; 3] = std::array::from_fn(|d| x[d] - mk.surface_offset * mk.normal[d]);
        let rr = (root[0] * root[0] + root[1] * root[1] + root[2] * root[2]).sqrt();
        if mk.area > 0.0 {
            dev.push((rr - r_v, mk.area));
        }
    }
    // Area-weighted mean and largest deviation from the smooth sphere (the staircase itself
    // spans 0.87 Δs: the centres lie between R - 0.87 and R).
    let a: f64 = dev.iter().map(|d| d.1).sum();
    let mean = dev.iter().map(|d| d.0 * d.1).sum::<f64>() / a;
    let worst = dev.iter().map(|d| d.0.abs()).fold(0.0, f64::max);
    println!("sphere surface points: mean {mean:+.4} Δs, largest {worst:.4} Δs from R_v");
    assert!(
        mean.abs() < 0.05 && worst < 0.35,
        "mean {mean}, largest {worst}"
    );
}

fn total_area(m: &[Marker]) -> f64 {
    m.iter().map(|mk| mk.area).sum()
}

/// The exposed-faces rule: the A_h of a body add up to its area. Voxel spheres (D / Δs = 8 and
/// 16, three positions of the lattice) to 3 % of pi D_v^2, D_v the diameter of the ball with
/// the particles' volume N Δs³ (the voxel ball of nominal radius 4 holds 4.5 % more or 4.1 %
/// less volume than the ball, depending on where the lattice sits, and the area follows); a
/// fibre three spacings thick (a cylinder of diameter 3 Δs: 3 x 3 sites a slice) to 5 % of the
/// lateral area pi D_v L of the cylinder with the particles' cross-section (9 Δs², D_v = 3.39 Δs;
/// the nominal cylinder has 7.07 Δs²), away from its ends. A face count would give 1.5 pi D^2
/// on the sphere (the mean of |n_x| + |n_y| + |n_z|) and 1.13 pi D_v L on the fibre; Δs² a
/// particle (the old rule) 0.75 pi D_v L.
#[test]
fn face_areas_add_up_to_the_surface() {
    for radius in [4.0, 8.0] {
        for c in [0.0, 0.25, 0.5] {
            let sec = section(&format!(
                "spacing = 1.0\n[[solid.geometry]]\nkind = \"sphere\"\ncentre = [{c}, {c}, {c}]\nradius = {radius}\n[solid.material]\nE = 1.0\nrho = 1.0\ns0 = 1.0\n"
            ));
            let mut s = Solid::new(&sec).unwrap();
            let a = total_area(&markers(&mut s));
            let d_v = (6.0 * s.len() as f64 / std::f64::consts::PI).cbrt();
            let exact = std::f64::consts::PI * d_v * d_v;
            let nominal = 4.0 * std::f64::consts::PI * radius * radius;
            println!(
                "sphere D/ds {}, centre {c}: sum A_h / pi D_v^2 = {:.4} (/ pi D^2 = {:.4})",
                2.0 * radius,
                a / exact,
                a / nominal
            );
            assert!(
                (a / exact - 1.0).abs() < 0.03,
                "sphere R {radius} centre {c}: {a} vs {exact}"
            );
        }
    }
    let sec = section(
        "spacing = 1.0\n[[solid.geometry]]\nkind = \"cylinder\"\nstart = [0.0, 5.5, 5.5]\nend = [30.0, 5.5, 5.5]\nradius = 1.5\n[solid.material]\nE = 1.0\nrho = 1.0\ns0 = 1.0\n",
    );
    let mut s = Solid::new(&sec).unwrap();
    assert_eq!(s.len(), 9 * 30);
    let m = markers(&mut s);
    let (x0, x1) = (8.0, 22.0);
    let a: f64 = m
        .iter()
        .filter(|mk| (x0..x1).contains(&mk.position[0]))
        .map(|mk| mk.area)
        .sum();
    let d_v = (4.0 * 9.0 / std::f64::consts::PI).sqrt();
    let exact = std::f64::consts::PI * d_v * (x1 - x0);
    println!(
        "fibre 3 ds thick: sum A_h / pi D_v L = {:.4} (/ pi 3 ds L = {:.4})",
        a / exact,
        a / (std::f64::consts::PI * 3.0 * (x1 - x0))
    );
    assert!((a / exact - 1.0).abs() < 0.05, "fibre: {a} vs {exact}");
}

/// A block cut in two adds the area of both new faces (2 x 8 x 8 Δs²) within 5 %, and each
/// marker's spreading volume is its area times the fluid's spacing.
#[test]
fn a_cut_adds_the_area_of_both_new_faces() {
    let mut s = Solid::new(&block(
        [16, 8, 8],
        "pmb",
        "[solid.interface]\nfluid_spacing = 0.8",
    ))
    .unwrap();
    let before = total_area(&markers(&mut s));
    assert!(s.cut(0, 8.0) > 0);
    let m = markers(&mut s);
    let added = total_area(&m) - before;
    println!("cut: area added {added} (2 faces of 64)");
    assert!((added / 128.0 - 1.0).abs() < 0.05, "added {added}");
    for mk in &m {
        assert!((mk.volume - 0.8 * mk.area).abs() < 1e-12);
    }
}

#[test]
fn a_cut_exposes_new_faces_and_the_gap_rule_holds_their_force() {
    let mut s = Solid::new(&block(
        [12, 6, 6],
        "pmb",
        "[solid.interface]\ngap_factor = 1.0",
    ))
    .unwrap();
    let before = markers(&mut s).len();
    assert!(s.cut(0, 6.0) > 0);
    let m = markers(&mut s);
    let fresh: Vec<&Marker> = m
        .iter()
        .filter(|mk| mk.flags & MARKER_CRACK_SURFACE != 0)
        .collect();
    // The two new faces are 4 x 4 interior particles each (their rims were surface already).
    assert_eq!(
        fresh.len(),
        2 * 16,
        "{} new of {} (before {before})",
        fresh.len(),
        m.len()
    );
    for mk in &fresh {
        let x = s.reference_position(mk.id as usize)[0];
        assert!(x == 5.5 || x == 6.5, "fresh face at x = {x}");
        // Closed crack: no force yet. Normal points into its own half.
        assert_eq!(mk.flags & MARKER_FORCED, 0);
        assert!(
            mk.normal[0] * (x - 6.0).signum() > 0.8,
            "normal {:?} at x = {x}",
            mk.normal
        );
    }
    // Open the crack by 2 Δs (beyond gap_factor · Δf = 1): the faces get forces.
    for c in 0..s.len() {
        let x = s.reference_position(c);
        s.set_state(c, [if x[0] > 6.0 { 2.0 } else { 0.0 }, 0.0, 0.0], [0.0; 3]);
    }
    let m = markers(&mut s);
    let fresh: Vec<&Marker> = m
        .iter()
        .filter(|mk| mk.flags & MARKER_CRACK_SURFACE != 0)
        .collect();
    assert_eq!(fresh.len(), 32);
    assert!(fresh.iter().all(|mk| mk.flags & MARKER_FORCED != 0));
}

fn run_threads(threads: usize) -> Vec<[f64; 3]> {
    run_threads_with(threads, None)
}

fn run_threads_with(threads: usize, kernel: Option<solid_solver::PmbKernel>) -> Vec<[f64; 3]> {
    let extra = format!(
        "threads = {threads}\n[solid.damping]\npair = 0.05\n[solid.contact]\nenabled = true"
    );
    let mut sec = block([14, 9, 7], "pmb", &extra);
    sec.material.s0 = Some(2e-3);
    sec.material.fracture = true;
    let mut s = Solid::new(&sec).unwrap();
    if let Some(k) = kernel {
        s.set_pmb_kernel(k);
    }
    for c in 0..s.len() {
        let x = s.reference_position(c);
        s.set_state(
            c,
            [0.0; 3],
            [0.05 * (x[0] - 7.0).signum(), 0.01 * (x[1] * 0.7).sin(), 0.0],
        );
    }
    let dt = s.stable_dt();
    let mut broken = 0;
    for _ in 0..300 {
        broken = s.advance(dt).unwrap().broken_total;
    }
    assert!(broken > 0, "the test should break bonds");
    (0..s.len())
        .flat_map(|c| [s.position(c), s.velocity(c)])
        .collect()
}

/// The compact kernel (the porous bodies' default) on 1 and 2 threads, as the test below.
#[test]
fn the_compact_kernel_gives_identical_bits_on_one_and_two_threads() {
    let k = Some(solid_solver::PmbKernel::Compact);
    let (a, b) = (run_threads_with(1, k), run_threads_with(2, k));
    assert!(
        a.iter()
            .zip(&b)
            .all(|(x, y)| x.iter().zip(y).all(|(p, q)| p.to_bits() == q.to_bits()))
    );
}

#[test]
fn one_and_two_threads_give_identical_bits() {
    let a = run_threads(1);
    let b = run_threads(2);
    assert!(
        a.iter()
            .zip(&b)
            .all(|(x, y)| x.iter().zip(y).all(|(p, q)| p.to_bits() == q.to_bits()))
    );
}

/// LPS (nu = 0.3) with its surface correction meets linear elasticity in block tension:
/// axial strain within 3 %, lateral contraction within 5 % (40 x 20 x 20, m = 3: 1.8 % and
/// 3.9 %); without the correction the near-surface layer makes the block 9 % too stiff
/// (32 x 16 x 16: 0.907).
#[test]
fn lps_block_tension_meets_linear_elasticity_with_the_surface_correction() {
    let r = validate::block_tension([40, 20, 20], 3.0, Model::Lps, 0.3, true);
    assert!(
        (r.axial_ratio - 1.0).abs() < 0.03,
        "axial strain / (σ/E) = {}",
        r.axial_ratio
    );
    assert!(
        (r.poisson - 0.3).abs() / 0.3 < 0.05,
        "nu_measured {}",
        r.poisson
    );
    let bare = validate::block_tension([32, 16, 16], 3.0, Model::Lps, 0.3, false);
    assert!(
        bare.axial_ratio < 0.93,
        "the uncorrected block is too stiff: {}",
        bare.axial_ratio
    );
}

#[test]
fn pmb_uniaxial_tension_matches_linear_elasticity() {
    let r = validate::block_tension([28, 14, 14], 3.0, Model::Pmb, 0.25, true);
    assert!(
        (r.axial_ratio - 1.0).abs() < 0.03,
        "axial strain / (σ/E) = {}",
        r.axial_ratio
    );
}

/// A clamped PMB fibre under a uniform load bends more than beam theory says, by the softer
/// surface layer one horizon deep, and less so as D / Δs grows (docs/ibm.md, "`launcher validate
/// cantilever`"; `solid-solver validate beam-bending` runs the series to D / Δs = 10).
#[test]
fn a_clamped_fibre_bends_towards_beam_theory_as_it_is_refined() {
    let coarse = validate::beam_bending(4, 3.0, Model::Pmb);
    let fine = validate::beam_bending(6, 3.0, Model::Pmb);
    for r in [coarse, fine] {
        assert!(r.settle.abs() < 2e-3, "not settled: {r:?}");
        assert!(r.ratio > 1.0, "stiffer than beam theory: {r:?}");
    }
    assert!(fine.ratio < 1.15, "D/ds 6: {fine:?}");
    assert!(
        fine.ratio - 1.0 < 0.6 * (coarse.ratio - 1.0),
        "{coarse:?} -> {fine:?}"
    );
}

/// A plate with a central pre-crack (`validate::CrackedPlate`, W = 20 Δs, a = 0.4 W = 2.7 δ,
/// PMB; `solid-solver validate fracture-toughness` runs the series):
/// - the elastic solve says where the first bond breaks: the solve scaled to 0.97 of that load
///   and held with fracture on breaks nothing, scaled to 1.03 it breaks bonds at the tips;
/// - the crack grows only well above it, near LEFM's load: it needs the energy G0, not one bond
///   at s0 (measured 0.875 of σ_c here, the first bond at 0.585; 0.985 at W = 40).
#[test]
fn a_pre_cracked_plate_breaks_where_its_elastic_solve_says_and_grows_near_lefms_load() {
    let mut p = validate::CrackedPlate::new(20, 0.4, 3.0, Model::Pmb);
    let sigma0 = 1e-4;
    p.set_uniform(sigma0);
    p.relax(12.0);
    let first = sigma0 * p.solid.constants().s0 / p.tip_stretch();
    let elastic = p.solid.snapshot();
    let pre = p.solid.broken_total();
    for (f, breaks) in [(0.97, false), (1.03, true)] {
        p.solid.restore(elastic.clone()).unwrap();
        p.solid.set_fracture(true);
        p.load(sigma0);
        p.scale(f * first / sigma0);
        p.relax(1.0);
        let broken = p.solid.broken_total() - pre;
        assert_eq!(
            broken > 0,
            breaks,
            "at {f} of the first break's load: {broken} broken"
        );
        if breaks {
            assert!(
                p.advance() < 1.5,
                "the first bonds break at the tips: {}",
                p.advance()
            );
        }
    }
    let r = validate::fracture_toughness(20, 0.4, Model::Pmb);
    let ratio = r.sigma_growth / r.sigma_lefm;
    assert!(
        (0.8..1.05).contains(&ratio),
        "growth at {ratio} of LEFM's σ_c: {r:?}"
    );
    assert!(r.sigma_growth > 1.3 * r.sigma_first, "{r:?}");
    assert!(r.at_tip && r.advance > 1.5, "{r:?}");
}

/// A block with a spherical hole and a thin post (rows of every length, short ones included).
fn holed(extra: &str) -> SolidSection {
    section(&format!(
        "spacing = 1.0\n{extra}\n[[solid.geometry]]\nkind = \"box\"\nmin = [0.0, 0.0, 0.0]\nmax = [13.0, 9.0, 8.0]\n[[solid.geometry]]\nkind = \"sphere\"\ncentre = [6.2, 4.4, 4.1]\nradius = 2.6\nop = \"subtract\"\n[[solid.geometry]]\nkind = \"box\"\nmin = [0.0, 0.0, 8.0]\nmax = [2.0, 3.0, 12.0]\n[solid.material]\nmodel = \"pmb\"\nE = 1.0\nnu = 0.25\nrho = 1.0\ns0 = 0.004\n"
    ))
}

#[test]
fn half_compact_and_full_kernels_agree() {
    half_and_full_agree(&holed("threads = 2"), 6.5);
}

/// The half kernel visits only the offsets where a unit has neighbours and the compact one
/// only the bonds that exist: on a porous fibre block (runs of 1-4 particles, most offsets
/// empty) both must still agree with the full kernel, and the compact kernel is its default.
#[test]
fn half_compact_and_full_kernels_agree_on_a_fibre_block() {
    let sec = section(
        "spacing = 1.0\nthreads = 2\n[[solid.geometry]]\nkind = \"fibres\"\nmin = [0.0, 0.0, 0.0]\nmax = [24.0, 20.0, 10.0]\ndiameter = 3.0\nlength = 14.0\nspread_deg = 10.0\nsolid_fraction = 0.12\nseed = 3\n[solid.material]\nmodel = \"pmb\"\nE = 1.0\nnu = 0.25\nrho = 1.0\ns0 = 0.004\n",
    );
    assert_eq!(
        Solid::new(&sec).unwrap().pmb_kernel(),
        solid_solver::PmbKernel::Compact
    );
    half_and_full_agree(&sec, 12.0);
}

/// A non-finite displacement or velocity stops the step, naming the first particle that has
/// one.
#[test]
fn a_non_finite_value_is_reported_with_its_particle() {
    let sec = section(
        "spacing = 1.0\nthreads = 2\n[[solid.geometry]]\nkind = \"box\"\nmin = [0.0, 0.0, 0.0]\nmax = [6.0, 5.0, 4.0]\n[solid.material]\nmodel = \"pmb\"\nE = 1.0\nnu = 0.25\nrho = 1.0\ns0 = 1.0\nfracture = false\n",
    );
    let mut s = Solid::new(&sec).unwrap();
    assert!(s.check_finite().is_ok());
    let n = s.len();
    for (c, u, v) in [
        (n - 1, [0.0, f64::NAN, 0.0], [0.0; 3]),
        (n / 2, [0.0; 3], [f64::INFINITY, 0.0, 0.0]),
    ] {
        s.set_state(c, u, v);
        match s.check_finite() {
            Err(solid_solver::StepError::NonFinite { particle, .. }) => assert_eq!(particle, c),
            other => panic!("{other:?}"),
        }
    }
}

/// The compact kernel's vector (AVX2) build and its portable one do the same operations in
/// the same order: the same forces, positions and broken bonds to the bit, on a fibre block
/// that breaks bonds. (On a CPU without AVX2 both solids run the portable build.)
#[test]
fn the_compact_kernels_vector_and_portable_builds_give_the_same_bits() {
    let sec = section(
        "spacing = 1.0\nthreads = 2\n[[solid.geometry]]\nkind = \"fibres\"\nmin = [0.0, 0.0, 0.0]\nmax = [24.0, 20.0, 10.0]\ndiameter = 3.0\nlength = 14.0\nspread_deg = 10.0\nsolid_fraction = 0.12\nseed = 3\n[solid.material]\nmodel = \"pmb\"\nE = 1.0\nnu = 0.25\nrho = 1.0\ns0 = 0.004\n",
    );
    let mut s = [Solid::new(&sec).unwrap(), Solid::new(&sec).unwrap()];
    s[1].use_portable_kernel();
    for k in &mut s {
        assert_eq!(k.pmb_kernel(), solid_solver::PmbKernel::Compact);
        for c in 0..k.len() {
            let x = k.reference_position(c);
            let v = [
                0.02 * (x[0] - 12.0).signum(),
                0.01 * (0.7 * x[1]).sin(),
                0.0,
            ];
            k.set_state(c, smooth(x, 0.004), v);
        }
    }
    let dt = s[0].stable_dt();
    let mut broken = [0, 0];
    for _ in 0..40 {
        for (k, b) in s.iter_mut().zip(&mut broken) {
            *b = k.advance(dt).unwrap().broken_total;
        }
    }
    assert!(broken[0] > 0, "the test should break bonds");
    assert_eq!(broken[0], broken[1]);
    for c in 0..s[0].len() {
        let (a, b) = (s[0].force_density(c), s[1].force_density(c));
        let (p, q) = (s[0].position(c), s[1].position(c));
        for d in 0..3 {
            assert_eq!(a[d].to_bits(), b[d].to_bits(), "force c={c} d={d}");
            assert_eq!(p[d].to_bits(), q[d].to_bits(), "position c={c} d={d}");
        }
    }
}

/// The compact kernel copies u, ghosts included, after the ghosts are put on their prescribed
/// motion: on a fibre block whose bottom layer is moved by a ramp (which the drift alone would
/// not follow: it puts a ghost at u + dt v, the ramp at u(t + dt)), the compact kernel's run
/// follows the half kernel's (the same pair arithmetic, other round-off: 1e-10 of the
/// displacement; the test failed when a version that wrote the kernel's copy in the drift
/// did not rewrite the ghosts' entries).
#[test]
fn the_compact_kernel_sees_the_ghosts_where_their_motion_puts_them() {
    use solid_solver::PmbKernel;
    let sec = section(
        "spacing = 1.0\nthreads = 2\n[[solid.geometry]]\nkind = \"fibres\"\nmin = [0.0, 0.0, 0.0]\nmax = [24.0, 20.0, 10.0]\ndiameter = 3.0\nlength = 14.0\nspread_deg = 10.0\nsolid_fraction = 0.12\nseed = 3\n[[solid.boundary]]\nmin = [-1.0, -1.0, -1.0]\nmax = [30.0, 30.0, 2.0]\ndisplacement = [0.05, 0.0, 0.02]\nramp_time = 2.0\n[solid.material]\nmodel = \"pmb\"\nE = 1.0\nnu = 0.25\nrho = 1.0\ns0 = 1.0\nfracture = false\n",
    );
    let mut s = [Solid::new(&sec).unwrap(), Solid::new(&sec).unwrap()];
    assert_eq!(s[0].pmb_kernel(), PmbKernel::Compact);
    s[1].set_pmb_kernel(PmbKernel::Half);
    let dt = s[0].stable_dt();
    for _ in 0..30 {
        for k in &mut s {
            k.advance(dt).unwrap();
        }
    }
    let (mut umax, mut worst) = (0.0f64, 0.0f64);
    for c in 0..s[0].len() {
        let (p, q, x) = (
            s[0].position(c),
            s[1].position(c),
            s[0].reference_position(c),
        );
        for d in 0..3 {
            umax = umax.max((p[d] - x[d]).abs());
            worst = worst.max((p[d] - q[d]).abs());
        }
    }
    assert!(umax > 1e-3, "the body should move: {umax:e}");
    assert!(
        worst <= 1e-10 * umax,
        "compact against half: {worst:e} of {umax:e}"
    );
}

/// A fibre block whose bottom layer a ramp moves (the drift would put those ghosts elsewhere)
/// and whose bonds break (contact on, by default with fracture), `more` appended.
fn breaking_fibres(more: &str) -> SolidSection {
    section(&format!(
        "spacing = 1.0\nthreads = 2\n[[solid.geometry]]\nkind = \"fibres\"\nmin = [0.0, 0.0, 0.0]\nmax = [24.0, 20.0, 10.0]\ndiameter = 3.0\nlength = 14.0\nspread_deg = 10.0\nsolid_fraction = 0.12\nseed = 3\n[[solid.boundary]]\nmin = [-1.0, -1.0, -1.0]\nmax = [30.0, 30.0, 2.0]\ndisplacement = [0.3, 0.0, 0.1]\nramp_time = 2.0\n[solid.material]\nmodel = \"pmb\"\nE = 1.0\nnu = 0.25\nrho = 1.0\ns0 = 0.004\nfracture = true\n{more}"
    ))
}

/// Velocity Verlet's closing half kick and the next sub-step's opening half kick and drift
/// in one pass (with the compact kernel's copy of u written there) give the bits of the
/// passes apart: a fibre block whose bottom layer a ramp moves (the drift would put those
/// ghosts elsewhere), whose bonds break (and contact acts), with a fluid's load, a body force
/// and global damping, advanced by four sub-steps at a time, with the compact and the half kernel. It
/// fails when the lookahead leaves the ghosts' entries in the kernel's copy where the drift
/// put them, kicks by another h, leaves out the contact forces or adds the body force in
/// another order between two sub-steps (all tried).
#[test]
fn one_pass_between_two_verlet_sub_steps_gives_the_bits_of_two() {
    use solid_solver::PmbKernel;
    let sec = breaking_fibres(
        "[solid.damping]\nglobal = 0.05\n[solid.loads]\nbody_force = [0.0, 0.0, -0.01]\n",
    );
    for kernel in [PmbKernel::Compact, PmbKernel::Half] {
        let mut s = [Solid::new(&sec).unwrap(), Solid::new(&sec).unwrap()];
        s[1].use_separate_verlet_passes();
        // A fluid's load on every third particle.
        let loads: Vec<_> = (0..s[0].len() as u64)
            .step_by(3)
            .map(|id| coupler_proto::messages::Traction {
                force: [1e-3, -2e-3, 5e-4],
                traction: [0.0; 3],
                pressure: 0.0,
                id,
            })
            .collect();
        for k in &mut s {
            k.set_pmb_kernel(kernel);
            k.set_external_forces(&loads);
        }
        let dt = 4.0 * s[0].stable_dt();
        for _ in 0..15 {
            for k in &mut s {
                assert_eq!(k.advance(dt).unwrap().substeps, 4);
            }
        }
        assert!(s[0].broken_total() > 0, "{kernel:?}: no bond broke");
        assert_same_bits(&s, &format!("{kernel:?}"));
    }
}

/// The two solids have broken the same bonds and have the same bits in every particle's
/// position, velocity and force density.
fn assert_same_bits(s: &[Solid; 2], what: &str) {
    assert_eq!(s[0].broken_total(), s[1].broken_total(), "{what}");
    for c in 0..s[0].len() {
        let a = [s[0].position(c), s[0].velocity(c), s[0].force_density(c)];
        let b = [s[1].position(c), s[1].velocity(c), s[1].force_density(c)];
        for (q, (a, b)) in a.iter().zip(&b).enumerate() {
            for d in 0..3 {
                assert_eq!(a[d].to_bits(), b[d].to_bits(), "{what} c={c} q={q} d={d}");
            }
        }
    }
}

/// Advances the two solids (`s[1]` never reusing kept internal forces) `steps` times by four
/// sub-steps, a fluid's load on every third particle that changes each advance, and asserts
/// that they keep the same bits (positions, velocities, forces) and that `s[0]` reused the
/// kept forces at least `reuses` times (never, where 0). `between` acts on both before each
/// advance.
fn advance_from_kept_and_full(
    s: &mut [Solid; 2],
    steps: usize,
    reuses: u64,
    what: &str,
    between: impl Fn(usize, &mut Solid),
) {
    s[1].never_reuse_kept_forces();
    let dt = 4.0 * s[0].stable_dt();
    for step in 0..steps {
        for k in s.iter_mut() {
            between(step, k);
        }
        let f = 1e-3 * (1.0 + 0.3 * (step as f64).sin());
        let loads: Vec<_> = (0..s[0].len() as u64)
            .step_by(3)
            .map(|id| coupler_proto::messages::Traction {
                force: [f, -2.0 * f, 0.5 * f],
                traction: [0.0; 3],
                pressure: 0.0,
                id,
            })
            .collect();
        for k in s.iter_mut() {
            k.set_external_forces(&loads);
            assert_eq!(k.advance(dt).unwrap().substeps, 4);
        }
    }
    let n = s[0].kept_force_reuses();
    if reuses == 0 {
        assert_eq!(n, 0, "{what}: reused");
    } else {
        assert!(n >= reuses, "{what}: reused {n} times");
    }
    assert_eq!(s[1].kept_force_reuses(), 0, "{what}");
    assert_same_bits(s, what);
}

/// An advance that starts where only the fluid's load changed since the last one ended takes
/// its first forces from the internal forces that advance kept (no pass over the bonds), with
/// the bits of a full evaluation, under a load that changes every advance as a coupled run's
/// does: the breaking fibre block of the test above (a ramped boundary layer, a body force and
/// global damping) with each PMB kernel, the same block without fracture (nearly every
/// advance then reuses) with a cut and a particle moved between advances (the next advance a
/// full one), and two blocks that run into each other (contact). It fails when the kept forces
/// leave out contact, are kept under pair damping or survive a cut (tried all three).
#[test]
fn an_advance_from_the_kept_internal_forces_gives_the_bits_of_a_full_evaluation() {
    use solid_solver::PmbKernel;
    let sec = breaking_fibres(
        "[solid.damping]\nglobal = 0.05\n[solid.loads]\nbody_force = [0.0, 0.0, -0.01]\n",
    );
    for kernel in [PmbKernel::Compact, PmbKernel::Half, PmbKernel::Full] {
        let mut s = [Solid::new(&sec).unwrap(), Solid::new(&sec).unwrap()];
        for k in &mut s {
            k.set_pmb_kernel(kernel);
        }
        advance_from_kept_and_full(&mut s, 20, 1, &format!("{kernel:?}"), |_, _| {});
        assert!(s[0].broken_total() > 0, "{kernel:?}: no bond broke");
        // No fracture: every advance but the first and the two after a change of the state
        // starts from the kept forces.
        let mut s = [Solid::new(&sec).unwrap(), Solid::new(&sec).unwrap()];
        for k in &mut s {
            k.set_pmb_kernel(kernel);
            k.set_fracture(false);
        }
        let what = format!("{kernel:?}, no fracture");
        advance_from_kept_and_full(&mut s, 20, 17, &what, |step, k| match step {
            8 => assert!(k.cut(0, 12.0) > 0, "the cut should break bonds"),
            14 => k.set_state(0, k.displacement(0), [0.01, 0.0, 0.0]),
            _ => {}
        });
    }
    // Pair damping makes the internal forces depend on v, which the closing kick changes:
    // nothing is kept.
    let sec = breaking_fibres("[solid.damping]\npair = 0.05\n");
    let mut s = [Solid::new(&sec).unwrap(), Solid::new(&sec).unwrap()];
    advance_from_kept_and_full(&mut s, 20, 0, "pair damping", |_, _| {});
    // The second block 1.8 from the first, closing at 0.2: in contact within the run.
    let mut s = [two_blocks([4.0, 4.0, 4.0]), two_blocks([4.0, 4.0, 4.0])];
    for k in &mut s {
        for c in 0..k.len() {
            if k.reference_position(c)[0] > 6.0 {
                k.set_state(c, [-3.2, 0.0, 0.0], [-0.2, 0.0, 0.0]);
            }
        }
    }
    advance_from_kept_and_full(&mut s, 30, 1, "contact", |_, _| {});
    let gap = (0..s[0].len())
        .filter(|&c| s[0].reference_position(c)[0] > 6.0)
        .map(|c| s[0].position(c)[0])
        .fold(f64::INFINITY, f64::min)
        - (0..s[0].len())
            .filter(|&c| s[0].reference_position(c)[0] < 6.0)
            .map(|c| s[0].position(c)[0])
            .fold(f64::NEG_INFINITY, f64::max);
    assert!(gap < 1.0, "the blocks should have met: gap {gap}");
}

/// The largest damage an advance reports, taken over the particles with a broken bond only,
/// is the largest over every particle's family, at every advance while bonds break (the list
/// of those particles must be caught up with each advance's breaks first: the test failed
/// when the list was caught up after the report was taken).
#[test]
fn the_damage_an_advance_reports_is_the_largest_of_all_particles() {
    let sec = breaking_fibres("");
    let mut s = Solid::new(&sec).unwrap();
    let dt = 4.0 * s.stable_dt();
    let (mut rises, mut last) = (0, 0.0);
    for _ in 0..15 {
        let r = s.advance(dt).unwrap();
        assert_eq!(r.max_damage.to_bits(), s.max_damage().to_bits());
        if r.max_damage > last {
            rises += 1;
            last = r.max_damage;
        }
    }
    assert!(
        rises >= 2,
        "the damage should grow over several advances: {rises}"
    );
}

fn half_and_full_agree(sec: &SolidSection, x_mid: f64) {
    use solid_solver::PmbKernel;
    let mut s = [
        Solid::new(sec).unwrap(),
        Solid::new(sec).unwrap(),
        Solid::new(sec).unwrap(),
    ];
    s[0].set_pmb_kernel(PmbKernel::Half);
    s[1].set_pmb_kernel(PmbKernel::Full);
    s[2].set_pmb_kernel(PmbKernel::Compact);
    for k in &mut s {
        for c in 0..k.len() {
            let x = k.reference_position(c);
            let v = [
                0.02 * (x[0] - x_mid).signum(),
                0.01 * (0.7 * x[1]).sin(),
                0.0,
            ];
            k.set_state(c, smooth(x, 0.004), v);
        }
        k.evaluate_forces();
    }
    let n = s[0].len();
    let fmax = (0..n)
        .flat_map(|c| s[1].force_density(c))
        .fold(0.0f64, |m, v| m.max(v.abs()));
    assert!(fmax > 0.0);
    // Round-off only: the sums run in another order; at this strain (~1e-3) that is ~1e-13 of
    // the force.
    for k in [0, 2] {
        for c in 0..n {
            let (a, b) = (s[k].force_density(c), s[1].force_density(c));
            for d in 0..3 {
                assert!(
                    (a[d] - b[d]).abs() <= 1e-12 * fmax,
                    "k={k} c={c} {a:?} {b:?}"
                );
            }
        }
    }
    let dt = s[0].stable_dt();
    let mut broken = [0, 0, 0];
    for _ in 0..40 {
        for (k, b) in s.iter_mut().zip(&mut broken) {
            *b = k.advance(dt).unwrap().broken_total;
        }
    }
    assert!(broken[0] > 0, "the test should break bonds");
    assert_eq!(broken[0], broken[1]);
    assert_eq!(broken[2], broken[1]);
    for k in [0, 2] {
        for c in 0..n {
            assert_eq!(s[k].damage(c).to_bits(), s[1].damage(c).to_bits(), "c={c}");
            let (a, b) = (s[k].position(c), s[1].position(c));
            for d in 0..3 {
                assert!((a[d] - b[d]).abs() < 1e-11, "k={k} c={c} {a:?} {b:?}");
            }
        }
    }
}

/// Prints Σ A_h / pi D^2 for voxel spheres of several sizes and lattice offsets (not a check).
#[test]
#[ignore]
fn explore_sphere_areas() {
    for radius in [4.0, 6.0, 8.0, 12.0] {
        for c in [0.0, 0.5, 0.25] {
            let sec = section(&format!(
                "spacing = 1.0\n[[solid.geometry]]\nkind = \"sphere\"\ncentre = [{c}, {c}, {c}]\nradius = {radius}\n[solid.material]\nE = 1.0\nrho = 1.0\ns0 = 1.0\n"
            ));
            let mut s = Solid::new(&sec).unwrap();
            let a = total_area(&markers(&mut s));
            let exact = 4.0 * std::f64::consts::PI * radius * radius;
            let v = s.len() as f64 / (4.0 / 3.0 * std::f64::consts::PI * radius.powi(3));
            println!(
                "R {radius} centre {c}: sum A_h / pi D^2 = {:.4}, volume / ball {v:.4}",
                a / exact
            );
        }
    }
}

#[test]
#[ignore]
fn explore_block_areas() {
    let mut s = Solid::new(&block([16, 16, 16], "pmb", "")).unwrap();
    let m = markers(&mut s);
    let total = total_area(&m);
    let mut vec = [0.0; 3];
    let mut zpos = 0.0;
    for mk in &m {
        for d in 0..3 {
            vec[d] -= mk.normal[d] * mk.area;
        }
        if mk.position[2] > 8.0 {
            zpos -= mk.normal[2] * mk.area;
        }
    }
    println!(
        "markers {} total {total} (6 x 256 = 1536) closure {vec:?} top-half z {zpos} (256)",
        m.len()
    );
    for mk in m
        .iter()
        .filter(|mk| mk.position[1] == 8.5 && mk.position[2] > 13.0)
    {
        println!("{:?} n {:?} A {}", mk.position, mk.normal, mk.area);
    }
}

/// The per-particle maximum bond stretch (the `.vtp` field `max_stretch`): under a uniform
/// strain eps along x the bonds along x stretch by exactly eps and every other bond by less;
/// with no strain it is zero, and under compression along x no bond stretches.
#[test]
fn max_stretch_is_the_strain_along_the_stretched_bonds() {
    let mut s = Solid::new(&block([7, 5, 5], "pmb", "")).unwrap();
    s.evaluate_forces();
    assert!((0..s.len()).all(|c| s.max_stretch(c).abs() < 1e-15));
    let eps = 2e-3;
    for c in 0..s.len() {
        let x = s.reference_position(c);
        s.set_state(c, [eps * x[0], 0.0, 0.0], [0.0; 3]);
    }
    s.evaluate_forces();
    for c in 0..s.len() {
        let m = s.max_stretch(c);
        assert!((m - eps).abs() < 1e-12 * (1.0 + eps), "particle {c}: {m}");
    }
    // Compression: the bonds along x shorten by eps; those across keep their length.
    for c in 0..s.len() {
        let x = s.reference_position(c);
        s.set_state(c, [-eps * x[0], 0.0, 0.0], [0.0; 3]);
    }
    s.evaluate_forces();
    assert!((0..s.len()).all(|c| s.max_stretch(c).abs() < 1e-12));
}

/// Pairwise damping is internal: no force under a rigid velocity field (translation plus
/// rotation), and forces that sum to zero (momentum is conserved) under any other.
#[test]
fn damping_leaves_rigid_motion_alone_and_conserves_momentum() {
    let mut s = Solid::new(&block([6, 5, 4], "pmb", "[solid.damping]\npair = 0.5")).unwrap();
    let (w, v0) = ([0.3, -0.2, 0.5], [0.7, -1.1, 0.4]);
    for c in 0..s.len() {
        let x = s.reference_position(c);
        let v = [
            v0[0] + w[1] * x[2] - w[2] * x[1],
            v0[1] + w[2] * x[0] - w[0] * x[2],
            v0[2] + w[0] * x[1] - w[1] * x[0],
        ];
        s.set_state(c, [0.0; 3], v);
    }
    s.evaluate_forces();
    let rigid = (0..s.len())
        .map(|c| {
            s.force_density(c)
                .iter()
                .map(|f| f.abs())
                .fold(0.0, f64::max)
        })
        .fold(0.0, f64::max);
    // The same solid under a deforming velocity field: the scale of the damping force.
    for c in 0..s.len() {
        let x = s.reference_position(c);
        s.set_state(c, [0.0; 3], smooth(x, 1.0));
    }
    s.evaluate_forces();
    let (mut sum, mut scale, mut largest) = ([0.0f64; 3], 0.0f64, 0.0f64);
    for c in 0..s.len() {
        let f = s.force_density(c);
        for d in 0..3 {
            sum[d] += f[d] * s.volume();
            scale += f[d].abs() * s.volume();
            largest = largest.max(f[d].abs());
        }
    }
    assert!(
        largest > 1e-3,
        "damping acts on a deforming motion: {largest}"
    );
    assert!(
        rigid < 1e-12 * largest,
        "rigid motion damped: {rigid} vs {largest}"
    );
    assert!(
        sum.iter().all(|v| v.abs() < 200.0 * f64::EPSILON * scale),
        "momentum: {sum:?} (scale {scale})"
    );
}

/// A vibrating block with pairwise damping loses energy, step window by step window; without
/// damping it keeps it (the Verlet energy error at CFL 0.025 is below 1e-4).
#[test]
fn damping_makes_the_energy_of_a_vibrating_block_decay() {
    let run = |damping: &str| {
        let extra = format!("[solid.time]\ncfl = 0.025\n{damping}");
        let mut s = Solid::new(&block([8, 4, 4], "pmb", &extra)).unwrap();
        for c in 0..s.len() {
            let x = s.reference_position(c);
            s.set_state(c, smooth(x, 1e-4), [0.0; 3]);
        }
        s.evaluate_forces();
        let dt = s.stable_dt();
        let mut e = vec![s.kinetic_energy() + s.elastic_energy()];
        for _ in 0..40 {
            for _ in 0..100 {
                s.advance(dt).unwrap();
            }
            e.push(s.kinetic_energy() + s.elastic_energy());
        }
        e
    };
    let free = run("");
    let damped = run("[solid.damping]\npair = 0.05");
    let e0 = free[0];
    assert!(
        free.iter().all(|e| (e / e0 - 1.0).abs() < 1e-4),
        "undamped: {:?}",
        free.iter().map(|e| e / e0).collect::<Vec<_>>()
    );
    let r: Vec<f64> = damped.iter().map(|e| e / e0).collect();
    println!("damped energy / E0 every 100 steps: {r:?}");
    assert!(
        r.windows(2).all(|w| w[1] <= w[0] * (1.0 + 1e-4)),
        "monotone decay (to the Verlet error): {r:?}"
    );
    assert!(*r.last().unwrap() < 0.5, "it decays: {r:?}");
}

/// Two PMB blocks of size `n` (Δs = 1), the second 4 spacings beyond the first along x (their
/// nearest centres 5 apart, so no bond joins them), with contact on and no fracture.
fn two_blocks(n: [f64; 3]) -> Solid {
    Solid::new(&section(&format!(
        "spacing = 1.0\n\
         [[solid.geometry]]\nkind = \"box\"\nmin = [0.0, 0.0, 0.0]\nmax = [{a}, {b}, {c}]\n\
         [[solid.geometry]]\nkind = \"box\"\nmin = [{x0}, 0.0, 0.0]\nmax = [{x1}, {b}, {c}]\n\
         [solid.material]\nE = 1.0\nnu = 0.25\nrho = 1.0\ns0 = 1.0\nfracture = false\n\
         [solid.contact]\nenabled = true\n",
        a = n[0],
        b = n[1],
        c = n[2],
        x0 = n[0] + 4.0,
        x1 = 2.0 * n[0] + 4.0,
    )))
    .unwrap()
}

/// Contact (Macek & Silling): between two unbonded blocks it is zero while their nearest
/// particles are farther apart than r_c = Δs, and once closer it pushes them apart with equal
/// and opposite total forces.
#[test]
fn contact_is_zero_beyond_its_radius_and_equal_and_opposite_within() {
    // Particle centres 0.5..3.5 and 8.5..11.5 apart by 5 > δ + Δs/2 = 3.5: no bond joins them.
    let mut s = two_blocks([4.0, 4.0, 4.0]);
    let totals = |s: &mut Solid, shift: f64| {
        for c in 0..s.len() {
            let x = s.reference_position(c);
            let u = if x[0] > 6.0 {
                [-shift, 0.0, 0.0]
            } else {
                [0.0; 3]
            };
            s.set_state(c, u, [0.0; 3]);
        }
        s.evaluate_forces();
        let (mut a, mut b) = ([0.0f64; 3], [0.0f64; 3]);
        for c in 0..s.len() {
            let f = s.force_density(c);
            let side = if s.reference_position(c)[0] > 6.0 {
                &mut b
            } else {
                &mut a
            };
            for d in 0..3 {
                side[d] += f[d] * s.volume();
            }
        }
        (a, b)
    };
    // Nearest centres 1.6 apart (> r_c = 1): nothing.
    let (a, b) = totals(&mut s, 3.4);
    assert!(a.iter().chain(&b).all(|f| *f == 0.0), "{a:?} {b:?}");
    // 0.8 apart: repulsion, A pushed to -x, B to +x, equal and opposite.
    let (a, b) = totals(&mut s, 4.2);
    assert!(a[0] < 0.0 && b[0] > 0.0, "{a:?} {b:?}");
    for d in 0..3 {
        assert!(
            (a[d] + b[d]).abs() < 1e-12 * a[0].abs(),
            "equal and opposite: {a:?} {b:?}"
        );
    }
    // The law: a force density k_c ((r_c / |ζ|)^n - 1) dV per pair with k_c = 15 c0 (n = 1).
    // Only the 4 x 4 facing pairs are within r_c (the next ones are sqrt(0.8² + 1) apart), so
    // B feels 16 k_c (1/0.8 - 1) dV².
    let pair = 15.0 * s.constants().c0 * (1.0 / 0.8 - 1.0) * s.volume() * s.volume();
    assert!(
        (b[0] / (16.0 * pair) - 1.0).abs() < 1e-9,
        "{} vs 16 pairs {}",
        b[0],
        16.0 * pair
    );
}

/// The compact kernel hands its bond sums to the closing pass, which adds the contact forces
/// there; the half kernel's sums go through the force arrays with the contact added after.
/// Both ways give the same force densities (to the kernels' round-off, 1e-12) on two blocks
/// pressed together (each one's bonds stretched, contact between them), where the contact is
/// there to add (the test fails without it). Forces taken twice: the sums start from zero.
#[test]
fn the_compact_kernels_sums_take_the_contact_forces_as_the_force_arrays_do() {
    use solid_solver::PmbKernel;
    let mut s = [two_blocks([4.0, 4.0, 4.0]), two_blocks([4.0, 4.0, 4.0])];
    s[0].set_pmb_kernel(PmbKernel::Compact);
    s[1].set_pmb_kernel(PmbKernel::Half);
    for k in &mut s {
        for c in 0..k.len() {
            let x = k.reference_position(c);
            let u = if x[0] > 6.0 {
                [-4.2, 0.01 * (0.7 * x[1]).sin(), 0.0]
            } else {
                [0.0, 0.0, 0.01 * (0.9 * x[2]).cos()]
            };
            k.set_state(c, u, [0.0; 3]);
        }
        // Twice: the second pass must start from zeroed sums.
        k.evaluate_forces();
        k.evaluate_forces();
    }
    let (mut fmax, mut worst, mut facing) = (0.0f64, 0.0f64, 0.0f64);
    for c in 0..s[0].len() {
        let (a, b) = (s[0].force_density(c), s[1].force_density(c));
        for d in 0..3 {
            fmax = fmax.max(a[d].abs());
            worst = worst.max((a[d] - b[d]).abs());
        }
        if (3.0..9.0).contains(&s[0].reference_position(c)[0]) {
            facing = facing.max(a[0].abs());
        }
    }
    assert!(facing > 0.0, "the facing layers should feel the contact");
    assert!(
        worst <= 1e-12 * fmax,
        "compact against half: {worst:e} of {fmax:e}"
    );
}

/// Two identical free bars (12 x 3 x 3) meeting head-on: the contact force is a spring that
/// stores and returns the energy of the approach, and the contact (9 facing pairs, k_c = 15 c0) is
/// about 8 times stiffer than a bar (E A / L), so, as two equal elastic bars in a stiff impact
/// (the waves return to the contact face together), they part with the speed they met at
/// (restitution 1), less what the contact's compliance and the lateral modes leave in the bars:
/// 0.938 measured (two 4^3 cubes, whose contact is only 3 times stiffer than they are: 0.896).
/// Momentum is conserved throughout.
#[test]
fn blocks_meeting_head_on_part_with_their_approach_speed() {
    // Bars 12 x 3 x 3, centres 0.5..11.5 and 16.5..27.5: no bond joins them (5 > δ + Δs/2).
    let mut s = two_blocks([12.0, 3.0, 3.0]);
    let v0 = 0.05;
    let left: Vec<bool> = (0..s.len())
        .map(|c| s.reference_position(c)[0] < 14.0)
        .collect();
    for c in 0..s.len() {
        let v = if left[c] { v0 } else { -v0 };
        s.set_state(c, [0.0; 3], [v, 0.0, 0.0]);
    }
    let mean_vx = |s: &Solid, side: bool| {
        let (mut sum, mut n) = (0.0, 0.0);
        for c in (0..s.len()).filter(|&c| left[c] == side) {
            sum += s.velocity(c)[0];
            n += 1.0;
        }
        sum / n
    };
    let gap = |s: &Solid| {
        let edge = |side: bool, f: fn(f64, f64) -> f64, init: f64| {
            (0..s.len())
                .filter(|&c| left[c] == side)
                .map(|c| s.position(c)[0])
                .fold(init, f)
        };
        edge(false, f64::min, f64::INFINITY) - edge(true, f64::max, f64::NEG_INFINITY)
    };
    let dt = s.stable_dt();
    // Closing from 5 to r_c = 1 at 2 v0, the impact (a few 2 L / c), then apart again.
    let steps = ((4.0 / (2.0 * v0) + 120.0) / dt).ceil() as usize;
    let mut touched = false;
    for _ in 0..steps {
        s.advance(dt).unwrap();
        let momentum: f64 = (0..s.len()).map(|c| s.velocity(c)[0]).sum();
        assert!(momentum.abs() < 1e-9, "momentum {momentum}");
        touched |= gap(&s) < 1.0;
    }
    assert!(touched, "the blocks never met (gap {})", gap(&s));
    assert!(gap(&s) > 1.0, "still in contact: gap {}", gap(&s));
    let e = (mean_vx(&s, false) - mean_vx(&s, true)) / (2.0 * v0);
    println!("restitution {e}");
    assert!((e - 1.0).abs() < 0.1, "restitution {e}");
}

/// A bar 24 x 8 x 4 (Δs = 1, s0 = 0.01) held by two grips (`[[solid.boundary]]`, x < 2 fixed,
/// x > 22 pulled to +0.4 over t = 600), its middle third `neck` spacings narrower in y; returns
/// the time of the first broken bond and the x range of the particles damaged at that moment.
/// `no_fail` "" leaves the key out (the default).
fn pulled_bar(no_fail: &str, neck: usize) -> (f64, f64, f64) {
    let no_fail_line = if no_fail.is_empty() {
        String::new()
    } else {
        format!("no_fail = \"{no_fail}\"\n")
    };
    let sec = section(&format!(
        "spacing = 1.0\n\
         [[solid.geometry]]\nkind = \"box\"\nmin = [0.0, 0.0, 0.0]\nmax = [8.0, 8.0, 4.0]\n\
         [[solid.geometry]]\nkind = \"box\"\nmin = [8.0, {neck}.0, 0.0]\nmax = [16.0, 8.0, 4.0]\n\
         [[solid.geometry]]\nkind = \"box\"\nmin = [16.0, 0.0, 0.0]\nmax = [24.0, 8.0, 4.0]\n\
         [[solid.boundary]]\nmin = [-1.0, -1.0, -1.0]\nmax = [2.0, 9.0, 5.0]\n\
         displacement = [0.0, 0.0, 0.0]\n\
         [[solid.boundary]]\nmin = [22.0, -1.0, -1.0]\nmax = [25.0, 9.0, 5.0]\n\
         displacement = [0.4, 0.0, 0.0]\nramp_time = 600.0\n\
         [solid.material]\nE = 1.0\nnu = 0.25\nrho = 1.0\ns0 = 0.01\n{no_fail_line}\
         [solid.damping]\nglobal = 0.05\n"
    ));
    let mut s = Solid::new(&sec).unwrap();
    let dt = s.stable_dt();
    for _ in 0..(600.0 / dt) as usize {
        s.advance(dt).unwrap();
        if s.broken_total() > 0 {
            let x: Vec<f64> = (0..s.len())
                .filter(|&c| s.damage(c) > 0.0)
                .map(|c| s.reference_position(c)[0])
                .collect();
            let lo = x.iter().cloned().fold(f64::INFINITY, f64::min);
            let hi = x.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
            return (s.time(), lo, hi);
        }
    }
    panic!("no_fail = {no_fail}: nothing broke");
}

/// `[solid.material] no_fail`. A bar with a neck one spacing narrower (8 -> 7, 12.5 %) breaks
/// in the neck first under the default (the key left out). A uniform bar breaks first where the
/// protected zone ends, so each setting moves the first break: into the pulled grip itself with
/// `none` (a bond of a ghost particle breaks: the clamp tears by itself), one to two spacings
/// from the grip with `ghosts`, the narrowest zone that keeps the grip whole and so the default,
/// beyond one horizon (3) with `horizon`, and a little later each time (docs/solid.md,
/// "No-fail zone").
#[test]
fn the_no_fail_setting_moves_the_first_break_off_the_grip() {
    let (_, lo, hi) = pulled_bar("", 1);
    assert!(
        lo > 8.0 && hi < 16.0,
        "necked bar, default: first damage at x {lo}..{hi}"
    );
    let (t_none, _, hi_none) = pulled_bar("none", 0);
    let ghosts = pulled_bar("ghosts", 0);
    let (t_ghosts, _, hi_ghosts) = ghosts;
    let (t_horizon, _, hi_horizon) = pulled_bar("horizon", 0);
    // Leaving the key out is `ghosts`, to the bit.
    assert_eq!(pulled_bar("", 0), ghosts);
    // The pulled grip's ghost particles start at x = 22.5: with `none` one of them is damaged.
    assert!(hi_none > 22.0, "none: first damage up to x {hi_none}");
    assert!(
        hi_ghosts > 19.0 && hi_ghosts < 21.0,
        "ghosts: first damage up to x {hi_ghosts}"
    );
    assert!(
        hi_horizon < 19.0,
        "horizon: first damage up to x {hi_horizon}"
    );
    assert!(
        t_none < t_ghosts && t_ghosts < t_horizon,
        "{t_none} {t_ghosts} {t_horizon}"
    );
}
