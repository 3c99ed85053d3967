//! The summed probe drag against the forcing drag on a small steady sphere case (Re 20,
//! D/dx 8): the default probe rule (quadratic wall gradient, viscous wall pressure gradient)
//! must be within 25 % of the forcing drag and much closer than SPEC's tip rule.
//!
//! Why 25 %: on the exact Stokes field at the same D/dx the default rule recovers 0.84 of the
//! exact drag (`ibm_probe_stokes`), an O(l) = O(2 dx) truncation of the extrapolation from the
//! tip; the IBM flow at Re 20, D/dx 8 gave 0.797 (docs/ibm.md). SPEC's rule gives 0.47 there.

use fluid_solver::ibm::sphere_drag::{Options, run_one};
use fluid_solver::probe::{WallGradient, WallPressure};

#[test]
fn probe_drag_agrees_with_forcing_drag_on_a_small_sphere() {
    let o = Options {
        re: vec![20.0],
        resolutions: vec![8],
        blockage: false,
        ..Options::default()
    };
    let r = run_one(20.0, 8, 1.0, &o).unwrap();
    let ratio = |g, p| {
        let x = r
            .rules
            .iter()
            .find(|x| x.0.gradient == g && x.0.pressure == p)
            .unwrap();
        x.1 / r.cd_forcing
    };
    let default = ratio(WallGradient::Quadratic, WallPressure::Viscous);
    let spec = ratio(WallGradient::Tip, WallPressure::Spec);
    println!(
        "Cd forcing {:.4}, probe/forcing default {default:.4}, SPEC tip {spec:.4}",
        r.cd_forcing
    );
    assert!((default - 1.0).abs() < 0.25, "default rule: {default}");
    assert!(default - spec > 0.2, "default {default} vs SPEC {spec}");
}
