//! The visual hull (thesis section 5.4): [`carve`] keeps the voxels inside every mask that sees
//! them; the result, [`Carved`], is what [`fit_reference`](super::fit_reference) fits.
//!
//! The bounds (by default the table top plus a margin, [`CarveParams::for_table`]) are cut into
//! cubic voxels of edge `voxel_m`. A voxel, represented by its centre `p`, **survives** iff
//! 1. in every view where `p` is *seen* — in front of the camera, inside the lens' valid field
//!    (see below) and projecting with [`Camera::project`] (distortion included) to a pixel that,
//!    rounded to the nearest integer, lies in the image — that pixel is in the view's mask, and
//! 2. `p` is seen by at least `min_views` views.
//!
//! This is the classic silhouette intersection (Laurentini's visual hull, the thesis' reference
//! \[42\]) evaluated at voxel centres. Condition 2 keeps voxels that only one or two views see
//! (near the image borders) from surviving unchecked; the thesis does not state its rule.
//!
//! **Valid field.** A Brown–Conrady lens with barrel distortion folds over far outside the
//! field of view: the radial map `r ↦ r(1 + k1 r² + k2 r⁴ + k3 r⁶)` reaches a maximum and then
//! decreases, so points 60–70° off-axis are projected back *into* the image by Eq. 3.1 although
//! the real lens never images them. A point counts as seen only if its undistorted normalised
//! radius is below the first zero of `d/dr [r(1 + k1 r² + k2 r⁴ + k3 r⁶)]` (tangential terms,
//! two orders smaller, are ignored there). Without distortion the field is unlimited.
//!
//! **Coarse to fine.** Testing every voxel in every view costs `voxels × views` projections
//! (2.7 M × 8 for the thesis' table at 2 mm). Instead the grid is cut into blocks of 8³ voxels,
//! and each block is first classified per view, conservatively, from its 8 corner voxels:
//! - perspective division maps the block (a box in front of the camera) onto the convex hull
//!   of its projected corners, so every voxel's normalised coordinates lie within
//!   `ρ = max_corner |x_corner − x_centre|` of the block centre's;
//! - the distortion is Lipschitz on the trusted disc (normalised radius up to the smaller of
//!   0.98 × the fold radius and 1.5 × the largest undistorted radius of an image pixel) with a
//!   constant `L` (the largest spectral norm of its Jacobian, sampled on a 65 × 72 polar grid,
//!   plus 5 %), so every voxel's raw pixel lies within `R = max(fx, fy) · L · ρ + 1 px` of the
//!   centre's projection `d` (the extra pixel covers the sampling of `L`);
//! - hence, if the disc `(d, R + ½)` lies inside the image, every voxel is seen, and if the
//!   distance from `round(d)` to the nearest mask pixel ([`distance_to_foreground`]) exceeds
//!   `R + 1.5` px (the two roundings add ≤ √2/2 px each), no voxel of the block projects onto the
//!   mask: the view **rejects** the block;
//! - if the disc `(d, R + 1)` misses the image, no voxel is seen: the view is **blind** to the
//!   block; a block with fewer than `min_views` non-blind views is rejected as well;
//! - otherwise (and whenever a corner is behind the camera or outside the trusted part of the
//!   field) the view is undecided.
//!
//! Blocks that no view rejects are refined voxel by voxel, skipping the blind views. The result
//! is exactly the per-voxel definition above (a test compares it with brute force); only the
//! work differs: typically a few per cent of the blocks are refined. Output voxels are sorted by
//! their grid index (x fastest, then y, then z), so the result is deterministic.

use super::CarveError;
use crate::camera::Camera;
use crate::edt::distance_to_foreground;
use crate::grid::{Grid, Mask};
use crate::pose::{CameraOptical, Pose, World};
use nalgebra::{Matrix2, Matrix3, Point3, Vector2, Vector3};

/// Edge of a coarse block, in voxels.
const BLOCK: usize = 8;
/// Most voxels a carve may cover (bounds / voxel³); a finer grid would take minutes.
pub const MAX_VOXELS: f64 = 1e9;
/// Corners closer to the camera plane than this (m) make a block undecided for that view.
const MIN_BLOCK_DEPTH_M: f64 = 1e-3;
/// Points at or below this depth (m) are not seen (as in [`Camera::project`]).
const MIN_DEPTH_M: f64 = 1e-9;
/// Largest squared normalised radius scanned for the distortion's fold (r = 10, 84°).
const FOLD_SCAN_MAX_S: f64 = 100.0;
/// Safety factor on the sampled Lipschitz constant of the distortion.
const LIPSCHITZ_MARGIN: f64 = 1.05;
/// Extra pixels added to a block's projected radius (safety for the sampled Lipschitz constant).
const BLOCK_MARGIN_PX: f64 = 1.0;

/// An axis-aligned box in the world frame (m).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Aabb {
    /// Lower corner.
    pub min: Point3<f64>,
    /// Upper corner.
    pub max: Point3<f64>,
}

impl Aabb {
    /// The box's edge lengths (m).
    pub fn size(&self) -> Vector3<f64> {
        self.max - self.min
    }
}

/// Settings of [`carve`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CarveParams {
    /// The region to carve (world frame, m); the object must lie inside it.
    pub bounds: Aabb,
    /// Voxel edge (m), e.g. 0.002.
    pub voxel_m: f64,
    /// A voxel is kept only if it is seen (projects inside the image) by at least this many views
    /// (and lies inside the mask of every view that sees it); ≥ 1.
    pub min_views: usize,
}

