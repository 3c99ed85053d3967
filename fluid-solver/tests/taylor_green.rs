//! Taylor-Green vortex: second order in space and in space-time (dt proportional to dx); in
//! time, third order for the velocity and second for the pressure at its time level, periodic,
//! between free-slip planes and between no-slip walls (see `validate::validate_taylor_green`).

use fluid_solver::validate::{
    TimeCase, fitted_order, taylor_green_joint, taylor_green_space, time_orders, time_series,
};

#[test]
fn second_order_in_space() {
    let rows = taylor_green_space(&[16, 32, 64], 0.05, 0.5, 100);
    let h: Vec<f64> = rows.iter().map(|r| 1.0 / r.n[0] as f64).collect();
    let e: Vec<f64> = rows.iter().map(|r| r.error).collect();
    let o = fitted_order(&h, &e);
    assert!((o - 2.0).abs() <= 0.1, "order {o}, errors {e:?}");
}

#[test]
fn second_order_in_space_and_time_together() {
    let rows = taylor_green_joint(&[16, 32, 64], 0.05, 0.5, 5);
    let h: Vec<f64> = rows.iter().map(|r| 1.0 / r.n[0] as f64).collect();
    let e: Vec<f64> = rows.iter().map(|r| r.error).collect();
    let o = fitted_order(&h, &e);
    assert!((o - 2.0).abs() <= 0.1, "order {o}, errors {e:?}");
}

/// The velocity is third order in time with no-slip walls as in a periodic box: the scheme is
/// fully explicit, so each substep with its exact projection is Wray's RK3 on the projected
/// ODE (no splitting error; see `validate::validate_taylor_green`). Against fine-dt runs on
/// the same 16 x 16 grid; the errors (1e-3 .. 1e-5) are far above round-off.
#[test]
fn velocity_third_order_in_time_with_walls_and_periodic() {
    for case in [TimeCase::Walls, TimeCase::FreeSlip, TimeCase::Periodic] {
        let rows = time_series(case, 16, 0.05, 1.0, &[10, 20, 40], 320);
        let [ou, _, opl] = time_orders(&rows);
        assert!(
            (ou - 3.0).abs() <= 0.1,
            "{case:?}: velocity order {ou}, {rows:?}"
        );
        // The pressure is the last substep's multiplier, second order at t_{n+1} - dt / 6.
        // With walls the ratios approach 4 from above (4.6, 4.3 at 10..40 steps), so only
        // the clean layouts are held to 2 +- 0.1; walls to [1.9, 2.3].
        let hi = if case == TimeCase::Walls { 2.3 } else { 2.1 };
        assert!(
            (1.9..=hi).contains(&opl),
            "{case:?}: pressure order {opl} at its level, {rows:?}"
        );
    }
}

/// The stored pressure as a value at t_{n+1} is only first order (it lives at t - dt / 6):
/// a check that the level test above measures what it claims.
#[test]
fn pressure_first_order_against_the_step_end() {
    let rows = time_series(TimeCase::Periodic, 16, 0.05, 1.0, &[10, 20, 40], 320);
    let [_, op, _] = time_orders(&rows);
    assert!((op - 1.0).abs() <= 0.15, "order {op}, {rows:?}");
}
