//! One module per subcommand; each exposes its clap arguments and a `run` function.

pub mod bench;
pub mod config;
pub mod eval;
pub mod events;
pub mod run;
pub mod sim;
pub mod track;

/// The error every subcommand returns: any error with a message that names what was wrong.
pub type CmdError = Box<dyn std::error::Error + Send + Sync>;
