//! A counting global allocator for a test or bench binary that includes this module: it
//! wraps the system allocator and counts every allocation, so that "zero allocations per
//! update" can be asserted (`tests/no_alloc.rs`) and measured (`benches/controllers.rs`).
//! Std only: not for the MCU builds.
//!
//! The count is per thread: the test harness's own thread allocates while a test runs (its
//! result channel, output capture), and a process-wide count once charged 4 of those to the
//! controller under test on a CI machine.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

struct Counting;

thread_local! {
    // `const` initialisation and no destructor: touching it never allocates or recurses.
    static THREAD_ALLOCS: Cell<u64> = const { Cell::new(0) };
}

fn count() {
    // `try_with`: a thread being torn down has no slot any more; its allocations do not
    // belong to a measured section anyway.
    let _ = THREAD_ALLOCS.try_with(|c| c.set(c.get() + 1));
}

// SAFETY: forwards every call unchanged to the system allocator; only counts.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        count();
        System.alloc(l)
    }
    unsafe fn alloc_zeroed(&self, l: Layout) -> *mut u8 {
        count();
        System.alloc_zeroed(l)
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        count();
        System.realloc(p, l, n)
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        System.dealloc(p, l)
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

/// Allocations (alloc, alloc_zeroed, realloc) made by the calling thread so far.
pub fn allocs() -> u64 {
    THREAD_ALLOCS.with(Cell::get)
}
