//! IBM case files: the shipped configs load and build their bodies; each bad file in
//! configs/tests/ibm-*.toml is refused with the message it must produce; the `ibm-channel`
//! config runs to the Poiseuille profile between its IBM planes.

use fluid_solver::case::{grid_of, solver_from_case};
use fluid_solver::grid::Location;
use fluid_solver::ibm::Ibm;
use fluid_solver::schema::FluidCase;
use std::path::PathBuf;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

const BAD: &[(&str, &str)] = &[
    (
        "ibm-sphere-no-diameter.toml",
        "fluid.ibm.bodies[0].diameter = \"missing\": expected a diameter > 0 for kind = sphere",
    ),
    (
        "ibm-plane-oblique.toml",
        "fluid.ibm.bodies[0].normal = [0.0, 0.6, 0.8]: expected a coordinate direction such as [0, 0, -1]",
    ),
    (
        "ibm-zero-iterations.toml",
        "fluid.ibm.iterations = 0: expected an integer in 1..=20",
    ),
    ("ibm-unknown-key.toml", "unknown field `radius`"),
    (
        "ibm-translate-no-velocity.toml",
        "fluid.ibm.bodies[0].velocity = \"missing\": expected a velocity for motion = \"translate\"",
    ),
];

#[test]
fn bad_ibm_cases_are_refused_with_their_message() {
    for (file, msg) in BAD {
        let e = FluidCase::load(root().join("configs/tests").join(file))
            .expect_err(file)
            .to_string();
        assert!(
            e.contains(msg),
            "{file}: got\n{e}\nexpected to contain\n{msg}"
        );
    }
}

#[test]
fn ibm_configs_load_and_build_their_bodies() {
    for (name, bodies) in [("sphere-drag", 1), ("ibm-channel", 2)] {
        let dir = root().join("configs").join(name);
        let case = FluidCase::load(&dir).unwrap();
        let f = case.fluid.as_ref().unwrap();
        let grid = grid_of(f);
        let ibm = Ibm::from_section(f.ibm.as_ref().unwrap(), &grid, f.viscosity(), &dir)
            .unwrap()
            .unwrap();
        assert_eq!(ibm.bodies.len(), bodies, "{name}");
        assert!(!ibm.markers.is_empty());
    }
}

#[test]
fn no_bodies_means_no_ibm() {
    let s = fluid_solver::schema::ibm::IbmSection::default();
    let g = fluid_solver::grid::Grid::new([4; 3], [1.0; 3], [true; 3]);
    assert!(
        Ibm::from_section(&s, &g, 0.1, std::path::Path::new("."))
            .unwrap()
            .is_none()
    );
}

/// configs/ibm-channel: planes at z = 0.25 and 1.25, G = 1, nu = 0.1: u = 5 z'(1 - z') with
/// z' = z - 0.25. Without retraction the IBM wall sits about 0.3 dx inside the fluid, so the
/// profile is within a few percent (dx = 1/32), not exact.
#[test]
fn ibm_channel_config_gives_poiseuille() {
    let dir = root().join("configs/ibm-channel");
    let case = FluidCase::load(&dir).unwrap();
    let f = case.fluid.as_ref().unwrap();
    let mut solver = solver_from_case(&case).unwrap();
    let grid = solver.grid().clone();
    let nu = f.viscosity();
    let mut ibm = Ibm::from_section(f.ibm.as_ref().unwrap(), &grid, nu, &dir)
        .unwrap()
        .unwrap();
    for _ in 0..case.run.steps {
        solver.step(&mut ibm).unwrap();
    }
    let u = &solver.velocity().0[0];
    let umax = 1.0 / (8.0 * nu);
    let mut e: f64 = 0.0;
    for k in 0..grid.n[2] as isize {
        let z = grid.position(Location::FaceX, 0, 0, k)[2] - 0.25;
        if z > 0.0 && z < 1.0 {
            let exact = z * (1.0 - z) / (2.0 * nu);
            e = e.max((u.at(&grid, 0, 0, k) - exact).abs() / umax);
        }
    }
    println!("ibm-channel: max error {e:.4} of u_max");
    assert!(e < 0.08, "error {e}");
}
