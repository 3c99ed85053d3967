//! The normal probes on an analytic field: Stokes flow past a sphere (radius a, far velocity U,
//! viscosity mu) has the drag 6 pi mu a U, one third from the pressure and two thirds from the
//! viscous stress. Sampled on the grid and probed from the markers of a rigid sphere, the summed
//! tractions converge to it as D/dx grows.

use fluid_solver::field::{Field, Velocity};
use fluid_solver::grid::{Grid, Location};
use fluid_solver::ibm::Ibm;
use fluid_solver::ibm::body::{Motion, RigidBody, Shape};
use fluid_solver::probe::{WallGradient, WallPressure};

/// Stokes flow past a sphere of radius `a` at the origin, U = e_x, mu = 1.
fn stokes(x: [f64; 3], a: f64) -> ([f64; 3], f64) {
    let r2 = x[0] * x[0] + x[1] * x[1] + x[2] * x[2];
    let r = r2.sqrt();
    let (r3, r5) = (r2 * r, r2 * r2 * r);
    let ux = x[0];
    let u = std::array::from_fn(|i| {
        let e = if i == 0 { 1.0 } else { 0.0 };
        e - 0.75 * a * (e / r + x[i] * ux / r3) - 0.25 * a.powi(3) * (e / r3 - 3.0 * x[i] * ux / r5)
    });
    (u, -1.5 * a * ux / r3)
}

/// (probe drag, pressure part, viscous part) for a sphere of diameter 1 at D/dx = `res`.
fn probe_drag(res: usize, mode: WallGradient, pressure: WallPressure) -> (f64, f64, f64) {
    let n = 4 * res;
    let g = Grid::new([n; 3], [4.0; 3], [false; 3]);
    let c = [2.0 + 0.13 / res as f64, 2.0, 2.0 - 0.21 / res as f64];
    let a = 0.5;
    let mut vel = Velocity::zeros(&g);
    let mut p = Field::zeros(&g, Location::Center);
    for k in -1..=n as isize {
        for j in -1..=n as isize {
            for i in -1..=n as isize {
                let at = |loc| {
                    let x = g.position(loc, i, j, k);
                    stokes([x[0] - c[0], x[1] - c[1], x[2] - c[2]], a)
                };
                let q = g.idx(i, j, k);
                for comp in 0..3 {
                    vel.0[comp].data[q] = at(Location::face(comp)).0[comp];
                }
                p.data[q] = at(Location::Center).1;
            }
        }
    }
    let body = RigidBody::new(
        "sphere".into(),
        Shape::Sphere { diameter: 1.0 },
        c,
        Motion::Fixed,
        [0.0; 3],
        &g,
        0.3,
    );
    let mut ibm = Ibm::with_bodies(&g, vec![body], 2, 0.3, 2.0, 1.0);
    ibm.wall_gradient = mode;
    ibm.wall_pressure = pressure;
    // The analytic field's wall is the sphere itself, not the wall a forcing would make:
    // the probes' root goes there (with the forcing's effective wall, 0.023 dx inside, the
    // quadratic rule reads 2 x 0.023 / 2 = 2.3 % less shear).
    ibm.wall_offset = ibm.retraction;
    ibm.evaluate_loads(&g, &vel, &p, 0.0, 1.0);
    let (mut fp, mut fv) = (0.0, 0.0);
    for (m, t) in ibm.markers.iter().zip(&ibm.tractions) {
        fp += t.pressure * m.normal[0] * m.area;
        fv += (t.traction[0] - t.pressure * m.normal[0]) * m.area;
    }
    (ibm.loads[0].force_probe[0], fp, fv)
}

/// Every rule's drag and split (`--ignored --nocapture`; the figures in docs/ibm.md).
#[test]
#[ignore]
fn explore_rules() {
    let exact = 6.0 * std::f64::consts::PI * 0.5;
    for pr in [
        WallPressure::Spec,
        WallPressure::Viscous,
        WallPressure::Extrapolated,
    ] {
        for mode in [
            WallGradient::Tip,
            WallGradient::OneSided,
            WallGradient::Quadratic,
        ] {
            for res in [8, 16, 32] {
                let (f, fp, fv) = probe_drag(res, mode, pr);
                println!(
                    "{pr:?} {mode:?} D/dx {res}: drag/exact {:.4} (pressure {:.4}, viscous {:.4})",
                    f / exact,
                    fp / exact,
                    fv / exact
                );
            }
        }
    }
}

#[test]
fn probe_drag_of_stokes_flow_converges() {
    let exact = 6.0 * std::f64::consts::PI * 0.5;
    for (mode, pr) in [
        (WallGradient::Tip, WallPressure::Spec),
        (WallGradient::Quadratic, WallPressure::Spec),
        (WallGradient::Quadratic, WallPressure::Viscous),
    ] {
        let mut errs = Vec::new();
        for res in [8, 16, 32] {
            let (f, fp, fv) = probe_drag(res, mode, pr);
            let e = (f - exact).abs() / exact;
            println!(
                "{mode:?}/{pr:?} D/dx {res}: drag {f:.4} (pressure {:.4}, viscous {:.4}) exact {exact:.4}, error {e:.4}",
                fp / exact,
                fv / exact
            );
            errs.push(e);
        }
        let order = (errs[0] / errs[2]).ln() / 4f64.ln();
        println!("{mode:?}/{pr:?}: order {order:.2}");
        assert!(errs[0] > errs[1] && errs[1] > errs[2], "{mode:?}: {errs:?}");
        // All rules converge at about first order (the pressure extrapolation of SPEC neglects the
        // viscous wall-normal pressure gradient, which Stokes flow has in full).
        assert!(order > 0.6 && order < 1.7, "{mode:?}: order {order}");
        if mode == WallGradient::Quadratic {
            assert!(errs[2] < 0.06, "{errs:?}");
        }
        if pr == WallPressure::Viscous {
            // The viscous wall-normal pressure gradient (taken at the tip) cuts the pressure
            // error from 23 % to 10 % at D/dx 16: measured 0.160/0.061/0.020.
            assert!(errs[1] < 0.075 && errs[2] < 0.03, "{errs:?}");
        }
    }
}
