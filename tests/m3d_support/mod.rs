//! A small synthetic stereo scene for M3D tests and benches: a textured square (fronto-parallel,
//! spinning in its plane) moving in front of a static textured background plane, rendered for both
//! rectified eyes, plus a minimal log-intensity event model (per-pixel reference, contrast threshold).
#![allow(dead_code, clippy::unwrap_used, missing_docs)]

use posestreamer_hal::calib::StereoCalib;
use posestreamer_hal::event::{Event, Polarity};

pub const CALIB: StereoCalib = posestreamer_sim::DEFAULT_CALIB;

const TEX: usize = 256;

struct SplitMix(u64);
impl SplitMix {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    fn unit(&mut self) -> f64 {
        (self.next() >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// A periodic smooth random texture of TEX × TEX.
fn texture(seed: u64, waves: usize, lo: f64, hi: f64) -> Vec<f32> {
    let mut rng = SplitMix(seed);
    let mut w = Vec::new();
    for _ in 0..waves {
        let kx = (rng.unit() * 12.0 - 6.0).round();
        let ky = (rng.unit() * 12.0 - 6.0).round();
        w.push((kx, ky, rng.unit() * std::f64::consts::TAU, 0.5 + rng.unit()));
    }
    let norm: f64 = w.iter().map(|x| x.3).sum();
    let mut t = vec![0.0f32; TEX * TEX];
    for y in 0..TEX {
        for x in 0..TEX {
            let (u, v) = (
                x as f64 / TEX as f64 * std::f64::consts::TAU,
                y as f64 / TEX as f64 * std::f64::consts::TAU,
            );
            let s: f64 = w
                .iter()
                .map(|&(kx, ky, ph, a)| a * (kx * u + ky * v + ph).sin())
                .sum();
            t[y * TEX + x] = (lo + (hi - lo) * (0.5 + 0.5 * s / norm * 1.6).clamp(0.0, 1.0)) as f32;
        }
    }
    t
}

fn sample(t: &[f32], x: f32, y: f32) -> f32 {
    let x = x.rem_euclid(TEX as f32);
    let y = y.rem_euclid(TEX as f32);
    let (x0, y0) = (x.floor() as usize, y.floor() as usize);
    let (ax, ay) = (x - x0 as f32, y - y0 as f32);
    let (x1, y1) = ((x0 + 1) % TEX, (y0 + 1) % TEX);
    let p = |xx: usize, yy: usize| t[yy * TEX + xx];
    (1.0 - ay) * ((1.0 - ax) * p(x0, y0) + ax * p(x1, y0))
        + ay * ((1.0 - ax) * p(x0, y1) + ax * p(x1, y1))
}

/// The moving square scene.
pub struct Scene {
    pub calib: StereoCalib,
    obj: Vec<f32>,
    bg: Vec<f32>,
    /// Side of the square, m.
    pub side_m: f64,
    /// Depth of the background plane, m.
    pub bg_depth_m: f64,
    /// Angular frequency of the trajectory, rad/s.
    pub omega: f64,
}

impl Scene {
    pub fn new(seed: u64, omega: f64) -> Self {
        Self {
            calib: CALIB,
            obj: texture(seed, 12, 40.0, 250.0),
            bg: texture(seed ^ 0xABCD, 12, 20.0, 120.0),
            side_m: 0.08,
            bg_depth_m: 3.0,
            omega,
        }
    }

    /// The square's centre in the left camera frame at `t_s`, m.
    pub fn centre_at(&self, t_s: f64) -> [f64; 3] {
        let w = self.omega;
        [
            0.06 * (w * t_s).sin(),
            0.04 * (w * t_s * 0.8).cos(),
            0.6 + 0.06 * (w * t_s * 0.6).sin(),
        ]
    }

    /// In-plane spin of the square at `t_s`, rad.
    pub fn spin_at(&self, t_s: f64) -> f64 {
        0.4 * (self.omega * t_s * 0.5).sin()
    }

    /// Renders the eye `right` at `t_s` as intensities 0..=255 (f32) into `out`.
    pub fn render(&self, t_s: f64, right: bool, out: &mut [f32]) {
        let c = self.calib;
        let p = self.centre_at(t_s);
        let xoff = if right { c.baseline_m } else { 0.0 };
        let uc = c.fx * (p[0] - xoff) / p[2] + c.cx;
        let vc = c.fy * p[1] / p[2] + c.cy;
        let hs = c.fx * self.side_m / 2.0 / p[2];
        let th = self.spin_at(t_s);
        let (cs, sn) = (th.cos() as f32, th.sin() as f32);
        let d_bg = (c.fx * c.baseline_m / self.bg_depth_m) as f32;
        let tex_scale = TEX as f32 / (2.0 * hs as f32);
        let (w, h) = (c.width as usize, c.height as usize);
        for y in 0..h {
            for x in 0..w {
                let (du, dv) = (x as f32 - uc as f32, y as f32 - vc as f32);
                let a = cs * du + sn * dv;
                let b = -sn * du + cs * dv;
                let v = if a.abs() <= hs as f32 && b.abs() <= hs as f32 {
                    sample(
                        &self.obj,
                        (a + hs as f32) * tex_scale,
                        (b + hs as f32) * tex_scale,
                    )
                } else {
                    let bx = x as f32 + if right { d_bg } else { 0.0 };
                    sample(&self.bg, bx * 0.7, y as f32 * 0.7)
                };
                out[y * w + x] = v;
            }
        }
    }

    /// Renders both eyes at `t_s` as 8-bit grey images.
    pub fn render_u8(&self, t_s: f64, left: &mut [u8], right: &mut [u8], scratch: &mut [f32]) {
        for (eye, out) in [(false, left), (true, right)] {
            self.render(t_s, eye, scratch);
            for (o, v) in out.iter_mut().zip(scratch.iter()) {
                *o = v.round().clamp(0.0, 255.0) as u8;
            }
        }
    }
}

/// A minimal event camera: per-pixel reference log intensity, ±`threshold` contrast steps.
pub struct EventCam {
    reference: Vec<f32>,
    frame: Vec<f32>,
    threshold: f32,
    right: bool,
}

impl EventCam {
    pub fn new(scene: &Scene, right: bool, t0_s: f64, threshold: f32) -> Self {
        let n = (scene.calib.width * scene.calib.height) as usize;
        let mut frame = vec![0.0; n];
        scene.render(t0_s, right, &mut frame);
        let reference = frame.iter().map(|v| (v + 1.0).ln()).collect();
        Self {
            reference,
            frame,
            threshold,
            right,
        }
    }

    /// Appends the events of `(t0_us, t1_us]`, sampling the scene `substeps` times.
    pub fn window(
        &mut self,
        scene: &Scene,
        t0_us: u64,
        t1_us: u64,
        substeps: u32,
        out: &mut Vec<Event>,
    ) {
        let w = scene.calib.width as usize;
        for k in 1..=substeps {
            let t_us = t0_us + (t1_us - t0_us) * u64::from(k) / u64::from(substeps);
            scene.render(t_us as f64 * 1e-6, self.right, &mut self.frame);
            for (i, (r, v)) in self.reference.iter_mut().zip(&self.frame).enumerate() {
                let l = (v + 1.0).ln();
                let mut d = l - *r;
                while d.abs() >= self.threshold {
                    let on = d > 0.0;
                    out.push(Event {
                        t_us,
                        x: (i % w) as u16,
                        y: (i / w) as u16,
                        polarity: if on { Polarity::On } else { Polarity::Off },
                    });
                    let s = if on { self.threshold } else { -self.threshold };
                    *r += s;
                    d -= s;
                }
            }
        }
    }
}

/// Event windows of both eyes over `n` windows of `window_us`, starting at `t0_us`.
pub fn event_windows(
    scene: &Scene,
    t0_us: u64,
    window_us: u64,
    n: usize,
) -> Vec<(u64, Vec<Event>, Vec<Event>)> {
    let mut l = EventCam::new(scene, false, t0_us as f64 * 1e-6, 0.15);
    let mut r = EventCam::new(scene, true, t0_us as f64 * 1e-6, 0.15);
    (0..n)
        .map(|k| {
            let a = t0_us + k as u64 * window_us;
            let b = a + window_us;
            let (mut el, mut er) = (Vec::new(), Vec::new());
            l.window(scene, a, b, 4, &mut el);
            r.window(scene, a, b, 4, &mut er);
            (b, el, er)
        })
        .collect()
}
