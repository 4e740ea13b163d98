//! Rasterizer tests: coverage against analytic areas, depth against ray-plane intersection,
//! determinism, clipping, shared-edge coverage.

use super::*;
use crate::symmetry::Symmetry;
use nalgebra::{Translation3, UnitQuaternion};
use proptest::prelude::*;

const CAM: Camera = Camera {
    fx: 300.0,
    fy: 300.0,
    cx: 172.5,
    cy: 129.5,
};

const CAM_W: u32 = 346;
const CAM_H: u32 = 260;

fn full_target() -> RenderTarget {
    RenderTarget::new(CAM_W, CAM_H)
}

fn pose(axis: [f64; 3], angle_deg: f64, t: [f64; 3]) -> Isometry3<f64> {
    let axis = nalgebra::Unit::new_normalize(Vector3::new(axis[0], axis[1], axis[2]));
    Isometry3::from_parts(
        Translation3::new(t[0], t[1], t[2]),
        UnitQuaternion::from_axis_angle(&axis, angle_deg.to_radians()),
    )
}

fn project(p: &Isometry3<f64>, v: [f32; 3]) -> ([f64; 2], Vector3<f64>) {
    let q = p * nalgebra::Point3::new(f64::from(v[0]), f64::from(v[1]), f64::from(v[2]));
    let c = CAM;
    (
        [
            f64::from(c.fx) * q.x / q.z + f64::from(c.cx),
            f64::from(c.fy) * q.y / q.z + f64::from(c.cy),
        ],
        q.coords,
    )
}

#[test]
fn cube_face_area_matches_the_projected_polygon_and_depth_the_ray_plane_intersection() {
    let mesh = Mesh::cube(0.1);
    let p = pose([0.3, -0.5, 0.2], 35.0, [0.01, -0.005, 0.3]);
    let mut r = Rasterizer::new(&mesh, 512);
    let mut t = full_target();
    r.render(&mesh, &p, &CAM, &mut t, Passes::ALL);
    let mut checked = 0;
    // Each quad is triangles 2k and 2k + 1.
    for k in 0..6u32 {
        let f = mesh.faces()[2 * k as usize];
        let g = mesh.faces()[2 * k as usize + 1];
        let quad = [f[0], f[1], f[2], g[2]];
        let pts: Vec<([f64; 2], Vector3<f64>)> = quad
            .iter()
            .map(|&i| project(&p, mesh.vertices()[i as usize]))
            .collect();
        let mut area = 0.0;
        for i in 0..4 {
            let (a, b) = (pts[i].0, pts[(i + 1) % 4].0);
            area += a[0] * b[1] - a[1] * b[0];
        }
        // Front faces wind clockwise in image coordinates (y down): negative shoelace area.
        let area = -0.5 * area;
        let count = t
            .face()
            .iter()
            .filter(|&&id| id == 2 * k || id == 2 * k + 1)
            .count() as f64;
        // Front-facing quads have positive area in image coordinates (y down, CCW from outside).
        if area <= 0.0 {
            assert_eq!(count, 0.0, "back face {k} drawn");
            continue;
        }
        if area < 2000.0 {
            continue;
        }
        checked += 1;
        let rel = (count - area).abs() / area;
        assert!(
            rel < 0.01,
            "face {k}: {count} px vs {area:.1} px ({rel:.4})"
        );
        // Depth: ray through each covered pixel meets the face's plane.
        let n = p.rotation
            * Vector3::new(
                f64::from(mesh.normals()[2 * k as usize][0]),
                f64::from(mesh.normals()[2 * k as usize][1]),
                f64::from(mesh.normals()[2 * k as usize][2]),
            );
        let d = n.dot(&pts[0].1);
        let mut worst = 0.0f64;
        for y in 0..260 {
            for x in 0..346 {
                let i = (y * 346 + x) as usize;
                if t.face()[i] != 2 * k && t.face()[i] != 2 * k + 1 {
                    continue;
                }
                let dir = Vector3::new(
                    (f64::from(x) - f64::from(CAM.cx)) / f64::from(CAM.fx),
                    (f64::from(y) - f64::from(CAM.cy)) / f64::from(CAM.fy),
                    1.0,
                );
                let z = d / n.dot(&dir);
                worst = worst.max((1.0 / f64::from(t.inv_depth()[i]) - z).abs());
            }
        }
        assert!(worst < 1e-4, "face {k}: depth error {worst} m");
    }
    assert!(
        checked >= 2,
        "the pose should show at least two large faces"
    );
}

