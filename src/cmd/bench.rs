//! `posestreamer bench`: the simulated benchmark in the paper's table layouts, with plots.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use clap::Args;
use posestreamer_sim::SceneKind;
use posestreamer_tracker::budget::{Budgets, STAGE_COUNT};
use posestreamer_tracker::pipeline::{Modules, TrackerConfig};
use posestreamer_tracker::rpf::Distribution;
use posestreamer_tracker::symmetry::Symmetry;
use serde_json::json;

use super::CmdError;
use crate::bench::{generate, run_timed, stage_names, BenchSequence, RunResult};
use crate::metrics::{BinMetrics, EvalReport};
use crate::profile::Profile;
use crate::report::{self, plot, table};
use crate::setup::tracker_config;

/// Arguments of `bench`.
#[derive(Debug, Args)]
pub struct BenchArgs {
    /// CI-sized subset: scene a for 1 s, Baseline and PoseStreamer only (under a minute).
    #[arg(long)]
    pub quick: bool,
    /// Seconds simulated per sequence (default 4, quick 1).
    #[arg(long)]
    pub seconds: Option<f64>,
    /// Simulator seed.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Output folder for bench.md, bench.json and the plots.
    #[arg(long, default_value = "results")]
    pub out: PathBuf,
    /// Board profile whose tracker parameters are benchmarked (default: the built-in rig).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Runs of PoseStreamer per sequence for the runtime table; each step keeps its shortest time
    /// (strips other processes' interference on a shared machine; the poses are identical).
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..=20))]
    pub timing_runs: u32,
}

/// Summary numbers the quick bench is checked against (also in bench.json).
#[derive(Clone, Copy, Debug, serde::Serialize)]
pub struct Headline {
    /// PoseStreamer ADD(S)@0.1d over all scored instants, %.
    pub ours_add_s_pct: f64,
    /// Baseline ADD(S)@0.1d, %.
    pub baseline_add_s_pct: f64,
    /// PoseStreamer steps per second on one core.
    pub steps_per_s: f64,
    /// Switches of PoseStreamer.
    pub switch: usize,
}

/// A benchmark sequence to generate: name, scene, optional object file stem and its symmetry.
type SequenceSpec = (String, SceneKind, Option<(String, Symmetry)>);

const OURS: [u8; 3] = [214, 39, 40];
const BASE: [u8; 3] = [31, 119, 180];

