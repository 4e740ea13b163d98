//! `posestreamer sim`: generate a simulated MoCapCube6D-style sequence directory (`DESIGN.md` §4.1).

use std::path::PathBuf;
use std::time::Instant;

use clap::Args;
use posestreamer_sim::{SimConfig, SimRig};

use super::CmdError;
use crate::profile::Profile;

/// Arguments of `sim`.
#[derive(Debug, Args)]
pub struct SimArgs {
    /// Scene: a (spin about changing axes), b (pendulum), c (a with appearance damage); default: the
    /// profile's `sim.scene`.
    #[arg(long)]
    pub scene: Option<String>,
    /// Sequence length, s.
    #[arg(long, default_value_t = 6.0)]
    pub seconds: f64,
    /// Seed of every random stream; default: the profile's `sim.seed`.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Output directory (created; existing files are overwritten).
    #[arg(long)]
    pub out: PathBuf,
    /// Board profile whose `[sim]`, `[sensors]` (frame rate, exposure) and `[calibration]` apply.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Object mesh (OBJ, PLY or STL; metres, origin at its centre) instead of the Rubik's cube.
    #[arg(long)]
    pub object: Option<PathBuf>,
    /// Sequence name written to sequence.toml; default: `scene-<s>-seed-<n>`.
    #[arg(long)]
    pub name: Option<String>,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
}

/// The simulator configuration a profile and the flags describe.
pub fn sim_config(args: &SimArgs, profile: &Profile) -> Result<SimConfig, CmdError> {
    let mut cfg =
        crate::setup::sim_config(profile, args.scene.as_deref(), args.seed, args.seconds)?;
    if let Some(path) = &args.object {
        cfg = cfg.with_object(posestreamer_drivers::mesh::load_mesh(path)?);
    }
    cfg.validate()?;
    Ok(cfg)
}

/// Runs `sim`.
pub fn run(args: SimArgs) -> Result<(), CmdError> {
    let profile = Profile::load_or_default(args.config.as_deref())?;
    let cfg = sim_config(&args, &profile)?;
    let name = args
        .name
        .clone()
        .unwrap_or_else(|| format!("scene-{}-seed-{}", cfg.scene, cfg.seed));
    let rig = SimRig::new(cfg.clone())?;
    let duration = cfg.duration_us();
    let bar = if args.quiet {
        indicatif::ProgressBar::hidden()
    } else {
        indicatif::ProgressBar::new(duration.max(1))
    };
    bar.set_style(indicatif::ProgressStyle::with_template(
        "{spinner} [{elapsed_precise}] {bar:40} {msg} (eta {eta})",
    )?);
    let start = Instant::now();
    let summary = posestreamer_sim::write_sequence(rig, &args.out, &name, |t, d| {
        bar.set_position(t);
        bar.set_message(format!("{:.2}/{:.2} s", t as f64 * 1e-6, d as f64 * 1e-6));
    })?;
    bar.finish_and_clear();
    let wall = start.elapsed().as_secs_f64();
    let total = summary.events[0] + summary.events[1];
    println!("wrote {} ({name})", args.out.display());
    println!(
        "scene {} seed {}, {:.3} s, {}x{} stereo, {} frame pairs, {} truth poses",
        cfg.scene,
        cfg.seed,
        cfg.seconds,
        cfg.calib.width,
        cfg.calib.height,
        summary.frames,
        summary.truth_poses
    );
    println!("speed bins (frames): {}", summary.bins);
    println!(
        "events: left {} right {} ({:.0} per simulated s)",
        summary.events[0],
        summary.events[1],
        total as f64 / cfg.seconds.max(1e-9)
    );
    let [l, r] = summary.eye_stats;
    println!(
        "renders: left {} right {} ({:.1} kHz per eye), {} steps over the log bound",
        l.steps,
        r.steps,
        (l.steps + r.steps) as f64 * 0.5 / cfg.seconds.max(1e-9) * 1e-3,
        l.steps_over_log_bound + r.steps_over_log_bound
    );
    println!(
        "generation: {wall:.2} s wall ({:.0} events/s, {:.2} s per simulated s)",
        total as f64 / wall.max(1e-9),
        wall / cfg.seconds.max(1e-9)
    );
    Ok(())
}
