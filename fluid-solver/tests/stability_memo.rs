//! The remembered stability limit is the grid's, before and after a step (never stale).

use fluid_solver::Solver;
use fluid_solver::bench::channel_section;
use fluid_solver::case::solver_from_section;
use fluid_solver::forcing::NoForcing;

#[test]
fn the_remembered_stability_limit_follows_the_velocity() {
    let f = channel_section([16, 8, 12], 1);
    let mut s = solver_from_section(&f, 1).unwrap();
    // A few steps so that the flow changes from one step to the next.
    for _ in 0..3 {
        s.step(&mut NoForcing).unwrap();
    }
    for _ in 0..3 {
        let memo = s.stability_memo();
        assert_eq!(memo, s.stability(), "the memo is the scan's");
        assert_eq!(s.stability_memo(), memo, "asked twice, one answer");
        let dt = 0.5 * Solver::dt_at_cfl(0.5, memo.0, memo.1);
        s.step_dt(dt, &mut NoForcing).unwrap();
        let fresh = s.stability();
        assert_ne!(fresh.0, memo.0, "the rate should change over a step");
        assert_eq!(
            s.stability_memo(),
            fresh,
            "the memo after a step is the new velocity's"
        );
    }
}
