//! PNG plots with tiny-skia: line plots (error over time, several series) and grouped bars (ADD(S) per
//! speed bin, Baseline vs ours), with axes, ticks, a legend and labels in the bitmap font.

use std::path::Path;

use tiny_skia::{Color, Paint, PathBuilder, Pixmap, Rect, Stroke, Transform};

use super::font::{draw_text, text_width, GLYPH_H};

/// Smallest plot accepted, pixels.
pub const MIN_SIZE_PX: u32 = 160;
/// Largest plot accepted, pixels.
pub const MAX_SIZE_PX: u32 = 8192;
/// Background colour (sRGB).
pub const BACKGROUND: [u8; 3] = [255, 255, 255];
/// A palette for series, sRGB.
pub const PALETTE: [[u8; 3]; 6] = [
    [31, 119, 180],
    [255, 127, 14],
    [44, 160, 44],
    [214, 39, 40],
    [148, 103, 189],
    [140, 86, 75],
];

const MARGIN_LEFT: f32 = 64.0;
const MARGIN_RIGHT: f32 = 16.0;
const MARGIN_TOP: f32 = 30.0;
/// Bar charts put their legend in one row under the title.
const MARGIN_TOP_BARS: f32 = 46.0;
/// Head-room above the tallest bar for its value label, fraction of the axis.
const BAR_LABEL_HEADROOM: f64 = 0.06;
const MARGIN_BOTTOM: f32 = 44.0;
const TICK_PX: f32 = 4.0;
const TARGET_TICKS: usize = 6;

/// Why a plot could not be drawn or written.
#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    /// The size is out of range.
    #[error("plot size {width}×{height} px is out of range {MIN_SIZE_PX}..={MAX_SIZE_PX}")]
    Size {
        /// Width, pixels.
        width: u32,
        /// Height, pixels.
        height: u32,
    },
    /// A bar series has a different number of values than there are groups.
    #[error("bar series {series:?} has {values} values for {groups} groups")]
    BarCount {
        /// The series' name.
        series: String,
        /// Its number of values.
        values: usize,
        /// The number of groups.
        groups: usize,
    },
    /// PNG encoding failed.
    #[error("PNG encoding: {0}")]
    Encode(String),
    /// Writing the file failed.
    #[error("{file}: {source}")]
    Io {
        /// The file.
        file: String,
        /// The I/O error.
        source: std::io::Error,
    },
}

/// One line of a line plot.
#[derive(Clone, Debug, PartialEq)]
pub struct Series {
    /// Legend name.
    pub name: String,
    /// Line colour, sRGB.
    pub color: [u8; 3],
    /// (x, y) points in data units, in drawing order; a non-finite y breaks the line.
    pub points: Vec<(f64, f64)>,
}

/// A line plot (e.g. error over time).
#[derive(Clone, Debug, PartialEq)]
pub struct LinePlot {
    /// Title above the plot.
    pub title: String,
    /// X axis label (with unit).
    pub x_label: String,
    /// Y axis label (with unit).
    pub y_label: String,
    /// The lines.
    pub series: Vec<Series>,
}

/// One series of a grouped bar chart: one value per group.
#[derive(Clone, Debug, PartialEq)]
pub struct BarSeries {
    /// Legend name.
    pub name: String,
    /// Bar colour, sRGB.
    pub color: [u8; 3],
    /// One value per group (NaN: no bar).
    pub values: Vec<f64>,
}

/// A grouped bar chart (e.g. ADD(S) per speed bin, Baseline vs ours).
#[derive(Clone, Debug, PartialEq)]
pub struct BarPlot {
    /// Title above the plot.
    pub title: String,
    /// Y axis label (with unit).
    pub y_label: String,
    /// Group names along x.
    pub groups: Vec<String>,
    /// The series, drawn side by side in each group.
    pub series: Vec<BarSeries>,
    /// Fixed top of the y axis (e.g. 100 for percentages); `None`: from the data.
    pub y_max: Option<f64>,
}

fn color([r, g, b]: [u8; 3]) -> Color {
    Color::from_rgba8(r, g, b, 255)
}

fn paint(c: [u8; 3]) -> Paint<'static> {
    let mut p = Paint::default();
    p.set_color(color(c));
    p.anti_alias = true;
    p
}

/// The plot rectangle and the data → pixel mapping.
#[derive(Clone, Copy, Debug)]
struct Frame {
    left: f32,
    top: f32,
    w: f32,
    h: f32,
    x0: f64,
    x1: f64,
    y0: f64,
    y1: f64,
}

