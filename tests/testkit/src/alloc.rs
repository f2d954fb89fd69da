//! A counting global allocator, for the tests that prove a real-time path allocates
//! nothing: a test binary installs it (`#[global_allocator] static A: Counting = Counting;`)
//! and counts what a closure allocates and frees on its own thread.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

/// The system allocator, counting on the threads that asked for it ([`allocations`]).
pub struct Counting;

thread_local! {
    // Per thread: the test harness runs tests (and allocates) on other threads.
    static COUNTING: Cell<bool> = const { Cell::new(false) };
    static ALLOCS: Cell<usize> = const { Cell::new(0) };
    static FREES: Cell<usize> = const { Cell::new(0) };
}

fn count_one() {
    ALLOCS.with(|a| a.set(a.get() + 1));
}

// SAFETY: forwards to the system allocator; only counts.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if COUNTING.with(|c| c.get()) {
            count_one();
            COUNTING.with(|c| c.set(false));
            if std::env::var_os("QUARTET_ALLOC_TRACE").is_some() {
                eprintln!(
                    "allocation of {} bytes:\n{}",
                    layout.size(),
                    std::backtrace::Backtrace::force_capture()
                );
            }
            COUNTING.with(|c| c.set(true));
        }
        // SAFETY: same contract as ours.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        if COUNTING.with(|c| c.get()) {
            FREES.with(|f| f.set(f.get() + 1));
        }
        // SAFETY: same contract as ours.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if COUNTING.with(|c| c.get()) {
            count_one();
        }
        // SAFETY: same contract as ours.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

/// Allocations (and reallocations) made by `f` on this thread; `QUARTET_ALLOC_TRACE=1`
/// prints a backtrace of each. Counts only where [`Counting`] is the global allocator.
pub fn allocations(f: impl FnOnce()) -> usize {
    let before = ALLOCS.with(Cell::get);
    COUNTING.with(|c| c.set(true));
    f();
    COUNTING.with(|c| c.set(false));
    ALLOCS.with(Cell::get) - before
}

/// Allocations and frees made by `f` on this thread.
pub fn allocations_and_frees(f: impl FnOnce()) -> (usize, usize) {
    let frees = FREES.with(Cell::get);
    let allocs = allocations(f);
    (allocs, FREES.with(Cell::get) - frees)
}
