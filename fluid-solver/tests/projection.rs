//! After a projection the discrete divergence is at round-off, for every pressure pair the
//! face conditions produce (PP, NN, DD, ND, DN in each axis), at odd and prime sizes.

use fluid_solver::boundary::{Boundary, FaceBc};
use fluid_solver::grid::Grid;
use fluid_solver::rk3::{Drive, Params, Solver};
use fluid_solver::rng::SplitMix64;

fn params() -> Params {
    Params {
        nu: 0.01,
        drive: Drive::None,
        cfl: 0.5,
        dt_fixed: None,
        dt_max: 1.0,
        dt_every: 1,
        dt_min: 1e-12,
        div_tol: 1e-10,
        u_ref: 1.0,
        check_every: 1,
        threads: 2,
        implicit: false,
    }
}

/// Face pairs giving each pressure pair (lower, upper).
fn faces(kind: &str) -> [FaceBc; 2] {
    let wall = FaceBc::Wall { velocity: [0.0; 3] };
    let inflow = FaceBc::Inflow {
        velocity: [0.3, -0.2, 0.5],
    };
    match kind {
        "PP" => [FaceBc::Periodic; 2],
        "NN" => [wall, FaceBc::FreeSlip],
        "DD" => [FaceBc::Outflow, FaceBc::Outflow],
        "ND" => [inflow, FaceBc::Outflow],
        "DN" => [FaceBc::Outflow, inflow],
        _ => unreachable!(),
    }
}

fn project_random(n: [usize; 3], kinds: [&str; 3]) -> f64 {
    let bc = Boundary::new(kinds.map(faces));
    let grid = Grid::new(n, [1.0, 0.9, 1.2], bc.periodic());
    let mut s = Solver::new(grid.clone(), bc, params()).unwrap();
    let mut rng = SplitMix64::new(7);
    let mut vel = s.velocity().clone();
    for f in vel.0.iter_mut() {
        for v in f.data.iter_mut() {
            *v = rng.uniform() - 0.5;
        }
    }
    let p = s.pressure().clone();
    s.set_state(vel, p);
    s.project();
    s.divergence()
}

#[test]
fn divergence_at_round_off_after_projection_for_every_pair() {
    let kinds = ["PP", "NN", "DD", "ND", "DN"];
    for (a, &kx) in kinds.iter().enumerate() {
        for &kz in &kinds {
            let ky = kinds[(a + 2) % 5];
            for n in [[7, 5, 11], [13, 6, 3]] {
                let d = project_random(n, [kx, ky, kz]);
                assert!(d < 1e-12, "{n:?} {kx}{ky}{kz}: max|div u| dx / U = {d:e}");
            }
        }
    }
}
