//! `posestreamer run`: sensors (the simulated rig or a recorded sequence) → tracker → pose sink, paced
//! by the data's timestamps (or as fast as possible), with a live status line and a summary.
//!
//! The simulated rig renders far slower than real time (physically modelled events at ≥ 2 kHz), so
//! `run` first simulates the requested seconds into memory, then streams them live through the tracker.

use std::io::Write as _;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use clap::Args;
use posestreamer_drivers::frame::CameraToWorld;
use posestreamer_drivers::sink::{self, Encoding, QueuedSink, SinkAddr, SinkConfig};
use posestreamer_drivers::wire::mav::{MavlinkOptions, MessageSet};
use posestreamer_hal::{EventSource, PoseFlags, StereoCalib, StereoFrameSource};
use posestreamer_sim::SimRig;
use posestreamer_tracker::pipeline::Tracker;
use posestreamer_tracker::symmetry::{Symmetry, SymmetryGroup};

use super::{track, CmdError};
use crate::bench::sample_pose;
use crate::metrics::{interpolate, TimedPose};
use crate::profile::{self, Profile, SensorSource};
use crate::recording::Recording;
use crate::runner::Runner;
use crate::setup::{build_tracker, tracker_config, truth_poses, StdClock};

/// Arguments of `run`.
#[derive(Debug, Args)]
pub struct RunArgs {
    /// Board profile (default: the built-in simulated rig, firmware-config/boards/sim-default.toml).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Where poses go, overriding the profile: `udp://HOST:PORT` or `serial:///dev/ttyX?baud=921600`.
    #[arg(long)]
    pub output: Option<String>,
    /// Pose encoding, overriding the profile.
    #[arg(long, value_parser = ["native", "mavlink"])]
    pub encoding: Option<String>,
    /// MAVLink messages to send: comma-separated odometry, vision, mocap, or all (default odometry).
    #[arg(long)]
    pub mavlink_messages: Option<String>,
    /// Seconds of data to run (simulated rig default 5; a replay runs to its end unless given).
    #[arg(long)]
    pub seconds: Option<f64>,
    /// Run as fast as possible instead of at the pace of the data's timestamps.
    #[arg(long)]
    pub fast: bool,
    /// Simulated scene, overriding the profile's `sim.scene` (a, b or c).
    #[arg(long)]
    pub scene: Option<String>,
    /// Simulator seed, overriding the profile's `sim.seed`.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Send no poses (overrides the profile's output).
    #[arg(long)]
    pub no_output: bool,
}

/// Runs the live pipeline.
pub fn run(args: RunArgs) -> Result<(), CmdError> {
    let profile = Profile::load_or_default(args.config.as_deref())?;
    let name = args.config.as_ref().map_or_else(
        || profile::DEFAULT_PROFILE_NAME.to_string(),
        |p| p.display().to_string(),
    );
    let sink = open_sink(&profile, &args)?;
    let config = tracker_config(&profile);

    let window_us = u64::from(profile.tracker.event_window_us);
    let max_events = profile.tracker.event_window_max_events as usize;
    let end_us = args.seconds.map_or(u64::MAX, |s| (s * 1e6) as u64);
    match profile.sensors.source {
        SensorSource::Sim => {
            let (recording, calib, mesh, truth) = simulate(&profile, &args)?;
            let tracker = build_tracker(config, calib, &mesh, Symmetry::Cube)?;
            let (f, l, r) = recording.sources();
            let runner = Runner::new(f, l, r, window_us, max_events, 0)
                .with_end(end_us.min(recording.end_us()));
            live(
                runner,
                tracker,
                sink,
                Some(&truth),
                Symmetry::Cube,
                None,
                &args,
                &name,
            )
        }
        SensorSource::Replay => {
            let root = PathBuf::from(&profile.sensors.replay_path);
            let seq = track::open_sequence(&root)?;
            let tracker = build_tracker(config, seq.calib, &seq.mesh, seq.symmetry)?;
            let runner = Runner::new(seq.frames, seq.left, seq.right, window_us, max_events, 0)
                .with_end(end_us);
            let files = seq.event_files;
            live(
                runner,
                tracker,
                sink,
                None,
                seq.symmetry,
                Some(&files),
                &args,
                &name,
            )
        }
        SensorSource::Device => Err(format!(
            "{name}: sensors.source = \"device\": this build has no live camera drivers; \
             record a sequence and use source = \"replay\", or run the simulated rig"
        )
        .into()),
    }
}

