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

use crate::layout::Scene;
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

    /// Depth along the optical axis of every hit; NaN where nothing is hit.
    fn depth_of(&self, hits: &Grid<PixelHit>) -> Grid<f32> {
        let w = self.camera.width();
        Grid::from_fn(w, self.camera.height(), |u, v| {
            let hit = hits.at(u, v);
            if hit.range_m.is_finite() {
                hit.range_m * self.rays[v * w + u].z as f32
            } else {
                f32::NAN
            }
        })
    }
}

/// What a pixel's ray hits first.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Surface {
    /// Nothing (the ray goes up or misses every plane).
    Nothing,
    /// The floor (z = 0).
    Floor,
    /// The table top.
    Table,
    /// Strand `k` of the scene.
    Strand(u8),
    /// Attachment `k` of the scene.
    Attachment(u8),
}

/// The first hit of one pixel's ray.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PixelHit {
    /// What was hit.
    pub surface: Surface,
    /// Distance along the unit ray (m); infinite for [`Surface::Nothing`].
    pub range_m: f32,
    /// Outward unit surface normal at the hit, world frame.
    pub normal: [f32; 3],
    /// Where on a strand (metres of arc length from its first end), or 0.
    pub arc_m: f32,
}

/// One view of a whole [`Scene`].
#[derive(Debug, Clone, PartialEq)]
pub struct SceneView {
    /// Exact mask of the DLO's strands (all of them) in the raw image.
    pub mask: Mask,
    /// Exact mask of the rigid attachments where they are in front.
    pub attachment_mask: Mask,
    /// Metric depth along the optical axis (m) of the first surface; NaN where nothing is hit.
    pub depth: Grid<f32>,
    /// The first hit of every pixel.
    pub hits: Grid<PixelHit>,
    /// The rendered colour image (RGB, 8 bit), raw image; `None` from [`Renderer::trace_scene`].
    pub rgb: Option<Grid<[u8; 3]>>,
}

struct Sphere {
    centre: Point3<f64>,
    radius: f64,
    surface: Surface,
    arc_m: f32,
}

impl Renderer {
    /// The unit ray of raw pixel `(u, v)`, camera frame.
    pub fn ray(&self, u: usize, v: usize) -> Vector3<f64> {
        self.rays[v * self.camera.width() + u]
    }

    /// Renders the whole `scene` from `world_from_camera`: strands, attachments, table, floor,
    /// and the shaded RGB image.
    pub fn render_scene(
        &self,
        world_from_camera: &Pose<World, CameraOptical>,
        scene: &Scene,
    ) -> SceneView {
        let mut view = self.trace_scene(world_from_camera, scene);
        view.rgb = Some(crate::appearance::shade(
            self,
            world_from_camera,
            scene,
            &view.hits,
        ));
        view
    }

    /// The geometry of [`Renderer::render_scene`] without shading (`rgb` is `None`): what the
    /// perception emulation needs, at a fraction of the cost.
    pub fn trace_scene(
        &self,
        world_from_camera: &Pose<World, CameraOptical>,
        scene: &Scene,
    ) -> SceneView {
        let (w, h) = (self.camera.width(), self.camera.height());
        let mut spheres = Vec::new();
        for (k, strand) in scene.strands.iter().enumerate() {
            let surface = Surface::Strand(k as u8);
            for (i, p) in strand.centreline.iter().enumerate() {
                spheres.push(Sphere {
                    centre: *p,
                    radius: strand.radius_m(),
                    surface,
                    arc_m: (i as f64 * crate::scene::STEP_M) as f32,
                });
            }
        }
        for (k, a) in scene.attachments.iter().enumerate() {
            let n = ((a.b - a.a).norm() / 0.0005).ceil().max(1.0) as usize;
            for i in 0..=n {
                spheres.push(Sphere {
                    centre: a.a + (a.b - a.a) * (i as f64 / n as f64),
                    radius: a.radius_m,
                    surface: Surface::Attachment(k as u8),
                    arc_m: 0.0,
                });
            }
        }
        let hits = self.trace(world_from_camera, &scene.table, &spheres);
        let mask = Grid::from_fn(w, h, |u, v| {
            matches!(hits.at(u, v).surface, Surface::Strand(_))
        });
        let attachment_mask = Grid::from_fn(w, h, |u, v| {
            matches!(hits.at(u, v).surface, Surface::Attachment(_))
        });
        let depth = self.depth_of(&hits);
        SceneView {
            mask,
            attachment_mask,
            depth,
            hits,
            rgb: None,
        }
    }

