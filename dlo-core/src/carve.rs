//! Ground truth by voxel carving (thesis section 5.4): the visual hull of the DLO from the
//! masks and poses of an episode plus extra carve-only views, and a reference B-spline fitted to
//! the carved volume.
//!
//! # Carving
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
//!
//! # Reference spline
//! The thesis fits SciPy's weighted `make_ls_spline` to "a union of uniformly subsampled occupied
//! voxels and a small ordered set of guide points", with the spline's ends pinned to the first and
//! last guide point. Here ([`fit_reference`]):
//! 1. **Subsampling.** The voxels are binned into cubic cells of edge `sample_m` (cell index
//!    `floor(p / sample_m)`, world frame); each occupied cell becomes its voxels' centroid,
//!    weighted by its voxel count.
//! 2. **Selection.** Without guide points, centroids of 26-neighbouring cells are joined by an
//!    edge weighted by their distance, and the largest connected component (by voxel count) is
//!    kept, so small phantom volumes left by the carving and, for several DLOs, all but the
//!    largest one are dropped. With guide points, all cells are kept: the guide says where the
//!    DLO is, and the pieces that mask errors cut the volume into (a gap in one mask removes
//!    that part of the DLO from the hull) are ordered along it and bridged by the fit.
//! 3. **Ordering path.** Without guide points, the component's geodesic diameter: Dijkstra from
//!    its first cell to the farthest cell `a`, then from `a` to the farthest cell `b`; the
//!    shortest path `a → b`, smoothed by a 5-node moving average, is the ordering polyline. With
//!    guide points, the guide polyline is the ordering path.
//! 4. **Arc positions.** Every centroid gets the arc position of its nearest point on the path:
//!    on the geodesic path, the path node nearest *along the graph* (a multi-source Dijkstra from
//!    all path nodes, which keeps a cell on the part of the tube it is connected to) and the
//!    closest point on that node's two segments; on a guide polyline, the Euclidean closest point.
//!    Centroids whose closest guide point is the guide's first or last vertex lie beyond the
//!    pinned ends and are dropped.
//! 5. **Slices.** Centroids are grouped into slices of `sample_m` of arc position and each slice
//!    is replaced by its voxel-weighted centroid. Ordering the centroids themselves would make
//!    neighbours in the list zigzag across the carved cross-section, which distorts the chord-
//!    length parameterisation of the fit; slice centroids are samples of the hull's axis, in
//!    order. They are [`ReferenceFit::ordered_points`].
//! 6. **Fit.** [`fit_smoothing`] (FITPACK's criterion, chord-length parameters) with the
//!    caller's control-point count and smoothing. With guide points, the list is
//!    `[g_first × n, slices and interior guide points by arc position, g_last × n]` with
//!    `n = round(guide_weight)`: `fit_smoothing` has no weights, but repeated points share one
//!    parameter (0 and 1, where the clamped spline equals its first / last control point), so
//!    each copy adds one unit of weight — the thesis' weighted least squares with weight `n` at
//!    the ends and 1 elsewhere. The ends are pulled onto the guide ends (to within the residual
//!    weight `1/n` of the neighbouring data), not constrained exactly.
//!
//! # Limits
//! - **The visual hull is not the object.** It contains the object (up to the half-pixel
//!   rounding at the silhouette border) and is larger wherever the views do not constrain it:
//!   with views all from above, the cross-section is a diamond elongated along the mean viewing
//!   direction. Its slice centroids lie on the DLO's axis only when the hull is symmetric about
//!   it; clipping by the bounds (the table top 5 mm below, the upper bound) breaks that symmetry
//!   and biases the axis. Views from the sides (the thesis' two extra views) make the hull tight.
//! - **Pose and mask errors carve the object away.** A voxel needs *every* view; a pose off by
//!   more than the DLO's radius, or a mask that misses part of the DLO, removes that part. The
//!   error [`CarveError::Empty`] and [`CarveStats::removed_by_view`] say which view removed most.
//!   This is why the thesis corrected its masks by hand. With hsr-sim's moderate perception
//!   errors (one 10 px gap per mask) the carved DLO falls apart into pieces and, without guide
//!   points, only the largest (55–96 % of the volume) is fitted; guide points bridge the gaps
//!   (measured coverage 1.0, median 0.3–0.5 mm). 1 mm / 0.1° pose errors alone are harmless
//!   (median 0.3–0.7 mm).
//! - **Ends.** The hull extends past a DLO's end along the viewing rays, so the slice centroids
//!   near the ends are biased outwards or inwards by a few millimetres; the geodesic path ends at
//!   the extreme cell of each end cap.
//! - **Loops and coils.** Where the DLO crosses or touches itself, the carved volume has a
//!   cycle. The geodesic diameter from end to end then takes the shortest way through the
//!   crossing and skips the loop (the loop is always longer than the shortcut); the loop's cells
//!   are attached to the path nodes around the crossing, so their slices are averaged into a
//!   blob there and the reference spline misses the loop (and bends towards it). The fraction of
//!   the volume the path does not explain is reported as [`ReferenceFit::off_path_fraction`];
//!   when it is more than a few per cent, give guide points along the loop. With guide points,
//!   cells near a crossing are still ambiguous between the two passes (they are assigned to the
//!   nearer guide segment), which leaves a local error of the order of the hull's width there.
//! - **Phantom branches.** The hull of a curved DLO can have spurs where two silhouette cones
//!   intersect away from the object; if a spur is connected and long, the geodesic diameter may
//!   end in it. More (side) views remove such spurs.
//! - **Cost.** Carving is single-threaded: roughly proportional to `pixels × views` (one
//!   distance transform per view, most of the time) `+ blocks × views + refined voxels × views`.
//!   The thesis' table at 2 mm with 8 views of 640 × 480: about 45 ms in release, 3 % of the
//!   blocks refined.
//!
//! # Measured on the simulated episode
//! hsr-sim's default episode (0.8 m cable, six look-and-move views, exact masks and poses) plus
//! two carve-only views from the sides of the table, seeds 1–10: reference median error
//! 0.13–0.21 mm, max 1–5.5 mm, coverage 0.986–1.0, length within 0.7 %. Without the side views
//! (all views from the robot's side) the hull is three times larger and its axis is off:
//! median 3–5 mm, coverage 0.5–0.8.