/// The live loop: steps, pacing, sink, status line, summary. A corrupt or truncated input ends it
/// like the end of the data (summary, sink drained), then fails naming `event_files` when given.
#[allow(clippy::too_many_arguments)]
fn live<F: StereoFrameSource, L: EventSource, R: EventSource>(
    mut runner: Runner<F, L, R>,
    mut tracker: Tracker,
    mut sink: Option<QueuedSink>,
    truth: Option<&[TimedPose]>,
    symmetry: Symmetry,
    event_files: Option<&[PathBuf; 2]>,
    args: &RunArgs,
    name: &str,
) -> Result<(), CmdError> {
    let stop = Arc::new(AtomicBool::new(false));
    {
        let stop = stop.clone();
        // Ctrl-C ends the loop cleanly (summary, sink drained); a failure to install only loses that.
        if let Err(e) = ctrlc::set_handler(move || stop.store(true, Ordering::SeqCst)) {
            eprintln!("warning: Ctrl-C handler not installed: {e}");
        }
    }
    let group = SymmetryGroup::new(symmetry);
    let mut clock = StdClock::new();
    let wall0 = Instant::now();
    let mut last_status = Instant::now();
    let (mut tracked, mut lost, mut overruns, mut latency_sum, mut latency_max) =
        (0u64, 0u64, 0u64, 0u64, 0u64);
    let mut ep_sum = 0.0;
    let mut er_sum = 0.0;
    let mut scored = 0u64;
    let mut pace_behind_us = 0u64;
    let mut stderr = std::io::stderr();
    let mut stopped = None;
    while !stop.load(Ordering::SeqCst) {
        let t_wall = Instant::now();
        let out = match runner.step(&mut tracker, &mut clock) {
            Ok(Some(out)) => out,
            Ok(None) => break,
            Err(e) => {
                stopped = Some(e);
                break;
            }
        };
        let s = out.sample;
        if !args.fast {
            // Real-time pacing: the data of time t is not available before wall time t.
            let due = wall0 + Duration::from_micros(s.t_us);
            let now = Instant::now();
            if due > now {
                std::thread::sleep(due - now);
            } else {
                pace_behind_us = (now - due).as_micros() as u64;
            }
        }
        // Latency: from the newest input (available at its sensor time, or when read when running fast).
        let latency = if args.fast {
            t_wall.elapsed()
        } else {
            Instant::now().saturating_duration_since(wall0 + Duration::from_micros(s.t_us))
        };
        let latency_us = u64::try_from(latency.as_micros()).unwrap_or(u64::MAX);
        latency_sum += latency_us;
        latency_max = latency_max.max(latency_us);
        if let Some(sk) = sink.as_mut() {
            sk.send_with_latency(&s, u32::try_from(latency_us).unwrap_or(u32::MAX))?;
        }
        if s.flags.contains(PoseFlags::LOST) {
            lost += 1;
        } else {
            tracked += 1;
        }
        if s.flags.contains(PoseFlags::BUDGET_OVERRUN) {
            overruns += 1;
        }
        // The status line may compare with the simulator's truth; the tracker never sees it.
        let err = truth
            .and_then(|gt| interpolate(gt, s.t_us))
            .filter(|_| !s.flags.contains(PoseFlags::LOST))
            .map(|gt| {
                let est = sample_pose(&s);
                (
                    (est.translation.vector - gt.translation.vector).norm() * 100.0,
                    group.angle(&est.rotation, &gt.rotation).to_degrees(),
                )
            });
        if let Some((ep, er)) = err {
            ep_sum += ep;
            er_sum += er;
            scored += 1;
        }
        if last_status.elapsed() > Duration::from_millis(200) {
            last_status = Instant::now();
            let steps = runner.stats().steps;
            let rate = steps as f64 / wall0.elapsed().as_secs_f64().max(1e-9);
            let sent = sink.as_ref().map(|k| k.stats().sent).unwrap_or(0);
            let e = err.map_or(String::from("error –"), |(ep, er)| {
                format!("error {ep:5.2} cm {er:5.1}°")
            });
            let _ = write!(
                stderr,
                "\r t {:6.2} s | {:5.0} steps/s | latency {:6.0} µs | {} | {} | sent {} | behind {:.0} ms   ",
                s.t_us as f64 * 1e-6,
                rate,
                latency_us as f64,
                e,
                if s.flags.contains(PoseFlags::LOST) { "LOST    " } else { "tracking" },
                sent,
                pace_behind_us as f64 / 1000.0
            );
            let _ = stderr.flush();
        }
    }
    let _ = writeln!(stderr);
    let stats = runner.stats();
    let wall = wall0.elapsed().as_secs_f64();
    println!("run summary ({name}):");
    println!(
        "  {} steps in {:.2} s wall ({:.0} steps/s), {} events, {} frame pairs, {} events dropped",
        stats.steps,
        wall,
        stats.steps as f64 / wall.max(1e-9),
        stats.events,
        stats.frames,
        stats.events_dropped
    );
    println!(
        "  poses: {tracked} tracking, {lost} lost, {} re-initialisations, {overruns} budget overruns",
        tracker.reinit_count()
    );
    println!("  {}", tracker.track_stats());
    println!(
        "  latency: mean {:.0} µs, max {} µs",
        latency_sum as f64 / stats.steps.max(1) as f64,
        latency_max
    );
    if scored > 0 {
        println!(
            "  error vs simulator truth: mean {:.2} cm, {:.1}° over {scored} poses",
            ep_sum / scored as f64,
            er_sum / scored as f64
        );
    }
    if let Some(sk) = sink {
        let last_error = sk.last_error();
        let st = sk.close(Duration::from_millis(500));
        println!("  sink: {st}");
        if let (true, Some(e)) = (st.errors > 0, last_error) {
            // A UDP peer that is not listening refuses datagrams: counted, never holding the tracker.
            println!("  last sink error: {e} (is a receiver listening?)");
        }
    }
    if stop.load(Ordering::SeqCst) {
        println!("  stopped by Ctrl-C");
    }
    match stopped {
        None => Ok(()),
        Some(e) => Err(track::stopped_early(&e, event_files, runner.now_us()).into()),
    }
}

