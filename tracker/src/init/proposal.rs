//! Where an object might be before anything has moved: centre proposals from one stereo RGB pair.
//!
//! M3D finds the object by its motion, so it has nothing to offer while the object is still (the
//! first frames of a sequence, a slow start): every feature moves alike and its cluster is the whole
//! scene, the background included. The stereo pair alone still separates the object from what is
//! behind it, by depth:
//! 1. block matching: the image is cut into `block`² blocks (of the pyramid level given); each
//!    textured block is matched along its row in the right image over the disparity range of the
//!    depth range (sum of absolute differences, sub-pixel by a parabola through the minimum), and
//!    kept when the best match is clearly better than any other (`uniqueness`);
//! 2. each kept block is a 3D point (left camera frame);
//! 3. a point's support is the number of points within the object's diameter, less the number
//!    between one and two diameters at its own depth (within a radius of it, plus the depth error
//!    of one pixel of disparity): an object hanging in front of the scene has support and an empty
//!    shell (what is around it is far behind, or, an occluder, well in front), a wall, a table or
//!    a textured background has points all around;
//! 4. the best-supported points are the proposals, each taking the points around it at its own
//!    depth (so that the next is two diameters away, or at another depth): the mean of the points
//!    within a diameter, pushed back along its ray by the caller's surface-to-centre depth (the
//!    matched blocks lie on the surface facing the camera).
//!
//! Proposals are hypotheses: the initialisation's own score decides whether one holds an object.
//! The work is bounded by the image size and the disparity range; nothing is allocated after
//! [`Proposer::new`].

use alloc::vec::Vec;

use nalgebra::Vector3;
use posestreamer_hal::StereoCalib;

use crate::m3d::image::GrayView;

/// Most proposals one pair yields.
pub const MAX_PROPOSALS: usize = 3;

/// Configuration of the proposals.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ProposalConfig {
    /// Block side, pixels of the level matched.
    pub block: usize,
    /// Blocks whose mean absolute horizontal gradient is below this are not matched (grey levels
    /// per pixel): a uniform block matches anywhere.
    pub min_texture: f32,
    /// A block is kept when its best cost is below this fraction of the best cost at any
    /// disparity more than one pixel away.
    pub uniqueness: f32,
    /// Fewest points within a diameter for a proposal.
    pub min_support: usize,
}

impl Default for ProposalConfig {
    fn default() -> Self {
        Self {
            block: 4,
            min_texture: 3.0,
            uniqueness: 0.7,
            min_support: 4,
        }
    }
}

/// Centre proposals from a stereo pair, sized once for an image size.
pub struct Proposer {
    config: ProposalConfig,
    calib: StereoCalib,
    /// The finest level's scale the buffers hold one point per block of.
    finest_scale: u32,
    /// The matched blocks as points, left camera frame, metres.
    points: Vec<Vector3<f64>>,
    /// Per point: its support (see the module docs).
    support: Vec<i32>,
    /// Per point: already around a proposal (see step 4 of the module docs).
    taken: Vec<bool>,
    /// One block's matching cost per disparity.
    costs: Vec<u32>,
}

impl Proposer {
    /// Buffers for the blocks of a `calib.width × calib.height` image's pyramid level at
    /// `finest_scale` (image pixels per level pixel: 1 = full resolution, 2 = the first level, ...;
    /// at most one point per block): [`Proposer::propose`] takes that level or coarser ones.
    pub fn new(config: ProposalConfig, calib: StereoCalib, finest_scale: u32) -> Self {
        let block = config.block.max(2);
        let finest_scale = finest_scale.max(1);
        let level_blocks = |side: u32| (side.div_ceil(finest_scale) as usize).div_ceil(block);
        let n = level_blocks(calib.width) * level_blocks(calib.height);
        Self {
            config: ProposalConfig { block, ..config },
            calib,
            finest_scale,
            points: Vec::with_capacity(n),
            support: Vec::with_capacity(n),
            taken: Vec::with_capacity(n),
            costs: alloc::vec![0; calib.width as usize + 1],
        }
    }

    /// The points of the last [`Proposer::propose`], left camera frame, metres.
    pub fn points(&self) -> &[Vector3<f64>] {
        &self.points
    }