/// Runs the benchmark.
pub fn run_bench(args: BenchArgs) -> Result<(), CmdError> {
    let profile = Profile::load_or_default(args.config.as_deref())?;
    let ours_cfg = tracker_config(&profile);
    let seconds = args.seconds.unwrap_or(if args.quick { 1.0 } else { 4.0 });
    std::fs::create_dir_all(&args.out)
        .map_err(|e| format!("{}: cannot create: {e}", args.out.display()))?;

    let mut specs: Vec<SequenceSpec> = vec![("a".into(), SceneKind::A, None)];
    if !args.quick {
        specs.push(("b".into(), SceneKind::B, None));
        specs.push(("c".into(), SceneKind::C, None));
        for obj in ["lblock", "wedge"] {
            specs.push((
                format!("a/{obj}"),
                SceneKind::A,
                Some((obj.to_string(), Symmetry::None)),
            ));
        }
    }
    let mut seqs = Vec::new();
    for (name, scene, object) in specs {
        let object = match object {
            Some((file, sym)) => {
                let path = objects_dir().join(format!("{file}.obj"));
                let mesh = posestreamer_drivers::mesh::load_mesh(&path)
                    .map_err(|e| format!("{}: {e}", path.display()))?;
                Some((mesh, sym))
            }
            None => None,
        };
        let bar = progress_bar(seconds, &format!("simulating {name}"));
        let seq = generate(&name, scene, args.seed, seconds, object, |t| {
            bar.set_position(t / 1000);
        })?;
        bar.finish_and_clear();
        eprintln!(
            "sequence {name}: {:.1} s generated in {:.1} s, {} + {} events, {} frames, bins R/M/F/X {:?}",
            seconds,
            seq.generation_s,
            seq.recording.events[0].len(),
            seq.recording.events[1].len(),
            seq.recording.frames.len(),
            seq.bin_counts
        );
        seqs.push(seq);
    }

    let baseline_cfg = TrackerConfig {
        modules: Modules::BASELINE,
        ..ours_cfg
    };
    let mut table2_rows = Vec::new();
    let mut ours_runs: Vec<(String, RunResult)> = Vec::new();
    let mut base_runs: Vec<(String, RunResult)> = Vec::new();
    for seq in &seqs {
        let base = run_logged(seq, baseline_cfg, "Baseline")?;
        let ours = run_logged_timed(seq, ours_cfg, "PoseStreamer", args.timing_runs)?;
        table2_rows.push(table::Table2Row::from_report(
            &seq.name,
            "Baseline",
            &base.report,
        ));
        table2_rows.push(table::Table2Row::from_report(
            &seq.name,
            "PoseStreamer",
            &ours.report,
        ));
        base_runs.push((seq.name.clone(), base));
        ours_runs.push((seq.name.clone(), ours));
    }

    let mut md = String::new();
    let _ = writeln!(
        md,
        "# PoseStreamer benchmark (simulated MoCapCube6D-style sequences)\n"
    );
    let _ = writeln!(
        md,
        "{} s per sequence, seed {}, profile `{}`; scored at every RGB frame time (DESIGN.md §5). \
         Cube scenes use ADD-S, the non-symmetric objects ADD.\n",
        seconds, args.seed, profile.board.name
    );
    let _ = writeln!(md, "## Sequences\n\n| Sequence | events L+R | frames | Regular | Medium | Faster | Extreme | generation s |\n|---|---|---|---|---|---|---|---|");
    for s in &seqs {
        let _ = writeln!(
            md,
            "| {} | {} | {} | {} | {} | {} | {} | {:.1} |",
            s.name,
            s.recording.events[0].len() + s.recording.events[1].len(),
            s.recording.frames.len(),
            s.bin_counts[0],
            s.bin_counts[1],
            s.bin_counts[2],
            s.bin_counts[3],
            s.generation_s
        );
    }
    let _ = writeln!(
        md,
        "\n## Table II: ADD(S)@0.1d %, e_p (σ) cm, e_r (σ) deg per speed bin\n"
    );
    md.push_str(&table::table2(&table2_rows));

    let mut json_ablations = serde_json::Map::new();
    if !args.quick {
        let a = &seqs[0];
        // AMQ length N = 0..4.
        let mut rows = Vec::new();
        for n in 0..=4 {
            let r = run_logged(
                a,
                TrackerConfig {
                    amq_len: n,
                    ..ours_cfg
                },
                &format!("AMQ N={n}"),
            )?;
            let o = &r.report.overall;
            rows.push(table::AmqAblationRow {
                n,
                add_or_s_pct: o.add_or_s_pct,
                er_deg_mean: o.er_deg_mean,
                er_deg_std: o.er_deg_std,
                switch: o.switch as f64,
                fps: r.steps_per_s(),
            });
        }
        let _ = writeln!(md, "\n## AMQ length ablation (scene a)\n");
        md.push_str(&table::amq_ablation(&rows));
        json_ablations.insert("amq".into(), json!(rows.iter().map(|r| json!({"n": r.n, "add_s_pct": r.add_or_s_pct, "er_deg": r.er_deg_mean, "switch": r.switch, "fps": r.fps})).collect::<Vec<_>>()));

        // Cumulative: Baseline, +M3D, +AMQ, +RPF.
        let steps = [
            ("Baseline", Modules::BASELINE),
            (
                "+ M3D",
                Modules {
                    events: true,
                    m3d: true,
                    amq: false,
                    rpf: false,
                    stereo_depth: false,
                },
            ),
            (
                "+ AMQ",
                Modules {
                    events: true,
                    m3d: true,
                    amq: true,
                    rpf: false,
                    stereo_depth: false,
                },
            ),
            (
                "+ RPF",
                Modules {
                    stereo_depth: false,
                    ..Modules::FULL
                },
            ),
            ("+ stereo depth and refinement (ours)", Modules::FULL),
        ];
        let mut rows = Vec::new();
        for (name, modules) in steps {
            let r = run_logged(
                a,
                TrackerConfig {
                    modules,
                    ..ours_cfg
                },
                name,
            )?;
            let o = &r.report.overall;
            rows.push(table::CumulativeRow {
                setting: name.into(),
                add_pct: o.add_pct,
                add_or_s_pct: o.add_or_s_pct,
                proj5_pct: o.proj5_pct,
                switch: o.switch as f64,
                fps: r.steps_per_s(),
            });
        }
        let _ = writeln!(md, "\n## Cumulative ablation (scene a)\n");
        md.push_str(&table::cumulative_ablation(&rows));
        json_ablations.insert("cumulative".into(), json!(rows.iter().map(|r| json!({"setting": r.setting, "add_pct": r.add_pct, "add_s_pct": r.add_or_s_pct, "proj5_pct": r.proj5_pct, "switch": r.switch, "fps": r.fps})).collect::<Vec<_>>()));

        // RPF sampling distributions, on scene c: the ray hypotheses only run where the refinement
        // from the prediction fails, which on scenes a and b it never does (0 searches in 2000 steps
        // of each), and the occluders of scene c make it fail (219 searches, 60 won).
        let c = seqs
            .iter()
            .find(|s| s.name == "c")
            .ok_or_else(|| "bench: scene c was not generated".to_string())?;
        let mut rows = Vec::new();
        for (name, d) in [
            ("uniform", Distribution::Uniform),
            ("gaussian", Distribution::Gaussian),
            ("laplace", Distribution::Laplace),
            ("beta", Distribution::Beta),
        ] {
            let mut cfg = ours_cfg;
            cfg.rpf.distribution = d;
            let r = run_logged(c, cfg, name)?;
            let o = &r.report.overall;
            rows.push(table::RpfDistributionRow {
                distribution: name.into(),
                add_pct: o.add_pct,
                add_or_s_pct: o.add_or_s_pct,
                ep_cm_mean: o.ep_cm_mean,
                er_deg_mean: o.er_deg_mean,
            });
        }
        let _ = writeln!(
            md,
            "\n## RPF sampling distribution ablation (scene c: on a and b the ray search never runs)\n"
        );
        md.push_str(&table::rpf_distribution_ablation(&rows));
        json_ablations.insert("rpf_distribution".into(), json!(rows.iter().map(|r| json!({"distribution": r.distribution, "add_pct": r.add_pct, "add_s_pct": r.add_or_s_pct, "ep_cm": r.ep_cm_mean, "er_deg": r.er_deg_mean})).collect::<Vec<_>>()));
    }

    // Runtime over every PoseStreamer run.
    let runtime = runtime_summary(ours_runs.iter().map(|(_, r)| r));
    let _ = writeln!(md, "\n## Runtime (one core, PoseStreamer, all sequences)\n");
    if args.timing_runs > 1 {
        let _ = writeln!(
            md,
            "Per step, the shortest of {} identical runs (strips other processes' interference).\n",
            args.timing_runs
        );
    }
    md.push_str(&table::runtime(&runtime));
    let per_sequence: Vec<_> = ours_runs
        .iter()
        .map(|(name, r)| {
            let step: Vec<f64> = r.step_us.iter().map(|&v| f64::from(v)).collect();
            table::SequenceTiming {
                sequence: name.clone(),
                steps_per_s: r.steps_per_s(),
                p50_us: table::percentile(&step, 50.0),
                p99_us: table::percentile(&step, 99.0),
            }
        })
        .collect();
    let _ = writeln!(
        md,
        "\nPer sequence (one workload each): steps/s over all its steps, p50 / p99 of its tracking steps:\n"
    );
    md.push_str(&table::sequence_timing(&per_sequence));
    let over = overrun_share(ours_runs.iter().map(|(_, r)| r), &ours_cfg.budgets);
    let _ = writeln!(md, "\n{}", over.line(&ours_cfg.budgets));

    let headline = headline(&ours_runs, &base_runs, runtime.steps_per_s);
    let _ = writeln!(
        md,
        "\nHeadline: ADD(S)@0.1d PoseStreamer {:.1} % vs Baseline {:.1} %, Switch {}, {:.0} steps/s.",
        headline.ours_add_s_pct, headline.baseline_add_s_pct, headline.switch, headline.steps_per_s
    );

    write_plots(&args.out, &seqs, &ours_runs, &base_runs)?;
    let _ = writeln!(
        md,
        "\n![error over time](error_over_time_a.png)\n\n![ADD(S) per bin](add_s_per_bin.png)"
    );

    let json = json!({
        "seconds": seconds,
        "seed": args.seed,
        "quick": args.quick,
        "headline": headline,
        "sequences": seqs.iter().map(|s| json!({"name": s.name, "bins": s.bin_counts, "generation_s": s.generation_s})).collect::<Vec<_>>(),
        "table2": ours_runs.iter().zip(&base_runs).map(|((n, o), (_, b))| json!({"sequence": n, "ours": report_json(&o.report), "baseline": report_json(&b.report), "ours_steps_per_s": o.steps_per_s(), "ours_reinits": o.reinits})).collect::<Vec<_>>(),
        "ablations": json_ablations,
        "runtime": {
            "steps_per_s": runtime.steps_per_s,
            "init_ms": runtime.init_ms,
            "stages": runtime.stages.iter().map(|s| json!({"stage": s.stage, "p50_us": s.p50_us, "p99_us": s.p99_us, "max_us": s.max_us})).collect::<Vec<_>>(),
            "per_sequence": per_sequence.iter().map(|s| json!({"sequence": s.sequence, "steps_per_s": s.steps_per_s, "p50_us": s.p50_us, "p99_us": s.p99_us})).collect::<Vec<_>>(),
            "timing_runs": args.timing_runs,
            "budgets_us": {"stages": ours_cfg.budgets.stage_us, "step": ours_cfg.budgets.step_us},
            "overrun_steps": over.any,
            "overrun_stage_steps": over.stage,
            "overrun_step_total": over.step,
            "steps": over.steps,
        },
    });
    let md_path = args.out.join("bench.md");
    std::fs::write(&md_path, &md).map_err(|e| format!("{}: {e}", md_path.display()))?;
    let json_path = args.out.join("bench.json");
    let text = serde_json::to_string_pretty(&json).map_err(|e| e.to_string())?;
    std::fs::write(&json_path, text).map_err(|e| format!("{}: {e}", json_path.display()))?;
    print!("{md}");
    eprintln!("wrote {} and {}", md_path.display(), json_path.display());
    Ok(())
}