#[test]
fn rendering_twice_gives_identical_buffers() {
    let mesh = Mesh::cube(0.057);
    let p = pose([1.0, 2.0, 3.0], 50.0, [0.0, 0.0, 0.5]);
    let mut r = Rasterizer::new(&mesh, 256);
    let mut a = RenderTarget::new(96, 96);
    a.set_roi(Roi::centred(172.5, 129.5, 96)).unwrap();
    let mut b = a.clone();
    let sa = r.render(&mesh, &p, &CAM, &mut a, Passes::ALL);
    let samples_a = r.samples().to_vec();
    // Something else in between.
    r.render(
        &mesh,
        &pose([0.0, 1.0, 0.0], 10.0, [0.05, 0.0, 0.4]),
        &CAM,
        &mut b,
        Passes::ALL,
    );
    let sb = r.render(&mesh, &p, &CAM, &mut b, Passes::ALL);
    assert_eq!(sa, sb);
    assert_eq!(samples_a, r.samples());
    assert_eq!(
        a.inv_depth()
            .iter()
            .map(|d| d.to_bits())
            .collect::<Vec<_>>(),
        b.inv_depth()
            .iter()
            .map(|d| d.to_bits())
            .collect::<Vec<_>>()
    );
    assert_eq!(a.face(), b.face());
    assert_eq!(a.edges(), b.edges());
    assert!(a.covered_count() > 500);
    assert!(a.edges().iter().filter(|&&e| e == EDGE_SILHOUETTE).count() > 60);
}

#[test]
fn meshes_behind_or_through_the_camera_render_without_panic() {
    let mesh = Mesh::cube(0.2);
    let mut r = Rasterizer::new(&mesh, 256);
    let mut t = full_target();
    // Wholly behind.
    let s = r.render(
        &mesh,
        &pose([0.0, 1.0, 0.0], 20.0, [0.0, 0.0, -1.0]),
        &CAM,
        &mut t,
        Passes::ALL,
    );
    assert_eq!(t.covered_count(), 0);
    assert_eq!(s.samples, 0);
    // A plane tilted 60° through the near plane: the part beyond it still draws, nothing nearer.
    let plane = grid(0.6, 4);
    let mut rp = Rasterizer::new(&plane, 256);
    let s = rp.render(
        &plane,
        &pose([0.0, 1.0, 0.0], 60.0, [0.0, 0.0, 0.05]),
        &CAM,
        &mut t,
        Passes::ALL,
    );
    assert!(s.triangles > 0 && s.samples > 0);
    assert!(t.covered_count() > 10_000, "{}", t.covered_count());
    assert!(t
        .inv_depth()
        .iter()
        .all(|w| *w <= 1.0 / DEFAULT_NEAR_M * 1.001));
    // The camera inside the cube: every face is a back face.
    r.render(
        &mesh,
        &pose([0.0, 0.0, 1.0], 0.0, [0.0, 0.0, 0.0]),
        &CAM,
        &mut t,
        Passes::ALL,
    );
    assert_eq!(t.covered_count(), 0);
    // Extreme and degenerate poses.
    for z in [1e-9, 1e-3, 1e3, 1e9, f64::NAN] {
        r.render(
            &mesh,
            &pose([0.0, 1.0, 0.0], 45.0, [1e3, -1e3, z]),
            &CAM,
            &mut t,
            Passes::ALL,
        );
        r.render(
            &mesh,
            &pose([0.0, 1.0, 0.0], 45.0, [0.0, 0.0, z]),
            &CAM,
            &mut t,
            Passes::ALL,
        );
    }
}

