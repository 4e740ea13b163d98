//! Face colours: how well a pose's rendered faces agree with the colours an RGB frame shows there.
//!
//! Edges cannot tell every pose apart. On scene c's damaged frames the left eye's chamfer prefers
//! a cube tilted 20–40° off over its true rotation in two thirds of the steps where the track is
//! that far off, because the boards that hide part of the cube leave an outline both fit; the
//! colours the model gives each face still say which face shows where. A model with face colours
//! (an OBJ's `usemtl` / `Kd`, a PLY's face colours) gets a [`ColourModel`]: its palette, each
//! face's entry in it and, for a symmetric object, how each symmetry permutes the entries. Each
//! RGB frame is classified once over the region the step renders in ([`ColourObservation`]); a
//! render's face ids then give [`ColourObservation::mismatch`]: the share of the rendered pixels
//! whose observed colour is another face's, minimised over the symmetries (the metric and the pose
//! history treat a symmetric object's equivalent rotations as one, so the colours must too).
//!
//! Colours are compared by chromaticity (each channel over their sum), which shading scales
//! little; pixels too dark to have one (a Rubik's cube's black grid, shadow) count for neither.

use alloc::vec::Vec;

use nalgebra::Isometry3;
use posestreamer_hal::{ImageFrame, PixelFormat, StereoCalib};

use crate::model::Mesh;
use crate::raster::{Camera, Passes, Rasterizer, RenderTarget, Roi};
use crate::symmetry::{SymmetryGroup, CUBE_ROTATION_COUNT};

/// Most distinct face colours a model's palette may hold; a model with more is not judged by colour.
pub const MAX_PALETTE: usize = 8;
/// Class of a pixel too dark to classify, or outside the classified region.
const UNKNOWN: u8 = u8::MAX;
/// Below this sum of the three sRGB channels (of 765) a pixel has no reliable chromaticity: the
/// measured threshold of the offline study (0.25 of full scale per channel sum).
pub const MIN_CHANNEL_SUM: u16 = 64;
/// Fewer classified rendered pixels than this and a render has no colour verdict.
pub const MIN_CLASSIFIED_PIXELS: u32 = 24;

/// A model's face colours, as the tracker compares them (see the module docs).
#[derive(Clone, Debug)]
pub struct ColourModel {
    /// Chromaticity of each palette entry (r, g, b over their sum).
    palette: heapless::Vec<[f32; 3], MAX_PALETTE>,
    /// Palette entry of each face.
    face_entry: Vec<u8>,
    /// For each symmetry the colouring respects: the entry seen at a face of entry `e` when the
    /// object is turned by it (identity first).
    permutations: heapless::Vec<[u8; MAX_PALETTE], CUBE_ROTATION_COUNT>,
}

impl ColourModel {
    /// The colour model of `mesh`, or `None` when it has no face colours, only one colour, or
    /// more than [`MAX_PALETTE`].
    pub fn new(mesh: &Mesh) -> Option<Self> {
        let colours = mesh.face_colours()?;
        let mut distinct: heapless::Vec<[u8; 3], MAX_PALETTE> = heapless::Vec::new();
        let mut face_entry = Vec::with_capacity(colours.len());
        for c in colours {
            let entry = match distinct.iter().position(|d| d == c) {
                Some(e) => e,
                None => {
                    distinct.push(*c).ok()?;
                    distinct.len() - 1
                }
            };
            face_entry.push(entry as u8);
        }
        if distinct.len() < 2 {
            return None;
        }
        let palette = distinct
            .iter()
            .map(|c| chromaticity(c[0], c[1], c[2]).unwrap_or([1.0 / 3.0; 3]))
            .collect();
        let permutations = symmetry_permutations(mesh, &face_entry, distinct.len());
        Some(Self {
            palette,
            face_entry,
            permutations,
        })
    }

    /// Distinct face colours.
    pub fn palette_len(&self) -> usize {
        self.palette.len()
    }

    /// Symmetries (identity included) that map the colouring onto itself.
    pub fn symmetry_count(&self) -> usize {
        self.permutations.len()
    }