impl CarveParams {
    /// The thesis' table (5.2): the square table top of side `side_m` centred at `centre_xy`
    /// with its top at `top_z`, plus a 1 cm margin on every side; from 5 mm below the top (so
    /// that a DLO lying on it is inside with room for pose errors) to 6 cm above; 2 mm voxels;
    /// a voxel must be seen by at least 3 views.
    pub fn for_table(centre_xy: (f64, f64), side_m: f64, top_z: f64) -> Self {
        let half = side_m / 2.0 + 0.01;
        Self {
            bounds: Aabb {
                min: Point3::new(centre_xy.0 - half, centre_xy.1 - half, top_z - 0.005),
                max: Point3::new(centre_xy.0 + half, centre_xy.1 + half, top_z + 0.06),
            },
            voxel_m: 0.002,
            min_views: 3,
        }
    }
}

/// One view to carve with.
#[derive(Debug, Clone, Copy)]
pub struct CarveView<'a> {
    /// The raw camera, distortion included.
    pub camera: &'a Camera,
    /// The DLO's mask in the raw image (the camera's size).
    pub mask: &'a Mask,
    /// The camera pose.
    pub world_from_camera: Pose<World, CameraOptical>,
}

/// Where the voxels went: diagnostics of one carve.
#[derive(Debug, Clone, PartialEq)]
pub struct CarveStats {
    /// Voxels along x, y, z.
    pub grid: [usize; 3],
    /// All voxels of the grid.
    pub total_voxels: usize,
    /// Voxels removed by each view (a voxel outside several masks is counted for the first of
    /// them in the order tried: views in order, whole blocks before single voxels).
    pub removed_by_view: Vec<usize>,
    /// Voxels inside every mask that sees them but seen by fewer than `min_views` views.
    pub too_few_views: usize,
    /// Blocks of 8³ voxels in the grid.
    pub blocks: usize,
    /// Blocks that had to be tested voxel by voxel.
    pub refined_blocks: usize,
}

/// The carved volume.
#[derive(Debug, Clone, PartialEq)]
pub struct Carved {
    /// Voxel edge (m).
    pub voxel_m: f64,
    /// Centres of the occupied voxels (world frame, m), sorted by grid index (x fastest, then y,
    /// then z).
    pub voxels: Vec<Point3<f64>>,
    /// Where the other voxels went.
    pub stats: CarveStats,
}

/// Lens facts needed to project conservatively.
#[derive(Debug, Clone, Copy)]
pub(super) struct LensBounds {
    /// Squared undistorted normalised radius beyond which the lens model folds (∞: never).
    pub(super) fold_s: f64,
    /// Squared normalised radius up to which block bounds are trusted.
    trusted_s: f64,
    /// `max(fx, fy) · L`: pixels per unit of normalised distance, an upper bound on the trusted
    /// disc.
    px_per_normalized: f64,
}

impl LensBounds {
    pub(super) fn of(camera: &Camera) -> Self {
        let d = camera.distortion();
        // First zero of d/dr [r (1 + k1 s + k2 s² + k3 s³)] = 1 + 3 k1 s + 5 k2 s² + 7 k3 s³.
        let slope = |s: f64| 1.0 + s * (3.0 * d.k1 + s * (5.0 * d.k2 + s * 7.0 * d.k3));
        let mut fold_s = f64::INFINITY;
        let steps = 100_000;
        let mut prev = 0.0;
        for i in 1..=steps {
            let s = FOLD_SCAN_MAX_S * i as f64 / steps as f64;
            if slope(s) <= 0.0 {
                let (mut lo, mut hi) = (prev, s);
                for _ in 0..60 {
                    let mid = 0.5 * (lo + hi);
                    if slope(mid) <= 0.0 {
                        hi = mid;
                    } else {
                        lo = mid;
                    }
                }
                fold_s = lo;
                break;
            }
            prev = s;
        }
        // Largest undistorted radius of an image pixel (its border).
        let (w, h) = (camera.width(), camera.height());
        let mut border_r: f64 = 0.0;
        let mut visit = |u: usize, v: usize| {
            let xd = Vector2::new(
                (u as f64 - camera.cx()) / camera.fx(),
                (v as f64 - camera.cy()) / camera.fy(),
            );
            let xu = camera.undistort_normalized(xd);
            if xu.iter().all(|c| c.is_finite()) {
                border_r = border_r.max(xu.norm());
            }
        };
        for u in 0..w {
            visit(u, 0);
            visit(u, h - 1);
        }
        for v in 0..h {
            visit(0, v);
            visit(w - 1, v);
        }
        let trusted_r = (0.98 * fold_s.sqrt()).min(1.5 * border_r.max(1e-3));
        // Lipschitz constant of the distortion on the trusted disc.
        let mut lip: f64 = 1.0;
        if !d.is_zero() {
            let (nr, na) = (64, 72);
            for i in 0..=nr {
                let r = trusted_r * i as f64 / nr as f64;
                for j in 0..na {
                    let a = std::f64::consts::TAU * j as f64 / na as f64;
                    let (_, jac) = camera
                        .distort_normalized_with_jacobian(Vector2::new(r * a.cos(), r * a.sin()));
                    lip = lip.max(spectral_norm(&jac));
                }
            }
            lip *= LIPSCHITZ_MARGIN;
        }
        Self {
            fold_s,
            trusted_s: trusted_r * trusted_r,
            px_per_normalized: camera.fx().max(camera.fy()) * lip,
        }
    }
}

