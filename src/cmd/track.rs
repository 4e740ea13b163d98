//! `posestreamer track`: runs the tracker over a recorded sequence directory and writes its estimate
//! as a TUM trajectory. The tracker gets the sensors, the calibration and the model — never `gt.tum`.

use std::io::{BufWriter, Write as _};
use std::path::{Path, PathBuf};

use clap::Args;
use posestreamer_drivers::events::{AnyEventReader, OpenOptions};
use posestreamer_drivers::mesh::MeshData;
use posestreamer_drivers::seq::{ImageSequenceSource, SequenceDir, Side};
use posestreamer_drivers::tum::{write_tum_line, TumPose};
use posestreamer_hal::{PoseFlags, StereoCalib};
use posestreamer_tracker::symmetry::Symmetry;

use super::CmdError;
use crate::profile::Profile;
use crate::runner::{RunError, Runner};
use crate::setup::{build_tracker, tracker_config, StdClock};

/// Arguments of `track`.
#[derive(Debug, Args)]
pub struct TrackArgs {
    /// The sequence directory (DESIGN.md §4.1: calib.toml, model, left/ and right/ frames and events).
    pub seq: PathBuf,
    /// Where to write the estimate (TUM: `t tx ty tz qx qy qz qw`, object → left camera).
    #[arg(long)]
    pub out: PathBuf,
    /// Board profile with the tracker parameters (default: the built-in one).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Also write poses flagged lost (they repeat the last good pose).
    #[arg(long)]
    pub with_lost: bool,
}

/// The streams and metadata of an opened sequence directory.
pub struct OpenSequence {
    /// Calibration from `calib.toml`.
    pub calib: StereoCalib,
    /// The object model.
    pub mesh: MeshData,
    /// The object's symmetry from `sequence.toml`.
    pub symmetry: Symmetry,
    /// Length in seconds from `sequence.toml` (0 when unknown).
    pub seconds: f64,
    /// Stereo frames.
    pub frames: ImageSequenceSource,
    /// Left events (RPG text, EVT 2.0 / 3.0 or AEDAT 4).
    pub left: AnyEventReader,
    /// Right events.
    pub right: AnyEventReader,
    /// The left and right event files, for messages.
    pub event_files: [PathBuf; 2],
}

/// Opens a sequence directory's streams (bounded memory: files are streamed, never loaded whole).
pub fn open_sequence(root: &Path) -> Result<OpenSequence, CmdError> {
    let dir = SequenceDir::open(root)?;
    let model_path = dir.model_path();
    let mesh = posestreamer_drivers::mesh::load_mesh(&model_path)
        .map_err(|e| format!("{}: {e}", model_path.display()))?;
    let symmetry = match dir.info().symmetry.as_str() {
        "cube" => Symmetry::Cube,
        "none" | "" => Symmetry::None,
        other => {
            return Err(format!(
                "{}: symmetry = {other:?} is not \"cube\" or \"none\"",
                root.join("sequence.toml").display()
            )
            .into())
        }
    };
    let (left, left_file) = open_events(&dir, Side::Left)?;
    let (right, right_file) = open_events(&dir, Side::Right)?;
    Ok(OpenSequence {
        calib: dir.calib(),
        seconds: dir.info().seconds,
        frames: dir.frames()?,
        left,
        right,
        event_files: [left_file, right_file],
        mesh,
        symmetry,
    })
}

/// Event file names a camera folder may hold, in order of preference: the sequence directory's RPG text,
/// or a recording in its camera's own format (Prophesee RAW EVT 2.0 / 3.0, iniVation AEDAT 4).
pub const EVENT_FILES: [&str; 3] = ["events.txt", "events.raw", "events.aedat4"];

