//! Entry point of the `posestreamer` command-line program.

/// Counts the heap per thread, for `bench`'s memory figures (see `posestreamer::heap`).
#[global_allocator]
static HEAP: posestreamer::heap::CountingAllocator = posestreamer::heap::CountingAllocator;

fn main() -> std::process::ExitCode {
    posestreamer::cli::main()
}
