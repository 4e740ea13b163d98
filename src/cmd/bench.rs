//! `posestreamer bench`: the simulated benchmark in the paper's table layouts, with plots.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use clap::Args;
use posestreamer_drivers::mesh::MeshData;
use posestreamer_hal::StereoCalib;
use posestreamer_sim::{SceneKind, DEFAULT_CALIB};
use posestreamer_tracker::budget::{Budgets, STAGE_COUNT};
use posestreamer_tracker::pipeline::{Modules, TrackerConfig};
use posestreamer_tracker::rpf::Distribution;
use posestreamer_tracker::symmetry::Symmetry;
use serde_json::json;

use super::CmdError;
use crate::bench::{build_measured, generate, run_timed, stage_names, BenchSequence, RunResult};
use crate::metrics::{BinMetrics, EvalReport};
use crate::profile::Profile;
use crate::report::{self, plot, table};
use crate::setup::tracker_config;

/// Arguments of `bench`.
#[derive(Debug, Args)]
pub struct BenchArgs {
    /// CI-sized subset: scene a for 1 s, Baseline and PoseStreamer only, and PoseStreamer on 0.2 s
    /// of scene a at 640×480 (under a minute).
    #[arg(long)]
    pub quick: bool,
    /// Seconds simulated per sequence (default 4, quick 1).
    #[arg(long)]
    pub seconds: Option<f64>,
    /// First simulator seed: each scene runs on seeds `seed`, `seed + 1`, ... (`--seeds` of them).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Sequences per scene, each with its own seed (default 5, quick 1). The tables pool a scene's
    /// instants, so that a bin's percentage rests on more than one trajectory.
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..=20))]
    pub seeds: Option<u32>,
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

const OURS: [u8; 3] = [214, 39, 40];
const BASE: [u8; 3] = [31, 119, 180];

