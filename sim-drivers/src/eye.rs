//! One eye of the rig: a DAVIS-like pixel array that is both an RGB camera (integrating radiance over
//! each exposure) and an event camera (ESIM / v2e on log intensity), driven by one render timeline.

use std::collections::VecDeque;

use posestreamer_hal::{Event, Polarity, StereoCalib};

use crate::raster::{Mode, Raster, Rect};
use crate::rng::SplitMix64;
use crate::world::World;

/// Luminance of linear RGB (Rec. 709 weights).
#[inline]
pub(crate) fn luminance(c: [f32; 3]) -> f32 {
    0.2126 * c[0] + 0.7152 * c[1] + 0.0722 * c[2]
}

/// Counters of the render timeline.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct EyeStats {
    /// Renders done after the initial one.
    pub steps: u64,
    /// Pixels rendered in all steps.
    pub pixels_rendered: u64,
    /// Steps whose largest per-pixel log change exceeded `max_log_step_fraction · C` (an edge's
    /// anti-aliasing sample flipping counts: supersampled coverage changes in discrete steps).
    pub steps_over_log_bound: u64,
    /// Steps cut to `min_step_us` although the geometric bound asked for a shorter one.
    pub steps_at_min: u64,
    /// Signal events emitted.
    pub signal_events: u64,
    /// Noise and leak events emitted.
    pub noise_events: u64,
}

pub(crate) struct EyeSim {
    pub eye_x: f64,
    calib: StereoCalib,
    pub t_us: u64,
    bg: Vec<[f32; 3]>,
    cur: Vec<[f32; 3]>,
    cur_l: Vec<f32>,
    ref_l: Vec<f32>,
    c_on: Vec<f32>,
    c_off: Vec<f32>,
    ready_us: Vec<u64>,
    /// Per instance (object, occluders): its pixel box at the previous render.
    prev_bbox: Vec<Option<Rect>>,
    /// Disjoint regions to re-render this step.
    regions: Vec<Rect>,
    raster: Raster,
    buf: Vec<[f32; 3]>,
    pub events_on: bool,
    pub ev_queue: VecDeque<Event>,
    step_events: Vec<Event>,
    noise_rng: SplitMix64,
    noise_mean_gap_us: f64,
    next_noise_us: f64,
    leak_share: f64,
    pub frames_on: bool,
    frame_k: u64,
    acc: Vec<[f32; 3]>,
    pub frame_queue: VecDeque<(u64, Vec<u8>)>,
    seed: u64,
    eye: usize,
    pub stats: EyeStats,
}

