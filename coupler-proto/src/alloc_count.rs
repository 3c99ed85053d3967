//! A counting global allocator for the tests that assert a step allocates nothing. A test
//! binary installs it with
//!
//! ```ignore
//! #[global_allocator]
//! static A: coupler_proto::alloc_count::Counting = coupler_proto::alloc_count::Counting;
//! ```
//!
//! and compares [`allocations`] before and after the code under test.
//!
//! The process's main thread is not counted. In a test binary it is the harness's: it runs no
//! test, but it books the test it has just spawned (a map entry, a queue entry) while that test
//! already runs, so a fast test could see those allocations as its own (CI once saw 4 inside a
//! sequential test's window). Code under test runs on the test's thread or on a pool's.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicUsize, Ordering};

static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

const UNKNOWN: u8 = 0;
const MAIN: u8 = 1;
const OTHER: u8 = 2;

thread_local! {
    // `const`-initialised and without a destructor: touching it never allocates.
    static KIND: Cell<u8> = const { Cell::new(UNKNOWN) };
}

fn on_main_thread() -> bool {
    let ask = || {
        // SAFETY: getpid and gettid have no preconditions.
        let main = unsafe { libc::gettid() == libc::getpid() };
        if main { MAIN } else { OTHER }
    };
    // A thread being torn down has no thread-locals left: ask the kernel each time.
    let kind = KIND
        .try_with(|k| {
            if k.get() == UNKNOWN {
                k.set(ask());
            }
            k.get()
        })
        .unwrap_or_else(|_| ask());
    kind == MAIN
}

/// The system allocator, counting every allocation made off the main thread.
pub struct Counting;

// SAFETY: every call is forwarded to the system allocator unchanged.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        if !on_main_thread() {
            ALLOCATIONS.fetch_add(1, Ordering::SeqCst);
        }
        // SAFETY: the caller's contract is System's.
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        // SAFETY: the caller's contract is System's.
        unsafe { System.dealloc(p, l) }
    }
}

/// Allocations so far off the main thread (of a binary whose global allocator is
/// [`Counting`]).
pub fn allocations() -> usize {
    ALLOCATIONS.load(Ordering::SeqCst)
}

/// The threads this process has now (`/proc/self/task`; 0 where that cannot be read).
pub fn threads() -> usize {
    std::fs::read_dir("/proc/self/task")
        .map(|d| d.count())
        .unwrap_or(0)
}

/// Waits until this process has at most `n` threads (at most 10 s) and says whether it got
/// there. A dropped thread pool's workers leave after the drop, in their own time, and
/// allocate as they go (their thread-locals' teardown); on a loaded machine a count begun
/// before they are gone takes their allocations for the code's (CI once counted 1-4 so).
pub fn wait_for_threads(n: usize) -> bool {
    let t0 = std::time::Instant::now();
    while threads() > n {
        if t0.elapsed() > std::time::Duration::from_secs(10) {
            return false;
        }
        std::thread::sleep(std::time::Duration::from_millis(1));
    }
    true
}
