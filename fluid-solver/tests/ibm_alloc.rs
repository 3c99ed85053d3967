//! The immersed boundary allocates nothing per step: forcing substeps, marker motion and probe
//! evaluation run on scratch built at set-up (STYLE §1).

use fluid_solver::field::{Field, Velocity};
use fluid_solver::forcing::{Forcing, StepEnd, SubstepInfo};
use fluid_solver::grid::{Grid, Location};
use fluid_solver::ibm::Ibm;
use fluid_solver::ibm::body::{Motion, RigidBody, Shape};

#[global_allocator]
static GLOBAL: coupler_proto::alloc_count::Counting = coupler_proto::alloc_count::Counting;

#[test]
fn a_forced_step_allocates_nothing() {
    let g = Grid::new([24, 24, 24], [1.0; 3], [true, true, false]);
    let moving = RigidBody::new(
        "moving".into(),
        Shape::Sphere { diameter: 0.3 },
        [0.3, 0.5, 0.5],
        Motion::Translate([0.2, 0.0, 0.0]),
        [0.0; 3],
        &g,
        0.3,
    );
    let fixed = RigidBody::new(
        "fixed".into(),
        Shape::Cylinder {
            diameter: 0.2,
            axis: 1,
        },
        [0.7, 0.5, 0.5],
        Motion::Fixed,
        [0.0; 3],
        &g,
        0.3,
    );
    let mut ibm = Ibm::with_bodies(&g, vec![moving, fixed], 2, 0.3, 2.0, 0.01);
    // Sequential: rayon's first use allocates its thread pool, which is set-up, not a step.
    ibm.parallel = false;
    // The set-up's stencils were built in parallel, which started rayon's pool; its workers
    // allocate as they start, on their own threads, and on a loaded machine they may start
    // only after the counted steps have begun (CI counted 2: 1520 and 2304 bytes on a worker's
    // thread). A job on every worker waits until all have started.
    rayon::broadcast(|_| ());
    let mut vel = Velocity::zeros(&g);
    let p = Field::zeros(&g, Location::Center);
    let dt = 0.01;
    let gammas = [8.0 / 15.0, 2.0 / 15.0, 1.0 / 3.0];
    let step = |ibm: &mut Ibm, vel: &mut Velocity, n: u64| {
        for (r, gamma) in gammas.iter().enumerate() {
            let info = SubstepInfo {
                step: n,
                substep: r + 1,
                time: n as f64 * dt,
                dt,
                gamma_dt: gamma * dt,
            };
            ibm.apply(&g, vel, &info);
        }
        let end = StepEnd {
            time: (n + 1) as f64 * dt,
            dt,
            drive_force: [0.0; 3],
        };
        ibm.end_of_step(&g, vel, &p, &end);
    };
    step(&mut ibm, &mut vel, 0);
    let before = coupler_proto::alloc_count::allocations();
    for n in 1..4 {
        step(&mut ibm, &mut vel, n);
    }
    let after = coupler_proto::alloc_count::allocations();
    assert_eq!(after - before, 0, "allocations during three forced steps");
    assert!(ibm.loads[0].force_forcing[0].is_finite());
}