impl EyeSim {
    pub fn new(world: &World, eye: usize) -> Self {
        let cfg = &world.cfg;
        let calib = cfg.calib;
        let eye_x = if eye == 0 { 0.0 } else { calib.baseline_m };
        let n = calib.width as usize * calib.height as usize;
        let bg = world.background_image(&calib, eye_x);
        let mut th = SplitMix64::derive(cfg.seed, "thresholds", eye as u64);
        let e = &cfg.events;
        let mut draw =
            || (e.contrast_threshold + e.contrast_sigma * th.normal()).max(e.min_threshold) as f32;
        let c_on: Vec<f32> = (0..n).map(|_| draw()).collect();
        let c_off: Vec<f32> = (0..n).map(|_| draw()).collect();
        let extra = cfg.damage.as_ref().map_or(0.0, |d| d.extra_event_noise_hz);
        let rate = (e.noise_rate_hz + extra + e.leak_rate_hz) * n as f64;
        let leak_share = if rate > 0.0 {
            e.leak_rate_hz * n as f64 / rate
        } else {
            0.0
        };
        let mut noise_rng = SplitMix64::derive(cfg.seed, "event-noise", eye as u64);
        let noise_mean_gap_us = if rate > 0.0 {
            1e6 / rate
        } else {
            f64::INFINITY
        };
        let next_noise_us = noise_rng.exponential(noise_mean_gap_us);
        let mut s = Self {
            eye_x,
            calib,
            t_us: 0,
            bg,
            cur: vec![[0.0; 3]; n],
            cur_l: vec![0.0; n],
            ref_l: vec![0.0; n],
            c_on,
            c_off,
            ready_us: vec![0; n],
            prev_bbox: Vec::new(),
            regions: Vec::new(),
            raster: Raster::new(cfg.render.samples_per_pixel),
            buf: Vec::new(),
            events_on: true,
            ev_queue: VecDeque::new(),
            step_events: Vec::new(),
            noise_rng,
            noise_mean_gap_us,
            next_noise_us,
            leak_share,
            frames_on: true,
            frame_k: 0,
            acc: vec![[0.0; 3]; n],
            frame_queue: VecDeque::new(),
            seed: cfg.seed,
            eye,
            stats: EyeStats::default(),
        };
        // The initial render: the whole frame at t = 0; every pixel's reference starts at its level.
        let inst = world.instances(0, eye_x);
        let full = Rect::full(calib.width, calib.height);
        let k0 = world.illumination(0) as f32;
        s.raster.render(
            &calib,
            &inst,
            &world.light,
            k0,
            Mode::Shaded,
            full,
            &s.bg,
            k0,
            &mut s.buf,
        );
        let eps = cfg.events.log_eps as f32;
        for (i, c) in s.buf.iter().enumerate() {
            s.cur[i] = *c;
            let l = (eps + luminance(*c)).ln();
            s.cur_l[i] = l;
            s.ref_l[i] = l;
        }
        s.prev_bbox = (0..inst.len())
            .map(|i| Raster::bbox(&calib, &inst[i..=i]))
            .collect();
        s
    }

    /// True once the timeline has reached the end of the sequence.
    pub fn done(&self, world: &World) -> bool {
        self.t_us >= world.duration_us
    }

    /// The next instant the timeline must render at exactly: an exposure start or end, or the end.
    fn next_boundary(&self, world: &World) -> u64 {
        let mut b = world.duration_us;
        if self.frame_k < world.frame_count {
            let (s, e) = world.exposure_of(self.frame_k);
            for x in [s, e] {
                if x > self.t_us {
                    b = b.min(x);
                }
            }
        }
        b
    }

    /// Advances the timeline by one adaptive step (no-op at the end).
    pub fn step(&mut self, world: &World) {
        if self.done(world) {
            return;
        }
        let ep = &world.cfg.events;
        let t0 = self.t_us;
        let dt = self
            .choose_step(world)
            .min(self.next_boundary(world) - t0)
            .max(1);
        let t1 = t0 + dt;
        let inst = world.instances(t1, self.eye_x);
        let w = self.calib.width;
        self.update_regions(&inst, world.global_change());
        let k1 = world.illumination(t1) as f32;
        let k_base = world.cfg.lighting.illumination as f32;
        let eps = ep.log_eps as f32;
        let refractory = u64::from(ep.refractory_us);
        let (exp_s, exp_e) = if self.frame_k < world.frame_count {
            world.exposure_of(self.frame_k)
        } else {
            (u64::MAX, u64::MAX)
        };
        let accumulate = self.frames_on && t0 >= exp_s && t1 <= exp_e;
        let mut max_dl = 0.0f32;
        self.step_events.clear();
        let regions = core::mem::take(&mut self.regions);
        for &region in &regions {
            self.raster.render(
                &self.calib,
                &inst,
                &world.light,
                k1,
                Mode::Shaded,
                region,
                &self.bg,
                k1,
                &mut self.buf,
            );
            self.stats.pixels_rendered += region.area() as u64;
            let rw = region.width() as usize;
            let dtf = dt as f32;
            for y in region.y0..region.y1 {
                for x in region.x0..region.x1 {
                    let p = y as usize * w as usize + x as usize;
                    let li = (y - region.y0) as usize * rw + (x - region.x0) as usize;
                    let new = self.buf[li];
                    let prev = self.cur[p];
                    if accumulate {
                        let b = self.bg[p];
                        let a = &mut self.acc[p];
                        for c in 0..3 {
                            a[c] += dtf * (0.5 * (prev[c] + new[c]) - b[c] * k_base);
                        }
                    }
                    let l0 = self.cur_l[p];
                    let l1 = (eps + luminance(new)).ln();
                    max_dl = max_dl.max((l1 - l0).abs());
                    self.cur[p] = new;
                    self.cur_l[p] = l1;
                    if self.events_on {
                        self.pixel_events(p, x as u16, y as u16, l0, l1, t0, t1, refractory);
                    }
                }
            }
        }
        self.regions = regions;
        if self.events_on {
            self.noise_events(t0, t1);
            self.step_events
                .sort_unstable_by_key(|e| (e.t_us, e.y, e.x, e.polarity as u8));
            self.ev_queue.extend(self.step_events.iter().copied());
        }
        let bound = (ep.max_log_step_fraction * ep.contrast_threshold) as f32;
        if max_dl > bound {
            self.stats.steps_over_log_bound += 1;
        }
        self.stats.steps += 1;
        self.t_us = t1;
        if self.frames_on && t1 == exp_e {
            self.finish_frame(world, exp_e - exp_s);
        } else if !self.frames_on && t1 >= exp_e {
            self.frame_k += 1;
        }
    }