fn report_json(r: &EvalReport) -> serde_json::Value {
    serde_json::to_value(r).unwrap_or(serde_json::Value::Null)
}

fn run_logged(seq: &BenchSequence, cfg: TrackerConfig, what: &str) -> Result<RunResult, CmdError> {
    run_logged_timed(seq, cfg, what, 1)
}

fn run_logged_timed(
    seq: &BenchSequence,
    cfg: TrackerConfig,
    what: &str,
    runs: u32,
) -> Result<RunResult, CmdError> {
    let r = run_timed(seq, cfg, runs)?;
    eprintln!(
        "  {:>14} on {:>8}: ADD(S) {:5.1} %, e_p {:.2} cm, e_r {:.1}°, switch {}, {:.0} steps/s, reinit {}",
        what,
        seq.name,
        r.report.overall.add_or_s_pct,
        r.report.overall.ep_cm_mean,
        r.report.overall.er_deg_mean,
        r.report.overall.switch,
        r.steps_per_s(),
        r.reinits
    );
    Ok(r)
}

fn headline(
    ours: &[(String, RunResult)],
    base: &[(String, RunResult)],
    steps_per_s: f64,
) -> Headline {
    let pooled = |runs: &[(String, RunResult)]| pooled_add_s(runs, |r| &r.overall);
    Headline {
        ours_add_s_pct: pooled(ours),
        baseline_add_s_pct: pooled(base),
        steps_per_s,
        switch: ours.iter().map(|(_, r)| r.report.overall.switch).sum(),
    }
}

