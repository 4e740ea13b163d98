//! `posestreamer events`: inspect and convert event recordings (RPG text, EVT 2.0 / 3.0, AEDAT 4).
//!
//! Both subcommands stream: memory stays bounded whatever the file size.

use clap::Subcommand;
use indicatif::{ProgressBar, ProgressStyle};
use std::path::{Path, PathBuf};

use posestreamer_drivers::events::aedat4::Compression;
use posestreamer_drivers::events::{
    parse_resolution, AnyEventReader, AnyEventWriter, EventFormat, OpenOptions, WriteOptions,
};
use posestreamer_hal::{Event, EventSource, Polarity};

use super::CmdError;

/// Events handed from reader to writer per step.
const BATCH_EVENTS: usize = 1 << 16;

/// What to do with event recordings.
#[derive(Debug, Subcommand)]
pub enum EventsCommand {
    /// Print a recording's format, sensor size, event count, time span and rate.
    Info {
        /// The recording (.txt, .raw, .aedat4; the format is detected from the content).
        file: PathBuf,
        /// Sensor size, width x height in pixels (e.g. 640x480), for files that do not state it (text, RAW without geometry).
        #[arg(long, value_parser = parse_res)]
        resolution: Option<(u16, u16)>,
    },
    /// Convert a recording to another format, streaming (any readable format to text, EVT 2.0,
    /// EVT 3.0 or AEDAT 4).
    Convert {
        /// The input recording (format detected from the content).
        input: PathBuf,
        /// The output file; its extension picks the format (.txt text, .raw EVT 3.0, .aedat4 AEDAT 4)
        /// unless --to is given.
        output: PathBuf,
        /// Output format: text, evt2, evt3 or aedat4.
        #[arg(long, value_parser = parse_format)]
        to: Option<EventFormat>,
        /// Sensor size, width x height in pixels (e.g. 640x480), for inputs that do not state it.
        #[arg(long, value_parser = parse_res)]
        resolution: Option<(u16, u16)>,
        /// AEDAT 4 packet compression: none, lz4 or zstd.
        #[arg(long, default_value = "lz4", value_parser = parse_compression)]
        compression: Compression,
        /// No progress bar.
        #[arg(long, short)]
        quiet: bool,
    },
}

fn parse_res(s: &str) -> Result<(u16, u16), String> {
    parse_resolution(s).ok_or_else(|| format!("bad resolution {s:?} (expected WxH, e.g. 640x480)"))
}

fn parse_format(s: &str) -> Result<EventFormat, String> {
    EventFormat::from_name(s).ok_or_else(|| {
        let names: Vec<_> = EventFormat::ALL.iter().map(|f| f.name()).collect();
        format!(
            "unknown format {s:?} (expected one of {})",
            names.join(", ")
        )
    })
}

fn parse_compression(s: &str) -> Result<Compression, String> {
    match s.to_ascii_lowercase().as_str() {
        "none" => Ok(Compression::None),
        "lz4" => Ok(Compression::Lz4),
        "zstd" => Ok(Compression::Zstd),
        _ => Err(format!(
            "unknown compression {s:?} (expected none, lz4 or zstd)"
        )),
    }
}

/// Runs an `events` subcommand.
pub fn run(cmd: EventsCommand) -> Result<(), CmdError> {
    match cmd {
        EventsCommand::Info { file, resolution } => info(&file, resolution),
        EventsCommand::Convert {
            input,
            output,
            to,
            resolution,
            compression,
            quiet,
        } => convert(&input, &output, to, resolution, compression, quiet),
    }
}

fn open(path: &Path, resolution: Option<(u16, u16)>) -> Result<AnyEventReader, CmdError> {
    AnyEventReader::open(path, &OpenOptions { resolution })
        .map_err(|e| format!("{}: {e}", path.display()).into())
}

