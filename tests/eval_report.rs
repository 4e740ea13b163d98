//! Report pieces: the markdown tables hold the expected rows; the plots are valid PNGs of the requested
//! size with the series' colours where the series are and background elsewhere.
#![allow(clippy::unwrap_used)]

use posestreamer::report::plot::*;
use posestreamer::report::table::*;
use tiny_skia::Pixmap;

fn cell(add: f64, ep: f64, er: f64) -> Table2Cell {
    Table2Cell {
        add_or_s_pct: add,
        ep_cm_mean: ep,
        ep_cm_std: ep / 10.0,
        er_deg_mean: er,
        er_deg_std: er / 10.0,
    }
}

#[test]
fn table2_has_one_row_per_scene_and_method() {
    let rows = vec![
        Table2Row {
            scene: "a".into(),
            method: "Baseline".into(),
            bins: [
                cell(75.8, 15.4, 26.4),
                cell(62.3, 24.5, 44.2),
                cell(41.7, 43.4, 65.1),
            ],
            extreme: cell(f64::NAN, f64::NAN, f64::NAN),
        },
        Table2Row {
            scene: "a".into(),
            method: "Ours".into(),
            bins: [
                cell(89.2, 8.7, 15.6),
                cell(78.5, 13.2, 24.6),
                cell(65.9, 22.5, 30.4),
            ],
            extreme: cell(50.0, 30.0, 40.0),
        },
    ];
    let t = table2(&rows);
    let lines: Vec<&str> = t.lines().collect();
    assert_eq!(lines.len(), 4, "{t}");
    assert!(lines[0].starts_with("| Scene | Method | Regular ADD(S) |"));
    assert_eq!(lines[0].matches('|').count(), 15);
    assert_eq!(
        lines[2],
        "| a | Baseline | 75.8 | 15.4 (1.5) | 26.4 (2.6) | 62.3 | 24.5 (2.5) | 44.2 (4.4) | 41.7 | 43.4 (4.3) | 65.1 (6.5) | – | – | – |"
    );
    assert!(
        lines[3].starts_with("| a | Ours | 89.2 | 8.7 (0.9) |"),
        "{}",
        lines[3]
    );
    assert!(
        lines[3].ends_with("| 50.0 | 30.0 (3.0) | 40.0 (4.0) |"),
        "{}",
        lines[3]
    );
}

#[test]
fn ablation_tables_have_the_paper_rows() {
    let amq: Vec<AmqAblationRow> = [
        (0, 73.4, 8.7, 4.0),
        (1, 78.3, 6.2, 2.0),
        (4, 84.3, 3.7, 0.0),
    ]
    .iter()
    .map(|&(n, a, e, s)| AmqAblationRow {
        n,
        add_or_s_pct: a,
        er_deg_mean: e,
        er_deg_std: 1.0,
        switch: s,
        fps: 1234.4,
    })
    .collect();
    let t = amq_ablation(&amq);
    assert!(t.contains("| 0 | 73.4 | 8.7 (1.0) | 4.0 | 1234 |"), "{t}");
    assert!(t.contains("| 4 | 84.3 | 3.7 (1.0) | 0.0 | 1234 |"), "{t}");
    assert_eq!(t.lines().count(), 5);

    let cum: Vec<CumulativeRow> = [
        ("Baseline", 3.4, 41.7, 8.0, 36.4),
        ("+ M3D", 4.6, 67.5, 100.0, 36.1),
        ("+ AMQ", 8.1, 75.1, 100.0, 3.4),
        ("+ RPF", 10.6, 84.3, 100.0, 2.8),
    ]
    .iter()
    .map(|&(s, a, b, c, d)| CumulativeRow {
        setting: s.into(),
        add_pct: a,
        add_or_s_pct: b,
        proj5_pct: c,
        switch: d,
        fps: 45.0,
    })
    .collect();
    let t = cumulative_ablation(&cum);
    assert!(
        t.contains("| + AMQ | 8.1 | 75.1 | 100.0 | 3.4 | 45 |"),
        "{t}"
    );
    // The paper's "= Totally" row: +7.2, +42.6, +92, −33.6, 0.
    assert!(
        t.contains("| = Total | +7.2 | +42.6 | +92.0 | -33.6 | +0 |"),
        "{t}"
    );

    let rpf: Vec<RpfDistributionRow> = ["uniform", "gaussian", "laplace", "beta"]
        .iter()
        .enumerate()
        .map(|(i, d)| RpfDistributionRow {
            distribution: (*d).into(),
            add_pct: 10.0 - i as f64,
            add_or_s_pct: 84.3 - i as f64,
            ep_cm_mean: 1.0,
            er_deg_mean: 2.0,
        })
        .collect();
    let t = rpf_distribution_ablation(&rpf);
    for d in [
        "| uniform | 10.0 | 84.3 |",
        "| gaussian |",
        "| laplace |",
        "| beta | 7.0 | 81.3 |",
    ] {
        assert!(t.contains(d), "{d} missing in {t}");
    }

    let rt = Runtime {
        stages: vec![
            StageTiming {
                stage: "m3d".into(),
                steps: 40,
                p50_us: 200.0,
                p99_us: 260.0,
                max_us: 400.0,
            },
            StageTiming {
                stage: "step".into(),
                steps: 40,
                p50_us: 500.0,
                p99_us: 700.0,
                max_us: 900.0,
            },
        ],
        steps_per_s: 1900.0,
        init_ms: 120.5,
    };
    let t = runtime(&rt);
    assert!(
        t.contains("| m3d | 40 | 200.0 | 260.0 | 400.0 | 1.30 |"),
        "{t}"
    );
    assert!(
        t.contains("| step | 40 | 500.0 | 700.0 | 900.0 | 1.40 |"),
        "{t}"
    );
    assert!(
        t.contains("Steps/s (one core): 1900; initialisation: 120.5 ms"),
        "{t}"
    );
}

