//! Zero heap allocations per M3D step after construction, on event windows and on frames
//! (a counting global allocator wraps the system one).
#![allow(clippy::unwrap_used)]

mod m3d_support;

use m3d_support::{event_windows, Scene};
use posestreamer_hal::camera::{FrameMeta, ImageFrame, PixelFormat};
use posestreamer_tracker::m3d::{M3d, M3dConfig};

#[path = "support/alloc_counter.rs"]
mod alloc_counter;
use alloc_counter::counting;

#[test]
fn no_allocation_per_step() {
    let scene = Scene::new(11, 8.0);
    let windows = event_windows(&scene, 0, 2000, 120);
    let c = scene.calib;
    let (w, h) = (c.width as usize, c.height as usize);
    let mut frames = Vec::new();
    let mut s = vec![0f32; w * h];
    for k in 0..12u64 {
        let (mut l, mut r) = (vec![0u8; w * h], vec![0u8; w * h]);
        scene.render_u8(k as f64 * 0.02, &mut l, &mut r, &mut s);
        frames.push((k * 20_000, l, r));
    }
    let mut m3d = M3d::new(M3dConfig::default(), c).unwrap();
    let mut centres = 0usize;
    let mut detected = 0usize;
    let ((), n) = counting(|| {
        for (i, (t_us, el, er)) in windows.iter().enumerate() {
            let out = m3d.step_events(el, er, *t_us);
            centres += usize::from(out.centre_cam_m.is_some());
            detected += out.detected;
            if i % 10 == 0 {
                let (t, l, r) = &frames[i / 10];
                let meta = FrameMeta {
                    width: c.width,
                    height: c.height,
                    stride: w,
                    format: PixelFormat::Gray8,
                    t_us: *t,
                    exposure_us: 0,
                };
                let out = m3d.step_frames(
                    &ImageFrame::new(meta, l).unwrap(),
                    &ImageFrame::new(meta, r).unwrap(),
                );
                centres += usize::from(out.centre_cam_m.is_some());
                detected += out.detected;
            }
        }
    });
    // The steps did real work: detection, tracking and triangulation all ran.
    assert!(
        centres > 100 && detected > 50,
        "centres {centres}, detected {detected}"
    );
    assert_eq!(
        n,
        0,
        "{n} allocations during {} steps",
        windows.len() + frames.len()
    );
}
