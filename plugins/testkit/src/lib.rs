//! What the project's tests and benchmarks share (a dev-dependency only; nothing here is
//! in the product). Random sensors come from `inclino_sdk::rng` and the simulator.
//!
//! `CountingAllocator` backs the zero-allocation checks of the hot path: a test binary
//! makes it its global allocator and compares `allocations_on_this_thread()` around the
//! code it checks. The count is per thread, so the test harness's other threads (other
//! tests, output capture) do not count.
//!
//! ```text
//! #[global_allocator]
//! static GLOBAL: inclino_testkit::CountingAllocator = inclino_testkit::CountingAllocator;
//! ```
//!
//! ## Public API
//!
//! Everything public at the crate's root (the `api_lists` test holds this list to the code):
//!
//! - `CountingAllocator`, `allocations_on_this_thread`: a counting allocator for the
//!   zero-allocation tests.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

/// The system allocator, counting allocations and reallocations per thread.
pub struct CountingAllocator;

thread_local! {
    static ALLOCATIONS: Cell<u64> = const { Cell::new(0) };
}

// SAFETY: every call is passed to `System` unchanged; the counter is a thread-local
// `Cell` with a const initialiser, which allocates nothing itself.
unsafe impl GlobalAlloc for CountingAllocator {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.with(|n| n.set(n.get() + 1));
        unsafe { System.alloc(layout) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCATIONS.with(|n| n.set(n.get() + 1));
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

/// Allocations (and reallocations) this thread made so far, where `CountingAllocator` is
/// the global allocator (else always 0).
pub fn allocations_on_this_thread() -> u64 {
    ALLOCATIONS.with(|n| n.get())
}
