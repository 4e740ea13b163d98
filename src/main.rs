//! Entry point of the `posestreamer` command-line program.

fn main() -> std::process::ExitCode {
    posestreamer::cli::main()
}