    /// The palette entry nearest an sRGB pixel's chromaticity (L1), or [`UNKNOWN`] when too dark.
    fn classify(&self, r: u8, g: u8, b: u8) -> u8 {
        let Some(c) = chromaticity(r, g, b) else {
            return UNKNOWN;
        };
        let mut best = (f32::INFINITY, UNKNOWN);
        for (e, p) in self.palette.iter().enumerate() {
            let d = (c[0] - p[0]).abs() + (c[1] - p[1]).abs() + (c[2] - p[2]).abs();
            if d < best.0 {
                best = (d, e as u8);
            }
        }
        best.1
    }
}

/// Chromaticity of an sRGB pixel, `None` below [`MIN_CHANNEL_SUM`].
fn chromaticity(r: u8, g: u8, b: u8) -> Option<[f32; 3]> {
    let sum = u16::from(r) + u16::from(g) + u16::from(b);
    if sum < MIN_CHANNEL_SUM {
        return None;
    }
    let s = f32::from(sum);
    Some([f32::from(r) / s, f32::from(g) / s, f32::from(b) / s])
}

/// For each rotation S of the mesh's symmetry group: the entry the object turned by S shows at a
/// face of entry `e`. Rendered at `R · S`, the pixel where `R` shows surface point `y` shows the
/// model's point `S⁻¹ y`, on the face whose normal is nearest `S⁻¹ n`. A symmetry under which one
/// entry would show as two (the colouring does not respect it) is left out.
fn symmetry_permutations(
    mesh: &Mesh,
    face_entry: &[u8],
    entries: usize,
) -> heapless::Vec<[u8; MAX_PALETTE], CUBE_ROTATION_COUNT> {
    let normals = mesh.normals();
    let group = SymmetryGroup::new(mesh.symmetry());
    let mut out = heapless::Vec::new();
    for s in group.rotations() {
        let inv = s.inverse();
        let mut perm = [UNKNOWN; MAX_PALETTE];
        let mut consistent = true;
        for (f, n) in normals.iter().enumerate() {
            if *n == [0.0; 3] {
                continue;
            }
            let m = inv * nalgebra::Vector3::new(f64::from(n[0]), f64::from(n[1]), f64::from(n[2]));
            let mut best = (f64::NEG_INFINITY, 0usize);
            for (g, o) in normals.iter().enumerate() {
                let d = m.x * f64::from(o[0]) + m.y * f64::from(o[1]) + m.z * f64::from(o[2]);
                if d > best.0 {
                    best = (d, g);
                }
            }
            let (from, to) = (face_entry[f] as usize, face_entry[best.1]);
            if perm[from] == UNKNOWN {
                perm[from] = to;
            } else if perm[from] != to {
                consistent = false;
                break;
            }
        }
        if consistent && perm[..entries].iter().all(|&e| e != UNKNOWN) {
            let _ = out.push(perm);
        }
    }
    out
}

/// An RGB frame's pixels classified by a [`ColourModel`]'s palette over one region, sized once.
#[derive(Clone, Debug)]
pub struct ColourObservation {
    width: u32,
    height: u32,
    classes: Vec<u8>,
    /// The classified region (empty: nothing to compare with).
    region: Roi,
}

impl ColourObservation {
    /// Buffers for `width × height` frames.
    pub fn new(width: u32, height: u32) -> Self {
        Self {
            width,
            height,
            classes: alloc::vec![UNKNOWN; width as usize * height as usize],
            region: Roi::default(),
        }
    }

    /// Forgets the frame: [`ColourObservation::mismatch`] gives no verdict until the next one.
    pub fn clear(&mut self) {
        self.region = Roi::default();
    }

    /// Whether a frame is classified.
    pub fn is_set(&self) -> bool {
        self.region.width > 0 && self.region.height > 0
    }

