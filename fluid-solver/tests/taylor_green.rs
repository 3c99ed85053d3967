//! Taylor-Green vortex: second order in space and in space-time (dt proportional to dx), and at
//! least second order in time (the periodic box keeps RK3's third order, see `validate`).

use fluid_solver::validate::{
    fitted_order, taylor_green_joint, taylor_green_space, taylor_green_time,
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

#[test]
fn at_least_second_order_in_time() {
    let rows = taylor_green_time(16, 0.05, 1.0, &[5, 10, 20], 320);
    let h: Vec<f64> = rows.iter().map(|r| 1.0 / r.steps as f64).collect();
    let e: Vec<f64> = rows.iter().map(|r| r.error).collect();
    let o = fitted_order(&h, &e);
    assert!(o >= 1.9, "order {o}, errors {e:?}");
}
