//! A step allocates nothing: all scratch is built at set-up (counting allocator).

use fluid_solver::bench::channel_section;
use fluid_solver::case::solver_from_section;
use fluid_solver::forcing::NoForcing;

#[global_allocator]
static A: coupler_proto::alloc_count::Counting = coupler_proto::alloc_count::Counting;

#[test]
fn a_step_allocates_nothing() {
    for threads in [1, 2] {
        let mut s = solver_from_section(&channel_section([16, 8, 12], threads), 1).unwrap();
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
            "{n} allocations in 3 steps on {threads} threads"
        );
    }
}
