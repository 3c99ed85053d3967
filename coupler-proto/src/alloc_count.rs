//! A counting global allocator for the tests that assert a step allocates nothing. A test
//! binary installs it with
//!
//! ```ignore
//! #[global_allocator]
//! static A: coupler_proto::alloc_count::Counting = coupler_proto::alloc_count::Counting;
//! ```
//!
//! and compares [`allocations`] before and after the code under test.

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

/// The system allocator, counting every allocation.
pub struct Counting;

// SAFETY: every call is forwarded to the system allocator unchanged.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::SeqCst);
        // SAFETY: the caller's contract is System's.
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        // SAFETY: the caller's contract is System's.
        unsafe { System.dealloc(p, l) }
    }
}

/// Allocations so far (of a binary whose global allocator is [`Counting`]).
pub fn allocations() -> usize {
    ALLOCATIONS.load(Ordering::SeqCst)
}