/// ADD(S)@0.1d pooled over runs (weighted by scored instants) in the bin `bin` picks; 0 when empty.
fn pooled_add_s(runs: &[(String, RunResult)], bin: impl Fn(&EvalReport) -> &BinMetrics) -> f64 {
    let (mut hit, mut n) = (0.0, 0usize);
    for (_, r) in runs {
        let b = bin(&r.report);
        if b.count > 0 && b.add_or_s_pct.is_finite() {
            hit += b.add_or_s_pct * b.count as f64;
            n += b.count;
        }
    }
    if n == 0 {
        0.0
    } else {
        hit / n as f64
    }
}

/// Steps over their budgets, counted on the (minimum) timings the runtime table shows.
struct OverrunShare {
    steps: u64,
    any: u64,
    step: u64,
    stage: [u64; STAGE_COUNT],
}

impl OverrunShare {
    fn line(&self, b: &Budgets) -> String {
        let pct = |n: u64| 100.0 * n as f64 / self.steps.max(1) as f64;
        let mut s = format!(
            "Budget overruns (budgets µs: events {}, m3d {}, amq {}, rpf {}, step {}): {} of {} steps ({:.1} %); step total over {:.1} %",
            b.stage_us[0], b.stage_us[1], b.stage_us[2], b.stage_us[3], b.step_us,
            self.any, self.steps, pct(self.any), pct(self.step)
        );
        for (name, n) in stage_names().iter().zip(self.stage) {
            let _ = write!(s, ", {name} {:.1} %", pct(n));
        }
        s
    }
}

