//! Implicit diffusion (`[fluid.time] diffusion = "implicit"`, Crank-Nicolson in each RK3
//! substep): second order in time, stable past the explicit viscous limit, and the same exact
//! discrete steady states as the explicit scheme.

use fluid_solver::case::solver_from_section;
use fluid_solver::forcing::NoForcing;
use fluid_solver::rk3::VISC_SAFETY;
use fluid_solver::schema::fluid::{Diffusion, FluidSection};
use fluid_solver::validate::{
    TimeCase, couette_section, in_plane_difference, poiseuille_discrete, poiseuille_section,
    profile_error, taylor_green_error, taylor_green_section, time_orders, time_series_with,
};

/// Against fine-dt runs of the same scheme on the same 16 x 16 grid. Periodic and free-slip:
/// the error ratios are 4.00 per halving (the Crank-Nicolson term; the explicit scheme's are
/// 8). Between no-slip walls the explicit convection's third-order error still dominates at
/// 10-40 steps (ratios 6.9, 5.7, then 5.0 at 80): held to [1.9, 2.8].
#[test]
fn implicit_velocity_is_second_order_in_time_with_walls_and_periodic() {
    for case in [TimeCase::Walls, TimeCase::FreeSlip, TimeCase::Periodic] {
        let rows = time_series_with(case, Diffusion::Implicit, 16, 0.05, 1.0, &[10, 20, 40], 320);
        let [ou, _, opl] = time_orders(&rows);
        let (lo, hi) = if case == TimeCase::Walls {
            (1.9, 2.8)
        } else {
            (1.9, 2.1)
        };
        assert!(
            (lo..=hi).contains(&ou),
            "{case:?}: velocity order {ou}, {rows:?}"
        );
        assert!(
            (1.9..=2.2).contains(&opl),
            "{case:?}: pressure order {opl} at its level, {rows:?}"
        );
    }
}

/// The viscous limit of a box where viscosity dominates.
fn viscous_limit(f: &FluidSection) -> f64 {
    let nu = f.nu.unwrap();
    let s2: f64 = (0..3)
        .map(|a| (f.grid.n[a] as f64 / f.grid.l[a]).powi(2))
        .sum();
    VISC_SAFETY / (4.0 * nu * s2)
}

/// A hard case for the explicit scheme: Taylor-Green at nu = 0.5 on 32 x 32 with dt = 8 times
/// its viscous limit. The explicit scheme blows up; the implicit one follows the explicit
/// scheme's solution at a stable dt to 1e-3 of the amplitude over 4 decay times (the error
/// is Crank-Nicolson's, about sum(gamma_r^3) x^3 / 12 = 1e-5 per step at x = 2 nu k^2 dt =
/// 0.085, 5e-4 over the 47 steps), and its kinetic energy never rises.
#[test]
fn implicit_diffusion_is_stable_and_accurate_at_eight_times_the_viscous_limit() {
    let nu = 0.5;
    let probe = taylor_green_section(32, nu, 1.0, 1);
    let dt = 8.0 * viscous_limit(&probe);
    let t_end = 4.0 / (2.0 * nu);
    let steps = (t_end / dt).round() as u64;
    let mut explicit = solver_from_section(&taylor_green_section(32, nu, dt, 1), 1).unwrap();
    let blew_up = (0..steps).any(|_| explicit.step(&mut NoForcing).is_err())
        || taylor_green_error(&explicit, nu) > 1.0;
    assert!(blew_up, "the explicit scheme should not survive dt = {dt}");

    let mut f = taylor_green_section(32, nu, dt, 1);
    f.time.diffusion = Diffusion::Implicit;
    let mut s = solver_from_section(&f, 1).unwrap();
    let energy = |s: &fluid_solver::rk3::Solver| -> f64 {
        s.velocity()
            .0
            .iter()
            .map(|c| c.data.iter().map(|v| v * v).sum::<f64>())
            .sum()
    };
    let mut e_prev = energy(&s);
    for _ in 0..steps {
        s.step(&mut NoForcing).unwrap();
        let e = energy(&s);
        assert!(
            e <= e_prev,
            "kinetic energy rose: {e_prev} -> {e} at t = {}",
            s.time()
        );
        e_prev = e;
    }
    // Against the explicit scheme on the same grid at a stable dt (the same t): the time
    // error alone (the grid's own error, 1.3 % of the amplitude here, cancels).
    let fine = 16;
    let mut reference =
        solver_from_section(&taylor_green_section(32, nu, dt / fine as f64, 1), 1).unwrap();
    for _ in 0..steps * fine {
        reference.step(&mut NoForcing).unwrap();
    }
    let amplitude = (-2.0 * nu * s.time()).exp();
    let diff = in_plane_difference(&s, &reference);
    let err = diff / amplitude;
    eprintln!(
        "relative time error {err:e}, grid error {}",
        taylor_green_error(&s, nu) / amplitude
    );
    assert!(
        err < 1e-3,
        "relative time error {err} after {steps} steps of dt = {dt}"
    );
}

/// Steady states do not depend on the time scheme: Poiseuille at a constant pressure gradient
/// and Couette under a moving wall reach the explicit scheme's exact discrete profiles, at
/// 20 times the viscous limit (walls along z: the tridiagonal ends and the moving wall's
/// boundary term).
#[test]
fn implicit_channel_flows_reach_the_exact_discrete_steady_states() {
    let nu = 0.5;
    let nz = 10;
    let dz = 1.0 / nz as f64;
    let mut f = poiseuille_section(nz, nu, false);
    f.time.diffusion = Diffusion::Implicit;
    f.time.dt = Some(20.0 * viscous_limit(&f));
    let mut s = solver_from_section(&f, 1).unwrap();
    for _ in 0..400 {
        s.step(&mut NoForcing).unwrap();
    }
    let e = profile_error(&s, |z| poiseuille_discrete(z, dz, 12.0 * nu, nu));
    assert!(e < 1e-10, "Poiseuille profile error {e:e}");

    let mut f = couette_section(12, nu);
    f.time.diffusion = Diffusion::Implicit;
    f.time.dt = Some(20.0 * viscous_limit(&f));
    let mut s = solver_from_section(&f, 1).unwrap();
    for _ in 0..400 {
        s.step(&mut NoForcing).unwrap();
    }
    let e = profile_error(&s, |z| z);
    assert!(e < 1e-10, "Couette profile error {e:e}");
}
