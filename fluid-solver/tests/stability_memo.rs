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

/// The limit a step leaves is taken in its last correction, slab by slab, before the boundary
/// conditions are filled: the full scan's bits after them on every kind of face (walls, a
/// moving one too, free slip, inflow and outflow on either side of each axis, periodic).
#[test]
fn the_limit_taken_in_the_correction_is_the_scans_on_every_boundary() {
    use fluid_solver::boundary::FaceBc;
    use fluid_solver::schema::fluid::{BcSpec, FluidSection, GridSpec, InitSpec};
    let section = |faces: [[FaceBc; 2]; 3]| FluidSection {
        // 19 rows: runs of 8, 8 and 3 rows in the correction's scan.
        grid: GridSpec {
            n: [9, 19, 7],
            l: [1.0, 1.0, 1.0],
        },
        re: Some(50.0),
        bc: BcSpec::from_faces(faces),
        init: InitSpec::Uniform {
            velocity: [0.2, -0.1, 0.05],
        },
        threads: 2,
        ..FluidSection::default()
    };
    let mut cases = Vec::new();
    for axis in 0..3 {
        for sign in [1.0, -1.0] {
            // An inflow of 2 against a flow of about 0.2 elsewhere: the inflow face is the
            // fastest point of its component, so a wrong value there shows.
            let mut vel = [0.0; 3];
            vel[axis] = 2.0 * sign;
            let inflow = FaceBc::Inflow { velocity: vel };
            let mut faces = [[FaceBc::FreeSlip; 2]; 3];
            faces[(axis + 1) % 3] = [FaceBc::Periodic; 2];
            faces[(axis + 2) % 3] = [
                FaceBc::Wall { velocity: [0.0; 3] },
                FaceBc::Wall {
                    velocity: [0.3, 0.2, 0.1],
                },
            ];
            faces[axis] = if sign > 0.0 {
                [inflow, FaceBc::Outflow]
            } else {
                [FaceBc::Outflow, inflow]
            };
            cases.push((format!("axis {axis} sign {sign}"), faces));
        }
    }
    // Without an outflow (which implicit diffusion cannot take), also with implicit diffusion
    // (its own ghost rules after the predictor).
    let closed = [
        ("periodic".to_string(), [[FaceBc::Periodic; 2]; 3]),
        (
            "walls".to_string(),
            [
                [FaceBc::Periodic; 2],
                [FaceBc::FreeSlip; 2],
                [
                    FaceBc::Wall { velocity: [0.0; 3] },
                    FaceBc::Wall {
                        velocity: [0.5, -0.3, 0.0],
                    },
                ],
            ],
        ),
    ];
    cases.extend(closed.iter().cloned());
    for (name, faces, implicit) in cases
        .into_iter()
        .map(|(n, f)| (n, f, false))
        .chain(closed.into_iter().map(|(n, f)| (n + ", implicit", f, true)))
    {
        let mut f = section(faces);
        if implicit {
            f.time.diffusion = fluid_solver::schema::fluid::Diffusion::Implicit;
        }
        let mut s = solver_from_section(&f, 1).unwrap();
        for step in 0..4 {
            let memo = s.stability_memo();
            let dt = 0.5 * Solver::dt_at_cfl(0.5, memo.0, memo.1);
            s.step_dt(dt, &mut NoForcing).unwrap();
            let memo = s.stability_memo();
            assert_eq!(
                (memo.0.to_bits(), memo.1.to_bits()),
                (s.stability().0.to_bits(), s.stability().1.to_bits()),
                "{name}, step {step}: the limit from the correction against the scan"
            );
        }
    }
}

/// A state that goes non-finite within a step is caught by the step's own check, which reads
/// the velocity's part from the limit the correction took: one NaN in the pressure (the
/// velocity finite, so the step starts) fills the flow with NaN by the projection, and the
/// limit the correction took says so (NaN) without a scan of its own.
#[test]
fn a_step_that_goes_non_finite_is_refused_by_its_check() {
    let f = channel_section([16, 8, 12], 1);
    let mut s = solver_from_section(&f, 1).unwrap();
    s.step(&mut NoForcing).unwrap();
    let vel = s.velocity().clone();
    let mut p = s.pressure().clone();
    let g = s.grid().clone();
    let m = g.idx(5, 3, 4);
    p.data[m] = f64::NAN;
    s.set_state(vel, p);
    match s.step(&mut NoForcing) {
        Err(fluid_solver::StepError::NonFinite { step, .. }) => assert_eq!(step, 2),
        other => panic!("expected the non-finite state to be refused, got {other:?}"),
    }
    assert!(
        s.stability_memo().0.is_nan(),
        "the limit from the correction should be NaN"
    );
}

/// A bulk-velocity drive must run along a periodic axis (its uniform shift would move a wall's
/// faces, and the limit the correction takes with them): the library refuses it as the case
/// schema does.
#[test]
fn a_bulk_drive_across_walls_is_refused() {
    use fluid_solver::boundary::Boundary;
    use fluid_solver::case::{grid_of, params_of};
    use fluid_solver::rk3::{Drive, SetupError};
    let f = channel_section([8, 8, 8], 1);
    let (grid, bc) = (grid_of(&f), Boundary::new(f.bc.faces()));
    let mut params = params_of(&f, 1);
    assert!(Solver::new(grid.clone(), bc.clone(), params.clone()).is_ok());
    // The channel's walls are along z.
    params.drive = Drive::BulkVelocity {
        axis: 2,
        velocity: 1.0,
    };
    match Solver::new(grid, bc, params) {
        Err(e @ SetupError::DriveAxis { axis: 2 }) => {
            assert!(e.to_string().contains("axis 2"), "{e}")
        }
        Err(e) => panic!("another refusal: {e}"),
        Ok(_) => panic!("a bulk drive across the walls was accepted"),
    }
}