/// A flat square of side `s` split into an `n × n` grid of quads, facing −z (towards a camera on −z).
fn grid(s: f32, n: u32) -> Mesh {
    let mut p = Vec::new();
    let mut t = Vec::new();
    for j in 0..=n {
        for i in 0..=n {
            p.push([
                s * (i as f32 / n as f32 - 0.5),
                s * (j as f32 / n as f32 - 0.5),
                0.0,
            ]);
        }
    }
    for j in 0..n {
        for i in 0..n {
            let a = j * (n + 1) + i;
            let (b, c, d) = (a + 1, a + n + 2, a + n + 1);
            // Normal −z: counter-clockwise seen from −z.
            t.push([a, c, b]);
            t.push([a, d, c]);
        }
    }
    Mesh::from_triangles(&p, &t, Symmetry::None).unwrap()
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]
    /// A finely tessellated plane covers the same pixels as the two-triangle plane (no gaps), and
    /// every covered pixel was written once (fragments = covered pixels: no double writes).
    #[test]
    fn tessellated_plane_has_no_gaps_or_double_writes(
        ax in -1.0f64..1.0, ay in -1.0f64..1.0, angle in -50.0f64..50.0,
        tx in -0.05f64..0.05, ty in -0.05f64..0.05, tz in 0.2f64..0.6, n in 2u32..9,
    ) {
        let fine = grid(0.12, n);
        let coarse = grid(0.12, 1);
        let p = pose([ax, ay, 0.3], angle, [tx, ty, tz]);
        let mut r = Rasterizer::new(&fine, 64);
        let mut t = full_target();
        let sc = r.render(&coarse, &p, &CAM, &mut t, Passes::ALL);
        prop_assert_eq!(sc.fragments as usize, t.covered_count());
        let (w, h) = (CAM_W as i32, CAM_H as i32);
        let coarse_map: Vec<bool> = (0..h).flat_map(|y| (0..w).map(move |x| (x, y)))
            .map(|(x, y)| t.covered(x, y)).collect();
        let sf = r.render(&fine, &p, &CAM, &mut t, Passes::ALL);
        prop_assert_eq!(sf.fragments as usize, t.covered_count(), "double writes");
        // Intermediate outline vertices snap by up to 1/512 px off the outer edge line, which may
        // move pixel centres lying within that distance of it (many, along an edge nearly parallel
        // to a pixel row): a pixel may differ only where the coarse render's outline runs, never
        // inside (a gap) or away from it.
        let at = |x: i32, y: i32| x >= 0 && y >= 0 && x < w && y < h && coarse_map[(y * w + x) as usize];
        for y in 0..h {
            for x in 0..w {
                if t.covered(x, y) != at(x, y) {
                    let on_outline = [(1, 0), (-1, 0), (0, 1), (0, -1)]
                        .iter()
                        .any(|&(dx, dy)| at(x + dx, y + dy) != at(x, y));
                    prop_assert!(on_outline, "pixel ({}, {}) differs away from the outline", x, y);
                }
            }
        }
    }
}

#[test]
fn edge_samples_lie_on_the_silhouette_of_a_cube() {
    let mesh = Mesh::cube(0.057);
    let p = pose([0.2, 1.0, 0.1], 30.0, [0.0, 0.0, 0.45]);
    let mut r = Rasterizer::new(&mesh, 512);
    let mut t = full_target();
    r.render(&mesh, &p, &CAM, &mut t, Passes::ALL);
    assert!(r.samples().len() > 50);
    for s in r.samples() {
        // Re-projecting the object point gives the sample's pixel.
        let (uv, _) = project(&p, s.p_obj);
        assert!(
            (uv[0] - f64::from(s.uv[0])).abs() < 1e-2 && (uv[1] - f64::from(s.uv[1])).abs() < 1e-2
        );
        // Near an edge-map pixel.
        let (x, y) = (s.uv[0].round() as i32, s.uv[1].round() as i32);
        let mut near = false;
        for dy in -1..=1 {
            for dx in -1..=1 {
                let (xx, yy) = (x + dx, y + dy);
                if (0..346).contains(&xx)
                    && (0..260).contains(&yy)
                    && t.edges()[(yy * 346 + xx) as usize] != 0
                {
                    near = true;
                }
            }
        }
        assert!(near, "sample at {:?} far from the edge map", s.uv);
    }
    let sil = r.samples().iter().filter(|s| s.silhouette).count();
    assert!(sil > 0 && sil < r.samples().len());
}