fn decoded(p: &Pixmap) -> Pixmap {
    let png = encode_png(p).unwrap();
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
    Pixmap::decode_png(&png).unwrap()
}

fn is_color(p: &Pixmap, x: u32, y: u32, c: [u8; 3]) -> bool {
    let px = p.pixel(x, y).unwrap();
    let d = |a: u8, b: u8| (i32::from(a) - i32::from(b)).abs();
    d(px.red(), c[0]) < 40 && d(px.green(), c[1]) < 40 && d(px.blue(), c[2]) < 40
}

fn count_color(p: &Pixmap, c: [u8; 3], rows: std::ops::Range<u32>) -> usize {
    let mut n = 0;
    for y in rows {
        for x in 0..p.width() {
            n += usize::from(is_color(p, x, y, c));
        }
    }
    n
}

#[test]
fn line_plot_draws_series_where_they_are() {
    // Two horizontal series: red at y = 10 (the top of the data, near the plot's top) and blue at y = 0
    // (the x axis's height). Without anything else red pixels appear only near that row.
    let red = [214, 39, 40];
    let blue = [31, 119, 180];
    let plot = LinePlot {
        title: "e_r over time, scene a".into(),
        x_label: "time (s)".into(),
        y_label: "e_r (deg)".into(),
        series: vec![
            Series {
                name: "Ours".into(),
                color: red,
                points: (0..=50).map(|k| (k as f64 * 0.1, 10.0)).collect(),
            },
            Series {
                name: "Baseline".into(),
                color: blue,
                points: (0..=50).map(|k| (k as f64 * 0.1, 5.0)).collect(),
            },
        ],
    };
    let (w, h) = (480, 320);
    let p = decoded(&render_line_plot(&plot, w, h).unwrap());
    assert_eq!((p.width(), p.height()), (w, h));
    // Plot area: top 30, bottom margin 44 → h_plot = 246; y range 0..10.5 → y = 10 at 30 + 246·(0.5/10.5).
    let y_red = (30.0f64 + 246.0 * (0.5 / 10.5)).round() as u32;
    let y_blue = (30.0f64 + 246.0 * (5.5 / 10.5)).round() as u32;
    let red_near = count_color(&p, red, y_red - 2..y_red + 3);
    let blue_near = count_color(&p, blue, y_blue - 2..y_blue + 3);
    // The lines span most of the 400 px plot width (the legend covers a corner).
    assert!(red_near > 250, "red pixels near row {y_red}: {red_near}");
    assert!(
        blue_near > 300,
        "blue pixels near row {y_blue}: {blue_near}"
    );
    // Far from both lines (between them), no series colour except the legend swatches (top right).
    let between = (y_red + 10..y_blue - 10).step_by(1);
    for y in between {
        for x in 70..300 {
            assert!(
                !is_color(&p, x, y, red) && !is_color(&p, x, y, blue),
                "({x}, {y})"
            );
        }
    }
    // Background in a margin corner; dark text pixels in the title band.
    assert!(is_color(&p, w - 3, h - 3, BACKGROUND));
    assert!(count_color(&p, [0, 0, 0], 4..24) > 100, "no title text");
}