impl Frame {
    fn px(&self, x: f64) -> f32 {
        self.left + ((x - self.x0) / (self.x1 - self.x0)) as f32 * self.w
    }
    fn py(&self, y: f64) -> f32 {
        self.top + self.h - ((y - self.y0) / (self.y1 - self.y0)) as f32 * self.h
    }
}

fn canvas(width: u32, height: u32) -> Result<Pixmap, PlotError> {
    let range = MIN_SIZE_PX..=MAX_SIZE_PX;
    if !range.contains(&width) || !range.contains(&height) {
        return Err(PlotError::Size { width, height });
    }
    let mut p = Pixmap::new(width, height).ok_or(PlotError::Size { width, height })?;
    p.fill(color(BACKGROUND));
    Ok(p)
}

/// Tick positions at 1-2-5 steps covering `lo..=hi`, and the decimals their labels need.
pub fn nice_ticks(lo: f64, hi: f64, target: usize) -> (Vec<f64>, usize) {
    let span = hi - lo;
    if !(span.is_finite() && span > 0.0) {
        return (vec![lo], 0);
    }
    let raw = span / target.max(1) as f64;
    let mag = 10f64.powf(raw.log10().floor());
    let step = [1.0, 2.0, 5.0, 10.0]
        .iter()
        .map(|m| m * mag)
        .find(|s| *s >= raw)
        .unwrap_or(10.0 * mag);
    let decimals = (-step.log10().floor()).max(0.0) as usize;
    let mut ticks = Vec::new();
    let mut k = (lo / step).ceil();
    while k * step <= hi + step * 1e-9 {
        ticks.push(k * step);
        k += 1.0;
    }
    (ticks, decimals)
}

fn padded_range(lo: f64, hi: f64) -> (f64, f64) {
    if !(lo.is_finite() && hi.is_finite()) {
        return (0.0, 1.0);
    }
    if hi - lo < 1e-12 {
        return (lo - 1.0, hi + 1.0);
    }
    (lo, hi)
}

/// Axes, grid, ticks with labels, the axis labels and the title.
fn draw_axes(
    pixmap: &mut Pixmap,
    f: &Frame,
    title: &str,
    x_label: &str,
    y_label: &str,
    x_ticks: bool,
) {
    let ink = color([0, 0, 0]);
    let grid = paint([225, 225, 225]);
    let axis = paint([0, 0, 0]);
    let (yt, yd) = nice_ticks(f.y0, f.y1, TARGET_TICKS);
    for y in yt {
        let py = f.py(y);
        fill(pixmap, f.left, py, f.w, 1.0, &grid);
        fill(pixmap, f.left - TICK_PX, py, TICK_PX, 1.0, &axis);
        let label = format!("{y:.yd$}");
        let w = text_width(&label, 1) as f32;
        draw_text(
            pixmap,
            f.left - TICK_PX - 3.0 - w,
            py - (GLYPH_H / 2) as f32,
            &label,
            1,
            ink,
            false,
        );
    }
    if x_ticks {
        let (xt, xd) = nice_ticks(f.x0, f.x1, TARGET_TICKS);
        for x in xt {
            let px = f.px(x);
            fill(pixmap, px, f.top, 1.0, f.h, &grid);
            fill(pixmap, px, f.top + f.h, 1.0, TICK_PX, &axis);
            let label = format!("{x:.xd$}");
            let w = text_width(&label, 1) as f32;
            draw_text(
                pixmap,
                px - w / 2.0,
                f.top + f.h + TICK_PX + 3.0,
                &label,
                1,
                ink,
                false,
            );
        }
    }
    // Axis lines on top of the grid.
    fill(pixmap, f.left, f.top, 1.0, f.h + 1.0, &axis);
    fill(pixmap, f.left, f.top + f.h, f.w, 1.0, &axis);
    let tw = text_width(title, 2) as f32;
    draw_text(pixmap, f.left + (f.w - tw) / 2.0, 6.0, title, 2, ink, false);
    let xw = text_width(x_label, 1) as f32;
    let height = pixmap.height() as f32;
    draw_text(
        pixmap,
        f.left + (f.w - xw) / 2.0,
        height - 4.0 - GLYPH_H as f32,
        x_label,
        1,
        ink,
        false,
    );
    let yw = text_width(y_label, 1) as f32;
    draw_text(pixmap, 4.0, f.top + (f.h + yw) / 2.0, y_label, 1, ink, true);
}