    /// Classifies `frame`'s pixels inside `region` (clamped to the image); a grey frame, one of
    /// another size, or an empty region leaves nothing classified.
    pub fn set_from_frame(&mut self, model: &ColourModel, frame: &ImageFrame<'_>, region: Roi) {
        self.clear();
        if frame.meta().format != PixelFormat::Rgb8
            || frame.width() != self.width
            || frame.height() != self.height
        {
            return;
        }
        let x0 = region.x0.clamp(0, self.width as i32) as u32;
        let y0 = region.y0.clamp(0, self.height as i32) as u32;
        let x1 =
            (i64::from(region.x0) + i64::from(region.width)).clamp(0, i64::from(self.width)) as u32;
        let y1 = (i64::from(region.y0) + i64::from(region.height)).clamp(0, i64::from(self.height))
            as u32;
        if x1 <= x0 || y1 <= y0 {
            return;
        }
        for y in y0..y1 {
            let row = frame.row(y);
            let out = &mut self.classes[(y * self.width) as usize..][..self.width as usize];
            for x in x0..x1 {
                let p = &row[3 * x as usize..3 * x as usize + 3];
                out[x as usize] = model.classify(p[0], p[1], p[2]);
            }
        }
        self.region = Roi {
            x0: x0 as i32,
            y0: y0 as i32,
            width: x1 - x0,
            height: y1 - y0,
        };
    }

    /// The share (0..=1) of `target`'s rendered pixels (face ids of `model`'s mesh) whose observed
    /// colour is not the one the render puts there, for the symmetry that explains most of them;
    /// `None` with fewer than [`MIN_CLASSIFIED_PIXELS`] classified rendered pixels.
    pub fn mismatch(&self, model: &ColourModel, target: &RenderTarget) -> Option<f32> {
        if !self.is_set() {
            return None;
        }
        let roi = target.roi();
        let scale = target.scale();
        let (bw, bh) = target.buffer_size();
        let faces = target.face();
        // counts[rendered entry][observed entry]
        let mut counts = [[0u32; MAX_PALETTE]; MAX_PALETTE];
        let mut total = 0u32;
        let half = (scale / 2) as i32;
        for by in 0..bh {
            let y = roi.y0 + (by * scale) as i32 + half;
            if y < self.region.y0 || y - self.region.y0 >= self.region.height as i32 {
                continue;
            }
            let row = &faces[(by * bw) as usize..][..bw as usize];
            let classes = &self.classes[(y as u32 * self.width) as usize..][..self.width as usize];
            for (bx, &f) in row.iter().enumerate() {
                let Some(&rendered) = model.face_entry.get(f as usize) else {
                    continue;
                };
                let x = roi.x0 + (bx as u32 * scale) as i32 + half;
                if !self.region.contains(x, y) {
                    continue;
                }
                let observed = classes[x as usize];
                if observed != UNKNOWN {
                    counts[rendered as usize][observed as usize] += 1;
                    total += 1;
                }
            }
        }
        if total < MIN_CLASSIFIED_PIXELS {
            return None;
        }
        let entries = model.palette.len();
        let best = model
            .permutations
            .iter()
            .map(|perm| {
                (0..entries)
                    .map(|e| counts[e][perm[e] as usize])
                    .sum::<u32>()
            })
            .max()
            .unwrap_or(0);
        Some(1.0 - best as f32 / total as f32)
    }
}

/// Image pixels per render pixel of a colour verdict in an image whose shorter side is at most
/// [`RENDER_SCALE_SIDE_PX`]: a 2 × 2 block is one sample (a cube 80 px across still gives about
/// 1600).
const RENDER_SCALE: u32 = 2;
/// A larger image renders its verdicts at [`RENDER_SCALE`] times its shorter side in these,
/// rounded up (2 × 2 blocks at 346 × 260, 4 × 4 at 640 × 480): its objects project larger by about
/// as much, so a verdict keeps about as many samples and costs as little, and its buffer stays as
/// small (0.13 MiB at 640 × 480 instead of 0.52).
const RENDER_SCALE_SIDE_PX: u32 = 320;
/// Pixels added to a pose's projected diameter for the square its verdict renders in.
const RENDER_MARGIN_PX: f64 = 6.0;