#[test]
fn bar_plot_bar_heights_follow_the_values() {
    let ours = [44, 160, 44];
    let base = [148, 103, 189];
    let plot = BarPlot {
        title: "ADD(S) per speed bin".into(),
        y_label: "ADD(S)@0.1d (%)".into(),
        groups: vec![
            "Regular".into(),
            "Medium".into(),
            "Faster".into(),
            "Extreme".into(),
        ],
        series: vec![
            BarSeries {
                name: "Baseline".into(),
                color: base,
                values: vec![50.0, 25.0, 10.0, f64::NAN],
            },
            BarSeries {
                name: "Ours".into(),
                color: ours,
                values: vec![100.0, 100.0, 100.0, 100.0],
            },
        ],
        y_max: Some(100.0),
    };
    let (w, h) = (640, 360);
    let p = decoded(&render_bar_plot(&plot, w, h).unwrap());
    assert_eq!((p.width(), p.height()), (w, h));
    let all = 0..h;
    let n_ours = count_color(&p, ours, all.clone()) as f64;
    let n_base = count_color(&p, base, all) as f64;
    // Same bar width: areas are in the ratio of the summed heights, 400 : 85 (legend swatches aside).
    let ratio = n_ours / n_base;
    assert!(
        (ratio - 400.0 / 85.0).abs() < 0.5,
        "ours {n_ours} base {n_base} ratio {ratio}"
    );
    // The first bar of "Ours" reaches 100 %: the plot area spans 0..106 % from row 46 to row h − 44.
    let group_w = (640.0 - 64.0 - 16.0) / 4.0;
    let bar_w = group_w * 0.8 / 2.0;
    let x = (64.0 + group_w * 0.1 + bar_w * 1.5) as u32;
    let top_100 = 46.0 + (f64::from(h) - 90.0) * (6.0 / 106.0);
    assert!(is_color(&p, x, top_100 as u32 + 2, ours));
    assert!(!is_color(&p, x, top_100 as u32 - 12, ours));
    assert!(is_color(&p, x, h - 46, ours));
    // A series with the wrong number of values is an error, not a panic.
    let mut bad = plot.clone();
    bad.series[0].values.pop();
    assert!(matches!(
        render_bar_plot(&bad, w, h),
        Err(PlotError::BarCount { .. })
    ));
    assert!(matches!(
        render_bar_plot(&plot, 10, 10),
        Err(PlotError::Size { .. })
    ));
}

#[test]
fn helpers_turn_an_eval_report_into_plot_series() {
    use nalgebra::{Isometry3, Translation3, UnitQuaternion};
    use posestreamer::metrics::{score_at_frames, EvalInput, Model, TimedPose};
    use posestreamer::report::{bin_bar_series, frame_series, SPEED_BIN_NAMES};
    use posestreamer_tracker::symmetry::Symmetry;

    let model = Model::from_mesh(
        &[[-0.05, 0.0, 0.0], [0.05, 0.0, 0.0], [0.0, 0.05, 0.0]],
        &[[0, 1, 2]],
    )
    .unwrap();
    let at =
        |x: f64| Isometry3::from_parts(Translation3::new(x, 0.0, 1.0), UnitQuaternion::identity());
    let gt: Vec<TimedPose> = (0..=4)
        .map(|k| TimedPose {
            t_us: k * 100_000,
            pose: at(0.0),
        })
        .collect();
    let est: Vec<TimedPose> = (0..=4)
        .map(|k| TimedPose {
            t_us: k * 100_000,
            pose: at(0.015 * k as f64),
        })
        .collect();
    let calib = posestreamer_hal::StereoCalib {
        width: 320,
        height: 240,
        fx: 300.0,
        fy: 300.0,
        cx: 159.5,
        cy: 119.5,
        baseline_m: 0.1,
    };
    let input = EvalInput {
        model: &model,
        gt: &gt,
        est: &est,
        calib: &calib,
        symmetry: Symmetry::None,
    };
    let r = score_at_frames(&input, &[0, 100_000, 200_000, 300_000, 400_000]).unwrap();
    let s = frame_series("Ours", PALETTE[0], &r.frames, |f| f.ep_cm);
    assert_eq!(s.points.len(), 5);
    for (k, (t, ep)) in s.points.iter().enumerate() {
        assert!((t - 0.1 * k as f64).abs() < 1e-12);
        assert!((ep - 1.5 * k as f64).abs() < 1e-9, "{ep}");
    }
    let b = bin_bar_series("Ours", PALETTE[1], &r);
    assert_eq!(b.values.len(), SPEED_BIN_NAMES.len());
    // Static truth: all in Regular; diameter 0.1 m → threshold 1 cm: offsets 0 (pass), 1.5, 3, 4.5, 6 cm.
    assert!((b.values[0] - 20.0).abs() < 1e-9, "{:?}", b.values);
    assert!(b.values[1].is_nan() && b.values[3].is_nan());
}
