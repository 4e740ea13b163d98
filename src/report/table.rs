//! Markdown tables in the paper's layouts, rendered from plain structs.
//!
//! Percentages with one decimal, errors as `mean (σ)`; a value that is not a number (an empty bin)
//! prints as `–`.

use std::fmt::Write;

use posestreamer_tracker::pipeline::TrackStats;

use crate::metrics::{BinMetrics, EvalReport, MISS_ROTATION_DEG};

/// Formats `v` with `decimals` decimals, or `–` when it is not finite.
pub fn num(v: f64, decimals: usize) -> String {
    if v.is_finite() {
        format!("{v:.decimals$}")
    } else {
        "–".to_string()
    }
}

/// `mean (σ)` with one decimal.
pub fn mean_sigma(mean: f64, sigma: f64) -> String {
    if mean.is_finite() {
        format!("{} ({})", num(mean, 1), num(sigma, 1))
    } else {
        "–".to_string()
    }
}

fn row(cells: &[String]) -> String {
    let mut s = String::from("|");
    for c in cells {
        s.push(' ');
        s.push_str(c);
        s.push_str(" |");
    }
    s.push('\n');
    s
}

fn header(cells: &[&str]) -> String {
    let owned: Vec<String> = cells.iter().map(|c| (*c).to_string()).collect();
    let mut s = row(&owned);
    s.push_str(&row(&vec!["---".to_string(); cells.len()]));
    s
}

/// Every metric of an evaluation, one row per metric, one column per speed bin plus overall.
pub fn eval_table(r: &EvalReport) -> String {
    let bins: [(&str, &BinMetrics); 5] = [
        ("Regular", &r.regular),
        ("Medium", &r.medium),
        ("Faster", &r.faster),
        ("Extreme", &r.extreme),
        ("Overall", &r.overall),
    ];
    let mut cols = vec!["metric"];
    cols.extend(bins.iter().map(|(n, _)| *n));
    let mut s = header(&cols);
    let line = |name: &str, f: &dyn Fn(&BinMetrics) -> String| {
        let mut cells = vec![name.to_string()];
        cells.extend(bins.iter().map(|(_, b)| f(b)));
        row(&cells)
    };
    s.push_str(&line("instants", &|b| b.count.to_string()));
    s.push_str(&line("no estimate", &|b| b.missing.to_string()));
    s.push_str(&line(
        &format!("ADD(S) miss, e_r > {MISS_ROTATION_DEG}°"),
        &|b| b.missed_rotation.to_string(),
    ));
    s.push_str(&line(
        &format!("ADD(S) miss, e_r ≤ {MISS_ROTATION_DEG}°"),
        &|b| b.missed_position.to_string(),
    ));
    s.push_str(&line("ADD(S)@0.1d %", &|b| num(b.add_or_s_pct, 1)));
    s.push_str(&line("ADD@0.1d %", &|b| num(b.add_pct, 1)));
    s.push_str(&line("ADD-S@0.1d %", &|b| num(b.add_s_pct, 1)));
    s.push_str(&line("e_p (σ) cm", &|b| {
        mean_sigma(b.ep_cm_mean, b.ep_cm_std)
    }));
    s.push_str(&line("e_r (σ) deg", &|b| {
        mean_sigma(b.er_deg_mean, b.er_deg_std)
    }));
    s.push_str(&line("Proj@5pix %", &|b| num(b.proj5_pct, 1)));
    s.push_str(&line("Switch", &|b| b.switch.to_string()));
    s
}

/// One speed bin's cell group of Table II.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Table2Cell {
    /// ADD(S)@0.1d, %.
    pub add_or_s_pct: f64,
    /// Mean translation error, cm.
    pub ep_cm_mean: f64,
    /// Its σ, cm.
    pub ep_cm_std: f64,
    /// Mean rotation error, degrees.
    pub er_deg_mean: f64,
    /// Its σ, degrees.
    pub er_deg_std: f64,
}

impl From<&BinMetrics> for Table2Cell {
    fn from(b: &BinMetrics) -> Self {
        Self {
            add_or_s_pct: b.add_or_s_pct,
            ep_cm_mean: b.ep_cm_mean,
            ep_cm_std: b.ep_cm_std,
            er_deg_mean: b.er_deg_mean,
            er_deg_std: b.er_deg_std,
        }
    }
}

