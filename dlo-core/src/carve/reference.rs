//! The reference spline (thesis section 5.4): [`fit_reference`] fits a centreline to a volume
//! carved by [`carve`](super::carve).
//!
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

use std::cmp::Ordering;
use std::collections::{BTreeMap, BinaryHeap};

use super::{CarveError, Carved};
use crate::bspline::BSpline;
use crate::fit::{fit_smoothing, FitParams};
use nalgebra::{Point3, Vector3};

/// The reference fit needs this many ordered points per control point: with fewer, least squares
/// approaches interpolation of the slice centroids, which oscillates (and with de Boor's knot
/// averaging can be nearly singular).
pub const POINTS_PER_CONTROL_POINT: usize = 2;
/// A centroid farther than this many `sample_m` from the ordering path counts as off the path.
const OFF_PATH_CELLS: f64 = 4.0;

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
    use super::super::fixtures::densify;
    use super::super::CarveStats;
    use super::*;
    use crate::fit::FitError;
    use crate::metrics::evaluate;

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
