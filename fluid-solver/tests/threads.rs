//! The same case on 1 and on 2 threads gives bitwise identical fields.

use fluid_solver::bench::channel_section;
use fluid_solver::case::solver_from_section;
use fluid_solver::forcing::NoForcing;
use fluid_solver::schema::fluid::Diffusion;

#[test]
fn identical_results_with_one_and_two_threads() {
    for diffusion in [Diffusion::Explicit, Diffusion::Implicit] {
        identical_with(diffusion);
    }
}

fn identical_with(diffusion: Diffusion) {
    let run = |threads| {
        let mut f = channel_section([24, 10, 17], threads);
        f.time.diffusion = diffusion;
        let mut s = solver_from_section(&f, 1).unwrap();
        for _ in 0..6 {
            s.step(&mut NoForcing).unwrap();
        }
        (s.velocity().clone(), s.pressure().clone(), s.time())
    };
    let (v1, p1, t1) = run(1);
    let (v2, p2, t2) = run(2);
    assert_eq!(t1.to_bits(), t2.to_bits());
    for c in 0..3 {
        let same = v1.0[c]
            .data
            .iter()
            .zip(&v2.0[c].data)
            .all(|(a, b)| a.to_bits() == b.to_bits());
        assert!(
            same,
            "{diffusion:?}: velocity component {c} differs between 1 and 2 threads"
        );
    }
    assert!(
        p1.data
            .iter()
            .zip(&p2.data)
            .all(|(a, b)| a.to_bits() == b.to_bits())
    );
    // and the run did something
    assert!(v1.0[2].data.iter().any(|w| w.abs() > 1e-6));
}