/// One row of Table II: a method on a scene, per speed bin.
#[derive(Clone, Debug, PartialEq)]
pub struct Table2Row {
    /// Scene name (`a`, `b`, `c`, an object name).
    pub scene: String,
    /// Method name (`Baseline`, `Ours`).
    pub method: String,
    /// Regular, Medium, Faster.
    pub bins: [Table2Cell; 3],
    /// Our Extreme column (v ≥ 1000 px/s).
    pub extreme: Table2Cell,
}

impl Table2Row {
    /// A row from an evaluation report.
    pub fn from_report(scene: &str, method: &str, r: &EvalReport) -> Self {
        Self {
            scene: scene.to_string(),
            method: method.to_string(),
            bins: [(&r.regular).into(), (&r.medium).into(), (&r.faster).into()],
            extreme: (&r.extreme).into(),
        }
    }
}

/// Table II: ADD(S), `e_p` (σ) cm, `e_r` (σ) deg per scene × Regular / Medium / Faster, plus Extreme.
pub fn table2(rows: &[Table2Row]) -> String {
    let mut s = header(&[
        "Scene",
        "Method",
        "Regular ADD(S)",
        "Regular e_p (σ) cm",
        "Regular e_r (σ) deg",
        "Medium ADD(S)",
        "Medium e_p (σ) cm",
        "Medium e_r (σ) deg",
        "Faster ADD(S)",
        "Faster e_p (σ) cm",
        "Faster e_r (σ) deg",
        "Extreme ADD(S)",
        "Extreme e_p (σ) cm",
        "Extreme e_r (σ) deg",
    ]);
    for r in rows {
        let mut cells = vec![r.scene.clone(), r.method.clone()];
        for c in r.bins.iter().chain(core::iter::once(&r.extreme)) {
            cells.push(num(c.add_or_s_pct, 1));
            cells.push(mean_sigma(c.ep_cm_mean, c.ep_cm_std));
            cells.push(mean_sigma(c.er_deg_mean, c.er_deg_std));
        }
        s.push_str(&row(&cells));
    }
    s
}

/// One row of the AMQ length ablation.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AmqAblationRow {
    /// Queue length N.
    pub n: usize,
    /// ADD(S)@0.1d, %.
    pub add_or_s_pct: f64,
    /// Mean rotation error, degrees.
    pub er_deg_mean: f64,
    /// Its σ, degrees.
    pub er_deg_std: f64,
    /// Switches (a count, or a mean over sequences).
    pub switch: f64,
    /// Tracker steps per second.
    pub fps: f64,
}

/// The AMQ length ablation (paper Table III): N, ADD(S), `e_r` (σ), Switch, FPS.
pub fn amq_ablation(rows: &[AmqAblationRow]) -> String {
    let mut s = header(&["N", "ADD(S) ↑", "e_r (σ) deg", "Switch ↓", "FPS ↑"]);
    for r in rows {
        s.push_str(&row(&[
            r.n.to_string(),
            num(r.add_or_s_pct, 1),
            mean_sigma(r.er_deg_mean, r.er_deg_std),
            num(r.switch, 1),
            num(r.fps, 0),
        ]));
    }
    s
}

/// One row of the cumulative ablation.
#[derive(Clone, Debug, PartialEq)]
pub struct CumulativeRow {
    /// Setting (`Baseline`, `+ M3D`, `+ AMQ`, `+ RPF`).
    pub setting: String,
    /// ADD@0.1d, %.
    pub add_pct: f64,
    /// ADD(S)@0.1d, %.
    pub add_or_s_pct: f64,
    /// Proj@5pix, %.
    pub proj5_pct: f64,
    /// Switches.
    pub switch: f64,
    /// Tracker steps per second.
    pub fps: f64,
}

/// The cumulative ablation (paper Table IV) with the paper's `= Total` row (last minus first).
pub fn cumulative_ablation(rows: &[CumulativeRow]) -> String {
    let mut s = header(&[
        "Setting",
        "ADD ↑",
        "ADD(S) ↑",
        "Proj@5pix ↑",
        "Switch ↓",
        "FPS ↑",
    ]);
    for r in rows {
        s.push_str(&row(&[
            r.setting.clone(),
            num(r.add_pct, 1),
            num(r.add_or_s_pct, 1),
            num(r.proj5_pct, 1),
            num(r.switch, 1),
            num(r.fps, 0),
        ]));
    }
    if let (Some(a), Some(b)) = (rows.first(), rows.last()) {
        if rows.len() > 1 {
            let d = |x: f64, y: f64, dec: usize| {
                let v = y - x;
                if v.is_finite() {
                    format!("{v:+.dec$}")
                } else {
                    "–".to_string()
                }
            };
            s.push_str(&row(&[
                "= Total".to_string(),
                d(a.add_pct, b.add_pct, 1),
                d(a.add_or_s_pct, b.add_or_s_pct, 1),
                d(a.proj5_pct, b.proj5_pct, 1),
                d(a.switch, b.switch, 1),
                d(a.fps, b.fps, 0),
            ]));
        }
    }
    s
}