/// Runs the benchmark.
pub fn run_bench(args: BenchArgs) -> Result<(), CmdError> {
    let profile = Profile::load_or_default(args.config.as_deref())?;
    let ours_cfg = tracker_config(&profile);
    let seconds = args.seconds.unwrap_or(if args.quick { 1.0 } else { 4.0 });
    let seed_count = args.seeds.unwrap_or(if args.quick { 1 } else { 5 });
    let seeds = args.seed..args.seed + u64::from(seed_count);
    std::fs::create_dir_all(&args.out)
        .map_err(|e| format!("{}: cannot create: {e}", args.out.display()))?;

    let specs = scene_specs(args.quick)?;
    let baseline_cfg = TrackerConfig {
        modules: Modules::BASELINE,
        ..ours_cfg
    };
    let mut ablations = if args.quick {
        Ablations::default()
    } else {
        Ablations::new(ours_cfg)
    };
    let mut scenes: Vec<SceneRuns> = specs
        .iter()
        .map(|s| SceneRuns {
            name: s.name.clone(),
            sequences: Vec::new(),
            baseline: Vec::new(),
            ours: Vec::new(),
            vga_core_bytes: None,
        })
        .collect();
    // Seed by seed, so that only one sequence's sensor data is held at a time (scene b's is
    // about 0.3 GB): each sequence is generated, run in every configuration that reads it, dropped.
    for seed in seeds.clone() {
        for (spec, scene) in specs.iter().zip(&mut scenes) {
            let label = format!("{} seed {seed}", spec.name);
            let seq = generate_shown(
                &label,
                spec.scene,
                seed,
                seconds,
                DEFAULT_CALIB,
                spec.object.clone(),
            )?;
            let info = SequenceInfo::of(&seq, seed);
            eprintln!(
                "sequence {label}: {seconds:.1} s generated in {:.1} s, {} events, {} frames, bins R/M/F/X {:?}",
                info.generation_s, info.events, info.frames, info.bins
            );
            scene.sequences.push(info);
            if scene.sequences.len() == 1 {
                // The object's tracker at 640×480 too (constructed only): the memory bound holds
                // at both sizes for every object, not for the cube of the 640×480 run alone.
                scene.vga_core_bytes = build_measured(&seq, ours_cfg, VGA_CALIB)?.1;
            }
            scene
                .baseline
                .push(run_logged(&seq, baseline_cfg, "Baseline")?);
            scene.ours.push(run_logged_timed(
                &seq,
                ours_cfg,
                "PoseStreamer",
                args.timing_runs,
            )?);
            for ab in ablations.reading(&spec.name) {
                ab.runs.push(run_logged(&seq, ab.config, &ab.label)?);
            }
        }
    }

    // DESIGN §6 also asks for ≥ 500 steps/s at 640×480: one sequence of scene a there.
    let vga_seconds = if args.quick {
        VGA_SECONDS_QUICK
    } else {
        VGA_SECONDS
    };
    let vga = {
        let label = format!("a 640x480 seed {}", args.seed);
        let seq = generate_shown(
            &label,
            SceneKind::A,
            args.seed,
            vga_seconds,
            VGA_CALIB,
            None,
        )?;
        eprintln!(
            "sequence {label}: {vga_seconds:.1} s generated in {:.1} s",
            seq.generation_s
        );
        run_logged_timed(&seq, ours_cfg, "PoseStreamer", args.timing_runs)?
    };

    let mut md = String::new();
    let _ = writeln!(
        md,
        "# PoseStreamer benchmark (simulated MoCapCube6D-style sequences)\n"
    );
    let _ = writeln!(
        md,
        "{} s per sequence, {} per scene (seeds {}–{}), profile `{}`; scored at every RGB frame \
         time (DESIGN.md §5), a scene's seeds pooled. Cube scenes use ADD-S, the non-symmetric \
         objects ADD.\n",
        seconds,
        seed_count,
        seeds.start,
        seeds.end - 1,
        profile.board.name
    );
    let _ = writeln!(md, "## Sequences\n\n| Sequence | Seed | events L+R | frames | Regular | Medium | Faster | Extreme | generation s |\n|---|---|---|---|---|---|---|---|---|");
    for scene in &scenes {
        for s in &scene.sequences {
            let _ = writeln!(
                md,
                "| {} | {} | {} | {} | {} | {} | {} | {} | {:.1} |",
                scene.name,
                s.seed,
                s.events,
                s.frames,
                s.bins[0],
                s.bins[1],
                s.bins[2],
                s.bins[3],
                s.generation_s
            );
        }
    }
    let mut table2_rows = Vec::new();
    let mut pooled_ours = Vec::new();
    let mut pooled_base = Vec::new();
    for scene in &scenes {
        let base = Pooled::of(&scene.baseline)?;
        let ours = Pooled::of(&scene.ours)?;
        table2_rows.push(table::Table2Row::from_report(
            &scene.name,
            "Baseline",
            &base.report,
        ));
        table2_rows.push(table::Table2Row::from_report(
            &scene.name,
            "PoseStreamer",
            &ours.report,
        ));
        pooled_base.push(base);
        pooled_ours.push(ours);
    }
    let _ = writeln!(
        md,
        "\n## Table II: ADD(S)@0.1d %, e_p (σ) cm, e_r (σ) deg per speed bin\n"
    );
    md.push_str(&table::table2(&table2_rows));
    if seed_count > 1 {
        let _ = writeln!(
            md,
            "\nPoseStreamer's ADD(S)@0.1d over all instants of each sequence, seed by seed (the \
             spread the pooled rows average over):\n"
        );
        md.push_str(&per_seed_table(&scenes, seeds.clone()));
    }
    let losses: Vec<table::TrackLosses> = scenes.iter().map(track_losses).collect();
    let _ = writeln!(
        md,
        "\n## Track losses (PoseStreamer, a scene's seeds together)\n\nWhy the tracker lost the \
         object, what became of the candidate centres its initialisation searched at, and how \
         often a re-detection replaced a doubtful track (`Tracker::track_stats`); steps \
         searching include each seed's start.\n"
    );
    md.push_str(&table::track_losses(&losses));

    let mut json_ablations = serde_json::Map::new();
    if !args.quick {
        let mut rows = Vec::new();
        for (n, ab) in ablations.amq.iter().enumerate() {
            let p = Pooled::of(&ab.runs)?;
            let o = &p.report.overall;
            rows.push(table::AmqAblationRow {
                n,
                add_or_s_pct: o.add_or_s_pct,
                er_deg_mean: o.er_deg_mean,
                er_deg_std: o.er_deg_std,
                switch: o.switch as f64,
                fps: p.steps_per_s,
            });
        }
        let _ = writeln!(md, "\n## AMQ length ablation (scene a)\n");
        md.push_str(&table::amq_ablation(&rows));
        json_ablations.insert("amq".into(), json!(rows.iter().map(|r| json!({"n": r.n, "add_s_pct": r.add_or_s_pct, "er_deg": r.er_deg_mean, "switch": r.switch, "fps": r.fps})).collect::<Vec<_>>()));

        let mut rows = Vec::new();
        for ab in &ablations.cumulative {
            let p = Pooled::of(&ab.runs)?;
            let o = &p.report.overall;
            rows.push(table::CumulativeRow {
                setting: ab.label.clone(),
                add_pct: o.add_pct,
                add_or_s_pct: o.add_or_s_pct,
                proj5_pct: o.proj5_pct,
                switch: o.switch as f64,
                fps: p.steps_per_s,
            });
        }
        let _ = writeln!(md, "\n## Cumulative ablation (scene a)\n");
        md.push_str(&table::cumulative_ablation(&rows));
        json_ablations.insert("cumulative".into(), json!(rows.iter().map(|r| json!({"setting": r.setting, "add_pct": r.add_pct, "add_s_pct": r.add_or_s_pct, "proj5_pct": r.proj5_pct, "switch": r.switch, "fps": r.fps})).collect::<Vec<_>>()));

        let mut rows = Vec::new();
        for ab in &ablations.rpf_distribution {
            let o = Pooled::of(&ab.runs)?.report.overall;
            rows.push(table::RpfDistributionRow {
                distribution: ab.label.clone(),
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
    let all_ours = || scenes.iter().flat_map(|s| &s.ours);
    let runtime = runtime_summary(all_ours());
    let machine = machine_description();
    let _ = writeln!(md, "\n## Runtime (one core, PoseStreamer, all sequences)\n");
    // Timings only compare on the same machine: name it.
    let _ = writeln!(md, "Machine: {machine}.\n");
    if args.timing_runs > 1 {
        let _ = writeln!(
            md,
            "Per step, the shortest of {} identical runs (strips other processes' interference).\n",
            args.timing_runs
        );
    }
    md.push_str(&table::runtime(&runtime));
    let per_scene: Vec<_> = scenes
        .iter()
        .map(|scene| sequence_timing(&scene.name, &scene.ours))
        .collect();
    let _ = writeln!(
        md,
        "\nPer scene (one workload each, all its seeds): steps/s over all its steps, p50 / p99 of its tracking steps:\n"
    );
    md.push_str(&table::sequence_timing(&per_scene));
    let over = overrun_share(all_ours(), &ours_cfg.budgets);
    let _ = writeln!(md, "\n{}", over.line(&ours_cfg.budgets));
    let vga_timing = sequence_timing(
        &format!("a, {}x{}", VGA_CALIB.width, VGA_CALIB.height),
        [&vga],
    );
    let _ = writeln!(
        md,
        "\n## Runtime at {}x{} (DESIGN.md §6: ≥ 500 steps/s)\n\nScene a, seed {}, {vga_seconds} s, the \
         same profile (the cube projects {:.2} × as wide); ADD(S)@0.1d {:.1} %.\n",
        VGA_CALIB.width,
        VGA_CALIB.height,
        args.seed,
        VGA_CALIB.fx / DEFAULT_CALIB.fx,
        vga.report.overall.add_or_s_pct
    );
    md.push_str(&table::sequence_timing(std::slice::from_ref(&vga_timing)));
    let memory = Memory::of(
        all_ours(),
        scenes.iter().map(|s| s.vga_core_bytes),
        &vga,
        args.timing_runs,
    );
    md.push_str(&memory.section());

    let headline = Headline {
        ours_add_s_pct: pooled_add_s(pooled_ours.iter().map(|p| &p.report), |r| &r.overall),
        baseline_add_s_pct: pooled_add_s(pooled_base.iter().map(|p| &p.report), |r| &r.overall),
        steps_per_s: runtime.steps_per_s,
        switch: pooled_ours.iter().map(|p| p.report.overall.switch).sum(),
    };
    let _ = writeln!(
        md,
        "\nHeadline: ADD(S)@0.1d PoseStreamer {:.1} % vs Baseline {:.1} %, Switch {}, {:.0} steps/s.",
        headline.ours_add_s_pct, headline.baseline_add_s_pct, headline.switch, headline.steps_per_s
    );

    write_plots(&args.out, &scenes, &pooled_ours, &pooled_base)?;
    let _ = writeln!(
        md,
        "\n![error over time](error_over_time_a.png)\n\n![ADD(S) per bin](add_s_per_bin.png)"
    );

    let json = json!({
        "seconds": seconds,
        "seed": args.seed,
        "seeds": seed_count,
        "quick": args.quick,
        "headline": headline,
        "sequences": scenes.iter().flat_map(|sc| sc.sequences.iter().map(|s| json!({"name": sc.name, "seed": s.seed, "bins": s.bins, "generation_s": s.generation_s}))).collect::<Vec<_>>(),
        "table2": scenes.iter().zip(pooled_ours.iter().zip(&pooled_base)).zip(&losses).map(|((sc, (o, b)), l)| json!({
            "sequence": sc.name,
            "ours": report_json(&o.report),
            "baseline": report_json(&b.report),
            "ours_steps_per_s": o.steps_per_s,
            "ours_reinits": l.reinits,
            "ours_track": {
                "steps": l.steps,
                "searching_steps": l.searching_steps,
                "losses": l.stats.losses(),
                "lost_jump": l.stats.lost_jump,
                "lost_unexplained": l.stats.lost_unexplained,
                "lost_implausible": l.stats.lost_implausible,
                "init_candidates": l.stats.init_candidates,
                "init_rejected_fit": l.stats.init_rejected_fit,
                "init_rejected_right_eye": l.stats.init_rejected_right_eye,
                "redetections": l.stats.redetections,
            },
            "ours_add_s_pct_per_seed": sc.ours.iter().map(|r| r.report.overall.add_or_s_pct).collect::<Vec<_>>(),
        })).collect::<Vec<_>>(),
        "ablations": json_ablations,
        "runtime": {
            "steps_per_s": runtime.steps_per_s,
            "init_ms": runtime.init_ms,
            "stages": runtime.stages.iter().map(|s| json!({"stage": s.stage, "steps": s.steps, "p50_us": s.p50_us, "p99_us": s.p99_us, "max_us": s.max_us})).collect::<Vec<_>>(),
            "per_sequence": per_scene.iter().map(timing_json).collect::<Vec<_>>(),
            "vga": {
                "width": VGA_CALIB.width,
                "height": VGA_CALIB.height,
                "seconds": vga_seconds,
                "add_s_pct": vga.report.overall.add_or_s_pct,
                "timing": timing_json(&vga_timing),
            },
            "timing_runs": args.timing_runs,
            "memory": {
                "core_bytes": memory.core_bytes,
                "vga_core_bytes": memory.vga_core_bytes,
                "step_allocations": memory.step_allocations,
                "steps": memory.steps,
            },
            "machine": machine,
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

/// A benchmark scene: its name, the simulated scene and the object (`None`: the cube).
struct SceneSpec {
    name: String,
    scene: SceneKind,
    object: Option<(MeshData, Symmetry)>,
}

/// The cameras of the 640×480 runtime run: the default rig's field of view (its focal length
/// scaled with the width), centred, the same baseline.
pub const VGA_CALIB: StereoCalib = StereoCalib {
    width: 640,
    height: 480,
    fx: 555.0,
    fy: 555.0,
    cx: 319.5,
    cy: 239.5,
    baseline_m: 0.1,
};

/// Seconds of the 640×480 run: its generation takes about 50 s per simulated second on a 2-core
/// host.
const VGA_SECONDS: f64 = 2.0;

/// Seconds of the 640×480 run with `--quick` (100 steps).
const VGA_SECONDS_QUICK: f64 = 0.2;

/// Steps/s over all of `runs`' steps, and p50 / p99 of their tracking steps.
fn sequence_timing<'a>(
    name: &str,
    runs: impl IntoIterator<Item = &'a RunResult>,
) -> table::SequenceTiming {
    let runs: Vec<&RunResult> = runs.into_iter().collect();
    let step_us: Vec<f64> = runs
        .iter()
        .flat_map(|r| &r.step_us)
        .map(|&v| f64::from(v))
        .collect();
    table::SequenceTiming {
        sequence: name.to_string(),
        steps_per_s: steps_per_s(runs.iter().copied()),
        p50_us: table::percentile(&step_us, 50.0),
        p99_us: table::percentile(&step_us, 99.0),
    }
}

/// Steps per second of tracker time over all of `runs`' steps (0 without any time).
fn steps_per_s<'a>(runs: impl IntoIterator<Item = &'a RunResult>) -> f64 {
    let (steps, secs) = runs
        .into_iter()
        .fold((0u64, 0.0f64), |(n, s), r| (n + r.steps, s + r.track_s));
    if secs > 0.0 {
        steps as f64 / secs
    } else {
        0.0
    }
}

/// A [`table::SequenceTiming`] row for bench.json.
fn timing_json(t: &table::SequenceTiming) -> serde_json::Value {
    json!({"sequence": t.sequence, "steps_per_s": t.steps_per_s, "p50_us": t.p50_us, "p99_us": t.p99_us})
}

/// Scene a with the cube; unless `quick`, also b, c and scene a with the non-cube objects.
fn scene_specs(quick: bool) -> Result<Vec<SceneSpec>, CmdError> {
    let cube = |name: &str, scene| SceneSpec {
        name: name.into(),
        scene,
        object: None,
    };
    let mut specs = vec![cube("a", SceneKind::A)];
    if !quick {
        specs.push(cube("b", SceneKind::B));
        specs.push(cube("c", SceneKind::C));
        for obj in ["lblock", "wedge"] {
            let path = objects_dir().join(format!("{obj}.obj"));
            let mesh = posestreamer_drivers::mesh::load_mesh(&path)
                .map_err(|e| format!("{}: {e}", path.display()))?;
            specs.push(SceneSpec {
                name: format!("a/{obj}"),
                scene: SceneKind::A,
                object: Some((mesh, Symmetry::None)),
            });
        }
    }
    Ok(specs)
}

/// What the tables say of one generated sequence.
struct SequenceInfo {
    seed: u64,
    /// Events of both eyes.
    events: usize,
    frames: usize,
    /// Truth instants per speed bin (Regular, Medium, Faster, Extreme).
    bins: [u64; 4],
    generation_s: f64,
}

impl SequenceInfo {
    fn of(seq: &BenchSequence, seed: u64) -> Self {
        Self {
            seed,
            events: seq.recording.events[0].len() + seq.recording.events[1].len(),
            frames: seq.recording.frames.len(),
            bins: seq.bin_counts,
            generation_s: seq.generation_s,
        }
    }
}

/// One scene's sequences and its Baseline and PoseStreamer runs, seed by seed.
struct SceneRuns {
    name: String,
    sequences: Vec<SequenceInfo>,
    baseline: Vec<RunResult>,
    ours: Vec<RunResult>,
    /// The core of PoseStreamer's tracker of the scene's object at 640×480, bytes.
    vga_core_bytes: Option<u64>,
}

/// One row of an ablation table: a configuration and its runs on every sequence of its scene.
struct AblationRun {
    label: String,
    config: TrackerConfig,
    runs: Vec<RunResult>,
}

impl AblationRun {
    fn new(label: &str, config: TrackerConfig) -> Self {
        Self {
            label: label.into(),
            config,
            runs: Vec::new(),
        }
    }
}

/// The ablation tables' configurations (empty for the quick bench).
#[derive(Default)]
struct Ablations {
    /// AMQ length N = 0..=4, on scene a.
    amq: Vec<AblationRun>,
    /// Baseline, + M3D, + AMQ, + RPF, + our stereo module, on scene a.
    cumulative: Vec<AblationRun>,
    /// RPF's sampling distributions, on scene c: the ray hypotheses only run where the refinement
    /// from the prediction fails, which on scenes a and b it never does (0 searches in 2000 steps
    /// of each), and the occluders of scene c make it fail.
    rpf_distribution: Vec<AblationRun>,
}

impl Ablations {
    fn new(ours: TrackerConfig) -> Self {
        let amq = (0..=4)
            .map(|n| AblationRun::new(&format!("AMQ N={n}"), TrackerConfig { amq_len: n, ..ours }))
            .collect();
        let events_m3d = Modules {
            events: true,
            m3d: true,
            amq: false,
            rpf: false,
            stereo_depth: false,
        };
        let cumulative = [
            ("Baseline", Modules::BASELINE),
            ("+ M3D", events_m3d),
            (
                "+ AMQ",
                Modules {
                    amq: true,
                    ..events_m3d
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
        ]
        .into_iter()
        .map(|(label, modules)| AblationRun::new(label, TrackerConfig { modules, ..ours }))
        .collect();
        let rpf_distribution = [
            ("uniform", Distribution::Uniform),
            ("gaussian", Distribution::Gaussian),
            ("laplace", Distribution::Laplace),
            ("beta", Distribution::Beta),
        ]
        .into_iter()
        .map(|(label, d)| {
            let mut cfg = ours;
            cfg.rpf.distribution = d;
            AblationRun::new(label, cfg)
        })
        .collect();
        Self {
            amq,
            cumulative,
            rpf_distribution,
        }
    }

    /// The configurations that run on scene `scene`'s sequences.
    fn reading(&mut self, scene: &str) -> Vec<&mut AblationRun> {
        match scene {
            "a" => self.amq.iter_mut().chain(&mut self.cumulative).collect(),
            "c" => self.rpf_distribution.iter_mut().collect(),
            _ => Vec::new(),
        }
    }
}

/// A configuration's runs over one scene's sequences as one run: their instants pooled, their
/// steps over their time.
struct Pooled {
    report: EvalReport,
    steps_per_s: f64,
}

impl Pooled {
    fn of(runs: &[RunResult]) -> Result<Self, CmdError> {
        let report = EvalReport::pooled(runs.iter().map(|r| &r.report))
            .ok_or("bench: no runs to pool, or runs of different objects")?;
        Ok(Self {
            report,
            steps_per_s: steps_per_s(runs),
        })
    }
}

/// PoseStreamer's losses and initialisation candidates on `scene`, its seeds together.
fn track_losses(scene: &SceneRuns) -> table::TrackLosses {
    let runs = &scene.ours;
    table::TrackLosses {
        sequence: scene.name.clone(),
        steps: runs.iter().map(|r| r.steps).sum(),
        searching_steps: runs.iter().map(|r| r.lost_us.len() as u64).sum(),
        reinits: runs.iter().map(|r| r.reinits).sum(),
        stats: runs.iter().map(|r| r.track_stats).sum(),
    }
}

/// PoseStreamer's overall ADD(S) per scene (rows) and seed (columns).
fn per_seed_table(scenes: &[SceneRuns], seeds: std::ops::Range<u64>) -> String {
    let mut s = String::from("| Scene |");
    for seed in seeds.clone() {
        let _ = write!(s, " seed {seed} |");
    }
    s.push_str("\n|---|");
    for _ in seeds {
        s.push_str("---|");
    }
    for scene in scenes {
        let _ = write!(s, "\n| {} |", scene.name);
        for r in &scene.ours {
            let _ = write!(s, " {:.1} |", r.report.overall.add_or_s_pct);
        }
    }
    s.push('\n');
    s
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

/// ADD(S)@0.1d pooled over reports (weighted by scored instants) in the bin `bin` picks; 0 when
/// empty.
fn pooled_add_s<'a>(
    reports: impl Iterator<Item = &'a EvalReport>,
    bin: impl Fn(&EvalReport) -> &BinMetrics,
) -> f64 {
    let (mut hit, mut n) = (0.0, 0usize);
    for r in reports {
        let b = bin(r);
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

/// The core's memory and the heap allocations of the timed steps (DESIGN.md §6).
struct Memory {
    /// The largest core (tracker heap after construction plus the tracker) of the 346×260 runs,
    /// bytes.
    core_bytes: Option<u64>,
    /// The largest core at 640×480: the 640×480 run's and every scene's object's, bytes.
    vga_core_bytes: Option<u64>,
    /// Heap allocations inside the timed steps of every run counted.
    step_allocations: Option<u64>,
    /// Steps those allocations were counted over.
    steps: u64,
}

impl Memory {
    /// Over the PoseStreamer runs `ours` (default rig) and `vga`, each timed `runs` times, and the
    /// objects' cores at 640×480 `vga_objects`.
    fn of<'a>(
        ours: impl Iterator<Item = &'a RunResult>,
        vga_objects: impl Iterator<Item = Option<u64>>,
        vga: &RunResult,
        runs: u32,
    ) -> Self {
        let mut m = Self {
            core_bytes: None,
            vga_core_bytes: vga_objects.fold(vga.core_bytes, Option::max),
            step_allocations: vga.step_allocations,
            steps: vga.steps,
        };
        for r in ours {
            m.core_bytes = m.core_bytes.max(r.core_bytes);
            m.step_allocations = m
                .step_allocations
                .zip(r.step_allocations)
                .map(|(a, b)| a + b);
            m.steps += r.steps;
        }
        m.steps *= u64::from(runs.max(1));
        m
    }

    /// The report's section.
    fn section(&self) -> String {
        let mib = |b: Option<u64>| {
            b.map_or("not measured".to_string(), |b| {
                format!("{:.2}", b as f64 / (1024.0 * 1024.0))
            })
        };
        let allocations = self
            .step_allocations
            .map_or("not counted".to_string(), |n| n.to_string());
        format!(
            "\n## Memory (DESIGN.md §6: core ≤ 16 MiB, no heap allocation per step)\n\n\
             The core: the heap the tracker holds after construction (every buffer is sized there), \
             plus the tracker itself; PoseStreamer's profile, the largest of the objects' trackers \
             at each size (at 640×480 constructed for each object, run for scene a's cube).\n\n\
             | Cameras | core MiB |\n| --- | --- |\n| {}x{} | {} |\n| {}x{} | {} |\n\n\
             Heap allocations inside {} timed steps (every PoseStreamer run, the runner's reads \
             included): {allocations}.\n",
            DEFAULT_CALIB.width,
            DEFAULT_CALIB.height,
            mib(self.core_bytes),
            VGA_CALIB.width,
            VGA_CALIB.height,
            mib(self.vga_core_bytes),
            self.steps,
        )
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
    let (mut with_pair, mut events_only) = (Vec::new(), Vec::new());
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
        for (&v, &pair) in r.step_us.iter().zip(&r.step_had_pair) {
            if pair {
                &mut with_pair
            } else {
                &mut events_only
            }
            .push(f64::from(v));
        }
        lost.extend(r.lost_us.iter().map(|&v| f64::from(v)));
        all.extend(r.all_us.iter().map(|&v| f64::from(v)));
        init.extend(r.init_us.iter().map(|&v| f64::from(v)));
        steps += r.steps;
        secs += r.track_s;
    }
    let timing = |stage: &str, v: &[f64]| table::StageTiming {
        stage: stage.into(),
        steps: v.len(),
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
    stages.push(timing("step (tracking, with an RGB pair)", &with_pair));
    stages.push(timing("step (tracking, events only)", &events_only));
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

/// Error over time of each scene's first sequence, and ADD(S) per speed bin over all of them.
fn write_plots(
    out: &Path,
    scenes: &[SceneRuns],
    ours: &[Pooled],
    base: &[Pooled],
) -> Result<(), CmdError> {
    for scene in scenes {
        let (Some(o), Some(b), Some(info)) = (
            scene.ours.first(),
            scene.baseline.first(),
            scene.sequences.first(),
        ) else {
            continue;
        };
        let metric = |f: &crate::metrics::FrameScore| f.add_s_m * 1000.0;
        let p = plot::LinePlot {
            title: format!(
                "SCENE {} SEED {}: ADD-S OVER TIME",
                scene.name.to_uppercase(),
                info.seed
            ),
            x_label: "TIME S".into(),
            y_label: "ADD-S MM".into(),
            series: vec![
                report::frame_series("BASELINE", BASE, &b.report.frames, metric),
                report::frame_series("POSESTREAMER", OURS, &o.report.frames, metric),
            ],
        };
        let file = out.join(format!(
            "error_over_time_{}.png",
            scene.name.replace('/', "_")
        ));
        let pix = plot::render_line_plot(&p, 800, 400).map_err(|e| e.to_string())?;
        plot::save_png(&pix, &file).map_err(|e| format!("{}: {e}", file.display()))?;
    }
    let pooled = |runs: &[Pooled], name: &str, color| {
        let bins: [fn(&EvalReport) -> &BinMetrics; 4] =
            [|r| &r.regular, |r| &r.medium, |r| &r.faster, |r| &r.extreme];
        plot::BarSeries {
            name: name.to_string(),
            color,
            values: bins
                .iter()
                .map(|bin| pooled_add_s(runs.iter().map(|p| &p.report), bin))
                .collect(),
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
    let pix = plot::render_bar_plot(&bars, 800, 400).map_err(|e| e.to_string())?;
    plot::save_png(&pix, &file).map_err(|e| format!("{}: {e}", file.display()))?;
    Ok(())
}

/// The CPU the timings ran on (the first `model name` of `/proc/cpuinfo` where there is one), its
/// logical CPU count and the architecture.
fn machine_description() -> String {
    let model = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|info| {
            info.lines()
                .filter_map(|l| l.split_once(':'))
                .find(|(key, _)| key.trim() == "model name")
                .map(|(_, v)| v.trim().to_string())
        })
        .unwrap_or_else(|| "unknown CPU".into());
    let cpus = std::thread::available_parallelism().map_or(0, usize::from);
    format!("{model}, {cpus} logical CPUs, {}", std::env::consts::ARCH)
}

fn objects_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("firmware-config/objects")
}

/// [`generate`] behind a progress bar named after `label`.
fn generate_shown(
    label: &str,
    scene: SceneKind,
    seed: u64,
    seconds: f64,
    calib: StereoCalib,
    object: Option<(MeshData, Symmetry)>,
) -> Result<BenchSequence, CmdError> {
    let bar = progress_bar(seconds, &format!("simulating {label}"));
    let seq = generate(label, scene, seed, seconds, calib, object, |t| {
        bar.set_position(t / 1000);
    })?;
    bar.finish_and_clear();
    Ok(seq)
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
