//! A step allocates nothing: all scratch is built at set-up (counting allocator).

use fluid_solver::bench::channel_section;
use fluid_solver::case::solver_from_section;
use fluid_solver::forcing::NoForcing;
use fluid_solver::schema::fluid::Diffusion;

#[global_allocator]
static A: coupler_proto::alloc_count::Counting = coupler_proto::alloc_count::Counting;

#[test]
fn a_step_allocates_nothing() {
    use coupler_proto::alloc_count::{threads, wait_for_threads};
    let base = threads();
    for (threads, diffusion) in [
        (1, Diffusion::Explicit),
        (2, Diffusion::Explicit),
        (1, Diffusion::Implicit),
        (2, Diffusion::Implicit),
    ] {
        // The last solver's pool gone, its workers' teardown with it.
        assert!(
            wait_for_threads(base),
            "the last pool's threads did not end"
        );
        let mut f = channel_section([16, 8, 12], threads);
        f.time.diffusion = diffusion;
        let mut s = solver_from_section(&f, 1).unwrap();
        s.step(&mut NoForcing).unwrap();
        let before = coupler_proto::alloc_count::allocations();
        for _ in 0..3 {
            s.step(&mut NoForcing).unwrap();
        }
        let n = coupler_proto::alloc_count::allocations() - before;
        // On 2 threads rayon's own work-stealing deques may grow once or twice (their
        // allocations, not the solver's); the solver's kernels allocate nothing.
        let allowed = if threads == 1 { 0 } else { 4 };
        assert!(
            n <= allowed,
            "{diffusion:?}: {n} allocations in 3 steps on {threads} threads"
        );
    }
}