/// Largest singular value of a 2×2 matrix.
fn spectral_norm(m: &Matrix2<f64>) -> f64 {
    let g = m.transpose() * m;
    let (a, b, c) = (g[(0, 0)], g[(0, 1)], g[(1, 1)]);
    let half_trace = 0.5 * (a + c);
    let disc = (0.25 * (a - c) * (a - c) + b * b).sqrt();
    (half_trace + disc).max(0.0).sqrt()
}

/// One view, prepared for carving.
struct ViewModel<'a> {
    camera: &'a Camera,
    mask: &'a Mask,
    /// Rotation and translation of `camera_from_world`.
    rot: Matrix3<f64>,
    trans: Vector3<f64>,
    /// Distance (px) of every pixel to the nearest mask pixel (∞ for an empty mask).
    dist: Grid<f32>,
    lens: LensBounds,
}

/// A view's verdict on a block.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Coarse {
    /// No voxel of the block is seen.
    Blind,
    /// Every voxel is seen and outside the mask.
    Reject,
    /// Undecided: test the voxels.
    Maybe,
}

impl<'a> ViewModel<'a> {
    fn new(view: &CarveView<'a>, lens: LensBounds) -> Self {
        let camera_from_world = view.world_from_camera.inverse();
        let iso = camera_from_world.isometry();
        let dist = distance_to_foreground(view.mask)
            .unwrap_or_else(|_| Grid::filled(view.mask.width(), view.mask.height(), f32::INFINITY));
        Self {
            camera: view.camera,
            mask: view.mask,
            rot: *iso.rotation.to_rotation_matrix().matrix(),
            trans: iso.translation.vector,
            dist,
            lens,
        }
    }

    #[inline]
    fn to_camera(&self, p: &Point3<f64>) -> Vector3<f64> {
        self.rot * p.coords + self.trans
    }

    /// `None` when `p` is not seen; otherwise whether its pixel is in the mask.
    #[inline]
    fn sees(&self, p: &Point3<f64>) -> Option<bool> {
        let c = self.to_camera(p);
        if c.z.is_nan() || c.z <= MIN_DEPTH_M {
            return None;
        }
        let (x, y) = (c.x / c.z, c.y / c.z);
        if x * x + y * y >= self.lens.fold_s {
            return None;
        }
        let uv = self.camera.project(&Point3::from(c))?;
        let (u, v) = (uv.x.round(), uv.y.round());
        let (w, h) = (self.mask.width() as f64, self.mask.height() as f64);
        if !(u >= 0.0 && v >= 0.0 && u < w && v < h) {
            return None;
        }
        Some(*self.mask.at(u as usize, v as usize))
    }

    /// Conservative verdict on the block whose voxel centres span the box of `corners`.
    fn classify(&self, corners: &[Point3<f64>; 8], centre: &Point3<f64>) -> Coarse {
        let cam: [Vector3<f64>; 8] = corners.map(|p| self.to_camera(&p));
        if cam.iter().all(|c| c.z <= MIN_DEPTH_M) {
            return Coarse::Blind;
        }
        if cam.iter().any(|c| c.z.is_nan() || c.z <= MIN_BLOCK_DEPTH_M) {
            return Coarse::Maybe;
        }
        let norm = cam.map(|c| Vector2::new(c.x / c.z, c.y / c.z));
        if norm.iter().any(|n| n.norm_squared() > self.lens.trusted_s) {
            return Coarse::Maybe;
        }
        let cc = self.to_camera(centre);
        let cn = Vector2::new(cc.x / cc.z, cc.y / cc.z);
        let rho = norm.iter().map(|n| (n - cn).norm()).fold(0.0, f64::max);
        let radius = self.lens.px_per_normalized * rho + BLOCK_MARGIN_PX;
        let Some(d) = self.camera.project(&Point3::from(cc)) else {
            return Coarse::Maybe;
        };
        let (w, h) = (self.mask.width() as f64, self.mask.height() as f64);
        // Distance from d to the box [0, w−1] × [0, h−1].
        let dx = (0.0 - d.x).max(d.x - (w - 1.0)).max(0.0);
        let dy = (0.0 - d.y).max(d.y - (h - 1.0)).max(0.0);
        if (dx * dx + dy * dy).sqrt() > radius + 1.0 {
            return Coarse::Blind;
        }
        let m = radius + 0.5;
        let inside = d.x - m >= 0.0 && d.y - m >= 0.0 && d.x + m <= w - 1.0 && d.y + m <= h - 1.0;
        if inside {
            let (u, v) = (d.x.round() as usize, d.y.round() as usize);
            if f64::from(*self.dist.at(u, v)) > radius + 1.5 {
                return Coarse::Reject;
            }
        }
        Coarse::Maybe
    }
}

/// Validated grid geometry.
pub(super) struct GridGeom {
    pub(super) min: Point3<f64>,
    pub(super) voxel_m: f64,
    pub(super) n: [usize; 3],
}