use std::cmp::Ordering;
use std::collections::{BTreeMap, BinaryHeap};

use crate::bspline::BSpline;
use crate::camera::Camera;
use crate::edt::distance_to_foreground;
use crate::fit::{fit_smoothing, FitError, FitParams};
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
/// The reference fit needs this many ordered points per control point: with fewer, least squares
/// approaches interpolation of the slice centroids, which oscillates (and with de Boor's knot
/// averaging can be nearly singular).
pub const POINTS_PER_CONTROL_POINT: usize = 2;
/// A centroid farther than this many `sample_m` from the ordering path counts as off the path.
const OFF_PATH_CELLS: f64 = 4.0;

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

/// Why [`carve`] or [`fit_reference`] failed.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum CarveError {
    /// No view was given; carving needs at least `min_views` views.
    #[error("no views to carve with: give the frames (masks and poses) of the episode")]
    NoViews,
    /// Fewer views than `min_views`: no voxel can survive. Add views or lower `min_views`.
    #[error("{views} views but min_views is {min_views}: no voxel could be seen often enough; add views or lower min_views")]
    NotEnoughViews {
        /// Number of views given.
        views: usize,
        /// The required number of views per voxel.
        min_views: usize,
    },
    /// A mask's size differs from its camera's image size; give the raw (unrectified) mask.
    #[error("view {view}: mask is {}x{} but the camera image is {}x{}; give the raw mask of the camera's image", got.0, got.1, expected.0, expected.1)]
    MaskSize {
        /// Index of the view.
        view: usize,
        /// The camera's (width, height).
        expected: (usize, usize),
        /// The mask's (width, height).
        got: (usize, usize),
    },
    /// A parameter is out of range.
    #[error("parameter `{field}`: {reason}")]
    BadParams {
        /// The parameter, e.g. `"voxel_m"`, `"bounds"`, `"guide"`.
        field: &'static str,
        /// What is wrong and what to do.
        reason: String,
    },
    /// No voxel survived. Usually one view's mask or pose does not agree with the others.
    #[error(
        "nothing survived carving ({total} voxels): {}; {too_few_views} voxels were seen by fewer \
         than min_views views. Check that view's mask and pose, enlarge the bounds (the object \
         must lie inside them, with a margin for pose errors) or lower min_views",
        match worst_view {
            Some(v) => format!("view {v} removed most ({removed_by_worst} voxels)"),
            None => "no view removed any voxel".to_string(),
        }
    )]
    Empty {
        /// Voxels in the grid.
        total: usize,
        /// The view that removed most voxels, if any view removed one.
        worst_view: Option<usize>,
        /// How many it removed.
        removed_by_worst: usize,
        /// Voxels removed for being seen by fewer than `min_views` views.
        too_few_views: usize,
    },
    /// Too few points to fit the reference (fewer than [`POINTS_PER_CONTROL_POINT`] per control
    /// point): use a smaller `sample_m` or fewer control points (a short DLO needs fewer).
    #[error("{got} ordered points for the reference fit, need at least {need} (2 per control point): use a smaller sample_m or fewer control points")]
    TooFewPoints {
        /// Distinct points available.
        got: usize,
        /// Points needed (2 per control point; 2 cells for the ordering path).
        need: usize,
    },
    /// The spline fit failed.
    #[error("reference fit: {0}")]
    Fit(#[from] FitError),
}

// ---------------------------------------------------------------------------------------------
// Carving
// ---------------------------------------------------------------------------------------------

/// Lens facts needed to project conservatively.
#[derive(Debug, Clone, Copy)]
struct LensBounds {
    /// Squared undistorted normalised radius beyond which the lens model folds (∞: never).
    fold_s: f64,
    /// Squared normalised radius up to which block bounds are trusted.
    trusted_s: f64,
    /// `max(fx, fy) · L`: pixels per unit of normalised distance, an upper bound on the trusted
    /// disc.
    px_per_normalized: f64,
}