    /// First hits of every pixel's ray: the table top, else the floor, unless one of `spheres`
    /// is in front.
    fn trace(
        &self,
        world_from_camera: &Pose<World, CameraOptical>,
        table: &Table,
        spheres: &[Sphere],
    ) -> Grid<PixelHit> {
        let (w, h) = (self.camera.width(), self.camera.height());
        let origin = world_from_camera.translation();
        let rot = world_from_camera.rotation();
        let mut hits: Vec<PixelHit> = self
            .rays
            .iter()
            .map(|ray| {
                let d = rot * ray;
                let hit = |plane_z: f64| -> Option<(f64, Vector3<f64>)> {
                    let t = (plane_z - origin.z) / d.z;
                    (d.z.abs() > 1e-12 && t > 0.0).then(|| (t, origin + d * t))
                };
                let up = [0.0, 0.0, 1.0];
                if let Some((t, p)) = hit(table.height_m) {
                    if table.contains(p.x, p.y) {
                        return PixelHit {
                            surface: Surface::Table,
                            range_m: t as f32,
                            normal: up,
                            arc_m: 0.0,
                        };
                    }
                }
                match hit(0.0) {
                    Some((t, _)) => PixelHit {
                        surface: Surface::Floor,
                        range_m: t as f32,
                        normal: up,
                        arc_m: 0.0,
                    },
                    None => PixelHit {
                        surface: Surface::Nothing,
                        range_m: f32::INFINITY,
                        normal: up,
                        arc_m: 0.0,
                    },
                }
            })
            .collect();
        let camera_from_world = world_from_camera.inverse();
        for s in spheres {
            let c = camera_from_world.transform_point(&s.centre);
            let r = s.radius;
            if c.z <= r + 0.005 {
                continue;
            }
            let Some(uv) = self.camera.project(&c) else {
                continue;
            };
            let r_px = self.camera.fx().max(self.camera.fy()) * r / (c.z - r) * 1.3 + 2.0;
            let (u0, u1) = ((uv.x - r_px).floor(), (uv.x + r_px).ceil());
            let (v0, v1) = ((uv.y - r_px).floor(), (uv.y + r_px).ceil());
            if u1 < 0.0 || v1 < 0.0 || u0 > (w - 1) as f64 || v0 > (h - 1) as f64 {
                continue;
            }
            let (u0, u1) = (u0.max(0.0) as usize, u1.min((w - 1) as f64) as usize);
            let (v0, v1) = (v0.max(0.0) as usize, v1.min((h - 1) as f64) as usize);
            let cc = c.coords;
            let c2 = cc.norm_squared();
            let r2 = r * r;
            for v in v0..=v1 {
                for u in u0..=u1 {
                    let i = v * w + u;
                    let e = self.rays[i];
                    let along = cc.dot(&e);
                    let d2 = c2 - along * along;
                    if d2 < r2 {
                        let t = along - (r2 - d2).sqrt();
                        if (t as f32) < hits[i].range_m {
                            let n_cam = (e * t - cc) / r;
                            let n = rot * n_cam;
                            hits[i] = PixelHit {
                                surface: s.surface,
                                range_m: t as f32,
                                normal: [n.x as f32, n.y as f32, n.z as f32],
                                arc_m: s.arc_m,
                            };
                        }
                    }
                }
            }
        }
        Grid::from_vec(w, h, hits).unwrap_or_else(|| {
            Grid::filled(
                w,
                h,
                PixelHit {
                    surface: Surface::Nothing,
                    range_m: f32::INFINITY,
                    normal: [0.0, 0.0, 1.0],
                    arc_m: 0.0,
                },
            )
        })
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

    #[test]
    fn scene_mask_agrees_with_every_strand_and_depth_with_the_hits() {
        use crate::layout::{DloKind, Layout, Scene, SceneSpec, Texture};
        let scene = Scene::generate(SceneSpec {
            kind: DloKind::DoubleTube,
            texture: Texture::Wood,
            layout: Layout::Crossing,
            seed: 4,
        });
        let cam = hand_camera();
        let rig = Rig::default();
        let pose = rig.camera(&rig.second_palm(Point3::new(0.6, 0.0, 0.45)));
        let renderer = Renderer::new(&cam);
        let view = renderer.render_scene(&pose, &scene);
        assert!(view.attachment_mask.count() > 100);
        for (k, strand) in scene.strands.iter().enumerate() {
            let mut seen = 0;
            for (i, p) in strand.centreline.iter().enumerate().step_by(7) {
                let arc = (i as f64 * crate::scene::STEP_M) as f32;
                let Some(uv) = project_world(&cam, &pose, p) else {
                    continue;
                };
                let (u, v) = (uv.x.round() as i64, uv.y.round() as i64);
                if !view.mask.contains(u, v) {
                    continue;
                }
                let hit = view.hits.at(u as usize, v as usize);
                // The centreline is covered by its own strand, or by what lies on top of it.
                if hit.surface == Surface::Strand(k as u8) && (hit.arc_m - arc).abs() < 0.01 {
                    seen += 1;
                    assert!(*view.mask.at(u as usize, v as usize));
                    // The hit is on the strand's surface, a radius from the centreline point.
                    let cp = pose.inverse().transform_point(p);
                    let range = cp.coords.norm() as f32;
                    assert!((hit.range_m - range).abs() <= strand.radius_m() as f32 + 2e-3);
                }
            }
            assert!(seen > 20, "strand {k}: {seen}");
        }
        // Depth is the hit range along the optical axis, and the strands are in front of the table.
        for v in (0..480).step_by(17) {
            for u in (0..640).step_by(13) {
                let hit = view.hits.at(u, v);
                let z = *view.depth.at(u, v);
                assert!((z - hit.range_m * renderer.ray(u, v).z as f32).abs() < 1e-6);
                assert_eq!(
                    *view.mask.at(u, v),
                    matches!(hit.surface, Surface::Strand(_))
                );
            }
        }
    }
}