/// A model's colours with the buffers that judge poses by them against one frame at a time.
#[derive(Clone, Debug)]
pub struct ColourJudge {
    model: ColourModel,
    obs: ColourObservation,
    raster: Rasterizer,
    target: RenderTarget,
    camera: Camera,
    radius_m: f64,
}

impl ColourJudge {
    /// A judge for `mesh` seen through `calib`'s left camera, or `None` when the mesh has no
    /// usable colours ([`ColourModel::new`]).
    pub fn new(mesh: &Mesh, calib: &StereoCalib) -> Option<Self> {
        let model = ColourModel::new(mesh)?;
        let side = calib.width.min(calib.height);
        Some(Self {
            model,
            obs: ColourObservation::new(calib.width, calib.height),
            raster: Rasterizer::new(mesh, 0),
            // A verdict's square is at most the image's shorter side.
            target: RenderTarget::with_scale(
                side,
                side,
                RENDER_SCALE * side.div_ceil(RENDER_SCALE_SIDE_PX).max(1),
            ),
            camera: Camera::from_calib(calib),
            radius_m: mesh.radius_m(),
        })
    }

    /// The model's colours.
    pub fn model(&self) -> &ColourModel {
        &self.model
    }

    /// Classifies the left `frame` over `region` (the whole image when empty); without a frame,
    /// forgets the last one.
    pub fn observe(&mut self, frame: Option<&ImageFrame<'_>>, region: Roi) {
        match frame {
            Some(frame) => {
                let region = if region.width == 0 || region.height == 0 {
                    Roi {
                        x0: 0,
                        y0: 0,
                        width: frame.width(),
                        height: frame.height(),
                    }
                } else {
                    region
                };
                self.obs.set_from_frame(&self.model, frame, region);
            }
            None => self.obs.clear(),
        }
    }

    /// [`ColourObservation::mismatch`] of `mesh` rendered at `pose` (object → left camera) in the
    /// observed frame; `None` without a frame, a pose behind the camera or too few classified pixels.
    pub fn mismatch(&mut self, mesh: &Mesh, pose: &Isometry3<f64>) -> Option<f32> {
        let centre = pose.translation.vector;
        if !self.obs.is_set() || centre.z <= 0.0 {
            return None;
        }
        let diameter_px = 2.0 * self.radius_m * f64::from(self.camera.fx) / centre.z;
        let (w, h) = (self.obs.width, self.obs.height);
        let side = (diameter_px + RENDER_MARGIN_PX).min(f64::from(w.min(h))) as u32;
        self.target
            .set_roi(self.camera.region_around(&centre, side))
            .ok()?;
        let passes = Passes {
            fill: true,
            edge_map: false,
            samples: false,
        };
        self.raster
            .render(mesh, pose, &self.camera, &mut self.target, passes);
        self.obs.mismatch(&self.model, &self.target)
    }
}

#[cfg(test)]
pub(crate) mod test {
    use super::*;
    use crate::model::Mesh;
    use crate::model::NO_FACE;
    use crate::rpf::test::{render_whole_image, CALIB};
    use nalgebra::{Translation3, UnitQuaternion, Vector3};
    use posestreamer_hal::FrameMeta;

    /// A 57 mm cube in the simulator's Rubik's cube face colours (`Mesh::cube`'s faces are in the
    /// same +x, −x, +y, −y, +z, −z order), two triangles each.
    pub(crate) fn coloured_cube() -> Mesh {
        let colours: Vec<[u8; 3]> = posestreamer_sim::scene::CUBE_FACE_COLORS
            .iter()
            .flat_map(|&c| [c, c])
            .collect();
        Mesh::cube(0.057).with_face_colours(&colours).unwrap()
    }

    fn pose(rotation: UnitQuaternion<f64>) -> Isometry3<f64> {
        Isometry3::from_parts(Translation3::new(0.01, -0.005, 0.35), rotation)
    }

    /// An RGB frame of `mesh` at `pose`: each covered pixel its face's colour at `shade` of its
    /// brightness, the rest mid grey.
    pub(crate) fn frame_of(mesh: &Mesh, pose: &Isometry3<f64>, shade: f32) -> Vec<u8> {
        let target = render_whole_image(mesh, pose);
        let colours = mesh.face_colours().unwrap();
        target
            .face()
            .iter()
            .flat_map(|&f| match f {
                NO_FACE => [128; 3],
                f => colours[f as usize].map(|c| (f32::from(c) * shade) as u8),
            })
            .collect()
    }

