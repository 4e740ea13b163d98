//! Motion-consistency clustering, the paper's Eq. (1).
//!
//! Each point i gets the feature `f_i = [Δp_i, λ·p̂_i]` with `p̂ = p / (W, H)`; the features are z-score
//! normalised and points i, j are linked (`C_ij = 1`) when `‖z(f_i) − z(f_j)‖₂ ≤ τ`; clusters are the
//! connected components of that graph (union–find). The z-score is taken per dimension over the point
//! set. Note on λ: a per-dimension z-score of `λ·p̂` would cancel λ, so λ is applied to the position
//! dimensions *after* their normalisation — that keeps the role the paper gives it (it weighs the
//! spatial term against motion, λ = 0.3). A dimension with zero spread (all equal) contributes zero.
//!
//! Guard for a degenerate spread: when every point lies on the target (event frames have no static
//! background), the spread of Δp is only the target's own sub-pixel rotation and noise, and a plain
//! z-score would blow it up to unit variance and shatter the target into many small clusters. The
//! motion dimensions are therefore divided by `max(σ, motion_std_floor)`; with a floor of 0 this is
//! exactly Eq. (1), and whenever the motion spread exceeds the floor (a moving object over a static
//! background) it is Eq. (1) as written.
//!
//! The pairwise pass is O(n²) over at most the configured capacity (≤ 512 points: 130 816 pairs of
//! 4-D squared distances, vectorised over j); the criterion bench `m3d` shows it fits the step budget.

use alloc::vec;
use alloc::vec::Vec;

/// Below this spread a dimension is treated as constant (z = 0), in its own units.
const MIN_STD: f32 = 1e-6;

/// Union–find clustering with fixed capacity.
#[derive(Clone, Debug)]
pub struct Clusterer {
    f: [Vec<f32>; 4],
    d2: Vec<f32>,
    parent: Vec<u16>,
    size: Vec<u16>,
    motion_sum: Vec<f32>,
    len: usize,
}

/// The parameters of Eq. (1).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ClusterParams {
    /// Weight λ of the normalised position (paper: 0.3).
    pub lambda: f32,
    /// Linking distance τ in z-scored feature space.
    pub tau: f32,
    /// Smallest spread Δp is divided by, px (0 = Eq. (1) verbatim).
    pub motion_std_floor: f32,
}

/// Summary of one cluster.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ClusterInfo {
    /// Index of the cluster's root point (its label).
    pub root: usize,
    /// Points in the cluster.
    pub len: usize,
    /// Mean displacement length |Δp| of its points, px.
    pub mean_motion_px: f32,
}

impl Clusterer {
    /// A clusterer for at most `capacity` (≤ 65 535) points; allocates once.
    pub fn new(capacity: usize) -> Self {
        let n = capacity.min(usize::from(u16::MAX));
        Self {
            f: [vec![0.0; n], vec![0.0; n], vec![0.0; n], vec![0.0; n]],
            d2: vec![0.0; n],
            parent: vec![0; n],
            size: vec![0; n],
            motion_sum: vec![0.0; n],
            len: 0,
        }
    }

    /// Most points one call accepts.
    pub fn capacity(&self) -> usize {
        self.parent.len()
    }

    /// Clusters points at `pos` (px) with displacements `motion` (px) in a `width × height` image;
    /// `motion_std_floor` (px) bounds the spread Δp is normalised by from below (see the module docs);
    /// points beyond the capacity are ignored. Afterwards [`Clusterer::label`] gives each point's cluster.
    ///
    /// # Panics
    /// If `pos` and `motion` differ in length (a caller bug).
    pub fn cluster(
        &mut self,
        pos: &[[f32; 2]],
        motion: &[[f32; 2]],
        width: usize,
        height: usize,
        params: &ClusterParams,
    ) {
        let ClusterParams {
            lambda,
            tau,
            motion_std_floor,
        } = *params;
        assert_eq!(pos.len(), motion.len());
        let n = pos.len().min(self.capacity());
        let (iw, ih) = (1.0 / width.max(1) as f32, 1.0 / height.max(1) as f32);
        for i in 0..n {
            self.f[0][i] = motion[i][0];
            self.f[1][i] = motion[i][1];
            self.f[2][i] = pos[i][0] * iw;
            self.f[3][i] = pos[i][1] * ih;
        }
        for (k, col) in self.f.iter_mut().enumerate() {
            let col = &mut col[..n];
            let mean = col.iter().sum::<f32>() / n.max(1) as f32;
            let var = col.iter().map(|v| (v - mean) * (v - mean)).sum::<f32>() / n.max(1) as f32;
            let std = libm::sqrtf(var);
            let (weight, std) = if k >= 2 {
                (lambda, std)
            } else {
                (1.0, std.max(motion_std_floor))
            };
            let scale = if std > MIN_STD { weight / std } else { 0.0 };
            for v in col.iter_mut() {
                *v = (*v - mean) * scale;
            }
        }
        for i in 0..n {
            self.parent[i] = i as u16;
            self.size[i] = 1;
        }
        let tau2 = tau * tau;
        for i in 0..n {
            let (a0, a1, a2, a3) = (self.f[0][i], self.f[1][i], self.f[2][i], self.f[3][i]);
            let m = n - i - 1;
            {
                let d2 = &mut self.d2[..m];
                let f0 = &self.f[0][i + 1..n];
                let f1 = &self.f[1][i + 1..n];
                let f2 = &self.f[2][i + 1..n];
                let f3 = &self.f[3][i + 1..n];
                for j in 0..m {
                    let (e0, e1, e2, e3) = (f0[j] - a0, f1[j] - a1, f2[j] - a2, f3[j] - a3);
                    d2[j] = e0 * e0 + e1 * e1 + e2 * e2 + e3 * e3;
                }
            }
            // Root of i, kept current across the unions below (saves one find per link).
            let mut ri = self.find(i);
            for j in 0..m {
                if self.d2[j] <= tau2 {
                    let rj = self.find(i + 1 + j);
                    if rj != ri {
                        ri = self.link(ri, rj);
                    }
                }
            }
        }
        self.motion_sum[..n].fill(0.0);
        for (i, m) in motion.iter().enumerate().take(n) {
            let r = self.find(i);
            self.motion_sum[r] += libm::hypotf(m[0], m[1]);
        }
        self.len = n;
    }

