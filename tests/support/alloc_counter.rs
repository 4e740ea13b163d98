//! The allocation tests' counter: the program's counting allocator ([`posestreamer::heap`])
//! installed in the test binary, and the allocations the calling thread makes inside
//! [`counting`]; other threads (the test harness, sender threads) are not counted. Include with
//! `#[path = "support/alloc_counter.rs"] mod alloc_counter;`.

use posestreamer::heap::{self, CountingAllocator};

#[global_allocator]
static GLOBAL: CountingAllocator = CountingAllocator;

/// Runs `f` and returns its result with the number of heap allocations this thread made in it.
pub fn counting<R>(f: impl FnOnce() -> R) -> (R, u64) {
    let (r, used) = heap::measure(f);
    (
        r,
        used.expect("the counting allocator is installed")
            .allocations,
    )
}
