//! Report pieces for `eval` and `bench`: markdown tables in the paper's layouts and PNG plots.
//!
//! - [`table`]: Table II, the AMQ length ablation, the cumulative ablation, the RPF distribution
//!   ablation, the runtime table and the per-bin table of `eval`, each from plain structs.
//! - [`plot`]: line plots (error over time) and grouped bars (ADD(S) per speed bin), drawn with tiny-skia.
//! - [`font`]: the 5 × 7 bitmap font the plots label with.

pub mod font;
pub mod plot;
pub mod table;

use crate::metrics::{EvalReport, FrameScore};
use plot::{BarSeries, Series};

/// Group names of the per-bin bar charts, in [`bin_bar_series`] order.
pub const SPEED_BIN_NAMES: [&str; 4] = ["Regular", "Medium", "Faster", "Extreme"];

/// A line series of one per-instant error over time (x in seconds), e.g. `|f| f.er_deg`.
pub fn frame_series(
    name: &str,
    color: [u8; 3],
    frames: &[FrameScore],
    metric: impl Fn(&FrameScore) -> f64,
) -> Series {
    Series {
        name: name.to_string(),
        color,
        points: frames
            .iter()
            .map(|f| (f.t_us as f64 * 1e-6, metric(f)))
            .collect(),
    }
}

/// ADD(S)@0.1d per speed bin (Regular, Medium, Faster, Extreme) of a report, as a bar series.
pub fn bin_bar_series(name: &str, color: [u8; 3], r: &EvalReport) -> BarSeries {
    BarSeries {
        name: name.to_string(),
        color,
        values: [&r.regular, &r.medium, &r.faster, &r.extreme]
            .iter()
            .map(|b| b.add_or_s_pct)
            .collect(),
    }
}