    fn find(&mut self, mut i: usize) -> usize {
        while usize::from(self.parent[i]) != i {
            let p = usize::from(self.parent[i]);
            self.parent[i] = self.parent[p];
            i = p;
        }
        i
    }

    /// Joins the trees of roots `ra` ≠ `rb`; returns the surviving root.
    fn link(&mut self, ra: usize, rb: usize) -> usize {
        // Larger tree keeps its root; on a tie the smaller index (deterministic).
        let (keep, gone) =
            if self.size[ra] > self.size[rb] || (self.size[ra] == self.size[rb] && ra < rb) {
                (ra, rb)
            } else {
                (rb, ra)
            };
        self.parent[gone] = keep as u16;
        self.size[keep] += self.size[gone];
        keep
    }

    /// The cluster label (root index) of point `i` of the last call.
    pub fn label(&mut self, i: usize) -> usize {
        self.find(i)
    }

    /// The clusters of the last call, in order of their root index.
    pub fn clusters(&self) -> impl Iterator<Item = ClusterInfo> + '_ {
        (0..self.len)
            .filter(|&i| usize::from(self.parent[i]) == i)
            .map(|i| ClusterInfo {
                root: i,
                len: usize::from(self.size[i]),
                mean_motion_px: self.motion_sum[i] / f32::from(self.size[i]),
            })
    }
}

#[cfg(test)]
#[allow(clippy::needless_range_loop)]
mod test {
    use super::*;
    use proptest::prelude::*;

    const P0: ClusterParams = ClusterParams {
        lambda: 0.3,
        tau: 0.5,
        motion_std_floor: 0.0,
    };

    #[test]
    fn moving_blob_separates_from_static_background() {
        let mut pos = Vec::new();
        let mut mot = Vec::new();
        // Static background spread over the image.
        for i in 0..60 {
            pos.push([(i % 10) as f32 * 30.0 + 10.0, (i / 10) as f32 * 40.0 + 10.0]);
            mot.push([0.0, 0.0]);
        }
        // A compact object moving right by ~3 px.
        for i in 0..30 {
            pos.push([150.0 + (i % 6) as f32 * 4.0, 100.0 + (i / 6) as f32 * 4.0]);
            mot.push([3.0 + (i % 3) as f32 * 0.05, 0.1]);
        }
        let mut c = Clusterer::new(512);
        c.cluster(&pos, &mot, 346, 260, &P0);
        let obj = c.label(60);
        for i in 60..90 {
            assert_eq!(c.label(i), obj);
        }
        for i in 0..60 {
            assert_ne!(c.label(i), obj);
        }
        let info: Vec<_> = c.clusters().collect();
        let o = info.iter().find(|k| k.root == obj).unwrap();
        assert_eq!(o.len, 30);
        assert!((o.mean_motion_px - 3.05).abs() < 0.1);
        assert_eq!(info.iter().map(|k| k.len).sum::<usize>(), 90);
    }

    proptest! {
        /// Same labels as a brute-force flood fill over the explicit link matrix of Eq. (1).
        #[test]
        fn components_match_a_flood_fill(pts in proptest::collection::vec((0.0f32..346.0, 0.0f32..260.0, -3.0f32..3.0, -3.0f32..3.0), 1..60)) {
            let pos: Vec<[f32; 2]> = pts.iter().map(|p| [p.0, p.1]).collect();
            let mot: Vec<[f32; 2]> = pts.iter().map(|p| [p.2, p.3]).collect();
            let mut c = Clusterer::new(64);
            c.cluster(&pos, &mot, 346, 260, &P0);
            let n = pos.len();
            // Reference: the same z-scored features, computed in f64.
            let mut f = vec![[0.0f64; 4]; n];
            for k in 0..4 {
                let col: Vec<f64> = (0..n).map(|i| match k { 0 => f64::from(mot[i][0]), 1 => f64::from(mot[i][1]), 2 => f64::from(pos[i][0]) / 346.0, _ => f64::from(pos[i][1]) / 260.0 }).collect();
                let mean = col.iter().sum::<f64>() / n as f64;
                let std = (col.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n as f64).sqrt();
                let w = if k >= 2 { 0.3 } else { 1.0 };
                for i in 0..n { f[i][k] = if std > 1e-6 { (col[i] - mean) / std * w } else { 0.0 }; }
            }
            let linked = |i: usize, j: usize| (0..4).map(|k| (f[i][k] - f[j][k]).powi(2)).sum::<f64>();
            let mut comp = vec![usize::MAX; n];
            for s in 0..n {
                if comp[s] != usize::MAX { continue; }
                comp[s] = s;
                let mut stack = vec![s];
                while let Some(i) = stack.pop() {
                    for j in 0..n {
                        // Skip pairs within float rounding of the threshold.
                        let d = linked(i, j);
                        if comp[j] == usize::MAX && d <= 0.25 - 1e-4 { comp[j] = s; stack.push(j); }
                    }
                }
            }
            for i in 0..n {
                for j in 0..n {
                    if comp[i] == comp[j] { prop_assert_eq!(c.label(i), c.label(j)); }
                }
            }
        }
    }
}