/// One row of the RPF sampling distribution ablation.
#[derive(Clone, Debug, PartialEq)]
pub struct RpfDistributionRow {
    /// Distribution (`uniform`, `gaussian`, `laplace`, `beta`).
    pub distribution: String,
    /// ADD@0.1d, %.
    pub add_pct: f64,
    /// ADD(S)@0.1d, %.
    pub add_or_s_pct: f64,
    /// Mean translation error, cm.
    pub ep_cm_mean: f64,
    /// Mean rotation error, degrees.
    pub er_deg_mean: f64,
}

/// The RPF depth-sampling distribution ablation (paper Fig. 4's table).
pub fn rpf_distribution_ablation(rows: &[RpfDistributionRow]) -> String {
    let mut s = header(&["Distribution", "ADD ↑", "ADD(S) ↑", "e_p cm", "e_r deg"]);
    for r in rows {
        s.push_str(&row(&[
            r.distribution.clone(),
            num(r.add_pct, 1),
            num(r.add_or_s_pct, 1),
            num(r.ep_cm_mean, 2),
            num(r.er_deg_mean, 2),
        ]));
    }
    s
}

/// Timing of one pipeline stage, µs.
#[derive(Clone, Debug, PartialEq)]
pub struct StageTiming {
    /// Stage name (`events`, `m3d`, `amq`, `rpf`, `step`).
    pub stage: String,
    /// Steps measured.
    pub steps: usize,
    /// Median, µs.
    pub p50_us: f64,
    /// 99th percentile, µs.
    pub p99_us: f64,
    /// Maximum, µs.
    pub max_us: f64,
}

/// The runtime summary.
#[derive(Clone, Debug, PartialEq)]
pub struct Runtime {
    /// Per-stage timings.
    pub stages: Vec<StageTiming>,
    /// Tracker steps per second on one core.
    pub steps_per_s: f64,
    /// Initialisation time, ms.
    pub init_ms: f64,
}

/// The runtime table: per-stage steps, p50 / p99 / max µs, then steps/s and initialisation time.
pub fn runtime(r: &Runtime) -> String {
    let mut s = header(&["Stage", "steps", "p50 µs", "p99 µs", "max µs", "p99 / p50"]);
    for t in &r.stages {
        s.push_str(&row(&[
            t.stage.clone(),
            t.steps.to_string(),
            num(t.p50_us, 1),
            num(t.p99_us, 1),
            num(t.max_us, 1),
            num(t.p99_us / t.p50_us, 2),
        ]));
    }
    let _ = write!(
        s,
        "\nSteps/s (one core): {}; initialisation: {} ms\n",
        num(r.steps_per_s, 0),
        num(r.init_ms, 1)
    );
    s
}

/// One sequence's tracking-step timing: the per-step jitter of one workload, which the pooled
/// percentiles of [`Runtime`] mix with the differences between workloads.
#[derive(Clone, Debug, PartialEq)]
pub struct SequenceTiming {
    /// Sequence name.
    pub sequence: String,
    /// Tracker steps per second on one core, over all its steps (initialisation and lost ones too).
    pub steps_per_s: f64,
    /// Median tracking step, µs.
    pub p50_us: f64,
    /// 99th-percentile tracking step, µs.
    pub p99_us: f64,
}

/// The per-sequence tracking-step table.
pub fn sequence_timing(rows: &[SequenceTiming]) -> String {
    let mut s = header(&["Sequence", "steps/s", "p50 µs", "p99 µs", "p99 / p50"]);
    for r in rows {
        s.push_str(&row(&[
            r.sequence.clone(),
            num(r.steps_per_s, 0),
            num(r.p50_us, 1),
            num(r.p99_us, 1),
            num(r.p99_us / r.p50_us, 2),
        ]));
    }
    s
}