    /// Proposals (left camera frame, metres, best first) for an object of `radius_m` (the largest
    /// distance of its surface from its centre) between `depth_m.0` and `depth_m.1`, from a left /
    /// right pair of one rectified level whose pixels are `scale` image pixels wide (1 = full
    /// resolution, 2 = the first pyramid level, ...). `behind_surface_m`: how far the centre lies
    /// behind the visible surface, metres. Returns how many were written to `out`: none for a
    /// level finer than [`Proposer::new`]'s, or a pair of two sizes.
    #[allow(clippy::too_many_arguments)]
    pub fn propose(
        &mut self,
        left: &GrayView<'_>,
        right: &GrayView<'_>,
        scale: u32,
        radius_m: f64,
        depth_m: (f64, f64),
        behind_surface_m: f64,
        out: &mut [Vector3<f64>; MAX_PROPOSALS],
    ) -> usize {
        self.points.clear();
        if left.width != right.width
            || left.height != right.height
            || radius_m <= 0.0
            || scale.max(1) < self.finest_scale
        {
            return 0;
        }
        self.match_blocks(left, right, f64::from(scale.max(1)), depth_m);
        let diameter = 2.0 * radius_m;
        // At its own depth: within a radius, widened by the depth error of one pixel of disparity
        // at the level matched (a far wall's points scatter in depth by more than an object's size).
        let depth_px_m = f64::from(scale.max(1)) / (self.calib.fx * self.calib.baseline_m);
        let same_depth = |p: &Vector3<f64>, q: &Vector3<f64>| {
            let z = p.z.max(q.z);
            (q.z - p.z).abs() <= radius_m + z * z * depth_px_m
        };
        let (d2, shell2) = (diameter * diameter, 4.0 * diameter * diameter);
        self.support.clear();
        for p in &self.points {
            let (mut inner, mut shell) = (0i32, 0i32);
            for q in &self.points {
                let e = (p - q).norm_squared();
                if e <= d2 {
                    inner += 1;
                } else if e <= shell2 && same_depth(p, q) {
                    shell += 1;
                }
            }
            self.support
                .push(if inner as usize >= self.config.min_support {
                    inner - shell
                } else {
                    i32::MIN
                });
        }
        self.taken.clear();
        self.taken.resize(self.points.len(), false);
        let mut count = 0;
        while count < MAX_PROPOSALS {
            let best = (0..self.points.len())
                .filter(|&i| !self.taken[i] && self.support[i] > 0)
                .max_by_key(|&i| (self.support[i], core::cmp::Reverse(i)));
            let Some(i) = best else { break };
            let p = self.points[i];
            let (mut sum, mut n) = (Vector3::zeros(), 0.0);
            for (q, taken) in self.points.iter().zip(self.taken.iter_mut()) {
                let e = (p - q).norm_squared();
                if e <= d2 {
                    sum += q;
                    n += 1.0;
                }
                if e <= d2 || (e <= shell2 && same_depth(&p, q)) {
                    *taken = true;
                }
            }
            let surface: Vector3<f64> = sum / n;
            out[count] = surface * ((surface.norm() + behind_surface_m) / surface.norm());
            count += 1;
        }
        count
    }

    /// Step 1 and 2 of the module docs: one point per textured, uniquely matched block.
    fn match_blocks(
        &mut self,
        left: &GrayView<'_>,
        right: &GrayView<'_>,
        scale: f64,
        depth_m: (f64, f64),
    ) {
        let c = &self.calib;
        let (w, h, b) = (left.width, left.height, self.config.block);
        if w < b || h < b || c.fx <= 0.0 || c.baseline_m <= 0.0 {
            return;
        }
        // Disparity range in the level's pixels.
        let fb = c.fx * c.baseline_m / scale;
        let d_lo = libm::floor(fb / depth_m.1.max(1e-3)).max(1.0) as usize;
        let d_hi = libm::ceil(fb / depth_m.0.max(1e-3)) as usize;
        let min_grad = (self.config.min_texture * (b * (b - 1)) as f32) as u32;
        for by in 0..h / b {
            for bx in 0..w / b {
                let (x0, y0) = (bx * b, by * b);
                let mut grad = 0u32;
                for y in y0..y0 + b {
                    let r = block_row(left, y, x0, b);
                    grad += r
                        .windows(2)
                        .map(|p| u32::from(p[0].abs_diff(p[1])))
                        .sum::<u32>();
                }
                if grad < min_grad || x0 < d_lo {
                    continue;
                }
                let top = d_hi.min(x0);
                if top < d_lo {
                    // A depth range given upside down (a `TrackerConfig` built by hand).
                    continue;
                }
                let costs = &mut self.costs[..=top - d_lo];
                for (k, cost) in costs.iter_mut().enumerate() {
                    let d = d_lo + k;
                    *cost = (y0..y0 + b)
                        .map(|y| {
                            let (l, r) =
                                (block_row(left, y, x0, b), block_row(right, y, x0 - d, b));
                            l.iter()
                                .zip(r)
                                .map(|(p, q)| u32::from(p.abs_diff(*q)))
                                .sum::<u32>()
                        })
                        .sum();
                }
                let Some((k, &best)) = costs.iter().enumerate().min_by_key(|&(k, &c)| (c, k))
                else {
                    continue;
                };
                let runner_up = costs
                    .iter()
                    .enumerate()
                    .filter(|&(j, _)| j + 1 < k || j > k + 1)
                    .map(|(_, &c)| c)
                    .min()
                    .unwrap_or(u32::MAX);
                // A minimum at the end of the range may lie beyond it.
                if k == 0
                    || k + 1 == costs.len()
                    || best as f32 >= self.config.uniqueness * runner_up as f32
                {
                    continue;
                }
                let (cm, c0, cp) = (
                    f64::from(costs[k - 1]),
                    f64::from(best),
                    f64::from(costs[k + 1]),
                );
                let denom = cm - 2.0 * c0 + cp;
                let sub = if denom > 0.0 {
                    (0.5 * (cm - cp) / denom).clamp(-0.5, 0.5)
                } else {
                    0.0
                };
                let disparity = ((d_lo + k) as f64 + sub) * scale;
                let z = c.fx * c.baseline_m / disparity;
                // The block's centre in image pixels: level pixel i covers image pixels
                // scale·i .. scale·(i + 1), so its centre is at scale·(i + ½) − ½.
                let u = scale * (x0 as f64 + 0.5 * b as f64) - 0.5;
                let v = scale * (y0 as f64 + 0.5 * b as f64) - 0.5;
                if self.points.len() == self.points.capacity() {
                    // A level larger than its scale says: the buffers never grow.
                    return;
                }
                self.points.push(Vector3::new(
                    (u - c.cx) * z / c.fx,
                    (v - c.cy) * z / c.fy,
                    z,
                ));
            }
        }
    }
}

