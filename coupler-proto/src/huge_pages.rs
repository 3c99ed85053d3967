//! The system allocator, asking the kernel to back every large allocation with transparent huge
//! pages (`madvise(MADV_HUGEPAGE)`, Linux). The solvers' fields and lists are tens of
//! megabytes each and swept every step; on 4 KiB pages their sweeps and their scattered reads
//! (the immersed boundary's stencils, the solid's neighbours) walk the page tables far more
//! often. Kernels set to `transparent_hugepage=always` give huge pages without asking; those set
//! to `madvise` (Ubuntu's default, and these VMs') only to memory advised so.
//!
//! A program installs it with
//!
//! ```ignore
//! #[global_allocator]
//! static A: coupler_proto::huge_pages::HugePages = coupler_proto::huge_pages::HugePages;
//! ```
//!
//! and may turn the advice off for the rest of the run with [`set_enabled`] (the programs do
//! where the environment sets `FSI_HUGE_PAGES=0`: to measure what it buys, or where memory is
//! short, since a huge page is committed whole). The advice changes no value the program
//! computes, only where its memory lies.

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicBool, Ordering};

/// Allocations of at least this many bytes are advised (a huge page is 2 MiB on x86-64; a
/// smaller block could hold none whole).
pub const THRESHOLD: usize = 4 << 20;

static ENABLED: AtomicBool = AtomicBool::new(true);

/// Turns the advice on or off for the allocations that follow.
pub fn set_enabled(on: bool) {
    ENABLED.store(on, Ordering::Relaxed);
}

/// Whether large allocations are advised now.
pub fn enabled() -> bool {
    ENABLED.load(Ordering::Relaxed)
}

/// Reads `FSI_HUGE_PAGES` (`0` turns the advice off; anything else, or nothing, leaves it on).
/// Call it first in `main`, before the large allocations.
pub fn configure_from_env() {
    if std::env::var_os("FSI_HUGE_PAGES").is_some_and(|v| v == "0") {
        set_enabled(false);
    }
}

/// The system allocator with large blocks advised for huge pages.
pub struct HugePages;

/// Advises the whole pages inside `[p, p + len)`.
fn advise(p: *mut u8, len: usize) {
    #[cfg(target_os = "linux")]
    if !p.is_null() && len >= THRESHOLD && enabled() {
        const PAGE: usize = 4096;
        let start = (p as usize).next_multiple_of(PAGE);
        let end = (p as usize + len) / PAGE * PAGE;
        if end > start {
            // SAFETY: the range lies within a block the allocator has just handed out; the
            // advice changes how the kernel backs it, never its contents. A refusal (an old
            // kernel, THP compiled out) leaves the memory as it was, so the result is ignored.
            unsafe {
                libc::madvise(start as *mut libc::c_void, end - start, libc::MADV_HUGEPAGE);
            }
        }
    }
    #[cfg(not(target_os = "linux"))]
    let _ = (p, len);
}

// SAFETY: every call is forwarded to the system allocator unchanged; the advice only changes
// how the kernel backs the returned block.
unsafe impl GlobalAlloc for HugePages {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        // SAFETY: the caller's contract is System's.
        let p = unsafe { System.alloc(l) };
        advise(p, l.size());
        p
    }
    unsafe fn alloc_zeroed(&self, l: Layout) -> *mut u8 {
        // SAFETY: the caller's contract is System's.
        let p = unsafe { System.alloc_zeroed(l) };
        advise(p, l.size());
        p
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, new_size: usize) -> *mut u8 {
        // SAFETY: the caller's contract is System's.
        let q = unsafe { System.realloc(p, l, new_size) };
        advise(q, new_size);
        q
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        // SAFETY: the caller's contract is System's.
        unsafe { System.dealloc(p, l) }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn advised_blocks_keep_their_contents_and_the_advice_can_be_turned_off() {
        let a = HugePages;
        for on in [true, false] {
            set_enabled(on);
            assert_eq!(enabled(), on);
            let l = Layout::from_size_align(THRESHOLD + 12_345, 8).unwrap();
            // SAFETY: a non-zero layout; the block is freed below with the same layout.
            unsafe {
                let p = a.alloc_zeroed(l);
                assert!(!p.is_null());
                let s = std::slice::from_raw_parts_mut(p, l.size());
                assert!(s.iter().all(|&b| b == 0));
                s.iter_mut().enumerate().for_each(|(i, b)| *b = i as u8);
                let q = a.realloc(p, l, 2 * l.size());
                let s = std::slice::from_raw_parts(q, l.size());
                assert!(s.iter().enumerate().all(|(i, &b)| b == i as u8));
                a.dealloc(q, Layout::from_size_align(2 * l.size(), 8).unwrap());
            }
        }
        set_enabled(true);
    }
}