/// One row of the track-loss table: what the tracker lost and found again on one scene.
pub struct TrackLosses {
    /// Scene name.
    pub sequence: String,
    /// Steps run, all seeds.
    pub steps: u64,
    /// Steps spent searching (flagged lost, initialisation steps excluded), all seeds.
    pub searching_steps: u64,
    /// Re-initialisations after each seed's first.
    pub reinits: u32,
    /// Losses by reason and initialisation candidates, all seeds.
    pub stats: TrackStats,
}

/// The track-loss table: searching share, losses by reason, what became of the
/// initialisation's candidate centres, the tracks a re-detection replaced, and the colour
/// searches and the tracks they turned.
pub fn track_losses(rows: &[TrackLosses]) -> String {
    let mut s = header(&[
        "Scene",
        "steps searching %",
        "losses",
        "jump",
        "unexplained",
        "implausible",
        "re-initialisations",
        "candidates tried",
        "fitted poorly",
        "rejected by the right eye",
        "re-detections",
        "colour searches",
        "colour turns",
    ]);
    for r in rows {
        let st = &r.stats;
        let searching_pct = if r.steps > 0 {
            100.0 * r.searching_steps as f64 / r.steps as f64
        } else {
            f64::NAN
        };
        s.push_str(&row(&[
            r.sequence.clone(),
            num(searching_pct, 1),
            st.losses().to_string(),
            st.lost_jump.to_string(),
            st.lost_unexplained.to_string(),
            st.lost_implausible.to_string(),
            r.reinits.to_string(),
            st.init_candidates.to_string(),
            st.init_rejected_fit.to_string(),
            st.init_rejected_right_eye.to_string(),
            st.redetections.to_string(),
            st.colour_searches.to_string(),
            st.colour_turns.to_string(),
        ]));
    }
    s
}

/// The p-th percentile (0..=100, nearest rank) of `samples`; NaN when empty.
pub fn percentile(samples: &[f64], p: f64) -> f64 {
    let mut v: Vec<f64> = samples.iter().copied().filter(|x| !x.is_nan()).collect();
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    let rank = (p.clamp(0.0, 100.0) / 100.0 * v.len() as f64).ceil() as usize;
    v[rank.clamp(1, v.len()) - 1]
}

#[cfg(test)]
mod test {
    use super::*;

    #[test]
    fn sequence_timing_gives_each_sequence_its_own_ratio() {
        let rows = [
            SequenceTiming {
                sequence: "a".into(),
                steps_per_s: 612.4,
                p50_us: 1600.0,
                p99_us: 2000.0,
            },
            SequenceTiming {
                sequence: "c".into(),
                steps_per_s: 400.0,
                p50_us: 2000.0,
                p99_us: 6000.0,
            },
        ];
        let t = sequence_timing(&rows);
        let lines: Vec<&str> = t.lines().collect();
        assert_eq!(lines.len(), 4);
        assert_eq!(lines[2], "| a | 612 | 1600.0 | 2000.0 | 1.25 |");
        assert_eq!(lines[3], "| c | 400 | 2000.0 | 6000.0 | 3.00 |");
    }

    #[test]
    fn track_losses_sums_the_reasons_and_gives_the_searching_share() {
        let rows = [TrackLosses {
            sequence: "c".into(),
            steps: 2000,
            searching_steps: 250,
            reinits: 4,
            stats: TrackStats {
                lost_jump: 3,
                lost_unexplained: 1,
                lost_implausible: 0,
                init_candidates: 40,
                init_rejected_fit: 30,
                init_rejected_right_eye: 5,
                redetections: 2,
                colour_searches: 6,
                colour_turns: 1,
            },
        }];
        let t = track_losses(&rows);
        let lines: Vec<&str> = t.lines().collect();
        assert_eq!(lines.len(), 3);
        assert_eq!(
            lines[2],
            "| c | 12.5 | 4 | 3 | 1 | 0 | 4 | 40 | 30 | 5 | 2 | 6 | 1 |"
        );
    }

    #[test]
    fn percentile_nearest_rank() {
        let v: Vec<f64> = (1..=100).map(f64::from).collect();
        assert_eq!(percentile(&v, 50.0), 50.0);
        assert_eq!(percentile(&v, 99.0), 99.0);
        assert_eq!(percentile(&v, 100.0), 100.0);
        assert_eq!(percentile(&v, 0.0), 1.0);
        assert!(percentile(&[], 50.0).is_nan());
    }
}
