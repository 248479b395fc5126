//! A counting global allocator for allocation-free tests: counts allocations (and frees) only
//! on the measuring thread and only inside the measuring window, so the test harness's own
//! threads do not interfere. A test binary includes it with `#[path]`; it installs itself as
//! that binary's global allocator. [`allocations_on_all_threads_in`] counts every thread's
//! (for code that runs helper threads, e.g. the controller's MPC thread); use it only in a test
//! binary of its own, where no other test runs concurrently.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

struct Counting;

static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);
static ALL_THREADS: AtomicBool = AtomicBool::new(false);

thread_local! {
    // `const` init of a `Cell<bool>`: no lazy initialisation, no destructor, so reading it from
    // inside the allocator never allocates itself.
    static COUNTING: Cell<bool> = const { Cell::new(false) };
}

fn note() {
    if ALL_THREADS.load(Ordering::Relaxed) || COUNTING.try_with(Cell::get).unwrap_or(false) {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
    }
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        note();
        unsafe { System.alloc(layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        note();
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        note();
        unsafe { System.realloc(ptr, layout, new_size) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        note();
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

/// Allocations (and frees) made by `f` on this thread.
pub fn allocations_in(f: impl FnOnce()) -> usize {
    let before = ALLOCATIONS.load(Ordering::Relaxed);
    COUNTING.with(|c| c.set(true));
    f();
    COUNTING.with(|c| c.set(false));
    ALLOCATIONS.load(Ordering::Relaxed) - before
}

/// Allocations (and frees) made by any thread while `f` runs.
#[allow(dead_code)]
pub fn allocations_on_all_threads_in(f: impl FnOnce()) -> usize {
    let before = ALLOCATIONS.load(Ordering::SeqCst);
    ALL_THREADS.store(true, Ordering::SeqCst);
    f();
    ALL_THREADS.store(false, Ordering::SeqCst);
    ALLOCATIONS.load(Ordering::SeqCst) - before
}