impl LensBounds {
    fn of(camera: &Camera) -> Self {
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
struct GridGeom {
    min: Point3<f64>,
    voxel_m: f64,
    n: [usize; 3],
}

impl GridGeom {
    fn new(params: &CarveParams) -> Result<Self, CarveError> {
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
    fn centre(&self, i: usize, j: usize, k: usize) -> Point3<f64> {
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

// ---------------------------------------------------------------------------------------------
// Reference spline
// ---------------------------------------------------------------------------------------------

/// Settings of [`fit_reference`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReferenceParams {
    /// Subsampling cell and slice width (m), e.g. 0.005.
    pub sample_m: f64,
    /// The spline fit (e.g. 40 control points, smoothing 0: least squares).
    pub fit: FitParams,
    /// With guide points: how many copies of the first and last guide point enter the fit
    /// (rounded; ≥ 1), i.e. their weight relative to one slice centroid. Ignored without guide.
    pub guide_weight: f64,
}

impl Default for ReferenceParams {
    /// 5 mm cells, 40 control points (2 cm apart on a 0.8 m DLO, enough for its 4 cm bends),
    /// least squares, guide ends weighted 20.
    fn default() -> Self {
        Self {
            sample_m: 0.005,
            fit: FitParams {
                n_control_points: 40,
                smoothing: 0.0,
            },
            guide_weight: 20.0,
        }
    }
}

/// The reference centreline fitted to a carved volume.
#[derive(Debug, Clone, PartialEq)]
pub struct ReferenceFit {
    /// The reference spline (domain [0, 1]; its direction follows the ordering path).
    pub spline: BSpline,
    /// The points that were fitted, in order: the slice centroids (with guide points: and the
    /// guide points, the end ones repeated).
    pub ordered_points: Vec<Point3<f64>>,
    /// Length of the ordering path (m): the smoothed geodesic diameter, or the guide polyline.
    pub path_length_m: f64,
    /// Fraction of the carved voxels that were fitted: those of the largest connected component
    /// (without guide), or those between the guide's ends (with guide).
    pub used_fraction: f64,
    /// Fraction of the fitted voxels whose cell centroid lies more than 4 cells from the
    /// ordering path: a loop the path short-cut, a branch, or a hull much wider than the DLO.
    pub off_path_fraction: f64,
}

/// One occupied cell of the subsampling.
#[derive(Debug, Clone, Copy)]
struct Cell {
    key: [i64; 3],
    centroid: Point3<f64>,
    /// Voxels in the cell.
    weight: usize,
}

/// `f64` distance with a total order, for the Dijkstra heap (smallest first).
#[derive(Debug, Clone, Copy, PartialEq)]
struct HeapItem {
    dist: f64,
    node: usize,
}

impl Eq for HeapItem {}

impl Ord for HeapItem {
    fn cmp(&self, other: &Self) -> Ordering {
        other
            .dist
            .total_cmp(&self.dist)
            .then_with(|| other.node.cmp(&self.node))
    }
}

impl PartialOrd for HeapItem {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}

/// Multi-source Dijkstra on `adj` from `sources`: per node, the distance and the source it is
/// nearest to (`usize::MAX` where unreachable), and the predecessor on its shortest path.
fn dijkstra(adj: &[Vec<(usize, f64)>], sources: &[usize]) -> (Vec<f64>, Vec<usize>, Vec<usize>) {
    let n = adj.len();
    let mut dist = vec![f64::INFINITY; n];
    let mut label = vec![usize::MAX; n];
    let mut pred = vec![usize::MAX; n];
    let mut heap = BinaryHeap::new();
    for (s_index, &s) in sources.iter().enumerate() {
        dist[s] = 0.0;
        label[s] = s_index;
        heap.push(HeapItem { dist: 0.0, node: s });
    }
    while let Some(HeapItem { dist: d, node }) = heap.pop() {
        if d > dist[node] {
            continue;
        }
        for &(next, w) in &adj[node] {
            let nd = d + w;
            if nd < dist[next] {
                dist[next] = nd;
                label[next] = label[node];
                pred[next] = node;
                heap.push(HeapItem {
                    dist: nd,
                    node: next,
                });
            }
        }
    }
    (dist, label, pred)
}

/// Index of the largest finite value (the first on ties).
fn farthest(dist: &[f64]) -> Option<usize> {
    let mut best: Option<usize> = None;
    for (i, d) in dist.iter().enumerate() {
        if d.is_finite() && best.is_none_or(|b| *d > dist[b]) {
            best = Some(i);
        }
    }
    best
}

/// Closest point of `p` on segment `a`–`b`: (parameter in [0, 1], distance).
fn project_on_segment(p: &Point3<f64>, a: &Point3<f64>, b: &Point3<f64>) -> (f64, f64) {
    let ab = b - a;
    let len2 = ab.norm_squared();
    let t = if len2 > 0.0 {
        ((p - a).dot(&ab) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (t, (a + ab * t - p).norm())
}

/// Cumulative lengths of a polyline (first 0).
fn cumulative(poly: &[Point3<f64>]) -> Vec<f64> {
    let mut cum = Vec::with_capacity(poly.len());
    let mut acc = 0.0;
    cum.push(0.0);
    for w in poly.windows(2) {
        acc += (w[1] - w[0]).norm();
        cum.push(acc);
    }
    cum
}

/// Subsamples the voxels into cells of `sample_m` (sorted by key).
fn cells_of(voxels: &[Point3<f64>], sample_m: f64) -> Result<Vec<Cell>, CarveError> {
    let mut acc: BTreeMap<[i64; 3], (Vector3<f64>, usize)> = BTreeMap::new();
    for (i, p) in voxels.iter().enumerate() {
        let q = p.coords / sample_m;
        if q.iter().any(|c| !c.is_finite() || c.abs() > 1e15) {
            return Err(CarveError::BadParams {
                field: "carved.voxels",
                reason: format!(
                    "voxel {i} at {:?} is not finite or too far out for cells of {sample_m} m",
                    p.coords.as_slice()
                ),
            });
        }
        let key = [q.x.floor() as i64, q.y.floor() as i64, q.z.floor() as i64];
        let e = acc.entry(key).or_insert((Vector3::zeros(), 0));
        e.0 += p.coords;
        e.1 += 1;
    }
    Ok(acc
        .into_iter()
        .map(|(key, (sum, n))| Cell {
            key,
            centroid: Point3::from(sum / n as f64),
            weight: n,
        })
        .collect())
}

/// Adjacency of 26-neighbouring cells, edges weighted by centroid distance.
fn adjacency(cells: &[Cell]) -> Vec<Vec<(usize, f64)>> {
    let index: BTreeMap<[i64; 3], usize> =
        cells.iter().enumerate().map(|(i, c)| (c.key, i)).collect();
    cells
        .iter()
        .map(|c| {
            let mut out = Vec::new();
            for dz in -1..=1 {
                for dy in -1..=1 {
                    for dx in -1..=1 {
                        if (dx, dy, dz) == (0, 0, 0) {
                            continue;
                        }
                        let key = [c.key[0] + dx, c.key[1] + dy, c.key[2] + dz];
                        if let Some(&j) = index.get(&key) {
                            out.push((j, (cells[j].centroid - c.centroid).norm()));
                        }
                    }
                }
            }
            out
        })
        .collect()
}

/// The nodes of the largest connected component (by voxel count; the first on ties), sorted.
fn largest_component(cells: &[Cell], adj: &[Vec<(usize, f64)>]) -> Vec<usize> {
    let mut comp = vec![usize::MAX; cells.len()];
    let mut best: (usize, Vec<usize>) = (0, Vec::new());
    for start in 0..cells.len() {
        if comp[start] != usize::MAX {
            continue;
        }
        let mut members = vec![start];
        comp[start] = start;
        let mut head = 0;
        while head < members.len() {
            let node = members[head];
            head += 1;
            for &(next, _) in &adj[node] {
                if comp[next] == usize::MAX {
                    comp[next] = start;
                    members.push(next);
                }
            }
        }
        let weight: usize = members.iter().map(|&m| cells[m].weight).sum();
        if weight > best.0 {
            members.sort_unstable();
            best = (weight, members);
        }
    }
    best.1
}

/// Moving average over ±2 nodes (ends kept).
fn smooth_polyline(poly: &[Point3<f64>]) -> Vec<Point3<f64>> {
    let n = poly.len();
    (0..n)
        .map(|i| {
            if i == 0 || i + 1 == n {
                return poly[i];
            }
            let half = 2.min(i).min(n - 1 - i);
            let sum: Vector3<f64> = poly[i - half..=i + half].iter().map(|p| p.coords).sum();
            Point3::from(sum / (2 * half + 1) as f64)
        })
        .collect()
}

/// A centroid placed on the ordering path.
#[derive(Debug, Clone, Copy)]
struct Placed {
    arc: f64,
    distance: f64,
    centroid: Point3<f64>,
    weight: usize,
}

/// Places the component's cells on its geodesic diameter; returns them and the path polyline.
fn place_on_geodesic(
    cells: &[Cell],
    members: &[usize],
) -> Result<(Vec<Placed>, Vec<Point3<f64>>), CarveError> {
    // Sub-graph of the component, re-indexed.
    let sub_cells: Vec<Cell> = members.iter().map(|&m| cells[m]).collect();
    let adj = adjacency(&sub_cells);
    let (d0, _, _) = dijkstra(&adj, &[0]);
    let a = farthest(&d0).unwrap_or(0);
    let (da, _, pred) = dijkstra(&adj, &[a]);
    let b = farthest(&da).unwrap_or(a);
    let mut path = vec![b];
    let mut node = b;
    while node != a {
        node = pred[node];
        if node == usize::MAX {
            break;
        }
        path.push(node);
    }
    path.reverse();
    if path.len() < 2 {
        return Err(CarveError::TooFewPoints {
            got: path.len(),
            need: 2,
        });
    }
    let poly = smooth_polyline(
        &path
            .iter()
            .map(|&i| sub_cells[i].centroid)
            .collect::<Vec<_>>(),
    );
    let cum = cumulative(&poly);
    let (_, label, _) = dijkstra(&adj, &path);
    let last = poly.len() - 1;
    let placed = sub_cells
        .iter()
        .zip(&label)
        .map(|(c, &k)| {
            let k = k.min(last);
            let mut best = (cum[k], f64::INFINITY);
            for s in [k.saturating_sub(1), k] {
                if s + 1 > last {
                    continue;
                }
                let (t, dist) = project_on_segment(&c.centroid, &poly[s], &poly[s + 1]);
                if dist < best.1 {
                    best = (cum[s] + t * (cum[s + 1] - cum[s]), dist);
                }
            }
            Placed {
                arc: best.0,
                distance: best.1,
                centroid: c.centroid,
                weight: c.weight,
            }
        })
        .collect();
    Ok((placed, poly))
}

/// Places the given cells on the guide polyline (Euclidean closest point); cells whose closest
/// point is the guide's first or last vertex are dropped.
fn place_on_guide(cells: &[Cell], members: &[usize], guide: &[Point3<f64>]) -> Vec<Placed> {
    let cum = cumulative(guide);
    let total = cum[cum.len() - 1];
    let eps = 1e-9 * total;
    members
        .iter()
        .filter_map(|&m| {
            let c = &cells[m];
            let mut best = (0.0, f64::INFINITY);
            for s in 0..guide.len() - 1 {
                let (t, dist) = project_on_segment(&c.centroid, &guide[s], &guide[s + 1]);
                if dist < best.1 {
                    best = (cum[s] + t * (cum[s + 1] - cum[s]), dist);
                }
            }
            (best.0 > eps && best.0 < total - eps).then_some(Placed {
                arc: best.0,
                distance: best.1,
                centroid: c.centroid,
                weight: c.weight,
            })
        })
        .collect()
}

/// Voxel-weighted centroids of the slices of width `sample_m` along the arc, in order, with
/// their arc position (the weighted mean of their members').
fn slices(placed: &[Placed], sample_m: f64) -> Vec<(f64, Point3<f64>)> {
    let mut bins: BTreeMap<i64, (f64, Vector3<f64>, usize)> = BTreeMap::new();
    for p in placed {
        let e = bins
            .entry((p.arc / sample_m).floor() as i64)
            .or_insert((0.0, Vector3::zeros(), 0));
        e.0 += p.arc * p.weight as f64;
        e.1 += p.centroid.coords * p.weight as f64;
        e.2 += p.weight;
    }
    bins.into_values()
        .map(|(arc, sum, w)| (arc / w as f64, Point3::from(sum / w as f64)))
        .collect()
}

/// Checks the guide points: ≥ 2, finite, not all coincident.
fn check_guide(guide: &[Point3<f64>], weight: f64) -> Result<(), CarveError> {
    if guide.len() < 2 {
        return Err(CarveError::BadParams {
            field: "guide",
            reason: format!(
                "has {} points; give at least the two ends, in order",
                guide.len()
            ),
        });
    }
    if let Some(i) = guide
        .iter()
        .position(|p| p.coords.iter().any(|c| !c.is_finite()))
    {
        return Err(CarveError::BadParams {
            field: "guide",
            reason: format!("point {i} is not finite"),
        });
    }
    if cumulative(guide).last().copied().unwrap_or(0.0) <= 0.0 {
        return Err(CarveError::BadParams {
            field: "guide",
            reason: "all points coincide; give the ends and points along the DLO".into(),
        });
    }
    if !(weight.is_finite() && weight.round() >= 1.0) {
        return Err(CarveError::BadParams {
            field: "guide_weight",
            reason: format!("is {weight}; give a weight ≥ 1 (copies of each guide end)"),
        });
    }
    Ok(())
}

/// Fits the reference centreline to a carved volume (see the module docs: subsampling, largest
/// component or guide selection, geodesic-diameter or guide ordering, slice centroids,
/// [`fit_smoothing`]).
///
/// `guide`: ordered world points along the DLO (the thesis' hand-placed guide points); when
/// given, they select and order the volume (all of it, not only the largest component), and the
/// spline's ends are pulled onto the first and last one with weight `params.guide_weight`.
///
/// # Errors
/// [`CarveError::BadParams`] for a non-positive `sample_m`, bad guide points or weight;
/// [`CarveError::TooFewPoints`] when the volume gives fewer than [`POINTS_PER_CONTROL_POINT`]
/// ordered points per control point;
/// [`CarveError::Fit`] when the fit fails otherwise.
pub fn fit_reference(
    carved: &Carved,
    guide: Option<&[Point3<f64>]>,
    params: &ReferenceParams,
) -> Result<ReferenceFit, CarveError> {
    let s = params.sample_m;
    if !(s.is_finite() && s > 0.0) {
        return Err(CarveError::BadParams {
            field: "sample_m",
            reason: format!("is {s}; give a positive cell edge in metres, e.g. 0.005"),
        });
    }
    if let Some(g) = guide {
        check_guide(g, params.guide_weight)?;
    }
    let need = (POINTS_PER_CONTROL_POINT * params.fit.n_control_points).max(2);
    if carved.voxels.is_empty() {
        return Err(CarveError::TooFewPoints { got: 0, need });
    }
    let cells = cells_of(&carved.voxels, s)?;
    let (placed, path_length_m) = match guide {
        None => {
            let adj = adjacency(&cells);
            let members = largest_component(&cells, &adj);
            let (placed, poly) = place_on_geodesic(&cells, &members)?;
            (placed, cumulative(&poly).last().copied().unwrap_or(0.0))
        }
        Some(g) => {
            let all: Vec<usize> = (0..cells.len()).collect();
            (
                place_on_guide(&cells, &all, g),
                cumulative(g).last().copied().unwrap_or(0.0),
            )
        }
    };
    let used_weight: usize = placed.iter().map(|p| p.weight).sum();
    let off: usize = placed
        .iter()
        .filter(|p| p.distance > OFF_PATH_CELLS * s)
        .map(|p| p.weight)
        .sum();
    let sliced = slices(&placed, s);
    let ordered_points: Vec<Point3<f64>> = match guide {
        None => sliced.into_iter().map(|(_, p)| p).collect(),
        Some(g) => {
            let copies = params.guide_weight.round() as usize;
            let cum = cumulative(g);
            let mut interior: Vec<(f64, Point3<f64>)> = sliced;
            interior.extend((1..g.len() - 1).map(|i| (cum[i], g[i])));
            interior.sort_by(|a, b| a.0.total_cmp(&b.0));
            let mut pts = vec![g[0]; copies];
            pts.extend(interior.into_iter().map(|(_, p)| p));
            pts.extend(std::iter::repeat_n(g[g.len() - 1], copies));
            pts
        }
    };
    let distinct = 1 + ordered_points
        .windows(2)
        .filter(|w| (w[1] - w[0]).norm() > 0.0)
        .count();
    if distinct < need {
        return Err(CarveError::TooFewPoints {
            got: distinct,
            need,
        });
    }
    let report = fit_smoothing(&ordered_points, &params.fit)?;
    let total: usize = carved.voxels.len();
    Ok(ReferenceFit {
        spline: report.spline,
        ordered_points,
        path_length_m,
        used_fraction: used_weight as f64 / total as f64,
        off_path_fraction: if used_weight > 0 {
            off as f64 / used_weight as f64
        } else {
            0.0
        },
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::Distortion;
    use crate::metrics::evaluate;
    use crate::pose::look_at;
    use nalgebra::Point2;

    /// The hand camera's lens on a small image (160 × 120, f = 115 px: the same field of view).
    fn wide_small() -> Camera {
        let d = Distortion::from_array([-0.28, 0.08, 0.0004, -0.0003, -0.01]);
        Camera::new(160, 120, 115.0, 115.0, 79.5, 59.5, d).unwrap()
    }

    fn pinhole(size: usize, f: f64) -> Camera {
        let c = (size as f64 - 1.0) / 2.0;
        Camera::new(size, size, f, f, c, c, Distortion::NONE).unwrap()
    }

    /// Unit ray (world frame) through raw pixel (u, v).
    fn pixel_ray(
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
    fn render_balls(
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
    fn densify(poly: &[Point3<f64>], step: f64) -> Vec<Point3<f64>> {
        let mut out = vec![poly[0]];
        for w in poly.windows(2) {
            let n = ((w[1] - w[0]).norm() / step).ceil().max(1.0) as usize;
            out.extend((1..=n).map(|i| w[0] + (w[1] - w[0]) * (i as f64 / n as f64)));
        }
        out
    }

    /// The per-voxel definition, evaluated for every voxel (the reference for the coarse-to-fine
    /// evaluation).
    fn brute_force(views: &[CarveView<'_>], params: &CarveParams) -> Vec<Point3<f64>> {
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
    fn assert_contains(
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

    #[test]
    fn straight_rod_reference_is_its_axis() {
        // Four views of a straight rod (Ø 8 mm, 0.2 m) from above.
        let cam = wide_small();
        let axis = densify(
            &[Point3::new(-0.1, 0.0, 0.004), Point3::new(0.1, 0.0, 0.004)],
            0.001,
        );
        let r = 0.004;
        let target = Point3::new(0.0, 0.0, 0.0);
        let poses = [
            look_at(Point3::new(-0.2, 0.0, 0.25), target),
            look_at(Point3::new(0.05, -0.22, 0.22), target),
            look_at(Point3::new(0.05, 0.22, 0.22), target),
            look_at(Point3::new(0.15, 0.0, 0.3), target),
        ];
        let masks: Vec<Mask> = poses
            .iter()
            .map(|p| render_balls(&cam, p, &axis, r))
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
            bounds: Aabb {
                min: Point3::new(-0.13, -0.03, -0.005),
                max: Point3::new(0.13, 0.03, 0.04),
            },
            voxel_m: 0.002,
            min_views: 3,
        };
        let carved = carve(&views, &params).unwrap();
        assert_eq!(carved.voxels, brute_force(&views, &params));
        // The rod's core is carved: 1 px ≈ 2.6 mm at 0.3 m, so the rounding may cut up to
        // ≈ 1.9 mm off the 4 mm radius.
        let near = |p: &Point3<f64>| (p.y.powi(2) + (p.z - 0.004).powi(2)).sqrt();
        assert_contains(
            &carved,
            &params,
            |p| near(p) <= 0.0021 && p.x.abs() <= 0.098,
            190,
        );
        let rp = ReferenceParams {
            sample_m: 0.005,
            fit: FitParams {
                n_control_points: 8,
                smoothing: 0.0,
            },
            guide_weight: 10.0,
        };
        let fit = fit_reference(&carved, None, &rp).unwrap();
        let s = &fit.spline;
        let worst = s
            .resample_n(200)
            .into_iter()
            .map(|u| {
                let p = s.point(u);
                let off_axis = near(&p);
                let beyond = (p.x.abs() - 0.1).max(0.0);
                (off_axis * off_axis + beyond * beyond).sqrt()
            })
            .fold(0.0, f64::max);
        // measured: 0.62 mm, 0.198 m, path 0.203 m
        assert!(worst < 0.0015, "{worst}");
        assert!((s.arc_length() - 0.2).abs() < 0.008, "{}", s.arc_length());
        assert!(
            fit.used_fraction > 0.99 && fit.off_path_fraction < 0.01,
            "{fit:?}"
        );
        assert!(
            (fit.path_length_m - 0.2).abs() < 0.01,
            "{}",
            fit.path_length_m
        );
    }

    /// A tube of voxels (2 mm) within `r` of a dense curve.
    fn tube_voxels(curve: &[Point3<f64>], r: f64) -> Carved {
        let v = 0.002;
        let (mut lo, mut hi) = (curve[0], curve[0]);
        for p in curve {
            lo = lo.inf(p);
            hi = hi.sup(p);
        }
        let lo = lo - Vector3::repeat(r + v);
        let n = ((hi - lo) / v).map(|x| x.ceil() as usize + 2);
        let mut voxels = Vec::new();
        for k in 0..n.z {
            for j in 0..n.y {
                for i in 0..n.x {
                    let p = lo + Vector3::new(i as f64, j as f64, k as f64) * v;
                    if curve.iter().any(|c| (c - p).norm_squared() <= r * r) {
                        voxels.push(p);
                    }
                }
            }
        }
        let stats = CarveStats {
            grid: [n.x, n.y, n.z],
            total_voxels: n.x * n.y * n.z,
            removed_by_view: Vec::new(),
            too_few_views: 0,
            blocks: 0,
            refined_blocks: 0,
        };
        Carved {
            voxel_m: v,
            voxels,
            stats,
        }
    }

    fn spline_through(curve: &[Point3<f64>]) -> BSpline {
        fit_smoothing(
            curve,
            &FitParams {
                n_control_points: 60,
                smoothing: 0.0,
            },
        )
        .unwrap()
        .spline
    }

    /// The nodal cubic y² = x²(x + 1), scaled: an α with a loop through a 90° crossing.
    fn alpha_curve() -> Vec<Point3<f64>> {
        (0..=640)
            .map(|i| {
                let t = -1.6 + 3.2 * i as f64 / 640.0;
                Point3::new(0.1 * (t * t - 1.0), 0.1 * t * (t * t - 1.0), 0.0)
            })
            .collect()
    }

    /// The limit of the geodesic diameter (it short-cuts the loop) and the guide as its remedy.
    #[test]
    fn loop_is_short_cut_without_guide_and_followed_with_it() {
        let curve = alpha_curve();
        let truth = spline_through(&curve);
        let carved = tube_voxels(&curve, 0.004);
        let rp = ReferenceParams::default();
        let plain = fit_reference(&carved, None, &rp).unwrap();
        let m = evaluate(&plain.spline, &truth, None);
        // measured: coverage 0.71, 29 % of the volume off the path
        assert!(m.coverage < 0.75, "{m:?}");
        assert!(
            plain.off_path_fraction > 0.15,
            "{}",
            plain.off_path_fraction
        );
        // guide points every eighth of the curve, ends exactly at the curve's ends
        let guide: Vec<Point3<f64>> = (0..=16).map(|i| curve[i * 40]).collect();
        let guided = fit_reference(&carved, Some(&guide), &rp).unwrap();
        let m = evaluate(&guided.spline, &truth, None);
        // measured: coverage 1.0, median 0.09 mm, max 0.41 mm
        assert!(
            m.coverage > 0.98 && m.error.median < 0.0005 && m.error.max < 0.002,
            "{m:?}"
        );
        assert!(
            guided.off_path_fraction < 0.02,
            "{}",
            guided.off_path_fraction
        );
        assert!((guided.path_length_m - truth.arc_length()).abs() < 0.05 * truth.arc_length());
    }

    #[test]
    fn plain_curve_reference_matches() {
        // a gentle S on 0.5 m: the geodesic ordering suffices
        let curve: Vec<Point3<f64>> = (0..=500)
            .map(|i| {
                let s = i as f64 / 500.0;
                Point3::new(0.5 * s, 0.05 * (std::f64::consts::TAU * s).sin(), 0.004)
            })
            .collect();
        let truth = spline_through(&curve);
        let carved = tube_voxels(&curve, 0.004);
        let fit = fit_reference(&carved, None, &ReferenceParams::default()).unwrap();
        let m = evaluate(&fit.spline, &truth, None);
        // measured: median 0.18 mm, max 1.2 mm, coverage 1.0
        assert!(
            m.error.median < 0.0005 && m.error.max < 0.0025 && m.coverage > 0.98,
            "{m:?}"
        );
        assert_eq!(
            fit.ordered_points.len() as f64,
            (fit.path_length_m / 0.005).ceil()
        );
    }

    #[test]
    fn guide_pins_the_ends() {
        let curve = densify(
            &[Point3::new(-0.1, 0.0, 0.0), Point3::new(0.1, 0.0, 0.0)],
            0.001,
        );
        let carved = tube_voxels(&curve, 0.004);
        let guide = [
            Point3::new(-0.06, 0.002, 0.0),
            Point3::new(0.0, 0.0, 0.0),
            Point3::new(0.07, -0.002, 0.001),
        ];
        let rp = ReferenceParams {
            fit: FitParams {
                n_control_points: 8,
                smoothing: 0.0,
            },
            ..ReferenceParams::default()
        };
        let fit = fit_reference(&carved, Some(&guide), &rp).unwrap();
        let (a, b) = fit.spline.domain();
        let (p0, p1) = (fit.spline.point(a), fit.spline.point(b));
        // measured: 0.03 and 0.04 mm
        assert!((p0 - guide[0]).norm() < 0.0005, "{p0:?}");
        assert!((p1 - guide[2]).norm() < 0.0005, "{p1:?}");
        // nothing beyond the pinned ends was fitted
        assert!(fit
            .ordered_points
            .iter()
            .all(|p| p.x >= -0.0601 && p.x <= 0.0701));
        assert_eq!(fit.ordered_points[..20], [guide[0]; 20]);
        assert!((fit.path_length_m - 0.13).abs() < 1e-3);
    }

    #[test]
    fn largest_component_is_fitted() {
        let long = densify(
            &[Point3::new(0.0, 0.0, 0.0), Point3::new(0.3, 0.0, 0.0)],
            0.001,
        );
        let short = densify(
            &[Point3::new(0.0, 0.1, 0.0), Point3::new(0.1, 0.1, 0.0)],
            0.001,
        );
        let mut carved = tube_voxels(&long, 0.004);
        carved.voxels.extend(tube_voxels(&short, 0.004).voxels);
        let rp = ReferenceParams {
            fit: FitParams {
                n_control_points: 10,
                smoothing: 0.0,
            },
            ..ReferenceParams::default()
        };
        let fit = fit_reference(&carved, None, &rp).unwrap();
        assert!(fit.ordered_points.iter().all(|p| p.y.abs() < 0.01));
        assert!(
            (fit.used_fraction - 0.75).abs() < 0.02,
            "{}",
            fit.used_fraction
        );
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

    #[test]
    fn reference_errors() {
        let line = densify(
            &[Point3::new(0.0, 0.0, 0.0), Point3::new(0.2, 0.0, 0.0)],
            0.001,
        );
        let carved = tube_voxels(&line, 0.004);
        let rp = ReferenceParams::default();
        let field =
            |g: Option<&[Point3<f64>]>, p: &ReferenceParams| match fit_reference(&carved, g, p) {
                Err(CarveError::BadParams { field, .. }) => field,
                other => panic!("{other:?}"),
            };
        assert_eq!(
            field(
                None,
                &ReferenceParams {
                    sample_m: 0.0,
                    ..rp
                }
            ),
            "sample_m"
        );
        assert_eq!(
            field(
                None,
                &ReferenceParams {
                    sample_m: f64::INFINITY,
                    ..rp
                }
            ),
            "sample_m"
        );
        let one = [Point3::origin()];
        assert_eq!(field(Some(&one), &rp), "guide");
        let same = [Point3::origin(); 3];
        assert_eq!(field(Some(&same), &rp), "guide");
        let nan = [Point3::origin(), Point3::new(f64::NAN, 0.0, 0.0)];
        assert_eq!(field(Some(&nan), &rp), "guide");
        let ends = [Point3::origin(), Point3::new(0.2, 0.0, 0.0)];
        assert_eq!(
            field(
                Some(&ends),
                &ReferenceParams {
                    guide_weight: 0.4,
                    ..rp
                }
            ),
            "guide_weight"
        );
        assert_eq!(
            field(
                Some(&ends),
                &ReferenceParams {
                    guide_weight: f64::NAN,
                    ..rp
                }
            ),
            "guide_weight"
        );
        // 0.2 m of tube (0.208 m of voxels) in 5 mm slices gives 41 points: enough for 20
        // control points, not for 21
        let with = |n: usize| {
            let mut p = rp;
            p.fit.n_control_points = n;
            fit_reference(&carved, None, &p)
        };
        assert_eq!(
            with(21),
            Err(CarveError::TooFewPoints { got: 41, need: 42 })
        );
        assert_eq!(with(20).unwrap().ordered_points.len(), 41);
        assert!(matches!(with(40), Err(CarveError::TooFewPoints { .. })));
        let empty = Carved {
            voxels: Vec::new(),
            ..carved.clone()
        };
        assert!(matches!(
            fit_reference(&empty, None, &rp),
            Err(CarveError::TooFewPoints { got: 0, .. })
        ));
        let single = Carved {
            voxels: vec![Point3::origin()],
            ..carved.clone()
        };
        assert!(matches!(
            fit_reference(&single, None, &rp),
            Err(CarveError::TooFewPoints { .. })
        ));
        let mut three = rp;
        three.fit.n_control_points = 3;
        assert_eq!(
            fit_reference(&carved, None, &three),
            Err(CarveError::Fit(FitError::TooFewControlPoints { got: 3 }))
        );
    }
}
