//! Heap accounting: a global allocator that forwards every call to the system's and
//! counts the bytes live and their peak. The `oswm` binary installs it, so `oswm bench`
//! reports what context encoding holds at its peak; `oswm-lab/tests/memory.rs` bounds the same
//! figure. Two relaxed atomic updates and a thread-local count per allocation: the step path allocates nothing, so
//! it costs nothing there.

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

/// The counting allocator (`#[global_allocator] static A: PeakAlloc = PeakAlloc;`).
pub struct PeakAlloc;

static LIVE: AtomicUsize = AtomicUsize::new(0);
static PEAK: AtomicUsize = AtomicUsize::new(0);

std::thread_local! {
    /// Allocations made by this thread (a `const` cell: reading it allocates nothing, so
    /// the allocator itself may count with it).
    static THIS_THREAD: std::cell::Cell<usize> = const { std::cell::Cell::new(0) };
}

fn grew(n: usize) {
    THIS_THREAD.with(|c| c.set(c.get() + 1));
    let now = LIVE.fetch_add(n, Ordering::Relaxed) + n;
    PEAK.fetch_max(now, Ordering::Relaxed);
}

// SAFETY: every call forwards to the system allocator unchanged; the counters only
// observe sizes.
unsafe impl GlobalAlloc for PeakAlloc {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        grew(layout.size());
        // SAFETY: forwarded as received.
        unsafe { System.alloc(layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        grew(layout.size());
        // SAFETY: forwarded as received.
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        LIVE.fetch_sub(layout.size(), Ordering::Relaxed);
        // SAFETY: forwarded as received.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        LIVE.fetch_sub(layout.size(), Ordering::Relaxed);
        grew(new_size);
        // SAFETY: forwarded as received.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

/// Bytes live on the heap now (0 where [`PeakAlloc`] is not the global allocator).
pub fn live_bytes() -> usize {
    LIVE.load(Ordering::Relaxed)
}

/// Runs `f` and returns its result with the number of allocations this thread made in it
/// (reallocations included): other threads' allocations are not counted, so a
/// no-allocation check cannot be disturbed by them.
pub fn allocations_of<T>(f: impl FnOnce() -> T) -> (T, usize) {
    let before = THIS_THREAD.with(|c| c.get());
    let out = f();
    (out, THIS_THREAD.with(|c| c.get()) - before)
}

/// Runs `f` and returns its result with the most bytes it held at once beyond those live
/// before it (its own allocations at their peak, the result's included).
pub fn peak_bytes_of<T>(f: impl FnOnce() -> T) -> (T, usize) {
    let before = LIVE.load(Ordering::Relaxed);
    PEAK.store(before, Ordering::Relaxed);
    let out = f();
    (out, PEAK.load(Ordering::Relaxed).saturating_sub(before))
}