    /// A `CALIB`-sized frame's layout.
    pub(crate) fn meta(format: PixelFormat) -> FrameMeta {
        FrameMeta {
            width: CALIB.width,
            height: CALIB.height,
            stride: CALIB.width as usize * format.bytes_per_pixel(),
            format,
            t_us: 0,
            exposure_us: 0,
        }
    }

    fn judge_of(mesh: &Mesh, pixels: &[u8]) -> ColourJudge {
        let mut judge = ColourJudge::new(mesh, &CALIB).unwrap();
        let frame = ImageFrame::new(meta(PixelFormat::Rgb8), pixels).unwrap();
        judge.observe(Some(&frame), Roi::default());
        judge
    }

    #[test]
    fn a_rubiks_cube_has_six_colours_and_keeps_all_24_symmetries() {
        let model = ColourModel::new(&coloured_cube()).unwrap();
        assert_eq!(model.palette_len(), 6);
        assert_eq!(model.symmetry_count(), 24);
        assert!(ColourModel::new(&Mesh::cube(0.057)).is_none(), "no colours");
        let grey = [[200u8; 3]; 12];
        let uniform = Mesh::cube(0.057).with_face_colours(&grey).unwrap();
        assert!(
            ColourModel::new(&uniform).is_none(),
            "one colour tells nothing"
        );
    }

    #[test]
    fn the_true_rotation_and_its_symmetric_equivalents_match_where_a_tilt_does_not() {
        let mesh = coloured_cube();
        let truth = UnitQuaternion::from_euler_angles(0.4, -0.5, 0.3);
        // Shaded to 70 %: chromaticity, not brightness, classifies.
        let pixels = frame_of(&mesh, &pose(truth), 0.7);
        let mut judge = judge_of(&mesh, &pixels);
        // Only the pixels along the faces' borders differ: a 2 × 2 render block is read at one
        // of its four pixels.
        let at_truth = judge.mismatch(&mesh, &pose(truth)).unwrap();
        assert!(at_truth < 0.05, "{at_truth}");
        // A quarter turn about a face normal puts other faces' colours where these are; the
        // colours are compared over the symmetries, as the metric compares rotations.
        let quarter =
            UnitQuaternion::from_axis_angle(&Vector3::x_axis(), core::f64::consts::FRAC_PI_2);
        let equivalent = judge.mismatch(&mesh, &pose(truth * quarter)).unwrap();
        assert!(equivalent < 0.05, "{equivalent}");
        let tilt = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), 30f64.to_radians());
        let tilted = judge.mismatch(&mesh, &pose(tilt * truth)).unwrap();
        assert!(tilted > 0.15, "a 30° tilt mismatches {tilted}");
    }

    #[test]
    fn no_verdict_without_colour_or_frame_or_pixels() {
        let mesh = coloured_cube();
        let p = pose(UnitQuaternion::identity());
        let mut judge = ColourJudge::new(&mesh, &CALIB).unwrap();
        assert_eq!(judge.mismatch(&mesh, &p), None, "no frame yet");
        let grey = alloc::vec![128u8; CALIB.width as usize * CALIB.height as usize];
        let frame = ImageFrame::new(meta(PixelFormat::Gray8), &grey).unwrap();
        judge.observe(Some(&frame), Roi::default());
        assert_eq!(
            judge.mismatch(&mesh, &p),
            None,
            "a grey frame has no colours"
        );
        // Too dark to classify: a black frame.
        let black = alloc::vec![0u8; 3 * CALIB.width as usize * CALIB.height as usize];
        let mut judge = judge_of(&mesh, &black);
        assert_eq!(judge.mismatch(&mesh, &p), None);
        judge.observe(None, Roi::default());
        assert_eq!(judge.mismatch(&mesh, &p), None, "forgotten");
    }
}