impl GridGeom {
    pub(super) fn new(params: &CarveParams) -> Result<Self, CarveError> {
        let v = params.voxel_m;
        if !(v.is_finite() && v > 0.0) {
            return Err(CarveError::BadParams {
                field: "voxel_m",
                reason: format!("is {v}; give a positive voxel edge in metres, e.g. 0.002"),
            });
        }
        if params.min_views == 0 {
            return Err(CarveError::BadParams {
                field: "min_views",
                reason: "is 0; a voxel must be seen by at least one view (the thesis' table: 3)"
                    .into(),
            });
        }
        let b = params.bounds;
        let finite = b.min.iter().chain(b.max.iter()).all(|c| c.is_finite());
        if !finite || (0..3).any(|a| b.max[a] <= b.min[a]) {
            return Err(CarveError::BadParams {
                field: "bounds",
                reason: format!(
                    "min {:?} / max {:?}: give finite corners with max > min on every axis",
                    b.min.coords.as_slice(),
                    b.max.coords.as_slice()
                ),
            });
        }
        let counts = b.size().map(|s| (s / v - 1e-9).ceil().max(1.0));
        let total = counts.x * counts.y * counts.z;
        if total > MAX_VOXELS {
            return Err(CarveError::BadParams {
                field: "voxel_m",
                reason: format!(
                    "gives {total:.3e} voxels, more than {MAX_VOXELS:.0e}: use a coarser voxel or smaller bounds"
                ),
            });
        }
        Ok(Self {
            min: b.min,
            voxel_m: v,
            n: [counts.x as usize, counts.y as usize, counts.z as usize],
        })
    }

    #[inline]
    pub(super) fn centre(&self, i: usize, j: usize, k: usize) -> Point3<f64> {
        Point3::new(
            self.min.x + (i as f64 + 0.5) * self.voxel_m,
            self.min.y + (j as f64 + 0.5) * self.voxel_m,
            self.min.z + (k as f64 + 0.5) * self.voxel_m,
        )
    }
}

