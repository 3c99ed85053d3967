//! Inflow on one face, outflow on the opposite one (either way round, any axis), free-slip or
//! periodic sides: a uniform stream stays uniform and divergence-free.

use fluid_solver::boundary::FaceBc;
use fluid_solver::case::solver_from_section;
use fluid_solver::forcing::NoForcing;
use fluid_solver::schema::fluid::{BcSpec, FluidSection, GridSpec, InitSpec};

fn stream(axis: usize, sign: f64) -> FluidSection {
    let mut vel = [0.0; 3];
    vel[axis] = sign;
    let inflow = FaceBc::Inflow { velocity: vel };
    let mut faces = [[FaceBc::FreeSlip; 2]; 3];
    faces[(axis + 1) % 3] = [FaceBc::Periodic; 2];
    faces[axis] = if sign > 0.0 {
        [inflow, FaceBc::Outflow]
    } else {
        [FaceBc::Outflow, inflow]
    };
    FluidSection {
        grid: GridSpec {
            n: [9, 8, 7],
            l: [1.0, 1.0, 1.0],
        },
        re: Some(50.0),
        bc: BcSpec::from_faces(faces),
        init: InitSpec::Uniform { velocity: [0.0; 3] },
        threads: 1,
        ..FluidSection::default()
    }
}

#[test]
fn a_stream_from_rest_becomes_uniform_and_stays_divergence_free() {
    for axis in 0..3 {
        for sign in [1.0, -1.0] {
            let mut s = solver_from_section(&stream(axis, sign), 1).unwrap();
            for _ in 0..60 {
                let r = s.step(&mut NoForcing).unwrap();
                assert!(
                    r.div.unwrap() < 1e-12,
                    "axis {axis} sign {sign}: div {:?}",
                    r.div
                );
            }
            let g = s.grid().clone();
            let f = &s.velocity().0[axis];
            let n = g.n.map(|n| n as isize);
            let mut e = 0.0f64;
            for k in 0..n[2] {
                for j in 0..n[1] {
                    for i in 0..n[0] {
                        e = e.max((f.at(&g, i, j, k) - sign).abs());
                    }
                }
            }
            assert!(e < 1e-10, "axis {axis} sign {sign}: |u - U| = {e:e}");
        }
    }
}