fn overrun_share<'a>(runs: impl Iterator<Item = &'a RunResult>, b: &Budgets) -> OverrunShare {
    let mut o = OverrunShare {
        steps: 0,
        any: 0,
        step: 0,
        stage: [0; STAGE_COUNT],
    };
    for r in runs {
        for (st, &total) in r.stage_us.iter().zip(&r.all_us) {
            o.steps += 1;
            let mut any = false;
            for (i, (&v, &budget)) in st.iter().zip(&b.stage_us).enumerate() {
                if v > budget {
                    o.stage[i] += 1;
                    any = true;
                }
            }
            if total > b.step_us {
                o.step += 1;
                any = true;
            }
            o.any += u64::from(any);
        }
    }
    o
}

fn runtime_summary<'a>(runs: impl Iterator<Item = &'a RunResult>) -> table::Runtime {
    let mut per_stage: Vec<Vec<f64>> = vec![Vec::new(); STAGE_COUNT];
    let mut step = Vec::new();
    let mut lost = Vec::new();
    let mut all = Vec::new();
    let mut init = Vec::new();
    let (mut steps, mut secs) = (0u64, 0.0);
    for r in runs {
        for s in &r.stage_us {
            for (i, v) in s.iter().enumerate() {
                per_stage[i].push(f64::from(*v));
            }
        }
        step.extend(r.step_us.iter().map(|&v| f64::from(v)));
        lost.extend(r.lost_us.iter().map(|&v| f64::from(v)));
        all.extend(r.all_us.iter().map(|&v| f64::from(v)));
        init.extend(r.init_us.iter().map(|&v| f64::from(v)));
        steps += r.steps;
        secs += r.track_s;
    }
    let timing = |stage: &str, v: &[f64]| table::StageTiming {
        stage: stage.into(),
        p50_us: table::percentile(v, 50.0),
        p99_us: table::percentile(v, 99.0),
        max_us: v.iter().copied().fold(f64::NAN, f64::max),
    };
    let mut stages: Vec<_> = stage_names()
        .iter()
        .zip(&per_stage)
        .map(|(n, v)| timing(n, v))
        .collect();
    stages.push(timing("step (tracking)", &step));
    stages.push(timing("step (lost, searching)", &lost));
    stages.push(timing("step (all, init included)", &all));
    table::Runtime {
        stages,
        steps_per_s: if secs > 0.0 { steps as f64 / secs } else { 0.0 },
        init_ms: if init.is_empty() {
            f64::NAN
        } else {
            init.iter().sum::<f64>() / init.len() as f64 / 1000.0
        },
    }
}

