//! Poiseuille and Couette flows reach the exact discrete steady state of the scheme.

use fluid_solver::case::solver_from_section;
use fluid_solver::forcing::NoForcing;
use fluid_solver::validate::{couette_section, poiseuille_discrete, poiseuille_run, profile_error};

#[test]
fn poiseuille_at_constant_flow_rate_is_exact_on_the_grid() {
    let nu = 0.5;
    for nz in [8usize, 13] {
        let (s, steps, force) = poiseuille_run(nz, nu, true, 100_000);
        let dz = 1.0 / nz as f64;
        // The scheme's steady pressure gradient: 12 nu / (1 + 2 dz^2), not 12 nu.
        let g = 12.0 * nu / (1.0 + 2.0 * dz * dz);
        assert!(
            (force - g).abs() < 1e-10 * g,
            "nz={nz}: gradient {force} vs {g}"
        );
        let e = profile_error(&s, |z| poiseuille_discrete(z, dz, g, nu));
        assert!(
            e < 1e-10,
            "nz={nz}: profile error {e:e} after {steps} steps"
        );
    }
}

#[test]
fn poiseuille_at_constant_pressure_gradient_is_exact_on_the_grid() {
    let nu = 0.5;
    let nz = 10;
    let (s, steps, _) = poiseuille_run(nz, nu, false, 100_000);
    let dz = 1.0 / nz as f64;
    let e = profile_error(&s, |z| poiseuille_discrete(z, dz, 12.0 * nu, nu));
    assert!(e < 1e-10, "profile error {e:e} after {steps} steps");
}

#[test]
fn couette_is_linear_and_exact() {
    let mut s = solver_from_section(&couette_section(12, 0.5), 1).unwrap();
    for _ in 0..6000 {
        s.step(&mut NoForcing).unwrap();
    }
    let e = profile_error(&s, |z| z);
    assert!(e < 1e-10, "Couette profile error {e:e}");
}