fn fill(pixmap: &mut Pixmap, x: f32, y: f32, w: f32, h: f32, p: &Paint<'_>) {
    if let Some(r) = Rect::from_xywh(x, y, w, h) {
        pixmap.fill_rect(r, p, Transform::identity(), None);
    }
}

/// A legend box in the plot's top-right corner.
fn draw_legend(pixmap: &mut Pixmap, f: &Frame, entries: &[(&str, [u8; 3])]) {
    if entries.is_empty() {
        return;
    }
    let line_h = GLYPH_H as f32 + 5.0;
    let w = entries
        .iter()
        .map(|(n, _)| text_width(n, 1))
        .max()
        .unwrap_or(0) as f32
        + 26.0;
    let h = entries.len() as f32 * line_h + 6.0;
    let x = f.left + f.w - w - 6.0;
    let y = f.top + 6.0;
    fill(pixmap, x, y, w, h, &paint([250, 250, 250]));
    let frame = paint([150, 150, 150]);
    fill(pixmap, x, y, w, 1.0, &frame);
    fill(pixmap, x, y + h, w, 1.0, &frame);
    fill(pixmap, x, y, 1.0, h, &frame);
    fill(pixmap, x + w, y, 1.0, h + 1.0, &frame);
    for (i, (name, c)) in entries.iter().enumerate() {
        let ly = y + 4.0 + i as f32 * line_h;
        fill(
            pixmap,
            x + 4.0,
            ly + 1.0,
            14.0,
            GLYPH_H as f32 - 2.0,
            &paint(*c),
        );
        draw_text(pixmap, x + 22.0, ly, name, 1, color([0, 0, 0]), false);
    }
}

fn frame_for(width: u32, height: u32, top: f32, x: (f64, f64), y: (f64, f64)) -> Frame {
    Frame {
        left: MARGIN_LEFT,
        top,
        w: width as f32 - MARGIN_LEFT - MARGIN_RIGHT,
        h: height as f32 - top - MARGIN_BOTTOM,
        x0: x.0,
        x1: x.1,
        y0: y.0,
        y1: y.1,
    }
}

/// Draws a line plot of `width` × `height` pixels. The y axis starts at 0 unless data go below it.
pub fn render_line_plot(plot: &LinePlot, width: u32, height: u32) -> Result<Pixmap, PlotError> {
    let mut pixmap = canvas(width, height)?;
    let finite = plot
        .series
        .iter()
        .flat_map(|s| s.points.iter())
        .filter(|(x, y)| x.is_finite() && y.is_finite());
    let (mut xl, mut xh, mut yl, mut yh) = (f64::INFINITY, f64::NEG_INFINITY, 0.0f64, 0.0f64);
    let mut any = false;
    for &(x, y) in finite {
        any = true;
        xl = xl.min(x);
        xh = xh.max(x);
        yl = yl.min(y);
        yh = yh.max(y);
    }
    let (x0, x1) = if any {
        padded_range(xl, xh)
    } else {
        (0.0, 1.0)
    };
    let (y0, y1) = padded_range(yl, yh);
    let (y0, y1) = (y0, y1 + 0.05 * (y1 - y0));
    let f = frame_for(width, height, MARGIN_TOP, (x0, x1), (y0, y1));
    draw_axes(
        &mut pixmap,
        &f,
        &plot.title,
        &plot.x_label,
        &plot.y_label,
        true,
    );
    let stroke = Stroke {
        width: 1.5,
        ..Stroke::default()
    };
    for s in &plot.series {
        let mut pb = PathBuilder::new();
        let mut pen_down = false;
        for &(x, y) in &s.points {
            if !(x.is_finite() && y.is_finite()) {
                pen_down = false;
                continue;
            }
            let (px, py) = (f.px(x), f.py(y));
            if pen_down {
                pb.line_to(px, py);
            } else {
                pb.move_to(px, py);
                // A lone point still shows: a zero-length segment gets a dot below.
                fill(&mut pixmap, px - 1.0, py - 1.0, 2.0, 2.0, &paint(s.color));
                pen_down = true;
            }
        }
        if let Some(path) = pb.finish() {
            pixmap.stroke_path(&path, &paint(s.color), &stroke, Transform::identity(), None);
        }
    }
    let entries: Vec<(&str, [u8; 3])> = plot
        .series
        .iter()
        .map(|s| (s.name.as_str(), s.color))
        .collect();
    draw_legend(&mut pixmap, &f, &entries);
    Ok(pixmap)
}