type Simulated = (
    Recording,
    StereoCalib,
    posestreamer_drivers::mesh::MeshData,
    Vec<TimedPose>,
);

fn simulate(profile: &Profile, args: &RunArgs) -> Result<Simulated, CmdError> {
    let seconds = args.seconds.unwrap_or(5.0);
    if !(seconds > 0.0 && seconds <= 600.0) {
        return Err(format!("--seconds {seconds}: expected 0 < S <= 600").into());
    }
    let cfg = crate::setup::sim_config(profile, args.scene.as_deref(), args.seed, seconds)?;
    let scene = cfg.scene;
    let rig = SimRig::new(cfg).map_err(|e| format!("simulator: {e}"))?;
    let calib = rig.calib();
    let mesh = rig.model().clone();
    let (frames, left, right, truth) = rig.split();
    let bar = indicatif::ProgressBar::new((seconds * 1000.0) as u64);
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "simulating scene {msg} [{bar:30}] {pos}/{len} ms ({eta}), then streaming live",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    bar.set_message(scene.to_string());
    let rec = Recording::record(frames, left, right, |t| {
        bar.set_position(t / 1000);
    })?;
    bar.finish_and_clear();
    Ok((rec, calib, mesh, truth_poses(&truth)))
}

fn open_sink(profile: &Profile, args: &RunArgs) -> Result<Option<QueuedSink>, CmdError> {
    let out = &profile.output;
    if args.no_output || (out.transport == profile::Transport::None && args.output.is_none()) {
        return Ok(None);
    }
    let address = args.output.as_deref().unwrap_or(&out.address);
    let address =
        SinkAddr::parse(address).map_err(|e| format!("output address {address:?}: {e}"))?;
    let encoding = match args.encoding.as_deref() {
        Some("mavlink") => profile::Encoding::Mavlink,
        Some(_) => profile::Encoding::Native,
        None => out.encoding,
    };
    let messages = match &args.mavlink_messages {
        Some(m) => MessageSet::parse(m).map_err(|e| format!("--mavlink-messages: {e}"))?,
        None => MessageSet::default(),
    };
    let encoding = match encoding {
        profile::Encoding::Native => Encoding::Native,
        profile::Encoding::Mavlink => Encoding::Mavlink(MavlinkOptions {
            system_id: out.mavlink_system_id,
            component_id: out.mavlink_component_id,
            messages,
        }),
    };
    let c2w = CameraToWorld::new(
        out.camera_to_world.translation_m,
        out.camera_to_world.rotation_wxyz,
    )
    .map_err(|e| format!("output.camera_to_world: {e}"))?;
    let sink = sink::open(&SinkConfig {
        address,
        encoding,
        rate_hz: out.rate_hz,
        queue_len: out.queue_len as usize,
        camera_to_world: c2w,
    })?;
    Ok(Some(sink))
}