/// `len` pixels of row `y` of `img` from column `x`.
fn block_row<'a>(img: &GrayView<'a>, y: usize, x: usize, len: usize) -> &'a [u8] {
    &img.data[y * img.width + x..][..len]
}

#[cfg(test)]
mod test {
    use super::*;
    use crate::m3d::image::Pyramid;
    use crate::rng::Rng;
    use alloc::vec;

    const CALIB: StereoCalib = posestreamer_sim::DEFAULT_CALIB;
    /// The cube's radius (57 mm side), metres.
    const RADIUS_M: f64 = 0.0494;

    /// A texture of 2 × 2-pixel cells of seeded random grey levels, 0 outside `0..size`.
    struct Texture {
        size: (usize, usize),
        cells: Vec<u8>,
    }

    impl Texture {
        fn new(size: (usize, usize), seed: u64) -> Self {
            let mut rng = Rng::new(seed);
            let n = size.0.div_ceil(2) * size.1.div_ceil(2);
            let cells = (0..n).map(|_| (rng.next_u32() >> 24) as u8).collect();
            Self { size, cells }
        }

        fn at(&self, x: i64, y: i64) -> u8 {
            if x < 0 || y < 0 || x as usize >= self.size.0 || y as usize >= self.size.1 {
                return 0;
            }
            self.cells[(y as usize / 2) * self.size.0.div_ceil(2) + x as usize / 2]
        }
    }

    /// A textured rectangle of a rectified pair: its top-left corner in the left image, its size
    /// and its disparity, pixels.
    struct Patch {
        at: (i64, i64),
        size: (i64, i64),
        disparity: i64,
    }

    /// A rectified pair: a textured wall at disparity `wall_px` (none: no wall, black) and the
    /// `patches`, each with its own texture, a later one drawn over an earlier one (nearer).
    fn pair(wall_px: Option<i64>, patches: &[Patch]) -> (Vec<u8>, Vec<u8>) {
        let (w, h) = (CALIB.width as usize, CALIB.height as usize);
        let wall = Texture::new((w + 64, h), 1);
        let faces: Vec<Texture> = (0..patches.len())
            .map(|k| {
                let (pw, ph) = patches[k].size;
                Texture::new((pw as usize, ph as usize), 2 + k as u64)
            })
            .collect();
        let (mut left, mut right) = (vec![0u8; w * h], vec![0u8; w * h]);
        for y in 0..h as i64 {
            for x in 0..w as i64 {
                let i = y as usize * w + x as usize;
                for (img, shift) in [(&mut left, 0), (&mut right, 1)] {
                    let mut v = wall_px.map_or(0, |d| wall.at(x + shift * d, y));
                    for (p, face) in patches.iter().zip(&faces) {
                        let (xo, yo) = (x + shift * p.disparity - p.at.0, y - p.at.1);
                        if (0..p.size.0).contains(&xo) && (0..p.size.1).contains(&yo) {
                            v = face.at(xo, yo);
                        }
                    }
                    img[i] = v;
                }
            }
        }
        (left, right)
    }

