//! `posestreamer config`: validate a board profile, print the resolved values or the default.

use clap::Subcommand;
use std::path::PathBuf;

use super::CmdError;
use crate::profile::{Profile, DEFAULT_PROFILE_TOML};

/// What to do with profiles.
#[derive(Debug, Subcommand)]
pub enum ConfigCommand {
    /// Validate a profile and print every key with its resolved value (defaults filled in).
    ///
    /// Exits non-zero with the file, the key, the value and the allowed range on the first problem.
    Check {
        /// The profile (TOML), e.g. firmware-config/boards/rpi5-davis346.toml.
        file: PathBuf,
    },
    /// Print the built-in default profile (the simulated rig), with its comments.
    Show,
}

/// Runs a `config` subcommand.
pub fn run(cmd: ConfigCommand) -> Result<(), CmdError> {
    match cmd {
        ConfigCommand::Check { file } => {
            let profile = Profile::load(&file)?;
            println!("# {}: valid", file.display());
            print!("{}", profile.to_toml());
        }
        ConfigCommand::Show => print!("{DEFAULT_PROFILE_TOML}"),
    }
    Ok(())
}
