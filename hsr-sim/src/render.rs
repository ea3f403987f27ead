//! Exact masks and depth of the DLO and the table, by ray casting through the distorted camera.
//!
//! The DLO is the union of spheres of its radius centred on its 1-mm centreline samples, which is
//! its tube to within R − √(R² − (0.5 mm)²) ≈ 0.01 mm. Every raw pixel's ray is computed once per
//! camera (undistortion by Newton); each sphere is tested against the rays of the pixels around its
//! projection only.

use dlo_core::camera::Camera;
use dlo_core::grid::{Grid, Mask};
use dlo_core::pose::{CameraOptical, Pose, World};
use nalgebra::{Point2, Point3, Vector3};

use crate::scene::{Dlo, Table};

/// What one view sees.
#[derive(Debug, Clone, PartialEq)]
pub struct RenderedView {
    /// The DLO's exact mask in the raw image.
    pub mask: Mask,
    /// Metric depth along the optical axis (m) of the first surface (DLO, table top, floor);
    /// NaN where the ray hits nothing.
    pub depth: Grid<f32>,
}

/// A camera with its per-pixel rays, ready to render many views.
#[derive(Debug, Clone)]
pub struct Renderer {
    camera: Camera,
    /// Unit ray direction of every raw pixel, camera frame.
    rays: Vec<Vector3<f64>>,
}

impl Renderer {
    /// Computes the rays of `camera`'s raw pixels.
    pub fn new(camera: &Camera) -> Self {
        let (w, h) = (camera.width(), camera.height());
        let mut rays = Vec::with_capacity(w * h);
        for v in 0..h {
            for u in 0..w {
                let rect = camera.undistort_pixel(Point2::new(u as f64, v as f64));
                rays.push(camera.ray_pinhole(rect).normalize());
            }
        }
        Self {
            camera: camera.clone(),
            rays,
        }
    }

    /// The camera.
    pub fn camera(&self) -> &Camera {
        &self.camera
    }

    /// Renders the DLO on the table from `world_from_camera`.
    pub fn render(
        &self,
        world_from_camera: &Pose<World, CameraOptical>,
        dlo: &Dlo,
        table: &Table,
    ) -> RenderedView {
        let (w, h) = (self.camera.width(), self.camera.height());
        let origin = world_from_camera.translation();
        let rot = world_from_camera.rotation();
        // Background: table top, else the floor (z = 0).
        let mut depth: Vec<f32> = self
            .rays
            .iter()
            .map(|ray| {
                let d = rot * ray;
                let hit = |plane_z: f64| -> Option<(f64, Vector3<f64>)> {
                    let t = (plane_z - origin.z) / d.z;
                    (d.z.abs() > 1e-12 && t > 0.0).then(|| (t, origin + d * t))
                };
                if let Some((t, p)) = hit(table.height_m) {
                    if table.contains(p.x, p.y) {
                        return (t * ray.z) as f32;
                    }
                }
                hit(0.0).map_or(f32::NAN, |(t, _)| (t * ray.z) as f32)
            })
            .collect();
        let mut mask = vec![false; w * h];
        let camera_from_world = world_from_camera.inverse();
        let r = dlo.radius_m();
        let r2 = r * r;
        for p in &dlo.centreline {
            let c = camera_from_world.transform_point(p);
            if c.z <= r + 0.005 {
                continue;
            }
            let Some(uv) = self.camera.project(&c) else {
                continue;
            };
            let r_px = self.camera.fx().max(self.camera.fy()) * r / (c.z - r) + 2.0;
            let (u0, u1) = ((uv.x - r_px).floor(), (uv.x + r_px).ceil());
            let (v0, v1) = ((uv.y - r_px).floor(), (uv.y + r_px).ceil());
            if u1 < 0.0 || v1 < 0.0 || u0 > (w - 1) as f64 || v0 > (h - 1) as f64 {
                continue;
            }
            let (u0, u1) = (u0.max(0.0) as usize, u1.min((w - 1) as f64) as usize);
            let (v0, v1) = (v0.max(0.0) as usize, v1.min((h - 1) as f64) as usize);
            let cc = c.coords;
            let c2 = cc.norm_squared();
            for v in v0..=v1 {
                for u in u0..=u1 {
                    let i = v * w + u;
                    let e = self.rays[i];
                    let along = cc.dot(&e);
                    let d2 = c2 - along * along;
                    if d2 < r2 {
                        let t = along - (r2 - d2).sqrt();
                        let z = (t * e.z) as f32;
                        // The DLO lies on the table: its first hit is always in front.
                        if !mask[i] || z < depth[i] {
                            depth[i] = z;
                        }
                        mask[i] = true;
                    }
                }
            }
        }
        RenderedView {
            mask: Grid::from_vec(w, h, mask).unwrap_or_else(|| Grid::filled(w, h, false)),
            depth: Grid::from_vec(w, h, depth).unwrap_or_else(|| Grid::filled(w, h, f32::NAN)),
        }
    }
}