/// Carves the visual hull of the masks inside `params.bounds` (see the module docs for the
/// survival rule and the coarse-to-fine evaluation).
///
/// # Errors
/// [`CarveError::NoViews`], [`CarveError::NotEnoughViews`], [`CarveError::BadParams`] (voxel,
/// bounds, `min_views`), [`CarveError::MaskSize`] (checked in that order before any work), and
/// [`CarveError::Empty`] when no voxel survives.
pub fn carve(views: &[CarveView<'_>], params: &CarveParams) -> Result<Carved, CarveError> {
    if views.is_empty() {
        return Err(CarveError::NoViews);
    }
    if views.len() < params.min_views {
        return Err(CarveError::NotEnoughViews {
            views: views.len(),
            min_views: params.min_views,
        });
    }
    let geom = GridGeom::new(params)?;
    for (i, v) in views.iter().enumerate() {
        let expected = (v.camera.width(), v.camera.height());
        let got = (v.mask.width(), v.mask.height());
        if expected != got {
            return Err(CarveError::MaskSize {
                view: i,
                expected,
                got,
            });
        }
    }
    // The lens analysis depends on the camera only; views usually share one camera.
    let mut lenses: Vec<(&Camera, LensBounds)> = Vec::new();
    let mut models: Vec<ViewModel<'_>> = Vec::with_capacity(views.len());
    for v in views {
        let lens = match lenses.iter().find(|(c, _)| *c == v.camera) {
            Some((_, l)) => *l,
            None => {
                let l = LensBounds::of(v.camera);
                lenses.push((v.camera, l));
                l
            }
        };
        models.push(ViewModel::new(v, lens));
    }
    let [nx, ny, nz] = geom.n;
    let nb = [nx.div_ceil(BLOCK), ny.div_ceil(BLOCK), nz.div_ceil(BLOCK)];
    let mut stats = CarveStats {
        grid: geom.n,
        total_voxels: nx * ny * nz,
        removed_by_view: vec![0; views.len()],
        too_few_views: 0,
        blocks: nb[0] * nb[1] * nb[2],
        refined_blocks: 0,
    };
    let mut kept: Vec<(usize, Point3<f64>)> = Vec::new();
    let mut candidates: Vec<usize> = Vec::with_capacity(views.len());
    for bk in 0..nb[2] {
        let (k0, k1) = (bk * BLOCK, ((bk + 1) * BLOCK).min(nz));
        for bj in 0..nb[1] {
            let (j0, j1) = (bj * BLOCK, ((bj + 1) * BLOCK).min(ny));
            for bi in 0..nb[0] {
                let (i0, i1) = (bi * BLOCK, ((bi + 1) * BLOCK).min(nx));
                let count = (i1 - i0) * (j1 - j0) * (k1 - k0);
                let lo = geom.centre(i0, j0, k0);
                let hi = geom.centre(i1 - 1, j1 - 1, k1 - 1);
                let corners = [
                    Point3::new(lo.x, lo.y, lo.z),
                    Point3::new(hi.x, lo.y, lo.z),
                    Point3::new(lo.x, hi.y, lo.z),
                    Point3::new(hi.x, hi.y, lo.z),
                    Point3::new(lo.x, lo.y, hi.z),
                    Point3::new(hi.x, lo.y, hi.z),
                    Point3::new(lo.x, hi.y, hi.z),
                    Point3::new(hi.x, hi.y, hi.z),
                ];
                let centre = nalgebra::center(&lo, &hi);
                candidates.clear();
                let mut rejected_by = None;
                for (vi, m) in models.iter().enumerate() {
                    match m.classify(&corners, &centre) {
                        Coarse::Blind => {}
                        Coarse::Reject => {
                            rejected_by = Some(vi);
                            break;
                        }
                        Coarse::Maybe => candidates.push(vi),
                    }
                }
                if let Some(vi) = rejected_by {
                    stats.removed_by_view[vi] += count;
                    continue;
                }
                if candidates.len() < params.min_views {
                    stats.too_few_views += count;
                    continue;
                }
                stats.refined_blocks += 1;
                for k in k0..k1 {
                    for j in j0..j1 {
                        for i in i0..i1 {
                            let p = geom.centre(i, j, k);
                            let mut seen = 0;
                            let mut removed = None;
                            for &vi in &candidates {
                                match models[vi].sees(&p) {
                                    None => {}
                                    Some(true) => seen += 1,
                                    Some(false) => {
                                        removed = Some(vi);
                                        break;
                                    }
                                }
                            }
                            if let Some(vi) = removed {
                                stats.removed_by_view[vi] += 1;
                            } else if seen < params.min_views {
                                stats.too_few_views += 1;
                            } else {
                                kept.push((i + nx * (j + ny * k), p));
                            }
                        }
                    }
                }
            }
        }
    }
    if kept.is_empty() {
        let worst = stats
            .removed_by_view
            .iter()
            .enumerate()
            .filter(|(_, &n)| n > 0)
            .max_by(|a, b| a.1.cmp(b.1).then(b.0.cmp(&a.0)));
        return Err(CarveError::Empty {
            total: stats.total_voxels,
            worst_view: worst.map(|(v, _)| v),
            removed_by_worst: worst.map_or(0, |(_, &n)| n),
            too_few_views: stats.too_few_views,
        });
    }
    kept.sort_unstable_by_key(|(index, _)| *index);
    Ok(Carved {
        voxel_m: geom.voxel_m,
        voxels: kept.into_iter().map(|(_, p)| p).collect(),
        stats,
    })
}

#[cfg(test)]
mod tests {
    use super::super::fixtures::{assert_contains, brute_force, pinhole, render_balls, wide_small};
    use super::*;
    use crate::camera::Distortion;
    use crate::pose::look_at;
    use nalgebra::Point2;

    fn cube(c: Point3<f64>, half: f64) -> Aabb {
        Aabb {
            min: c - Vector3::repeat(half),
            max: c + Vector3::repeat(half),
        }
    }

    /// Six pinhole views along ±x, ±y, ±z of a ball; coarse-to-fine equals brute force, the
    /// carved volume contains the ball and stays inside its visual hull.
    #[test]
    fn ball_from_six_axis_views() {
        let cam = pinhole(200, 200.0);
        let c = Point3::new(0.1, -0.05, 0.3);
        let r = 0.03;
        let dirs = [
            Vector3::x(),
            -Vector3::x(),
            Vector3::y(),
            -Vector3::y(),
            Vector3::z(),
            -Vector3::z(),
        ];
        let poses: Vec<_> = dirs.iter().map(|d| look_at(c + d * 0.4, c)).collect();
        let masks: Vec<Mask> = poses
            .iter()
            .map(|p| render_balls(&cam, p, &[c], r))
            .collect();
        let views: Vec<CarveView<'_>> = poses
            .iter()
            .zip(&masks)
            .map(|(p, m)| CarveView {
                camera: &cam,
                mask: m,
                world_from_camera: *p,
            })
            .collect();
        let params = CarveParams {
            bounds: cube(c, 0.05),
            voxel_m: 0.002,
            min_views: 6,
        };
        let carved = carve(&views, &params).unwrap();
        assert_eq!(carved.voxels, brute_force(&views, &params));
        assert_eq!(carved.stats.grid, [50, 50, 50]);
        // The ball, less the half-pixel rounding (≤ 0.71 px × 0.43 m / 200 px = 1.5 mm), is in.
        assert_contains(&carved, &params, |p| (p - c).norm() <= r - 0.0016, 10_000);
        // Visual hull bound: every voxel lies inside every view's cone (dilated by 1 px) ...
        for p in &carved.voxels {
            for pose in &poses {
                let e = Point3::from(pose.translation());
                let half_angle = (r / (c - e).norm()).asin();
                let angle = (p - e).angle(&(c - e));
                assert!(angle <= half_angle + 1.0 / 200.0, "{p:?}");
            }
        }
        // ... and the hull of three orthogonal pairs of cones is close to the Steinmetz solid
        // (volume 8(2 − √2) r³, farthest points √1.5 r from the centre).
        let far = carved
            .voxels
            .iter()
            .map(|p| (p - c).norm())
            .fold(0.0, f64::max);
        // (measured: 1.14 r and 1.013 × the Steinmetz volume; perspective cones are a little
        // wider than cylinders)
        assert!(far <= 1.25 * r, "{far}");
        let volume = carved.voxels.len() as f64 * 0.002f64.powi(3);
        let steinmetz = 8.0 * (2.0 - 2f64.sqrt()) * r.powi(3);
        assert!(
            volume > 0.95 * steinmetz && volume < 1.08 * steinmetz,
            "{volume} {steinmetz}"
        );
        // Most blocks are decided without refinement.
        assert!(
            carved.stats.refined_blocks * 3 < carved.stats.blocks,
            "{:?}",
            carved.stats
        );
        let removed: usize = carved.stats.removed_by_view.iter().sum();
        assert_eq!(
            removed + carved.stats.too_few_views + carved.voxels.len(),
            125_000
        );
    }

    /// Distorted cameras that see only part of the box, one inside it and one looking away:
    /// every branch of the coarse test, and still exactly the brute-force result.
    #[test]
    fn partial_views_match_brute_force() {
        let cam = wide_small();
        let c = Point3::new(0.0, 0.0, 0.0);
        let balls: Vec<Point3<f64>> = (0..5)
            .map(|i| c + Vector3::new(-0.08 + 0.04 * i as f64, 0.02 * (i as f64).sin(), 0.0))
            .collect();
        let r = 0.015;
        let poses = [
            look_at(Point3::new(-0.25, -0.05, 0.3), c),
            look_at(Point3::new(0.05, 0.3, 0.25), Point3::new(0.08, 0.0, 0.0)),
            look_at(Point3::new(0.2, -0.2, 0.15), Point3::new(-0.05, 0.0, 0.0)),
            look_at(Point3::new(0.0, 0.0, 0.35), c),
            // close above one end: sees only part of the box
            look_at(Point3::new(-0.08, 0.0, 0.07), Point3::new(-0.08, 0.0, 0.0)),
            // inside the box, looking sideways: blocks behind and beside it
            look_at(Point3::new(0.09, 0.0, 0.06), Point3::new(0.3, 0.1, 0.06)),
            // looking away
            look_at(Point3::new(0.0, 0.0, 0.3), Point3::new(0.0, 0.0, 1.0)),
        ];
        let masks: Vec<Mask> = poses
            .iter()
            .map(|p| render_balls(&cam, p, &balls, r))
            .collect();
        let views: Vec<CarveView<'_>> = poses
            .iter()
            .zip(&masks)
            .map(|(p, m)| CarveView {
                camera: &cam,
                mask: m,
                world_from_camera: *p,
            })
            .collect();
        for min_views in [1, 3] {
            let params = CarveParams {
                bounds: Aabb {
                    min: Point3::new(-0.13, -0.07, -0.03),
                    max: Point3::new(0.13, 0.07, 0.08),
                },
                voxel_m: 0.003,
                min_views,
            };
            let carved = carve(&views, &params).unwrap();
            let brute = brute_force(&views, &params);
            assert!(brute.len() > 1000, "{}", brute.len());
            assert_eq!(carved.voxels, brute, "min_views {min_views}");
            // deterministic, and sorted by grid index (z, then y, then x)
            assert_eq!(carve(&views, &params).unwrap(), carved);
            for w in carved.voxels.windows(2) {
                let key = |p: &Point3<f64>| (p.z, p.y, p.x);
                assert!(key(&w[0]) < key(&w[1]));
            }
        }
    }

    /// A small deterministic generator (xorshift64*), so the tests need no RNG crate.
    struct Xorshift(u64);

    impl Xorshift {
        fn next_u64(&mut self) -> u64 {
            self.0 ^= self.0 >> 12;
            self.0 ^= self.0 << 25;
            self.0 ^= self.0 >> 27;
            self.0.wrapping_mul(0x2545_F491_4F6C_DD1D)
        }

        /// Uniform in [lo, hi).
        fn range(&mut self, lo: f64, hi: f64) -> f64 {
            lo + (hi - lo) * (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
        }
    }

    /// The coarse test against its worst case: for random blocks and views, a mask holding only
    /// the pixel of the block's voxel that lands farthest from the block centre's projection
    /// must never reject the block; a rejected or blind block must really be fully seen or
    /// unseen.
    #[test]
    fn coarse_test_is_conservative_in_the_worst_case() {
        let mut rng = Xorshift(0x9E37_79B9_7F4A_7C15);
        let lens = Distortion::from_array([-0.28, 0.08, 0.0004, -0.0003, -0.01]);
        let cameras = [
            Camera::new(320, 240, 230.0, 230.0, 159.5, 119.5, Distortion::NONE).unwrap(),
            Camera::new(320, 240, 230.0, 230.0, 159.5, 119.5, lens).unwrap(),
        ];
        let mut decided = [0usize; 3];
        for cam in &cameras {
            let lens = LensBounds::of(cam);
            for _ in 0..400 {
                let target = Point3::new(rng.range(-0.1, 0.1), rng.range(-0.1, 0.1), 0.0);
                let eye = Point3::new(
                    rng.range(-0.3, 0.3),
                    rng.range(-0.3, 0.3),
                    rng.range(0.05, 0.4),
                );
                let pose = look_at(eye, target);
                let voxel = rng.range(0.001, 0.006);
                let n = [0, 1, 2].map(|_| 1 + (rng.next_u64() % 8) as usize);
                let spread = [0.02, 0.15, 0.5][(rng.next_u64() % 3) as usize];
                let lo = target
                    + Vector3::new(
                        rng.range(-spread, spread),
                        rng.range(-spread, spread),
                        rng.range(-0.05, 0.05),
                    );
                let voxels: Vec<Point3<f64>> = (0..n[2])
                    .flat_map(|k| (0..n[1]).flat_map(move |j| (0..n[0]).map(move |i| (i, j, k))))
                    .map(|(i, j, k)| lo + Vector3::new(i as f64, j as f64, k as f64) * voxel)
                    .collect();
                let hi = voxels[voxels.len() - 1];
                let corners = [
                    Point3::new(lo.x, lo.y, lo.z),
                    Point3::new(hi.x, lo.y, lo.z),
                    Point3::new(lo.x, hi.y, lo.z),
                    Point3::new(hi.x, hi.y, lo.z),
                    Point3::new(lo.x, lo.y, hi.z),
                    Point3::new(hi.x, lo.y, hi.z),
                    Point3::new(lo.x, hi.y, hi.z),
                    Point3::new(hi.x, hi.y, hi.z),
                ];
                let centre = nalgebra::center(&lo, &hi);
                let full = Mask::filled(320, 240, true);
                let view = CarveView {
                    camera: cam,
                    mask: &full,
                    world_from_camera: pose,
                };
                let model = ViewModel::new(&view, lens);
                let seen: Vec<Option<Point2<f64>>> = voxels
                    .iter()
                    .map(|p| {
                        model.sees(p).map(|_| {
                            let c = pose.inverse().transform_point(p);
                            cam.project(&c).unwrap()
                        })
                    })
                    .collect();
                let empty = Mask::filled(320, 240, false);
                let verdict = ViewModel::new(
                    &CarveView {
                        mask: &empty,
                        ..view
                    },
                    lens,
                )
                .classify(&corners, &centre);
                match verdict {
                    Coarse::Blind => assert!(seen.iter().all(Option::is_none)),
                    Coarse::Reject => assert!(seen.iter().all(Option::is_some)),
                    Coarse::Maybe => {}
                }
                decided[match verdict {
                    Coarse::Blind => 0,
                    Coarse::Reject => 1,
                    Coarse::Maybe => 2,
                }] += 1;
                let cc = pose.inverse().transform_point(&centre);
                let Some(d) = (cc.z > 1e-9).then(|| cam.project(&cc)).flatten() else {
                    continue;
                };
                let worst = seen
                    .iter()
                    .flatten()
                    .max_by(|a, b| (*a - d).norm().total_cmp(&(*b - d).norm()));
                if let Some(q) = worst {
                    let (u, v) = (q.x.round() as usize, q.y.round() as usize);
                    let mut one = Mask::filled(320, 240, false);
                    one.set(u, v, true);
                    let model = ViewModel::new(&CarveView { mask: &one, ..view }, lens);
                    assert_ne!(
                        model.classify(&corners, &centre),
                        Coarse::Reject,
                        "{q:?} {d:?}"
                    );
                }
            }
        }
        // every verdict occurs
        assert!(decided.iter().all(|&n| n > 40), "{decided:?}");
    }

    /// Sparse pseudo-random masks: the carve of single views equals brute force.
    #[test]
    fn sparse_masks_match_brute_force() {
        let cam = wide_small();
        let mut rng = Xorshift(0x0123_4567_89AB_CDEF);
        let poses = [
            look_at(Point3::new(-0.2, -0.05, 0.2), Point3::origin()),
            look_at(Point3::new(0.0, 0.0, 0.12), Point3::new(0.01, 0.0, 0.0)),
            look_at(Point3::new(0.25, 0.2, 0.1), Point3::new(0.0, 0.05, 0.0)),
        ];
        let params = CarveParams {
            bounds: Aabb {
                min: Point3::new(-0.1, -0.1, -0.05),
                max: Point3::new(0.1, 0.1, 0.05),
            },
            voxel_m: 0.0025,
            min_views: 1,
        };
        for pose in &poses {
            let mask = Mask::from_fn(160, 120, |_, _| rng.next_u64() & 511 == 0);
            let view = [CarveView {
                camera: &cam,
                mask: &mask,
                world_from_camera: *pose,
            }];
            let carved = carve(&view, &params).unwrap();
            let brute = brute_force(&view, &params);
            assert!(brute.len() > 100, "{}", brute.len());
            assert_eq!(carved.voxels, brute);
        }
    }

    #[test]
    fn fold_radius_known_answers() {
        // k1 only: d/dr r(1 + k1 r²) = 1 + 3 k1 r² = 0 at r² = −1 / (3 k1).
        let cam = |d: [f64; 5]| {
            Camera::new(
                640,
                480,
                460.0,
                460.0,
                319.5,
                239.5,
                Distortion::from_array(d),
            )
            .unwrap()
        };
        let l = LensBounds::of(&cam([-0.2, 0.0, 0.0, 0.0, 0.0]));
        assert!((l.fold_s - 1.0 / 0.6).abs() < 1e-9, "{}", l.fold_s);
        assert_eq!(LensBounds::of(&cam([0.0; 5])).fold_s, f64::INFINITY);
        assert_eq!(
            LensBounds::of(&cam([0.1, 0.01, 0.0, 0.0, 0.0])).fold_s,
            f64::INFINITY
        );
        // the hand lens: 1 − 0.84 s + 0.4 s² − 0.07 s³ = 0
        let l = LensBounds::of(&cam([-0.28, 0.08, 0.0004, -0.0003, -0.01]));
        let f = |s: f64| 1.0 - 0.84 * s + 0.4 * s * s - 0.07 * s * s * s;
        assert!(
            f(l.fold_s).abs() < 1e-9 && l.fold_s > 3.0 && l.fold_s < 3.6,
            "{}",
            l.fold_s
        );
        // a point 66° off axis is projected into the image by Eq. 3.1, but is not seen
        let hand = cam([-0.28, 0.08, 0.0004, -0.0003, -0.01]);
        let p = Point3::new(2.2 * 0.8, 2.2 * 0.6, 1.0);
        let uv = hand.project(&p).unwrap();
        assert!(
            uv.x > 0.0 && uv.x < 640.0 && uv.y > 0.0 && uv.y < 480.0,
            "{uv:?}"
        );
        let mask = Mask::filled(640, 480, true);
        let view = CarveView {
            camera: &hand,
            mask: &mask,
            world_from_camera: Pose::identity(),
        };
        let model = ViewModel::new(&view, LensBounds::of(&hand));
        assert_eq!(model.sees(&p), None);
        assert_eq!(model.sees(&Point3::new(0.1, 0.1, 1.0)), Some(true));
    }

    #[test]
    fn for_table_is_the_thesis_box() {
        let p = CarveParams::for_table((0.6, 0.0), 0.55, 0.45);
        assert!((p.bounds.min - Point3::new(0.315, -0.285, 0.445)).norm() < 1e-12);
        assert!((p.bounds.max - Point3::new(0.885, 0.285, 0.51)).norm() < 1e-12);
        assert_eq!((p.voxel_m, p.min_views), (0.002, 3));
        assert_eq!(GridGeom::new(&p).unwrap().n, [285, 285, 33]);
    }

    fn one_view_setup() -> (Camera, Mask, Pose<World, CameraOptical>) {
        let cam = pinhole(64, 60.0);
        let pose = look_at(Point3::new(0.0, 0.0, 0.5), Point3::origin());
        let mask = render_balls(&cam, &pose, &[Point3::origin()], 0.05);
        (cam, mask, pose)
    }

    #[test]
    fn carve_errors() {
        let (cam, mask, pose) = one_view_setup();
        let view = CarveView {
            camera: &cam,
            mask: &mask,
            world_from_camera: pose,
        };
        let ok = CarveParams {
            bounds: cube(Point3::origin(), 0.06),
            voxel_m: 0.005,
            min_views: 1,
        };
        assert!(carve(&[view], &ok).is_ok());
        assert_eq!(carve(&[], &ok), Err(CarveError::NoViews));
        let three = CarveParams { min_views: 3, ..ok };
        assert_eq!(
            carve(&[view, view], &three),
            Err(CarveError::NotEnoughViews {
                views: 2,
                min_views: 3
            })
        );
        let field = |p: CarveParams| match carve(&[view], &p) {
            Err(CarveError::BadParams { field, .. }) => field,
            other => panic!("{other:?}"),
        };
        assert_eq!(field(CarveParams { voxel_m: 0.0, ..ok }), "voxel_m");
        assert_eq!(
            field(CarveParams {
                voxel_m: f64::NAN,
                ..ok
            }),
            "voxel_m"
        );
        assert_eq!(
            field(CarveParams {
                voxel_m: 1e-5,
                ..ok
            }),
            "voxel_m"
        ); // 1.7e9 voxels
        assert_eq!(field(CarveParams { min_views: 0, ..ok }), "min_views");
        let flipped = Aabb {
            min: ok.bounds.max,
            max: ok.bounds.min,
        };
        assert_eq!(
            field(CarveParams {
                bounds: flipped,
                ..ok
            }),
            "bounds"
        );
        let nan = Aabb {
            min: Point3::new(f64::NAN, 0.0, 0.0),
            ..ok.bounds
        };
        assert_eq!(field(CarveParams { bounds: nan, ..ok }), "bounds");
        let small = Mask::filled(32, 64, true);
        let bad = CarveView {
            mask: &small,
            ..view
        };
        assert_eq!(
            carve(&[view, bad], &ok),
            Err(CarveError::MaskSize {
                view: 1,
                expected: (64, 64),
                got: (32, 64)
            })
        );
    }

    #[test]
    fn empty_results_name_the_view() {
        let (cam, mask, pose) = one_view_setup();
        let blank = Mask::filled(64, 64, false);
        let side = look_at(Point3::new(0.5, 0.0, 0.0), Point3::origin());
        let side_mask = render_balls(&cam, &side, &[Point3::origin()], 0.05);
        let params = CarveParams {
            bounds: cube(Point3::origin(), 0.06),
            voxel_m: 0.005,
            min_views: 2,
        };
        let views = [
            CarveView {
                camera: &cam,
                mask: &blank,
                world_from_camera: pose,
            },
            CarveView {
                camera: &cam,
                mask: &mask,
                world_from_camera: pose,
            },
            CarveView {
                camera: &cam,
                mask: &side_mask,
                world_from_camera: side,
            },
        ];
        let err = carve(&views, &params).unwrap_err();
        match &err {
            CarveError::Empty {
                total,
                worst_view,
                removed_by_worst,
                ..
            } => {
                assert_eq!(*total, 24 * 24 * 24);
                assert_eq!(*worst_view, Some(0));
                assert!(*removed_by_worst > 10_000, "{err}");
            }
            other => panic!("{other:?}"),
        }
        assert!(err.to_string().contains("view 0 removed most"), "{err}");
        // cameras looking away: nothing is seen, nothing removed by a view
        let away = look_at(Point3::new(0.0, 0.0, 0.5), Point3::new(0.0, 0.0, 2.0));
        let blind = [CarveView {
            camera: &cam,
            mask: &mask,
            world_from_camera: away,
        }; 2];
        assert_eq!(
            carve(&blind, &params),
            Err(CarveError::Empty {
                total: 13_824,
                worst_view: None,
                removed_by_worst: 0,
                too_few_views: 13_824
            })
        );
    }
}
