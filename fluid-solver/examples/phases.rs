use fluid_solver::*;
use std::time::Instant;
fn main() {
    let n: usize = std::env::args()
        .nth(1)
        .map(|s| s.parse().unwrap())
        .unwrap_or(128);
    let sec = bench::channel_section([n, n, n], 1);
    let mut s = case::solver_from_section(&sec, 1000).unwrap();
    s.step(&mut forcing::NoForcing).unwrap();
    let g = s.grid().clone();
    let bc = boundary::Boundary::new(sec.bc.faces());
    let mut ps = poisson::Poisson::new(&g, &bc, 1);
    let cells = g.cells() as f64;
    let t = |name: &str, f: &mut dyn FnMut()| {
        f();
        let t0 = Instant::now();
        for _ in 0..5 {
            f();
        }
        println!(
            "{name}: {:.1} ns/cell",
            t0.elapsed().as_secs_f64() / 5.0 * 1e9 / cells
        );
    };
    let mut vel = s.velocity().clone();
    let mut p = s.pressure().clone();
    let mut rhs = vel.clone();
    let mut us = vel.clone();
    let c = momentum::PredictCoefs {
        dt_alpha: 1e-3,
        dt_beta: 1e-3,
        gamma_dt: 1e-3,
        nu: 1e-3,
        force: [0.0; 3],
    };
    t("predict", &mut || {
        momentum::predict(&g, &vel, &p.data, &mut rhs, &mut us, &c)
    });
    t("fill_vel", &mut || {
        bc.fill_velocity(&g, &mut us, boundary::Stage::Predicted)
    });
    t("div", &mut || {
        operators::divergence_into(&g, &vel, 1.0, &mut ps.rhs)
    });
    t("poisson", &mut || ps.solve_div(&g, &vel, 1.0, &mut p));
    t("z", &mut || ps.solve_z());
    let mut phi = p.clone();
    t("copy_to", &mut || ps.copy_to(&g, &mut phi));
    t("fill_p", &mut || bc.fill_pressure(&g, &mut phi));
    t("correct", &mut || {
        operators::correct(&g, &mut vel, &mut p, &phi, 1e-3, [0.0; 3])
    });
    let mut sl = vec![0.0; n];
    t("mean", &mut || {
        diagnostics::interior_mean(&g, &vel.0[0], &mut sl);
    });
    t("max_rate", &mut || {
        diagnostics::max_rate(&g, &vel);
    });
    t("step", &mut || {
        s.step(&mut forcing::NoForcing).unwrap();
    });
}