/// Renders one view (builds the rays; use a [`Renderer`] for many views).
pub fn render_view(
    camera: &Camera,
    world_from_camera: &Pose<World, CameraOptical>,
    dlo: &Dlo,
    table: &Table,
) -> RenderedView {
    Renderer::new(camera).render(world_from_camera, dlo, table)
}

/// The raw pixel where `p` appears, if in front of the camera.
pub fn project_world(
    camera: &Camera,
    world_from_camera: &Pose<World, CameraOptical>,
    p: &Point3<f64>,
) -> Option<Point2<f64>> {
    camera.project(&world_from_camera.inverse().transform_point(p))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rig::{hand_camera, Rig};
    use crate::scene::{generate_dlo, DloSpec};

    #[test]
    fn mask_agrees_with_the_projected_centreline() {
        let table = Table::default();
        let dlo = generate_dlo(&DloSpec::cable(), &table, 3);
        let cam = hand_camera();
        let rig = Rig::default();
        let pose = rig.camera(&rig.initial_palm(Point3::new(0.6, 0.0, 0.45)));
        let view = render_view(&cam, &pose, &dlo, &table);
        assert!(view.mask.count() > 500, "{}", view.mask.count());
        // Every visible centreline point projects onto (or next to) a mask pixel.
        let mut checked = 0;
        for p in dlo.centreline.iter().step_by(10) {
            let Some(uv) = project_world(&cam, &pose, p) else {
                continue;
            };
            let (u, v) = (uv.x.round() as i64, uv.y.round() as i64);
            if !view.mask.contains(u, v) {
                continue;
            }
            let near = (-1..=1).any(|dv| {
                (-1..=1).any(|du| {
                    view.mask.contains(u + du, v + dv)
                        && *view.mask.at((u + du) as usize, (v + dv) as usize)
                })
            });
            assert!(near, "centreline point {p:?} at {uv:?} not in the mask");
            checked += 1;
        }
        assert!(checked > 50);
        // Mask pixels are near the projected centreline: no mask pixel is far from it.
        let projected: Vec<Point2<f64>> = dlo
            .centreline
            .iter()
            .filter_map(|p| project_world(&cam, &pose, p))
            .collect();
        for (u, v) in view.mask.foreground().step_by(37) {
            let d = projected
                .iter()
                .map(|q| ((q.x - u as f64).powi(2) + (q.y - v as f64).powi(2)).sqrt())
                .fold(f64::INFINITY, f64::min);
            assert!(
                d < 8.0,
                "mask pixel ({u},{v}) is {d} px from the centreline"
            );
        }
    }

    #[test]
    fn depth_of_the_table_matches_the_plane() {
        let table = Table::default();
        let dlo = generate_dlo(&DloSpec::cable(), &table, 3);
        let cam = hand_camera();
        let rig = Rig::default();
        let pose = rig.camera(&rig.initial_palm(Point3::new(0.6, 0.0, 0.45)));
        let view = render_view(&cam, &pose, &dlo, &table);
        // The image centre looks at the table near its centre; its depth is the distance along the axis.
        let z = f64::from(*view.depth.at(321, 238));
        let ray = cam.ray_pinhole(cam.undistort_pixel(Point2::new(321.0, 238.0)));
        let p = pose.transform_point(&Point3::from(ray * z));
        assert!((p.z - 0.45).abs() < 1e-4, "{p:?}");
        // The DLO is in front of the table.
        for (u, v) in view.mask.foreground().step_by(50) {
            let zt = f64::from(*view.depth.at(u, v));
            let ray = cam.ray_pinhole(cam.undistort_pixel(Point2::new(u as f64, v as f64)));
            let p = pose.transform_point(&Point3::from(ray * zt));
            assert!(p.z > 0.45 - 1e-4 && p.z < 0.45 + 0.0076, "{p:?}");
        }
    }
}