    /// The disjoint pixel rectangles that can change between the previous render and this one: per
    /// instance the union of its boxes then and now, overlapping rectangles merged.
    fn update_regions(&mut self, inst: &[crate::raster::Instance<'_>], global: bool) {
        self.regions.clear();
        if global {
            self.regions
                .push(Rect::full(self.calib.width, self.calib.height));
        }
        self.prev_bbox.resize(inst.len(), None);
        for i in 0..inst.len() {
            let now = Raster::bbox(&self.calib, &inst[i..=i]);
            if !global {
                if let Some(r) = Rect::union(self.prev_bbox[i], now) {
                    self.regions.push(r);
                }
            }
            self.prev_bbox[i] = now;
        }
        // Merge until disjoint (a handful of rectangles).
        let mut merged = true;
        while merged {
            merged = false;
            'outer: for a in 0..self.regions.len() {
                for b in a + 1..self.regions.len() {
                    if self.regions[a].intersects(&self.regions[b]) {
                        let rb = self.regions.swap_remove(b);
                        self.regions[a] =
                            Rect::union(Some(self.regions[a]), Some(rb)).unwrap_or(rb);
                        merged = true;
                        break 'outer;
                    }
                }
            }
        }
    }

    /// The adaptive step, µs: image motion of every vertex ≤ `max_motion_per_step_px` and an
    /// illumination change ≤ `max_log_step_fraction · C`, within `min_step_us..=max_step_us`.
    fn choose_step(&mut self, world: &World) -> u64 {
        let ep = &world.cfg.events;
        let (lo, hi) = (u64::from(ep.min_step_us), u64::from(ep.max_step_us));
        let disp = world.max_displacement_px(&self.calib, self.t_us, self.t_us + hi, self.eye_x);
        let mut dt = hi as f64;
        if disp > 0.0 {
            dt = dt.min(hi as f64 * ep.max_motion_per_step_px / disp);
        }
        let rate = world.cfg.lighting.illumination_log_rate_per_s.abs();
        if rate > 0.0 {
            dt = dt.min(ep.max_log_step_fraction * ep.contrast_threshold / rate * 1e6);
        }
        let dt = dt.floor() as u64;
        if dt < lo {
            self.stats.steps_at_min += 1;
        }
        dt.clamp(lo, hi)
    }