/// Draws a grouped bar chart of `width` × `height` pixels, value labels above the bars.
pub fn render_bar_plot(plot: &BarPlot, width: u32, height: u32) -> Result<Pixmap, PlotError> {
    for s in &plot.series {
        if s.values.len() != plot.groups.len() {
            return Err(PlotError::BarCount {
                series: s.name.clone(),
                values: s.values.len(),
                groups: plot.groups.len(),
            });
        }
    }
    let mut pixmap = canvas(width, height)?;
    let data_max = plot
        .series
        .iter()
        .flat_map(|s| s.values.iter())
        .copied()
        .filter(|v| v.is_finite())
        .fold(0.0f64, f64::max);
    let top = plot
        .y_max
        .filter(|m| m.is_finite() && *m > 0.0)
        .unwrap_or(if data_max > 0.0 { data_max * 1.1 } else { 1.0 });
    let n_groups = plot.groups.len().max(1);
    let f = frame_for(
        width,
        height,
        MARGIN_TOP_BARS,
        (0.0, n_groups as f64),
        (0.0, top * (1.0 + BAR_LABEL_HEADROOM)),
    );
    draw_axes(&mut pixmap, &f, &plot.title, "", &plot.y_label, false);
    let group_w = f.w / n_groups as f32;
    let n_series = plot.series.len().max(1) as f32;
    let bar_w = group_w * 0.8 / n_series;
    let ink = color([0, 0, 0]);
    for (g, name) in plot.groups.iter().enumerate() {
        let gx = f.left + g as f32 * group_w;
        let w = text_width(name, 1) as f32;
        draw_text(
            &mut pixmap,
            gx + (group_w - w) / 2.0,
            f.top + f.h + TICK_PX + 3.0,
            name,
            1,
            ink,
            false,
        );
        for (k, s) in plot.series.iter().enumerate() {
            let v = s.values[g];
            if !v.is_finite() {
                continue;
            }
            let x = gx + group_w * 0.1 + k as f32 * bar_w;
            let y = f.py(v.clamp(0.0, top));
            let base = f.py(0.0);
            fill(
                &mut pixmap,
                x + 1.0,
                y,
                bar_w - 2.0,
                base - y,
                &paint(s.color),
            );
            let label = format!("{v:.1}");
            let lw = text_width(&label, 1) as f32;
            draw_text(
                &mut pixmap,
                x + (bar_w - lw) / 2.0,
                y - GLYPH_H as f32 - 2.0,
                &label,
                1,
                ink,
                false,
            );
        }
    }
    let entries: Vec<(&str, [u8; 3])> = plot
        .series
        .iter()
        .map(|s| (s.name.as_str(), s.color))
        .collect();
    draw_legend_row(&mut pixmap, &f, &entries);
    Ok(pixmap)
}

/// A legend in one row, right-aligned above the plot area.
fn draw_legend_row(pixmap: &mut Pixmap, f: &Frame, entries: &[(&str, [u8; 3])]) {
    let widths: Vec<f32> = entries
        .iter()
        .map(|(n, _)| text_width(n, 1) as f32 + 30.0)
        .collect();
    let mut x = f.left + f.w - widths.iter().sum::<f32>();
    let y = f.top - GLYPH_H as f32 - 8.0;
    for ((name, c), w) in entries.iter().zip(widths) {
        fill(pixmap, x, y + 1.0, 14.0, GLYPH_H as f32 - 2.0, &paint(*c));
        draw_text(pixmap, x + 18.0, y, name, 1, color([0, 0, 0]), false);
        x += w;
    }
}

/// The PNG bytes of `pixmap`.
pub fn encode_png(pixmap: &Pixmap) -> Result<Vec<u8>, PlotError> {
    pixmap
        .encode_png()
        .map_err(|e| PlotError::Encode(e.to_string()))
}

/// Writes `pixmap` as a PNG file.
pub fn save_png(pixmap: &Pixmap, path: &Path) -> Result<(), PlotError> {
    let bytes = encode_png(pixmap)?;
    std::fs::write(path, bytes).map_err(|source| PlotError::Io {
        file: path.display().to_string(),
        source,
    })
}

#[cfg(test)]
mod test {
    use super::*;

    #[test]
    fn ticks_are_round_and_cover_the_range() {
        let (t, d) = nice_ticks(0.0, 100.0, 6);
        assert_eq!(t, vec![0.0, 20.0, 40.0, 60.0, 80.0, 100.0]);
        assert_eq!(d, 0);
        let (t, d) = nice_ticks(0.0, 0.7, 6);
        assert_eq!(t, vec![0.0, 0.2, 0.4, 0.6000000000000001]);
        assert_eq!(d, 1);
    }
}