fn progress(path: &Path, quiet: bool) -> ProgressBar {
    if quiet {
        return ProgressBar::hidden();
    }
    let len = std::fs::metadata(path).map(|m| m.len()).unwrap_or(0);
    let bar = ProgressBar::new(len);
    bar.set_style(
        ProgressStyle::with_template(
            "{bar:40} {binary_bytes}/{binary_total_bytes} {binary_bytes_per_sec} eta {eta} {msg}",
        )
        .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    bar
}

/// Statistics gathered while streaming.
#[derive(Debug, Default)]
struct Tally {
    count: u64,
    on: u64,
    first_us: Option<u64>,
    last_us: u64,
    max_x: u16,
    max_y: u16,
}

impl Tally {
    fn add(&mut self, events: &[Event]) {
        if let (Some(f), Some(l)) = (events.first(), events.last()) {
            self.first_us.get_or_insert(f.t_us);
            self.last_us = l.t_us;
        }
        for e in events {
            self.on += u64::from(e.polarity == Polarity::On);
            self.max_x = self.max_x.max(e.x);
            self.max_y = self.max_y.max(e.y);
        }
        self.count += events.len() as u64;
    }
}

fn info(path: &Path, resolution: Option<(u16, u16)>) -> Result<(), CmdError> {
    let mut r = open(path, resolution)?;
    let bar = progress(path, false);
    let mut buf = vec![Event::default(); BATCH_EVENTS];
    let mut tally = Tally::default();
    let result = loop {
        match r.read(&mut buf, u64::MAX) {
            Ok(0) if r.is_finished() => break Ok(()),
            Ok(n) => tally.add(&buf[..n]),
            Err(e) => break Err(e),
        }
        if let Some(p) = r.position() {
            bar.set_position(p);
        }
    };
    bar.finish_and_clear();
    println!("file: {}", path.display());
    println!(
        "format: {} ({})",
        r.format().description(),
        r.format().name()
    );
    if r.resolution_known() {
        let (w, h) = r.resolution();
        println!("resolution: {w}x{h} ({})", r.resolution_source());
    } else if tally.count > 0 {
        println!(
            "resolution: unknown (largest pixel seen {}, {}; pass --resolution)",
            tally.max_x, tally.max_y
        );
    } else {
        println!("resolution: unknown");
    }
    println!(
        "events: {} ({} ON, {} OFF)",
        tally.count,
        tally.on,
        tally.count - tally.on
    );
    if let Some(first) = tally.first_us {
        let span = tally.last_us - first;
        println!(
            "time: {first} .. {} µs, span {:.6} s",
            tally.last_us,
            span as f64 * 1e-6
        );
        if span > 0 {
            let rate = tally.count as f64 / (span as f64 * 1e-6);
            println!("rate: {:.3} M events/s (mean over the span)", rate * 1e-6);
        }
    }
    let s = r.stats();
    if s.triggers + s.skipped + s.before_time_base > 0 {
        println!(
            "not delivered: {} triggers, {} skipped words/packets, {} events before the first time base",
            s.triggers, s.skipped, s.before_time_base
        );
    }
    result.map_err(|e| {
        format!(
            "{}: {e} (after {} valid events)",
            path.display(),
            tally.count
        )
        .into()
    })
}

fn convert(
    input: &Path,
    output: &Path,
    to: Option<EventFormat>,
    resolution: Option<(u16, u16)>,
    compression: Compression,
    quiet: bool,
) -> Result<(), CmdError> {
    let format = to
        .or_else(|| EventFormat::from_extension(output))
        .ok_or_else(|| {
            format!(
                "{}: cannot tell the output format from the extension; use --to text|evt2|evt3|aedat4",
                output.display()
            )
        })?;
    let mut r = open(input, resolution)?;
    if !r.resolution_known() && format != EventFormat::Text {
        return Err(format!(
            "{}: the input gives no sensor size; pass --resolution WxH",
            input.display()
        )
        .into());
    }
    let mut w = AnyEventWriter::create(
        output,
        format,
        r.resolution(),
        &WriteOptions { compression },
    )
    .map_err(|e| format!("{}: {e}", output.display()))?;
    let bar = progress(input, quiet);
    let mut buf = vec![Event::default(); BATCH_EVENTS];
    let mut count = 0u64;
    let result = loop {
        match r.read(&mut buf, u64::MAX) {
            Ok(0) if r.is_finished() => break Ok(()),
            Ok(n) => {
                if let Err(e) = w.write(&buf[..n]) {
                    break Err(format!("{}: {e}", output.display()));
                }
                count += n as u64;
            }
            Err(e) => {
                break Err(format!(
                    "{}: {e} (after {count} valid events)",
                    input.display()
                ))
            }
        }
        match r.position() {
            Some(p) => bar.set_position(p),
            None => bar.set_message(format!("{count} events")),
        }
    };
    bar.finish_and_clear();
    // Keep what was converted even when the input turned out damaged.
    w.finish()
        .map_err(|e| format!("{}: {e}", output.display()))?;
    result?;
    if !quiet {
        eprintln!(
            "{count} events: {} -> {} ({})",
            input.display(),
            output.display(),
            format.description()
        );
    }
    Ok(())
}