fn write_plots(
    out: &Path,
    seqs: &[BenchSequence],
    ours: &[(String, RunResult)],
    base: &[(String, RunResult)],
) -> Result<(), CmdError> {
    for ((seq, (_, o)), (_, b)) in seqs.iter().zip(ours).zip(base) {
        let metric = |f: &crate::metrics::FrameScore| f.add_s_m * 1000.0;
        let p = plot::LinePlot {
            title: format!("SCENE {}: ADD-S OVER TIME", seq.name.to_uppercase()),
            x_label: "TIME S".into(),
            y_label: "ADD-S MM".into(),
            series: vec![
                report::frame_series("BASELINE", BASE, &b.report.frames, metric),
                report::frame_series("POSESTREAMER", OURS, &o.report.frames, metric),
            ],
        };
        let file = out.join(format!(
            "error_over_time_{}.png",
            seq.name.replace('/', "_")
        ));
        let pix = plot::render_line_plot(&p, 800, 400).map_err(|e| format!("{e:?}"))?;
        plot::save_png(&pix, &file).map_err(|e| format!("{}: {e:?}", file.display()))?;
    }
    let pooled = |runs: &[(String, RunResult)], name: &str, color| {
        let bins: [fn(&EvalReport) -> &BinMetrics; 4] =
            [|r| &r.regular, |r| &r.medium, |r| &r.faster, |r| &r.extreme];
        plot::BarSeries {
            name: name.to_string(),
            color,
            values: bins.iter().map(|bin| pooled_add_s(runs, bin)).collect(),
        }
    };
    let bars = plot::BarPlot {
        title: "ADD(S)@0.1D PER SPEED BIN, ALL SEQUENCES".into(),
        y_label: "%".into(),
        groups: report::SPEED_BIN_NAMES
            .iter()
            .map(|s| s.to_uppercase())
            .collect(),
        series: vec![
            pooled(base, "BASELINE", BASE),
            pooled(ours, "POSESTREAMER", OURS),
        ],
        y_max: Some(100.0),
    };
    let file = out.join("add_s_per_bin.png");
    let pix = plot::render_bar_plot(&bars, 800, 400).map_err(|e| format!("{e:?}"))?;
    plot::save_png(&pix, &file).map_err(|e| format!("{}: {e:?}", file.display()))?;
    Ok(())
}

fn objects_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("firmware-config/objects")
}

fn progress_bar(seconds: f64, msg: &str) -> indicatif::ProgressBar {
    let bar = indicatif::ProgressBar::new((seconds * 1000.0) as u64);
    bar.set_style(
        indicatif::ProgressStyle::with_template("{msg} [{bar:30}] {pos}/{len} ms sim time ({eta})")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    bar.set_message(msg.to_string());
    bar
}
