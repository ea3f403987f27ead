//! Synthetic scenes for the carving tests: small cameras, exact masks of unions of balls (seen
//! from poses made with [`look_at`](crate::pose::look_at)), and the per-voxel definition of the
//! hull evaluated by brute force.

use super::hull::{GridGeom, LensBounds};
use super::{CarveParams, CarveView, Carved};
use crate::camera::{Camera, Distortion};
use crate::grid::Mask;
use crate::pose::{CameraOptical, Pose, World};
use nalgebra::{Point2, Point3, Vector3};

/// The hand camera's lens on a small image (160 × 120, f = 115 px: the same field of view).
pub(super) fn wide_small() -> Camera {
    let d = Distortion::from_array([-0.28, 0.08, 0.0004, -0.0003, -0.01]);
    Camera::new(160, 120, 115.0, 115.0, 79.5, 59.5, d).unwrap()
}

pub(super) fn pinhole(size: usize, f: f64) -> Camera {
    let c = (size as f64 - 1.0) / 2.0;
    Camera::new(size, size, f, f, c, c, Distortion::NONE).unwrap()
}

/// Unit ray (world frame) through raw pixel (u, v).
pub(super) fn pixel_ray(
    cam: &Camera,
    pose: &Pose<World, CameraOptical>,
    u: usize,
    v: usize,
) -> Vector3<f64> {
    let rect = cam.undistort_pixel(Point2::new(u as f64, v as f64));
    pose.transform_vector(&cam.ray_pinhole(rect).normalize())
}

/// Exact mask of a union of balls: a pixel is set iff its centre ray passes within
/// `radius` of one of `centres` (in front of the camera).
pub(super) fn render_balls(
    cam: &Camera,
    pose: &Pose<World, CameraOptical>,
    centres: &[Point3<f64>],
    radius: f64,
) -> Mask {
    let o = Point3::from(pose.translation());
    Mask::from_fn(cam.width(), cam.height(), |u, v| {
        let d = pixel_ray(cam, pose, u, v);
        centres.iter().any(|c| {
            let oc = c - o;
            let along = oc.dot(&d);
            along > 0.0 && oc.norm_squared() - along * along < radius * radius
        })
    })
}

/// Points every 1 mm along a polyline.
pub(super) fn densify(poly: &[Point3<f64>], step: f64) -> Vec<Point3<f64>> {
    let mut out = vec![poly[0]];
    for w in poly.windows(2) {
        let n = ((w[1] - w[0]).norm() / step).ceil().max(1.0) as usize;
        out.extend((1..=n).map(|i| w[0] + (w[1] - w[0]) * (i as f64 / n as f64)));
    }
    out
}

/// The per-voxel definition, evaluated for every voxel (the reference for the coarse-to-fine
/// evaluation).
pub(super) fn brute_force(views: &[CarveView<'_>], params: &CarveParams) -> Vec<Point3<f64>> {
    let geom = GridGeom::new(params).unwrap();
    let folds: Vec<f64> = views
        .iter()
        .map(|v| LensBounds::of(v.camera).fold_s)
        .collect();
    let mut out = Vec::new();
    let [nx, ny, nz] = geom.n;
    for k in 0..nz {
        for j in 0..ny {
            for i in 0..nx {
                let p = geom.centre(i, j, k);
                let mut seen = 0;
                let mut ok = true;
                for (view, fold) in views.iter().zip(&folds) {
                    let c = view.world_from_camera.inverse().transform_point(&p);
                    if c.z <= 1e-9 || (c.x * c.x + c.y * c.y) / (c.z * c.z) >= *fold {
                        continue;
                    }
                    let uv = view.camera.project(&c).unwrap();
                    let (u, v) = (uv.x.round() as i64, uv.y.round() as i64);
                    if !view.mask.contains(u, v) {
                        continue;
                    }
                    seen += 1;
                    if !*view.mask.at(u as usize, v as usize) {
                        ok = false;
                    }
                }
                if ok && seen >= params.min_views {
                    out.push(p);
                }
            }
        }
    }
    out
}

/// Asserts that every grid voxel whose centre satisfies `inside` was carved (and that there
/// are at least `at_least` of them).
pub(super) fn assert_contains(
    carved: &Carved,
    params: &CarveParams,
    inside: impl Fn(&Point3<f64>) -> bool,
    at_least: usize,
) {
    let geom = GridGeom::new(params).unwrap();
    let key = |p: &Point3<f64>| -> [i64; 3] {
        ((p - geom.min) / geom.voxel_m)
            .map(|x| x.floor() as i64)
            .into()
    };
    let kept: std::collections::HashSet<[i64; 3]> = carved.voxels.iter().map(key).collect();
    let [nx, ny, nz] = geom.n;
    let mut count = 0;
    for k in 0..nz {
        for j in 0..ny {
            for i in 0..nx {
                let p = geom.centre(i, j, k);
                if inside(&p) {
                    count += 1;
                    assert!(kept.contains(&key(&p)), "{p:?} was carved away");
                }
            }
        }
    }
    assert!(count >= at_least, "{count}");
}
