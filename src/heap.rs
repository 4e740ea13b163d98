//! Heap accounting: a global allocator that forwards to the system's and counts, per thread, the
//! allocations made and the bytes still held, so that `bench` can report the core's memory
//! (DESIGN.md §6: ≤ 16 MiB) and show that the tracker's steps allocate nothing, and the
//! allocation tests can count.
//!
//! The program installs [`CountingAllocator`] (`main.rs`); so does each allocation test. Counting
//! is per thread: another thread's allocations (a sender thread, the test harness) never enter the
//! calling thread's figures. The cost is two thread-local additions per allocation; the tracker's
//! steps make none.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicBool, Ordering};

thread_local! {
    static ALLOCATIONS: Cell<u64> = const { Cell::new(0) };
    static LIVE_BYTES: Cell<i64> = const { Cell::new(0) };
}

/// Set by the first allocation through [`CountingAllocator`]: the figures mean something.
static INSTALLED: AtomicBool = AtomicBool::new(false);

/// `bytes` more held by this thread; `new_allocation` counts one allocation (or reallocation).
fn account(bytes: i64, new_allocation: bool) {
    if !INSTALLED.load(Ordering::Relaxed) {
        INSTALLED.store(true, Ordering::Relaxed);
    }
    // `try_with`: a thread's locals may already be gone while it shuts down.
    let _ = LIVE_BYTES.try_with(|b| b.set(b.get() + bytes));
    if new_allocation {
        let _ = ALLOCATIONS.try_with(|a| a.set(a.get() + 1));
    }
}

/// The system allocator, counting (see the module's doc). Install it with
/// `#[global_allocator] static HEAP: CountingAllocator = CountingAllocator;`.
pub struct CountingAllocator;

#[allow(unsafe_code)]
// SAFETY (the impl): every method forwards to `System` with the caller's arguments unchanged; the
// accounting touches only thread-locals that never allocate.
unsafe impl GlobalAlloc for CountingAllocator {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        // SAFETY: forwards to the system allocator with the caller's layout.
        let p = unsafe { System.alloc(layout) };
        if !p.is_null() {
            account(layout.size() as i64, true);
        }
        p
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        // SAFETY: forwards to the system allocator with the caller's layout.
        let p = unsafe { System.alloc_zeroed(layout) };
        if !p.is_null() {
            account(layout.size() as i64, true);
        }
        p
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: forwards to the system allocator with the caller's pointer and layout.
        unsafe { System.dealloc(ptr, layout) };
        account(-(layout.size() as i64), false);
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        // SAFETY: forwards to the system allocator with the caller's pointer, layout and size.
        let p = unsafe { System.realloc(ptr, layout, new_size) };
        if !p.is_null() {
            account(new_size as i64 - layout.size() as i64, true);
        }
        p
    }
}

/// What a piece of code did to the calling thread's heap.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct HeapUse {
    /// Allocations and reallocations made.
    pub allocations: u64,
    /// Bytes allocated less bytes freed: what it still holds (negative when it freed more).
    pub net_bytes: i64,
}

/// Whether [`CountingAllocator`] is this program's allocator (it has allocated once at least).
pub fn installed() -> bool {
    INSTALLED.load(Ordering::Relaxed)
}

/// This thread's totals so far.
fn totals() -> HeapUse {
    HeapUse {
        allocations: ALLOCATIONS.with(Cell::get),
        net_bytes: LIVE_BYTES.with(Cell::get),
    }
}

/// Runs `f` and returns its result with what it did to this thread's heap; `None` where
/// [`CountingAllocator`] is not installed.
pub fn measure<R>(f: impl FnOnce() -> R) -> (R, Option<HeapUse>) {
    let before = totals();
    let r = f();
    let after = totals();
    let used = installed().then_some(HeapUse {
        allocations: after.allocations - before.allocations,
        net_bytes: after.net_bytes - before.net_bytes,
    });
    (r, used)
}
