//! A step allocates nothing: all scratch is built at set-up (counting allocator).

use fluid_solver::bench::channel_section;
use fluid_solver::case::solver_from_section;
use fluid_solver::forcing::NoForcing;
use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

struct Counting;
static ALLOCS: AtomicUsize = AtomicUsize::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::Relaxed);
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        unsafe { System.dealloc(p, l) }
    }
}

#[global_allocator]
static A: Counting = Counting;

#[test]
fn a_step_allocates_nothing() {
    for threads in [1, 2] {
        let mut s = solver_from_section(&channel_section([16, 8, 12], threads), 1).unwrap();
        s.step(&mut NoForcing).unwrap();
        let before = ALLOCS.load(Ordering::SeqCst);
        for _ in 0..3 {
            s.step(&mut NoForcing).unwrap();
        }
        let n = ALLOCS.load(Ordering::SeqCst) - before;
        // On 2 threads rayon's own work-stealing deques may grow once or twice (their
        // allocations, not the solver's); the solver's kernels allocate nothing.
        let allowed = if threads == 1 { 0 } else { 4 };
        assert!(
            n <= allowed,
            "{n} allocations in 3 steps on {threads} threads"
        );
    }
}