    /// The centre of the 34 px square at 0.5 m (disparity 60 px) of the tests, centred on (190,
    /// 120), and the square.
    fn square_at_half_a_metre() -> (Vector3<f64>, Patch) {
        let z = CALIB.fx * CALIB.baseline_m / 60.0;
        let centre = Vector3::new(
            (189.5 - CALIB.cx) * z / CALIB.fx,
            (119.5 - CALIB.cy) * z / CALIB.fy,
            z,
        );
        let square = Patch {
            at: (173, 103),
            size: (34, 34),
            disparity: 60,
        };
        (centre, square)
    }

    /// The first pyramid level, as the tracker matches it (M3D's frame pyramid).
    fn halve(img: &[u8]) -> Vec<u8> {
        let mut pyramid = Pyramid::new(CALIB.width as usize, CALIB.height as usize, 2);
        assert!(pyramid.build(img));
        pyramid.level(1).data.to_vec()
    }

    fn propose(left: &[u8], right: &[u8], scale: u32) -> Vec<Vector3<f64>> {
        let (w, h) = (
            CALIB.width as usize / scale as usize,
            CALIB.height as usize / scale as usize,
        );
        let view = |data| GrayView {
            width: w,
            height: h,
            data,
        };
        // Sized for the level matched, as the tracker sizes it.
        let mut p = Proposer::new(ProposalConfig::default(), CALIB, scale);
        let mut out = [Vector3::zeros(); MAX_PROPOSALS];
        let n = p.propose(
            &view(left),
            &view(right),
            scale,
            RADIUS_M,
            (0.1, 5.0),
            0.0,
            &mut out,
        );
        out[..n].to_vec()
    }

    #[test]
    fn an_object_in_front_of_a_wall_is_the_first_proposal() {
        // Wall at 2 m (disparity 15 px), the square at 0.5 m.
        let (truth, square) = square_at_half_a_metre();
        let (left, right) = pair(Some(15), &[square]);
        for scale in [1, 2] {
            let (l, r) = if scale == 1 {
                (left.clone(), right.clone())
            } else {
                (halve(&left), halve(&right))
            };
            let found = propose(&l, &r, scale);
            assert!(!found.is_empty(), "scale {scale}: no proposal");
            let e = found[0] - truth;
            assert!(
                e.xy().norm() < 0.01 && e.z.abs() < 0.01,
                "scale {scale}: first proposal {:?} is {:?} from the square's centre",
                found[0],
                e
            );
        }
        // Buffers sized for the first level hold a quarter of the full resolution's blocks: that
        // level is refused rather than matched in part (or by growing them).
        let mut p = Proposer::new(ProposalConfig::default(), CALIB, 2);
        let full = |data| GrayView {
            width: CALIB.width as usize,
            height: CALIB.height as usize,
            data,
        };
        let mut out = [Vector3::zeros(); MAX_PROPOSALS];
        let n = p.propose(
            &full(&left),
            &full(&right),
            1,
            RADIUS_M,
            (0.1, 5.0),
            0.0,
            &mut out,
        );
        assert_eq!((n, p.points().len()), (0, 0));
    }

    #[test]
    fn an_occluder_beside_the_object_does_not_hide_its_proposal() {
        // Scene c: a bar 15 cm nearer than the object, 3 cm beside it (within two diameters):
        // what is around a point only counts against it at the point's own depth.
        let (truth, square) = square_at_half_a_metre();
        let bar = Patch {
            at: (224, 60),
            size: (14, 130),
            disparity: 86,
        };
        let (left, right) = pair(Some(15), &[square, bar]);
        let found = propose(&halve(&left), &halve(&right), 2);
        let near =
            |p: &Vector3<f64>| (p - truth).xy().norm() < 0.01 && (p.z - truth.z).abs() < 0.01;
        assert!(
            found.iter().any(near),
            "no proposal at the square's centre {truth:?}: {found:?}"
        );
    }

    #[test]
    fn a_wall_alone_proposes_nothing() {
        let (left, right) = pair(Some(15), &[]);
        let found = propose(&halve(&left), &halve(&right), 2);
        assert!(found.is_empty(), "a bare wall proposed {found:?}");
    }

    #[test]
    fn untextured_images_match_no_block() {
        let (w, h) = (CALIB.width as usize, CALIB.height as usize);
        let grey = vec![128u8; w * h];
        let view = GrayView {
            width: w,
            height: h,
            data: &grey,
        };
        let mut p = Proposer::new(ProposalConfig::default(), CALIB, 1);
        let mut out = [Vector3::zeros(); MAX_PROPOSALS];
        let n = p.propose(&view, &view, 1, RADIUS_M, (0.1, 5.0), 0.0, &mut out);
        assert_eq!((n, p.points().len()), (0, 0));
    }
}
