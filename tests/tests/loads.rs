//! The load the solid receives, through the real fluid and solid libraries at the coupled
//! default settings (issue 9): the peridynamic solid's own markers (areas, volumes, frames,
//! surface offset) forced and probed by the fluid's immersed boundary.

use coupler_proto::messages::{Marker, Traction};
use e2e_tests::Case;
use fluid_solver::boundary::{Boundary, FaceBc};
use fluid_solver::field::{Field, Velocity};
use fluid_solver::grid::{Grid, Location};
use fluid_solver::ibm::{Ibm, sphere_drag};
use fluid_solver::probe;
use fluid_solver::probe::{WallGradient, WallPressure};
use fluid_solver::rk3::{Drive, Params, Solver};
use fluid_solver::schema::ibm::{IbmSection, LoadRule};
use solid_solver::Solid;

fn case(text: &str) -> Case {
    Case::from_toml_str(text, "loads.toml".as_ref()).unwrap()
}

fn solid_of(body: &str) -> Solid {
    let c = case(&format!("version = 1\n[solid]\n{body}"));
    Solid::new(c.solid.as_ref().unwrap()).unwrap()
}

fn params(nu: f64, drive: Drive) -> Params {
    Params {
        nu,
        drive,
        cfl: 0.5,
        dt_fixed: None,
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

/// The immersed boundary on external markers at the defaults of `[fluid.ibm]` (N_s, r, l and
/// the probe rules), as a coupled run builds it.
fn default_ibm(grid: &Grid, markers: &[Marker], nu: f64) -> Ibm {
    let s = IbmSection::default();
    let mut ibm = Ibm::with_markers(
        grid,
        markers,
        s.iterations as usize,
        s.retraction,
        s.probe_length,
        nu,
    );
    ibm.set_probe_rules(&s);
    ibm
}

/// Sum of the markers' loads (what a coupled solid receives) over the markers `pick` selects.
fn load(ibm: &Ibm, pick: impl Fn(&Marker) -> bool) -> [f64; 3] {
    sum_of(&ibm.markers, &ibm.tractions, pick)
}

/// Sum of `forces` over the markers `pick` selects.
fn sum_of(markers: &[Marker], forces: &[Traction], pick: impl Fn(&Marker) -> bool) -> [f64; 3] {
    let mut f = [0.0; 3];
    for (m, t) in markers.iter().zip(forces) {
        if pick(m) {
            for d in 0..3 {
                f[d] += t.force[d];
            }
        }
    }
    f
}

/// The probe rule's loads (t_h A_h) on the flow of `s`, whatever rule the forcing returns.
fn probed(ibm: &Ibm, s: &Solver) -> Vec<Traction> {
    let mut out = vec![Traction::default(); ibm.markers.len()];
    probe::probe_tractions(
        s.grid(),
        s.velocity(),
        s.pressure(),
        &ibm.markers,
        &ibm.probe(),
        false,
        &mut out,
    );
    out
}

/// Couette flow between two peridynamic slabs (the solid's own interface particles, areas and
/// frames; Δs = Δf; default r and N_s), H/dx 16 and 32, the lower material surface at six
/// sub-cell positions: the wall shear each slab receives (the default forcing rule) is within
/// 2 % of mu U / H, H the distance between the material surfaces, and the one the probe rule
/// reads on the same flow within 3 %.
#[test]
fn pd_slab_couette_wall_shear_within_two_percent() {
    for n in [16usize, 32] {
        for offset in [4.0, 4.1, 4.2, 4.3, 4.4, 4.5] {
            let dx = 1.0 / n as f64;
            let nz = n + 17;
            let grid = Grid::new(
                [2, 2, nz],
                [2.0 * dx, 2.0 * dx, nz as f64 * dx],
                [true, true, false],
            );
            let z_lo = (offset + 4.0) * dx;
            let z_hi = z_lo + 1.0;
            // Slabs four spacings thick, four or more cells clear of the channel walls (a slab
            // on a wall would share its load with the wall), wider than the periodic box so
            // that the particles inside it have whole families; the lattice origin puts the
            // surfaces at z_lo, z_hi.
            let mut solid = solid_of(&format!(
                "spacing = {dx}\norigin = [0.0, 0.0, {z_lo}]\n\
                 [[solid.geometry]]\nkind = \"box\"\nmin = [{a}, {a}, {l0}]\nmax = [{b}, {b}, {z_lo}]\n\
                 [[solid.geometry]]\nkind = \"box\"\nmin = [{a}, {a}, {z_hi}]\nmax = [{b}, {b}, {h1}]\n\
                 [solid.material]\nE = 1.0\nrho = 1.0\ns0 = 1.0\n\
                 [solid.interface]\nfluid_spacing = {dx}\n",
                a = -4.0 * dx,
                b = 6.0 * dx,
                l0 = z_lo - 4.0 * dx,
                h1 = z_hi + 4.0 * dx,
            ));
            for c in 0..solid.len() {
                if solid.reference_position(c)[2] > z_hi - 1e-9 {
                    solid.set_state(c, [0.0; 3], [1.0, 0.0, 0.0]);
                }
            }
            let mut all = Vec::new();
            solid.interface_markers(&mut all);
            let inside = |x: f64| (-1e-9..2.0 * dx - 1e-9).contains(&x);
            let markers: Vec<Marker> = all
                .into_iter()
                .filter(|m| inside(m.position[0]) && inside(m.position[1]))
                .collect();
            // Both faces of each slab: its interior is fluid, which a leaky forcing lets
            // move; the slab's load is what its two faces take together.
            assert_eq!(markers.len(), 16, "four markers a face");
            let area: f64 = markers.iter().map(|m| m.area).sum();
            assert!(
                (area - 4.0 * grid.l[0] * grid.l[1]).abs() < 1e-12,
                "A_h {area}"
            );
            let gap_face = |m: &Marker| {
                (m.normal[2] < -0.99 && m.position[2] < z_lo && m.position[2] > z_lo - dx)
                    || (m.normal[2] > 0.99 && m.position[2] > z_hi && m.position[2] < z_hi + dx)
            };
            assert_eq!(markers.iter().filter(|m| gap_face(m)).count(), 8);
            let nu = 1.0;
            let mut ibm = default_ibm(&grid, &markers, nu);
            let bc = Boundary::new([
                [FaceBc::Periodic; 2],
                [FaceBc::Periodic; 2],
                [
                    FaceBc::Wall { velocity: [0.0; 3] },
                    FaceBc::Wall {
                        velocity: [1.0, 0.0, 0.0],
                    },
                ],
            ]);
            let mut s = Solver::new(grid.clone(), bc, params(nu, Drive::None)).unwrap();
            let mut vel = Velocity::zeros(&grid);
            for k in 0..nz as isize {
                for j in 0..2 {
                    for i in 0..2 {
                        let z = grid.position(Location::FaceX, i, j, k)[2];
                        vel.0[0].data[grid.idx(i, j, k)] = (z - z_lo).clamp(0.0, 1.0);
                    }
                }
            }
            s.set_state(vel, Field::zeros(&grid, Location::Center));
            while s.time() < 0.6 {
                s.step(&mut ibm).unwrap();
            }
            let per_area = grid.l[0] * grid.l[1];
            let lower = load(&ibm, |m| m.position[2] < z_lo)[0] / per_area;
            let upper = -load(&ibm, |m| m.position[2] > z_hi)[0] / per_area;
            // The probes of the faces that bound the gap.
            let p = probed(&ibm, &s);
            let pick = |m: &Marker, lo: bool| gap_face(m) && (m.position[2] < z_lo) == lo;
            let p_lower = sum_of(&ibm.markers, &p, |m| pick(m, true))[0] / per_area;
            let p_upper = -sum_of(&ibm.markers, &p, |m| pick(m, false))[0] / per_area;
            println!(
                "H/dx {n}, surface at {offset} dx: wall shear received {lower:.5} / {upper:.5}, probes {p_lower:.5} / {p_upper:.5}"
            );
            // The 2 % for what the solid receives; the probe rule, not the default,
            // within 3 %.
            for (tau, tol) in [
                (lower, 0.02),
                (upper, 0.02),
                (p_lower, 0.03),
                (p_upper, 0.03),
            ] {
                assert!(
                    (tau - 1.0).abs() < tol,
                    "H/dx {n}, offset {offset}: wall shear {tau} (exact 1, tolerance {tol})"
                );
            }
        }
    }
}

/// A peridynamic block (16^3 particles) at rest in fluid at rest under gravity, through the
/// coupled set-up (`[coupling] gravity`): the total force the solid feels, the fluid's probe
/// loads plus its weight, is (rho_s - rho_f) V_s g, to round-off.
#[test]
fn a_block_at_rest_feels_its_weight_less_its_buoyancy() {
    let n = 32;
    let dx = 1.0 / n as f64;
    let (lo, hi) = (8.0 * dx, 24.0 * dx);
    let c = case(&format!(
        "version = 1\n\
         [fluid]\nre = 10.0\nthreads = 1\n\
         [fluid.grid]\nn = [{n}, {n}, {n}]\nl = [1.0, 1.0, 1.0]\n\
         [fluid.bc]\nx_lo = {{ type = \"wall\" }}\nx_hi = {{ type = \"wall\" }}\n\
         y_lo = {{ type = \"wall\" }}\ny_hi = {{ type = \"wall\" }}\n\
         z_lo = {{ type = \"wall\" }}\nz_hi = {{ type = \"wall\" }}\n\
         [fluid.time]\ndt = 1e-3\n\
         [solid]\nspacing = {dx}\nthreads = 1\n\
         [[solid.geometry]]\nkind = \"box\"\nmin = [{lo}, {lo}, {lo}]\nmax = [{hi}, {hi}, {hi}]\n\
         [solid.material]\nE = 1.0\nrho = 3.0\ns0 = 1.0\n\
         [solid.interface]\nfluid_spacing = {dx}\n\
         [coupling]\ngravity = [0.5, 0.0, -2.0]\n"
    ));
    let fc = c.solid_unread();
    let mut fluid = fluid_solver::case::solver_from_case(&fc).unwrap();
    let mut ibm = fluid_solver::coupled::coupled_ibm(&fc, fluid.grid());
    let facts = fluid_solver::schema::fluid_facts(c.fluid.as_ref().unwrap());
    let mut solid =
        solid_solver::coupled::coupled_solid(&c.fluid_unread(), ".".as_ref(), &facts).unwrap();
    // Held at rest (the coupled run's fixed phase): its markers do not accelerate.
    solid.set_fixed(true);
    let mut markers = Vec::new();
    solid.interface_markers(&mut markers);
    ibm.set_markers(fluid.grid(), &markers);
    fluid.step(&mut ibm).unwrap();
    solid.set_external_forces(&ibm.tractions);
    solid.evaluate_forces();
    let dv = solid.volume();
    let total: [f64; 3] = std::array::from_fn(|d| {
        (0..solid.len())
            .map(|p| solid.force_density(p)[d] * dv)
            .sum()
    });
    let v_s = solid.len() as f64 * dv;
    let g = c.coupling.as_ref().unwrap().gravity;
    let want: [f64; 3] = std::array::from_fn(|d| (3.0 - 1.0) * v_s * g[d]);
    let buoyancy: [f64; 3] = std::array::from_fn(|d| load(&ibm, |_| true)[d]);
    println!("total {total:?}, (rho_s - rho_f) V g = {want:?}, fluid's part {buoyancy:?}");
    let size = (want[0] * want[0] + want[2] * want[2]).sqrt();
    // Exact for a linear pressure (the issue asks 1 %): the pressure acts at each particle's
    // pressure point on its face vector.
    for d in 0..3 {
        assert!(
            (total[d] - want[d]).abs() < 1e-9 * size,
            "component {d}: {} vs {}",
            total[d],
            want[d]
        );
    }
}

/// A peridynamic sphere (D/dx 16) held fixed in a triply periodic box, Stokes flow driven by a
/// mean pressure gradient G, and the sphere's probes with and without the linear part G . x of
/// the pressure.
fn periodic_box_sphere() -> (Grid, Solid, Ibm, Solver) {
    let n = 32;
    let dx = 1.0 / n as f64;
    let grid = Grid::new([n; 3], [1.0; 3], [true; 3]);
    let mut solid = solid_of(&format!(
        "spacing = {dx}\n[[solid.geometry]]\nkind = \"sphere\"\ncentre = [0.5, 0.5, 0.5]\n\
         radius = {r}\n[solid.material]\nE = 1.0\nrho = 1.0\ns0 = 1.0\n\
         [solid.interface]\nfluid_spacing = {dx}\n",
        r = 8.0 * dx
    ));
    let mut markers = Vec::new();
    solid.interface_markers(&mut markers);
    let nu = 10.0;
    let ibm = default_ibm(&grid, &markers, nu);
    let bc = Boundary::new([[FaceBc::Periodic; 2]; 3]);
    // f = 1: the driving force per unit volume, G = -f e_x.
    let s = Solver::new(
        grid.clone(),
        bc,
        params(nu, Drive::PressureGradient([1.0, 0.0, 0.0])),
    )
    .unwrap();
    (grid, solid, ibm, s)
}

/// A body moving with the drive's acceleration feels -G V_s = f V_s, by either rule. Fluid and
/// sphere move together with the drive's acceleration a = f (the periodic pressure and the
/// shear zero, the wall balance dp/dn = -a . n = G . n):
/// - probe rule: the sphere feels only the linear pressure G . x, exactly: the pressure on each
///   particle's face vector a_h is carried from the probe's root to its pressure point (half
///   the sum of its open faces), which makes a linear pressure's load exact face by face. (Read
///   at the roots instead, it was 0.945 of f V_s: on a staircase sphere the roots lie inside
///   the faces by about (1 - |n_x|) Δs / 2.)
/// - forcing rule (the default): no slip, so no forcing; the whole load is the inertia of the
///   fluid inside the body, rho_f V_s a, which the coupled solid adds.
#[test]
fn the_mean_pressure_gradient_reaches_the_solid() {
    let (grid, mut solid, mut ibm, _) = periodic_box_sphere();
    let f = [1.0, 0.0, 0.0];
    let u0 = 0.3;
    let mut markers = ibm.markers.clone();
    for m in markers.iter_mut() {
        m.velocity = [u0, 0.0, 0.0];
        m.acceleration = f;
    }
    ibm.set_markers(&grid, &markers);
    let mut vel = Velocity::zeros(&grid);
    vel.0[0].data.iter_mut().for_each(|u| *u = u0);
    let p = Field::zeros(&grid, Location::Center);
    ibm.mean_pressure_gradient = f.map(|x| -x);
    let v_s = solid.len() as f64 * solid.volume();
    // Probe rule.
    ibm.load_rule = LoadRule::Probes;
    ibm.evaluate_loads(&grid, &vel, &p, 0.0, 1.0);
    let probes = load(&ibm, |_| true);
    // Forcing rule: one forced substep (no slip: no forcing), then the solid, accelerating at
    // a = f (rho_s = 1, pushed by f dV on every particle), adds rho_f a dV.
    ibm.load_rule = LoadRule::Forcing;
    ibm.force_substep(&grid, &mut vel, 0.1);
    ibm.evaluate_loads(&grid, &vel, &p, 0.0, 1.0);
    let push: Vec<Traction> = (0..solid.len())
        .map(|c| Traction {
            force: f.map(|x| x * solid.volume()),
            id: c as u64,
            ..Default::default()
        })
        .collect();
    solid.set_fluid_inertia(1.0);
    solid.set_external_forces(&push);
    solid.evaluate_forces();
    solid.set_external_forces(&ibm.tractions);
    let forcing = solid.external_load();
    println!("load: probes {probes:?}, forcing + inertia {forcing:?}; f V_s {v_s:.6}");
    for with in [probes, forcing] {
        assert!((with[0] - v_s).abs() < 1e-9 * v_s, "{} vs {v_s}", with[0]);
        assert!(with[1].abs() < 1e-3 * v_s && with[2].abs() < 1e-3 * v_s);
    }
}

/// A coupled solid's markers report the mean velocity and acceleration over the last step: a
/// free block under a uniform body force b (rho_s = 2, so a = b / 2), from rest, after steps
/// of dt and 2 dt reports (X(3 dt) - X(dt)) / (2 dt) = 2 a dt and a, exactly (constant
/// acceleration is integrated exactly); held fixed, it reports zeros again.
#[test]
fn markers_report_the_mean_motion_over_the_last_step() {
    let mut solid = solid_of(
        "spacing = 0.1\n[[solid.geometry]]\nkind = \"box\"\nmin = [0.0, 0.0, 0.0]\n\
         max = [0.4, 0.4, 0.4]\n[solid.material]\nE = 1.0\nrho = 2.0\ns0 = 1.0\n\
         [solid.loads]\nbody_force = [0.0, 0.0, -4.0]\n",
    );
    solid.track_step_means();
    let dt = 0.5 * solid.stable_dt();
    solid.advance(dt).unwrap();
    solid.advance(2.0 * dt).unwrap();
    let mut markers = Vec::new();
    solid.interface_markers(&mut markers);
    assert!(!markers.is_empty());
    for m in &markers {
        let want_v = -2.0 * 2.0 * dt;
        assert!(
            (m.velocity[2] - want_v).abs() < 1e-9 * want_v.abs(),
            "{:?}",
            m.velocity
        );
        assert!(
            (m.acceleration[2] + 2.0).abs() < 1e-9,
            "{:?}",
            m.acceleration
        );
        assert!(m.velocity[0].abs() < 1e-12 && m.acceleration[1].abs() < 1e-9);
    }
    solid.set_fixed(true);
    solid.interface_markers(&mut markers);
    assert!(
        markers
            .iter()
            .all(|m| m.velocity == [0.0; 3] && m.acceleration == [0.0; 3])
    );
}

/// At steady state the fluid's momentum balance gives the load on the sphere, -G V_box; what
/// the solid receives (the forcing rule) is within 3 % of it. The probe rule, on the same flow,
/// gives 0.855 of it (docs/ibm.md: its curvature error on a body 16 cells across).
#[test]
fn pd_sphere_in_a_periodic_box_carries_the_mean_pressure_gradient() {
    let (_, solid, mut ibm, mut s) = periodic_box_sphere();
    let mut last = 0.0;
    let mut steps = 0;
    loop {
        s.step(&mut ibm).unwrap();
        steps += 1;
        let fx = load(&ibm, |_| true)[0];
        if steps % 50 == 0 {
            if ((fx - last) / fx).abs() < 1e-4 {
                break;
            }
            last = fx;
        }
        assert!(steps < 20_000, "no steady state");
    }
    let v_s = solid.len() as f64 * solid.volume();
    let want = 1.0;
    let received = load(&ibm, |_| true)[0];
    let probes = sum_of(&ibm.markers, &probed(&ibm, &s), |_| true)[0];
    let forcing = ibm.loads[0].force_forcing[0];
    println!(
        "steps {steps}: received {received:.5}, probes {probes:.5}, forcing {forcing:.5}, G V_box {want:.5}, G V_s {v_s:.5}"
    );
    assert!(
        (forcing - want).abs() < 0.003 * want,
        "forcing {forcing} vs {want}"
    );
    assert!(
        (received - want).abs() < 0.03 * want,
        "received load {received} vs {want}"
    );
}

/// The drag of a peridynamic sphere held fixed in uniform flow, each way, as drag coefficients.
struct PdSphereDrag {
    /// What the solid receives at the coupled defaults (the forcing rule).
    received: f64,
    /// The probe rule's load on the same flow.
    probe: f64,
    /// The forcing integral.
    forcing: f64,
}

/// Uniform flow (Re 20) past a peridynamic sphere held fixed, with the coupled defaults, at
/// D/dx `res` and Δs / Δf `ds_over_df`.
fn pd_sphere_drag(res: usize, ds_over_df: f64) -> PdSphereDrag {
    pd_sphere_drag_with(res, ds_over_df, |_, _| {})
}

/// [`pd_sphere_drag`] with `edit` applied to the markers and the forcing before the run.
fn pd_sphere_drag_with(
    res: usize,
    ds_over_df: f64,
    edit: impl Fn(&mut Vec<Marker>, &mut Ibm),
) -> PdSphereDrag {
    let re = 20.0;
    let o = sphere_drag::Options {
        threads: 2,
        ..Default::default()
    };
    let (mut s, centre) = sphere_drag::uniform_flow(re, res, 1.0, &o).unwrap();
    let grid = s.grid().clone();
    let dx = grid.d[0];
    let ds = ds_over_df * dx;
    // The lattice origin puts a site at the centre.
    let origin = centre.map(|c| c - 0.5 * ds);
    let mut solid = solid_of(&format!(
        "spacing = {ds}\norigin = {origin:?}\n[[solid.geometry]]\nkind = \"sphere\"\n\
         centre = {centre:?}\nradius = 0.5\n[solid.material]\nE = 1.0\nrho = 1.0\ns0 = 1.0\n\
         [solid.interface]\nfluid_spacing = {dx}\n"
    ));
    let mut markers = Vec::new();
    solid.interface_markers(&mut markers);
    let mut ibm = default_ibm(&grid, &[], 1.0 / re);
    edit(&mut markers, &mut ibm);
    ibm.set_markers(&grid, &markers);
    sphere_drag::run_to_steady(&mut s, &mut ibm, 1e-3, 20.0).unwrap();
    let received = load(&ibm, |_| true)[0];
    // The probe rule on the same flow.
    let probe_drag = sum_of(&ibm.markers, &probed(&ibm, &s), |_| true)[0];
    let forcing = ibm.loads[0].force_forcing[0];
    let q = 0.5 * std::f64::consts::PI / 4.0;
    println!(
        "PD sphere Re 20 D/dx {res} ds/df {ds_over_df}: markers {}, Cd received {:.4}, probes {:.4}, forcing {:.4}; received / forcing {:.6}, probes / forcing {:.4}",
        markers.len(),
        received / q,
        probe_drag / q,
        forcing / q,
        received / forcing,
        probe_drag / forcing
    );
    PdSphereDrag {
        received: received / q,
        probe: probe_drag / q,
        forcing: forcing / q,
    }
}

/// A peridynamic sphere held fixed in uniform flow at Re 20, D/dx 8 and 12, coupled defaults:
/// - the load the solid receives is the forcing integral (to round-off: the forcing rule);
/// - that drag, corrected for the 10 x 5 x 5 D domain (the factor 0.9326 that
///   `fluid-solver validate sphere-drag` measured at D/dx 16), is within 6 % (D/dx 8) and 4.5 %
///   (D/dx 12) of the reference band 2.61-2.72 (measured 5.3 % and 3.9%: docs/ibm.md), and
///   nearer at D/dx 12;
/// - the forcing does not depend on Δs / Δf (within 1 % at 1 and 1.25: the spreading volume is
///   a shell of the fluid's spacing);
/// - the probe rule, on the same flows, comes nearer the forcing as D/dx rises (0.70, 0.81:
///   issue 9's 0.93 is not met by the probes, which is why they are not the default).
#[test]
fn pd_sphere_drag_received_forcing_and_spacing_ratio() {
    let d8 = pd_sphere_drag(8, 1.0);
    let d12 = pd_sphere_drag(12, 1.0);
    let d8b = pd_sphere_drag(8, 1.25);
    for d in [&d8, &d12, &d8b] {
        assert!(
            ((d.received - d.forcing) / d.forcing).abs() < 1e-9,
            "received {} vs forcing {}",
            d.received,
            d.forcing
        );
    }
    let band = fluid_solver::ibm::reference::sphere_cd_band(20.0);
    let error =
        |d: &PdSphereDrag| fluid_solver::ibm::reference::band_error(d.received * 0.9326, band);
    let (e8, e12) = (error(&d8), error(&d12));
    println!("received Cd, corrected, against {band:?}: D/dx 8 {e8:.4}, 12 {e12:.4}");
    assert!(e8 < 0.06 && e12 < 0.045 && e12 < e8, "{e8} {e12}");
    assert!(
        ((d8b.forcing - d8.forcing) / d8.forcing).abs() < 0.01,
        "forcing drag at ds/df 1.25: {} vs {}",
        d8b.forcing,
        d8.forcing
    );
    let (r8, r12) = (d8.probe / d8.forcing, d12.probe / d12.forcing);
    assert!(
        r12 > r8 && r8 > 0.5,
        "probe / forcing does not rise with D/dx: {r8} {r12}"
    );
}

/// The flow of the periodic-box test probed two ways: with the peridynamic sphere's markers
/// that forced it, and with a rigid sphere's (Fibonacci markers on the smooth sphere of the
/// particles' volume). Prints; not a check.
#[test]
#[ignore]
fn explore_pd_and_rigid_probes_on_one_flow() {
    use fluid_solver::ibm::body::{Motion, RigidBody, Shape};
    let (grid, solid, mut ibm, mut s) = periodic_box_sphere();
    let nu = ibm.mu;
    for _ in 0..2000 {
        s.step(&mut ibm).unwrap();
    }
    let d_v = (6.0 * solid.len() as f64 * solid.volume() / std::f64::consts::PI).cbrt();
    let report = |name: &str, ibm: &mut Ibm| {
        ibm.load_rule = LoadRule::Probes;
        for (g, p) in [
            (WallGradient::Quadratic, WallPressure::Viscous),
            (WallGradient::Quadratic, WallPressure::Extrapolated),
            (WallGradient::Tip, WallPressure::Spec),
        ] {
            ibm.wall_gradient = g;
            ibm.wall_pressure = p;
            ibm.mean_pressure_gradient = [-1.0, 0.0, 0.0];
            ibm.evaluate_loads(&grid, s.velocity(), s.pressure(), s.time(), 1.0);
            let (mut fp, mut fv) = (0.0, 0.0);
            for (m, t) in ibm.markers.iter().zip(&ibm.tractions) {
                fp -= t.pressure * m.area_vector[0];
                fv += t.force[0] + t.pressure * m.area_vector[0];
            }
            println!(
                "{name} {g:?}/{p:?}: total {:.4} (pressure {fp:.4}, viscous {fv:.4}), forcing {:.4}",
                fp + fv,
                ibm.loads[0].force_forcing[0]
            );
        }
    };
    println!("t = {}, D_v = {d_v}", s.time());
    report("PD", &mut ibm);
    for l in [2.5, 3.0, 4.0] {
        ibm.probe_length = l * grid.d[0];
        report(&format!("PD l {l}"), &mut ibm);
    }
    for r in [0.3, 0.0] {
        let body = RigidBody::new(
            "sphere".into(),
            Shape::Sphere { diameter: d_v },
            [0.5; 3],
            Motion::Fixed,
            [0.0; 3],
            &grid,
            r,
        );
        let mut rigid = Ibm::with_bodies(&grid, vec![body], 2, r, 2.0, nu);
        report(&format!("rigid r {r}"), &mut rigid);
    }
}

/// Variants of the PD sphere at Re 20, D/dx 8, to find what the probes' deficit comes from
/// (prints; not a check): N_s 4; equal spreading volumes; markers at the smooth surface (the
/// surface offset folded into the position).
#[test]
#[ignore]
fn explore_pd_sphere_variants() {
    let _ = pd_sphere_drag_with(8, 1.0, |_, _| {});
    let _ = pd_sphere_drag_with(8, 1.0, |_, ibm| ibm.iterations = 4);
    let _ = pd_sphere_drag_with(8, 1.0, |m, _| {
        let forced: Vec<&Marker> = m.iter().filter(|x| x.area > 0.0).collect();
        let mean = forced.iter().map(|x| x.volume).sum::<f64>() / forced.len() as f64;
        for x in m.iter_mut() {
            if x.area > 0.0 {
                x.volume = mean;
            }
        }
    });
    let _ = pd_sphere_drag_with(8, 1.0, |m, _| m.retain(|x| x.area > 0.0));
    // Radial normals (the sphere's centre is the one of the case), root on the same surface.
    let radial = |m: &mut Vec<Marker>, vec_area: bool, normals: bool| {
        for x in m.iter_mut() {
            let c = [3.0, 2.5, 2.5];
            let root: [f64; 3] =
                std::array::from_fn(|d| x.position[d] - x.surface_offset * x.normal[d]);
            let r: [f64; 3] = std::array::from_fn(|d| root[d] - c[d]);
            let len = (r[0] * r[0] + r[1] * r[1] + r[2] * r[2]).sqrt();
            if normals {
                x.normal = r.map(|v| -v / len);
                x.position = root;
                x.surface_offset = 0.0;
            }
            if vec_area {
                x.area_vector = x.normal.map(|v| -v * x.area);
            }
        }
    };
    let _ = pd_sphere_drag_with(8, 1.0, |m, _| radial(m, true, false));
    let _ = pd_sphere_drag_with(8, 1.0, |m, _| radial(m, false, true));
    let _ = pd_sphere_drag_with(8, 1.0, |m, _| radial(m, true, true));
}