/// The camera's event reader and its file.
fn open_events(dir: &SequenceDir, side: Side) -> Result<(AnyEventReader, PathBuf), CmdError> {
    let calib = dir.calib();
    let options = OpenOptions {
        resolution: Some((calib.width as u16, calib.height as u16)),
    };
    for name in EVENT_FILES {
        let path = dir.camera_file(side, name);
        if path.exists() {
            return match AnyEventReader::open(&path, &options) {
                Ok(reader) => Ok((reader, path)),
                Err(e) => Err(format!("{}: {e}", path.display()).into()),
            };
        }
    }
    Err(format!(
        "{}: no event file (expected one of {})",
        dir.camera_file(side, "").display(),
        EVENT_FILES.join(", ")
    )
    .into())
}

/// Runs `track`.
pub fn run(args: TrackArgs) -> Result<(), CmdError> {
    let profile = Profile::load_or_default(args.config.as_deref())?;
    let seq = open_sequence(&args.seq)?;
    let mut tracker = build_tracker(tracker_config(&profile), seq.calib, &seq.mesh, seq.symmetry)?;
    let mut runner = Runner::new(
        seq.frames,
        seq.left,
        seq.right,
        u64::from(profile.tracker.event_window_us),
        profile.tracker.event_window_max_events as usize,
        0,
    );
    let file = std::fs::File::create(&args.out)
        .map_err(|e| format!("{}: cannot create: {e}", args.out.display()))?;
    let mut out = BufWriter::new(file);
    let bar = indicatif::ProgressBar::new((seq.seconds * 1000.0).max(1.0) as u64);
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "tracking [{bar:30}] {pos}/{len} ms sensor time, {per_sec} ({eta})",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    let mut clock = StdClock::new();
    let t0 = std::time::Instant::now();
    let (mut written, mut lost) = (0u64, 0u64);
    // A corrupt or truncated input stops the run; what was tracked before it is kept and said.
    let stopped = loop {
        let o = match runner.step(&mut tracker, &mut clock) {
            Ok(Some(o)) => o,
            Ok(None) => break None,
            Err(e) => break Some(e),
        };
        let s = o.sample;
        bar.set_position(s.t_us / 1000);
        if s.flags.contains(PoseFlags::LOST) {
            lost += 1;
            if !args.with_lost {
                continue;
            }
        }
        let pose = TumPose {
            t_us: s.t_us,
            position_m: s.position_m,
            orientation_wxyz: s.orientation_wxyz,
        };
        write_tum_line(&mut out, &pose).map_err(|e| format!("{}: {e}", args.out.display()))?;
        written += 1;
    };
    out.flush()
        .map_err(|e| format!("{}: {e}", args.out.display()))?;
    bar.finish_and_clear();
    let st = runner.stats();
    let wall = t0.elapsed().as_secs_f64();
    println!(
        "tracked {}: {} steps ({:.0} steps/s), {} poses written to {}, {} lost steps, {} re-initialisations, {} budget overruns, {} events ({} dropped), {} frame pairs",
        args.seq.display(),
        st.steps,
        st.steps as f64 / wall.max(1e-9),
        written,
        args.out.display(),
        lost,
        tracker.reinit_count(),
        tracker.overruns().any,
        st.events,
        st.events_dropped,
        st.frames
    );
    println!("  {}", tracker.track_stats());
    match stopped {
        None => Ok(()),
        Some(e) => Err(stopped_early(&e, Some(&seq.event_files), runner.now_us()).into()),
    }
}

/// Why a run stopped before the end of its input, naming the event file (when known) and the
/// sensor time reached; what was tracked before it is kept (written or streamed) by the caller.
pub(crate) fn stopped_early(e: &RunError, event_files: Option<&[PathBuf; 2]>, t_us: u64) -> String {
    let what = match (e, event_files) {
        (RunError::Events { side, message }, Some([left, right])) => {
            let file = match side {
                Side::Left => left,
                Side::Right => right,
            };
            format!("{} events {}: {message}", side.dir(), file.display())
        }
        (other, _) => other.to_string(),
    };
    format!(
        "stopped at {:.3} s of sensor time: {what}",
        t_us as f64 * 1e-6
    )
}