    #[allow(clippy::too_many_arguments)]
    #[inline]
    fn pixel_events(
        &mut self,
        p: usize,
        x: u16,
        y: u16,
        l0: f32,
        l1: f32,
        t0: u64,
        t1: u64,
        refr: u64,
    ) {
        let mut r = self.ref_l[p];
        let (con, coff) = (self.c_on[p], self.c_off[p]);
        let dl = l1 - l0;
        loop {
            let d = l1 - r;
            let (step, polarity) = if d >= con {
                (con, Polarity::On)
            } else if d <= -coff {
                (-coff, Polarity::Off)
            } else {
                break;
            };
            let target = r + step;
            // Linear interpolation of log intensity between the two renders.
            let frac = if dl.abs() > 1e-12 {
                ((target - l0) / dl).clamp(0.0, 1.0)
            } else {
                1.0
            };
            let tc = t0 as f64 + f64::from(frac) * (t1 - t0) as f64;
            let t_ev = (tc.ceil() as u64).max(t0 + 1).max(self.ready_us[p]);
            if t_ev > t1 {
                break; // still refractory: the pixel fires later, its reference unchanged
            }
            self.step_events.push(Event {
                t_us: t_ev,
                x,
                y,
                polarity,
            });
            self.stats.signal_events += 1;
            self.ready_us[p] = t_ev + refr;
            r = target;
        }
        self.ref_l[p] = r;
    }

    fn noise_events(&mut self, t0: u64, t1: u64) {
        let (w, h) = (u64::from(self.calib.width), u64::from(self.calib.height));
        while self.next_noise_us <= t1 as f64 {
            let t = (self.next_noise_us.ceil() as u64).max(t0 + 1);
            let pix = self.noise_rng.below(w * h);
            let leak = self.noise_rng.next_f64() < self.leak_share;
            let on = leak || self.noise_rng.next_u64() & 1 == 1;
            self.step_events.push(Event {
                t_us: t.min(t1),
                x: (pix % w) as u16,
                y: (pix / w) as u16,
                polarity: Polarity::from_bit(u8::from(on)),
            });
            self.stats.noise_events += 1;
            self.next_noise_us += self.noise_rng.exponential(self.noise_mean_gap_us);
        }
    }

    /// Linear radiance of the finished exposure → noisy, quantised 8-bit RGB (+ scene c damage).
    fn finish_frame(&mut self, world: &World, exposure_us: u64) {
        let cfg = &world.cfg;
        let rgb = &cfg.rgb;
        let k_base = cfg.lighting.illumination as f32;
        let mut rng = SplitMix64::derive(
            self.seed,
            if self.eye == 0 {
                "rgb-left"
            } else {
                "rgb-right"
            },
            self.frame_k,
        );
        let exposure_gain = exposure_us as f64 / f64::from(rgb.reference_exposure_us.max(1));
        let inv_exp = 1.0 / exposure_us.max(1) as f32;
        let n = self.acc.len();
        let mut out = vec![0u8; n * 3];
        let inv_gamma = 1.0 / rgb.gamma;
        let damage = cfg.damage.as_ref();
        for p in 0..n {
            for c in 0..3 {
                let radiance = f64::from(self.bg[p][c] * k_base + self.acc[p][c] * inv_exp);
                let mut e = radiance.max(0.0) * rgb.full_well_e * exposure_gain;
                if rgb.shot_noise {
                    e += e.sqrt() * rng.normal();
                }
                if rgb.read_noise_e > 0.0 {
                    e += rgb.read_noise_e * rng.normal();
                }
                let mut v = (e / rgb.full_well_e * rgb.gain)
                    .clamp(0.0, 1.0)
                    .powf(inv_gamma);
                if let Some(d) = damage {
                    if d.gaussian_sigma > 0.0 {
                        v += d.gaussian_sigma * rng.normal();
                    }
                }
                out[p * 3 + c] = (v.clamp(0.0, 1.0) * 255.0).round() as u8;
            }
            if let Some(d) = damage {
                let r = rng.next_f64();
                if r < d.salt_pepper_rate {
                    let v = if rng.next_u64() & 1 == 1 { 255 } else { 0 };
                    out[p * 3..p * 3 + 3].fill(v);
                } else if r < d.salt_pepper_rate + d.pixel_replacement_rate {
                    for c in 0..3 {
                        out[p * 3 + c] = (rng.next_u64() & 0xFF) as u8;
                    }
                }
            }
        }
        self.frame_queue.push_back((self.frame_k, out));
        self.acc.iter_mut().for_each(|a| *a = [0.0; 3]);
        self.frame_k += 1;
    }
}
