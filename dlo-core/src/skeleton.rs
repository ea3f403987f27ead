//! From a one-pixel-wide skeleton to ordered, branch-free centreline pieces (thesis 4.1.2).
//!
//! The Zhang–Suen skeleton of a DLO mask ([`crate::thinning`]) contains spurs and branch points
//! (crossing DLOs, forks at blunt ends, segmentation noise), which would make ordering the pixels
//! ambiguous. As in the thesis: detect junction pixels, excise a disc around each one whose
//! radius follows the local tube half-width (the distance to the mask background at the
//! junction, [`crate::edt::distance_to_background`]), split the rest into 8-connected
//! components, discard short ones, order every survivor from one end to the other, and keep the
//! longest as the centreline candidate.
//!
//! # Junctions
//! The thesis calls a pixel a junction when it has three or more skeleton neighbours. On an
//! 8-connected skeleton that also fires on every staircase step (a pixel with `N`, `NW`, `E`,
//! `SE` set has four neighbours but is a plain line pixel), and cutting a disc there would chop
//! the centreline into pieces. [`junctions`] therefore counts neighbour *groups*: the runs of set
//! pixels around the 8-ring, i.e. the number of 0→1 transitions in `N, NE, …, NW, N` (the
//! crossing number, `A(P1)` of Zhang–Suen). A line pixel has two groups, an end one, a branch
//! point three or more; the staircase step above has two (`NW N` and `E SE`).
//!
//! Counting groups alone misses one branch point that Zhang–Suen leaves intact: a 2×2 block where
//! arms leave from its corners (e.g. where two diagonal strokes cross). Each of its pixels has
//! two groups, the block and its own arm. So a pixel with two groups is a junction too when it
//! has three or more *essential* neighbours, a neighbour being inessential when it is a diagonal
//! neighbour next to a set 4-neighbour (the walk can reach it through that 4-neighbour, so
//! dropping it does not disconnect anything): the block corner with an arm has the two block
//! 4-neighbours and the arm. A staircase step has two essential neighbours, a line pixel two,
//! so neither fires. The price: a 2×2 lump on a line with only two arms also fires (a spurious
//! cut), but Zhang–Suen does not leave such lumps: a lump corner without an arm is deletable.
//!
//! # Ordering
//! The thesis walks from an endpoint along the neighbours until the component is exhausted. A
//! greedy walk can run into a one-pixel spur and stop half-way, so the walk here is the geodesic
//! diameter of the component (8-connected, steps of length 1 and √2): the farthest pixel from an
//! endpoint, then the shortest path to the pixel farthest from that one. On a branch-free
//! component that is the whole component end to end; spurs and small loops left after excision
//! are dropped. Where the path takes a diagonal step past a staircase corner, the corner pixel
//! (the 4-neighbour) is inserted, so staircases are walked pixel by pixel. A closed loop (no
//! endpoint) is cut open at one pixel, which then becomes the walk's last pixel.
//!
//! ```
//! use dlo_core::grid::{Grid, Mask};
//! use dlo_core::skeleton::{branches, junctions, SkeletonParams};
//! // a T: a 31-px bar on row 2 with a 12-px stem below its middle
//! let t = Mask::from_fn(33, 16, |u, v| {
//!     (v == 2 && (1..=31).contains(&u)) || (u == 16 && (2..=14).contains(&v))
//! });
//! assert_eq!(junctions(&t), vec![(16, 2)]);
//! let half_width = Grid::filled(33, 16, 2.0_f32); // distance_to_background of the mask
//! let params = SkeletonParams {
//!     min_branch_px: 5,
//!     excision_scale: 1.0,
//!     min_excision_px: 2.0,
//! };
//! let pieces = branches(&t, &half_width, &params);
//! // the disc of radius 2 around the junction leaves two bar halves and the stem, longest first
//! let lens: Vec<usize> = pieces.iter().map(|b| b.len()).collect();
//! assert_eq!(lens, vec![13, 13, 10]);
//! assert_eq!(pieces[2].pixels.first(), Some(&(16, 14))); // walked from the stem's free end
//! ```

use std::cmp::Reverse;
use std::collections::BinaryHeap;

use crate::grid::{Grid, Mask};

/// Parameters of [`branches`] and [`longest_branch`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SkeletonParams {
    /// components shorter than this many pixels are discarded
    pub min_branch_px: usize,
    /// excision radius = excision_scale × distance_to_background(mask) at the junction
    /// (≈ half the local width)
    pub excision_scale: f64,
    /// lower bound of the excision radius (px)
    pub min_excision_px: f64,
}

impl Default for SkeletonParams {
    /// The thesis' choice of radius (the distance to the background itself, scale 1), at least
    /// 2 px, and pieces of at least 10 px.
    fn default() -> Self {
        Self {
            min_branch_px: 10,
            excision_scale: 1.0,
            min_excision_px: 2.0,
        }
    }
}

/// An ordered 8-connected pixel walk `(u, v)` from one end to the other.
#[derive(Debug, Clone, PartialEq)]
pub struct Branch {
    /// the pixels in walk order; consecutive pixels are 8-neighbours
    pub pixels: Vec<(usize, usize)>,
}

impl Branch {
    /// Number of pixels.
    pub fn len(&self) -> usize {
        self.pixels.len()
    }

    /// Whether the branch has no pixel.
    pub fn is_empty(&self) -> bool {
        self.pixels.is_empty()
    }

    /// Sum of step lengths (1 or √2) in px.
    pub fn length_px(&self) -> f64 {
        self.pixels
            .windows(2)
            .map(|p| {
                let du = p[1].0 as f64 - p[0].0 as f64;
                let dv = p[1].1 as f64 - p[0].1 as f64;
                du.hypot(dv)
            })
            .sum()
    }
}

/// The 8-neighbourhood as `(du, dv)`, clockwise from north: `N, NE, E, SE, S, SW, W, NW`
/// (bit `k` of a neighbourhood code is `RING[k]`).
pub(crate) const RING: [(i64, i64); 8] = [
    (0, -1),
    (1, -1),
    (1, 0),
    (1, 1),
    (0, 1),
    (-1, 1),
    (-1, 0),
    (-1, -1),
];

/// Bit `k` set when the neighbour `RING[k]` of `(u, v)` is set; outside the image is unset.
pub(crate) fn neighbour_code(mask: &Mask, u: usize, v: usize) -> u8 {
    let mut code = 0u8;
    for (k, (du, dv)) in RING.iter().enumerate() {
        let (nu, nv) = (u as i64 + du, v as i64 + dv);
        if mask.contains(nu, nv) && *mask.at(nu as usize, nv as usize) {
            code |= 1 << k;
        }
    }
    code
}

/// Runs of set pixels around the 8-ring (0→1 transitions; 0 for an empty or full ring).
pub(crate) fn groups(code: u8) -> u32 {
    (!code & code.rotate_right(1)).count_ones()
}

/// Set neighbours that cannot be dropped: the 4-neighbours, and the diagonal neighbours with
/// neither adjacent 4-neighbour set.
fn essential(code: u8) -> u32 {
    let four = code & 0b0101_0101;
    // a diagonal bit k (odd) is flanked by the 4-neighbour bits k - 1 and k + 1
    let flanked = four.rotate_left(1) | four.rotate_right(1);
    let diagonal = code & 0b1010_1010 & !flanked;
    four.count_ones() + diagonal.count_ones()
}

/// Whether a skeleton pixel with neighbourhood `code` is a junction (see the module docs).
pub(crate) fn is_junction(code: u8) -> bool {
    let g = groups(code);
    g >= 3 || (g == 2 && essential(code) >= 3)
}

/// Extends every skeleton end through the mask to the mask's boundary.
///
/// Zhang–Suen stops short of a band's ends by about one to three half-widths (it erodes the end
/// cap as well as the sides), so a spline fitted to or refined against the raw skeleton loses
/// that much length at each end (part of the shrinkage of thesis 5.7). From each endpoint (one
/// neighbour group) this walks back up to `lookback_px` skeleton pixels for the local direction,
/// then marches on along it, in half-pixel steps, for as long as the mask is set (at most
/// `4 × lookback_px`), adding the pixels it crosses.
pub fn extend_ends(skeleton: &Mask, mask: &Mask, lookback_px: usize) -> Mask {
    extend_ends_at(skeleton, mask, lookback_px, (0, 0))
}

/// [`extend_ends`] on a window of a larger image whose top-left pixel is `origin` (in that
/// image): the march's positions are rounded in the larger image's coordinates, so the result is
/// bit for bit the window of the larger image's result whenever the window holds all of the
/// mask's foreground (the march stops where the mask ends, and outside the window it is unset).
pub(crate) fn extend_ends_at(
    skeleton: &Mask,
    mask: &Mask,
    lookback_px: usize,
    origin: (usize, usize),
) -> Mask {
    let (ou, ov) = (origin.0 as i64, origin.1 as i64);
    let mut out = skeleton.clone();
    let ends: Vec<(usize, usize)> = skeleton
        .foreground()
        .filter(|&(u, v)| groups(neighbour_code(skeleton, u, v)) == 1)
        .collect();
    for (eu, ev) in ends {
        // Walk back along the skeleton.
        let (mut cu, mut cv) = (eu as i64, ev as i64);
        let (mut pu, mut pv) = (i64::MIN, i64::MIN);
        let mut steps = 0;
        while steps < lookback_px {
            let next = RING
                .iter()
                .map(|(du, dv)| (cu + du, cv + dv))
                .filter(|&(nu, nv)| {
                    (nu, nv) != (pu, pv)
                        && skeleton.contains(nu, nv)
                        && *skeleton.at(nu as usize, nv as usize)
                        && (nu - eu as i64).pow(2) + (nv - ev as i64).pow(2)
                            > (cu - eu as i64).pow(2) + (cv - ev as i64).pow(2)
                })
                .max_by_key(|&(nu, nv)| (nu - eu as i64).pow(2) + (nv - ev as i64).pow(2));
            let Some((nu, nv)) = next else { break };
            (pu, pv) = (cu, cv);
            (cu, cv) = (nu, nv);
            steps += 1;
        }
        if steps < 2 {
            continue;
        }
        let (du, dv) = ((eu as i64 - cu) as f64, (ev as i64 - cv) as f64);
        let norm = (du * du + dv * dv).sqrt();
        let (du, dv) = (du / norm, dv / norm);
        for k in 1..=(8 * lookback_px) {
            let t = 0.5 * k as f64;
            let (x, y) = (
                ((ou + eu as i64) as f64 + du * t).round() as i64 - ou,
                ((ov + ev as i64) as f64 + dv * t).round() as i64 - ov,
            );
            if !mask.contains(x, y) || !*mask.at(x as usize, y as usize) {
                break;
            }
            out.set(x as usize, y as usize, true);
        }
    }
    out
}

/// Junction pixels of a skeleton, in row-major order.
///
/// The thesis' rule (≥ 3 skeleton neighbours) also fires on staircase steps, so this counts
/// neighbour groups (the crossing number): a pixel is a junction when it has ≥ 3 groups, or 2
/// groups and ≥ 3 neighbours none of which can be dropped without disconnecting (a diagonal
/// neighbour next to a set 4-neighbour can). The module docs give the reasoning.
pub fn junctions(skeleton: &Mask) -> Vec<(usize, usize)> {
    skeleton
        .foreground()
        .filter(|&(u, v)| is_junction(neighbour_code(skeleton, u, v)))
        .collect()
}

/// Excises a disc around each junction, splits the rest into 8-connected components, drops
/// short ones, and orders each from an endpoint (a closed loop without endpoints is cut open at
/// one pixel); sorted longest first (by pixel count, then by length).
///
/// `inside_distance` is [`crate::edt::distance_to_background`] of the mask the skeleton came
/// from. The excision radius at a junction is
/// `max(excision_scale × inside_distance, min_excision_px)`; where `inside_distance` has no
/// finite value at the junction (outside a smaller grid, or the infinity of an all-foreground
/// mask) the radius is `min_excision_px`. A radius below 0 (or NaN) removes the junction pixel alone. Branches whose
/// walk is shorter than `min_branch_px` pixels are dropped too.
pub fn branches(
    skeleton: &Mask,
    inside_distance: &Grid<f32>,
    params: &SkeletonParams,
) -> Vec<Branch> {
    // Only the skeleton's bounding box is worked on (issue 14): the walker's scratch buffers
    // are 21 bytes a pixel, 6.3 MB for a whole 640 × 480 image, and faulting them in cost as
    // much as the walk. Outside the box everything is background, so each pixel's neighbours,
    // the excised discs and the components are the same; the window's row-major order is the
    // image's, so every tie is broken alike; the branches are the image's, bit for bit.
    let Some((u0, v0, u1, v1)) = skeleton.bounding_box() else {
        return Vec::new();
    };
    let mut work = skeleton.crop(u0, v0, u1 - u0 + 1, v1 - v0 + 1);
    let (w, h) = (work.width(), work.height());
    for (ju, jv) in junctions(&work) {
        let half_width = inside_distance
            .get(u0 + ju, v0 + jv)
            .map(|&d| f64::from(d))
            .filter(|d| d.is_finite());
        let radius = match half_width {
            Some(d) => (params.excision_scale * d).max(params.min_excision_px),
            None => params.min_excision_px,
        };
        let radius = if radius >= 0.0 { radius } else { 0.0 };
        // the disc's bounding box, clipped to the window (radius may be huge)
        let r = radius.floor().min(w.max(h) as f64) as usize;
        for v in jv.saturating_sub(r)..=(jv + r).min(h - 1) {
            for u in ju.saturating_sub(r)..=(ju + r).min(w - 1) {
                let du = u as f64 - ju as f64;
                let dv = v as f64 - jv as f64;
                if du * du + dv * dv <= radius * radius {
                    work.set(u, v, false);
                }
            }
        }
    }

    let mut walker = Walker::new(&work);
    let mut out: Vec<Branch> = walker
        .components()
        .into_iter()
        .filter(|c| c.len() >= params.min_branch_px)
        .map(|c| walker.walk(&c))
        .filter(|b| b.len() >= params.min_branch_px && !b.is_empty())
        .map(|mut b| {
            for p in &mut b.pixels {
                *p = (p.0 + u0, p.1 + v0);
            }
            b
        })
        .collect();
    out.sort_by(|a, b| {
        b.len()
            .cmp(&a.len())
            .then(b.length_px().total_cmp(&a.length_px()))
    });
    out
}

/// The longest branch of [`branches`], or `None`.
pub fn longest_branch(
    skeleton: &Mask,
    inside_distance: &Grid<f32>,
    params: &SkeletonParams,
) -> Option<Branch> {
    branches(skeleton, inside_distance, params)
        .into_iter()
        .next()
}

/// Step costs of the geodesic walk, in 1/10000 px (integers keep the heap ordering exact).
const STRAIGHT: u64 = 10_000;
const DIAGONAL: u64 = 14_142;

/// The 8-neighbours of pixel index `i` of a `w` × `h` image, with their step costs.
fn ring_neighbours(w: usize, h: usize, i: usize) -> impl Iterator<Item = (usize, u64)> {
    let (u, v) = ((i % w) as i64, (i / w) as i64);
    RING.iter().filter_map(move |&(du, dv)| {
        let (nu, nv) = (u + du, v + dv);
        (nu >= 0 && nv >= 0 && (nu as usize) < w && (nv as usize) < h).then(|| {
            let cost = if du == 0 || dv == 0 {
                STRAIGHT
            } else {
                DIAGONAL
            };
            (nv as usize * w + nu as usize, cost)
        })
    })
}

/// Component labelling and geodesic walks on the excised skeleton, with scratch buffers sized
/// to the image and reset after each use.
struct Walker<'a> {
    mask: &'a Mask,
    /// component id + 1 of every pixel, 0 for background
    label: Vec<u32>,
    /// geodesic distance of the current sweep (`u64::MAX` = not reached)
    dist: Vec<u64>,
    /// predecessor on the shortest path of the current sweep
    pred: Vec<usize>,
    /// pixels whose `dist` was written by the current sweep
    touched: Vec<usize>,
    /// pixels already in the walk being built
    on_path: Vec<bool>,
}

impl<'a> Walker<'a> {
    fn new(mask: &'a Mask) -> Self {
        let n = mask.width() * mask.height();
        Self {
            mask,
            label: vec![0; n],
            dist: vec![u64::MAX; n],
            pred: vec![usize::MAX; n],
            touched: Vec::new(),
            on_path: vec![false; n],
        }
    }

    /// The 8-neighbours of pixel index `i` inside the image, with their step costs.
    fn neighbours(&self, i: usize) -> impl Iterator<Item = (usize, u64)> {
        ring_neighbours(self.mask.width(), self.mask.height(), i)
    }

    /// 8-connected components of the mask (pixel indices), labelled in `label`.
    fn components(&mut self) -> Vec<Vec<usize>> {
        let w = self.mask.width();
        let mut out = Vec::new();
        let mut stack = Vec::new();
        let starts: Vec<usize> = self.mask.foreground().map(|(u, v)| v * w + u).collect();
        for start in starts {
            if self.label[start] != 0 {
                continue;
            }
            let id = out.len() as u32 + 1;
            let mut comp = vec![start];
            self.label[start] = id;
            stack.push(start);
            while let Some(i) = stack.pop() {
                for (n, _) in ring_neighbours(w, self.mask.height(), i) {
                    if self.mask.data()[n] && self.label[n] == 0 {
                        self.label[n] = id;
                        comp.push(n);
                        stack.push(n);
                    }
                }
            }
            comp.sort_unstable();
            out.push(comp);
        }
        out
    }

    /// Dijkstra over the pixels of component `id` except `excluded`, from `start`; returns the
    /// farthest pixel reached (ties: the smallest index). `dist`/`pred` stay valid until the
    /// next `reset`.
    fn sweep(&mut self, start: usize, id: u32, excluded: Option<usize>) -> usize {
        let mut heap = BinaryHeap::new();
        self.dist[start] = 0;
        self.touched.push(start);
        heap.push(Reverse((0u64, start)));
        while let Some(Reverse((d, i))) = heap.pop() {
            if d > self.dist[i] {
                continue;
            }
            for (n, cost) in ring_neighbours(self.mask.width(), self.mask.height(), i) {
                if self.label[n] != id || Some(n) == excluded {
                    continue;
                }
                let nd = d + cost;
                if nd < self.dist[n] {
                    if self.dist[n] == u64::MAX {
                        self.touched.push(n);
                    }
                    self.dist[n] = nd;
                    self.pred[n] = i;
                    heap.push(Reverse((nd, n)));
                }
            }
        }
        self.touched
            .iter()
            .copied()
            .max_by_key(|&i| (self.dist[i], Reverse(i)))
            .unwrap_or(start)
    }

    fn reset(&mut self) {
        for &i in &self.touched {
            self.dist[i] = u64::MAX;
            self.pred[i] = usize::MAX;
        }
        self.touched.clear();
    }

    /// Whether pixel indices `a` and `b` are 8-neighbours.
    fn adjacent(&self, a: usize, b: usize) -> bool {
        let w = self.mask.width();
        let (au, av) = (a % w, a / w);
        let (bu, bv) = (b % w, b / w);
        a != b && au.abs_diff(bu) <= 1 && av.abs_diff(bv) <= 1
    }

    /// Orders one component (sorted pixel indices) into a walk; see the module docs.
    fn walk(&mut self, comp: &[usize]) -> Branch {
        let w = self.mask.width();
        let Some(&first) = comp.first() else {
            return Branch { pixels: Vec::new() };
        };
        let id = self.label[first];
        let code = |i: usize| neighbour_code(self.mask, i % w, i / w);
        let endpoint = comp.iter().copied().find(|&i| groups(code(i)) == 1);

        // a closed loop: cut it open at a plain line pixel (two neighbours, not adjacent to
        // each other) if there is one
        let (start, cut) = match endpoint {
            Some(e) => (e, None),
            None if comp.len() > 2 => {
                let plain = comp.iter().copied().find(|&i| {
                    let n: Vec<usize> = self
                        .neighbours(i)
                        .map(|(n, _)| n)
                        .filter(|&n| self.label[n] == id)
                        .collect();
                    n.len() == 2 && !self.adjacent(n[0], n[1])
                });
                let c = plain.unwrap_or(first);
                let start = self
                    .neighbours(c)
                    .map(|(n, _)| n)
                    .find(|&n| self.label[n] == id)
                    .unwrap_or(c);
                (start, Some(c))
            }
            None => (first, None),
        };

        let a = self.sweep(start, id, cut);
        self.reset();
        let b = self.sweep(a, id, cut);
        let mut path = vec![b];
        let mut i = b;
        while i != a && self.pred[i] != usize::MAX {
            i = self.pred[i];
            path.push(i);
        }
        path.reverse();
        self.reset();

        // insert skipped staircase corners (a 4-neighbour of both ends of a diagonal step)
        for &i in &path {
            self.on_path[i] = true;
        }
        let mut walk = Vec::with_capacity(path.len() * 3 / 2);
        for (k, &i) in path.iter().enumerate() {
            if let Some(&prev) = k.checked_sub(1).and_then(|k| path.get(k)) {
                let (pu, pv) = (prev % w, prev / w);
                let (iu, iv) = (i % w, i / w);
                if pu != iu && pv != iv {
                    let corner = [pv * w + iu, iv * w + pu]
                        .into_iter()
                        .find(|&c| self.label[c] == id && !self.on_path[c] && Some(c) != cut);
                    if let Some(c) = corner {
                        self.on_path[c] = true;
                        walk.push(c);
                    }
                }
            }
            walk.push(i);
        }
        if let Some(c) = cut {
            if walk.last().is_some_and(|&l| self.adjacent(l, c)) {
                walk.push(c);
            } else if walk.first().is_some_and(|&f| self.adjacent(f, c)) {
                walk.insert(0, c);
            }
        }
        for &i in &walk {
            self.on_path[i] = false;
        }
        Branch {
            pixels: walk.into_iter().map(|i| (i % w, i / w)).collect(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::edt::distance_to_background;
    use crate::thinning::zhang_suen;
    use proptest::prelude::*;

    fn from_rows(rows: &[&str]) -> Mask {
        Mask::from_fn(rows[0].len(), rows.len(), |u, v| {
            rows[v].as_bytes()[u] == b'#'
        })
    }

    /// Draws an 8-connected digital line from `a` to `b` (inclusive).
    fn line(m: &mut Mask, a: (i64, i64), b: (i64, i64)) {
        let n = (b.0 - a.0).abs().max((b.1 - a.1).abs());
        for k in 0..=n {
            let t = if n == 0 { 0.0 } else { k as f64 / n as f64 };
            let u = (a.0 as f64 + t * (b.0 - a.0) as f64).round() as usize;
            let v = (a.1 as f64 + t * (b.1 - a.1) as f64).round() as usize;
            m.set(u, v, true);
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(200))]

        /// The branches are worked out on the skeleton's bounding box: the same strokes drawn
        /// at an offset in a larger image give the same branches, moved by the offset (the
        /// window's order of pixels, and so every tie, is the image's).
        #[test]
        fn branches_move_with_the_skeleton(
            strokes in prop::collection::vec(((0i64..60, 0i64..40), (0i64..60, 0i64..40)), 1..5),
            blobs in prop::collection::vec((0usize..60, 0usize..40, 1usize..5), 0..3),
            (ou, ov) in (0usize..30, 0usize..30),
            min_branch in 1usize..6,
            scale in 0.0f64..2.0,
        ) {
            // drawn at (ou, ov) in a larger image; the small image is its window, skeleton and
            // inside distance alike (thinning and distances near a border are not at issue)
            let (w, h) = (60 + ou + 7, 40 + ov + 5);
            let mut m = Mask::filled(w, h, false);
            for &((a0, a1), (b0, b1)) in &strokes {
                let d = (ou as i64, ov as i64);
                line(&mut m, (a0 + d.0, a1 + d.1), (b0 + d.0, b1 + d.1));
            }
            for &(u, v, r) in &blobs {
                for y in v.saturating_sub(r)..(v + r).min(40) {
                    for x in u.saturating_sub(r)..(u + r).min(60) {
                        m.set(x + ou, y + ov, true);
                    }
                }
            }
            let skeleton = zhang_suen(&m);
            let inside = distance_to_background(&m);
            let p = SkeletonParams {
                min_branch_px: min_branch,
                excision_scale: scale,
                min_excision_px: 1.5,
            };
            let pixels = |bs: Vec<Branch>| -> Vec<Vec<(usize, usize)>> {
                bs.into_iter().map(|b| b.pixels).collect()
            };
            let here = pixels(branches(
                &skeleton.crop(ou, ov, 60, 40),
                &inside.crop(ou, ov, 60, 40),
                &p,
            ));
            let moved: Vec<Vec<(usize, usize)>> = here
                .iter()
                .map(|b| b.iter().map(|&(u, v)| (u + ou, v + ov)).collect())
                .collect();
            prop_assert_eq!(pixels(branches(&skeleton, &inside, &p)), moved);
        }
    }

    fn assert_walk(b: &Branch) {
        for p in b.pixels.windows(2) {
            assert!(
                p[0] != p[1] && p[0].0.abs_diff(p[1].0) <= 1 && p[0].1.abs_diff(p[1].1) <= 1,
                "step {:?} -> {:?} is not 8-adjacent",
                p[0],
                p[1]
            );
        }
        let mut seen = b.pixels.clone();
        seen.sort_unstable();
        seen.dedup();
        assert_eq!(seen.len(), b.len(), "a pixel is visited twice");
    }

    fn params(min_branch_px: usize) -> SkeletonParams {
        SkeletonParams {
            min_branch_px,
            excision_scale: 1.0,
            min_excision_px: 2.0,
        }
    }

    #[test]
    fn neighbourhood_helpers() {
        // staircase step: N, NW, E, SE → two groups, two essential neighbours
        let step = 0b0000_0001 | 0b1000_0000 | 0b0000_0100 | 0b0000_1000;
        assert_eq!((groups(step), essential(step)), (2, 2));
        assert!(!is_junction(step));
        // plus centre: N, E, S, W
        assert_eq!(groups(0b0101_0101), 4);
        assert!(is_junction(0b0101_0101));
        // Y with diagonal arms: NE, NW, S
        assert!(is_junction(0b0000_0010 | 0b1000_0000 | 0b0001_0000));
        // line pixel, end pixel, isolated pixel, full ring
        for code in [0b0100_0100u8, 0b0000_0100, 0, 0xFF] {
            assert!(!is_junction(code), "{code:#010b}");
        }
        // a corner of a 2×2 block (E, SE, S) with an arm to the NW
        let corner = 0b0000_0100 | 0b0000_1000 | 0b0001_0000 | 0b1000_0000;
        assert_eq!((groups(corner), essential(corner)), (2, 3));
        assert!(is_junction(corner));
        // a 2-px-thick line: W, SW, S, SE, E is one group
        assert!(!is_junction(0b0111_1100));
    }

    #[test]
    fn junctions_of_hand_drawn_shapes() {
        let t = from_rows(&[
            ".........", //
            ".#######.",
            "....#....",
            "....#....",
            ".........",
        ]);
        assert_eq!(junctions(&t), vec![(4, 1)]);
        let staircase = from_rows(&[
            "##.......", //
            ".##......",
            "..###....",
            "....##...",
            ".....#...",
        ]);
        assert!(junctions(&staircase).is_empty());
        // two diagonal strokes crossing on a 2×2 block
        let x = from_rows(&[
            "#......#", //
            ".#....#.", "..#..#..", "...##...", "...##...", "..#..#..", ".#....#.", "#......#",
        ]);
        assert_eq!(junctions(&x), vec![(3, 3), (4, 3), (3, 4), (4, 4)]);
    }

    #[test]
    fn y_shape_gives_three_branches_and_the_long_arm_first() {
        let mut m = Mask::filled(50, 60, false);
        line(&mut m, (25, 25), (25, 55)); // stem, 31 px
        line(&mut m, (25, 25), (12, 12)); // arms, 14 px each
        line(&mut m, (25, 25), (38, 12));
        assert_eq!(junctions(&m), vec![(25, 25)]);
        let inside = Grid::filled(50, 60, 3.0_f32);
        let bs = branches(&m, &inside, &params(5));
        assert_eq!(bs.len(), 3);
        for b in &bs {
            assert_walk(b);
            // nothing within the excision radius (3 px) of the junction survives
            assert!(b
                .pixels
                .iter()
                .all(|&(u, v)| (u as f64 - 25.0).hypot(v as f64 - 25.0) > 3.0));
        }
        let longest = longest_branch(&m, &inside, &params(5)).unwrap();
        assert_eq!(longest, bs[0]);
        // the stem minus the excised (25, 26..=28), ordered from one end to the other
        let mut ends = [longest.pixels[0], longest.pixels[longest.len() - 1]];
        ends.sort_unstable();
        assert_eq!(ends, [(25, 29), (25, 55)]);
        assert_eq!(longest.len(), 27);
        let vs: Vec<usize> = longest.pixels.iter().map(|p| p.1).collect();
        assert!(vs.windows(2).all(|s| s[0].abs_diff(s[1]) == 1));
        assert_eq!(bs[1].len(), 11);
        assert_eq!(bs[2].len(), 11);
    }

    #[test]
    fn crossing_of_two_lines_gives_four_branches() {
        let mut m = Mask::filled(41, 41, false);
        line(&mut m, (0, 20), (40, 20));
        line(&mut m, (20, 0), (20, 40));
        assert_eq!(junctions(&m), vec![(20, 20)]);
        let inside = Grid::filled(41, 41, 2.0_f32);
        let bs = branches(&m, &inside, &params(5));
        assert_eq!(bs.len(), 4);
        for b in &bs {
            assert_walk(b);
            assert_eq!(b.len(), 18); // 20 px per arm minus 2 excised
            assert!((b.length_px() - 17.0).abs() < 1e-12);
        }
    }

    #[test]
    fn crossing_of_two_thick_diagonal_bands_is_cut_into_four() {
        // the Zhang–Suen skeleton of an X of two 5-px-wide diagonal bands
        let m = Mask::from_fn(60, 60, |u, v| {
            let (x, y) = (u as f64 - 30.0, v as f64 - 30.0);
            let d1 = (x - y).abs() / 2f64.sqrt();
            let d2 = (x + y).abs() / 2f64.sqrt();
            (d1 <= 2.5 || d2 <= 2.5) && x.abs() < 25.0 && y.abs() < 25.0
        });
        let s = zhang_suen(&m);
        let inside = distance_to_background(&m);
        assert!(!junctions(&s).is_empty());
        let bs = branches(
            &s,
            &inside,
            &SkeletonParams {
                min_branch_px: 8,
                excision_scale: 1.5,
                min_excision_px: 2.0,
            },
        );
        assert_eq!(bs.len(), 4, "{bs:?}");
        for b in &bs {
            assert_walk(b);
            // each arm stays in one quadrant
            let (u, v) = b.pixels[0];
            let q = (u > 30, v > 30);
            assert!(b.pixels.iter().all(|&(u, v)| (u > 30, v > 30) == q));
        }
    }

    #[test]
    fn closed_circle_is_one_branch_covering_almost_everything() {
        let ring = Mask::from_fn(50, 50, |u, v| {
            let r = (u as f64 - 25.0).hypot(v as f64 - 24.0);
            (13.0..=17.0).contains(&r)
        });
        let s = zhang_suen(&ring);
        assert!(junctions(&s).is_empty(), "{:?}", junctions(&s));
        let inside = distance_to_background(&ring);
        let bs = branches(&s, &inside, &params(10));
        assert_eq!(bs.len(), 1);
        let b = &bs[0];
        assert_walk(b);
        assert!(
            b.len() as f64 >= 0.95 * s.count() as f64,
            "{} of {}",
            b.len(),
            s.count()
        );
        // the two ends of the cut are next to each other
        let (f, l) = (b.pixels[0], b.pixels[b.len() - 1]);
        assert!(
            f.0.abs_diff(l.0) <= 2 && f.1.abs_diff(l.1) <= 2,
            "{f:?} {l:?}"
        );
        // a digital circle of radius ≈ 15 walked with 4-steps at its staircases: between the
        // circumference and its 4-connected (Manhattan) length 8r
        assert!((2.0 * std::f64::consts::PI * 14.0..8.0 * 16.0).contains(&b.length_px()));
    }

    #[test]
    fn short_spur_is_removed() {
        let mut m = Mask::filled(45, 12, false);
        line(&mut m, (2, 8), (42, 8));
        line(&mut m, (22, 8), (22, 4)); // 4-px spur above the line
        let inside = Grid::filled(45, 12, 1.0_f32);
        let bs = branches(&m, &inside, &params(5));
        // the line is cut at the spur's base; the spur's remaining 2 px are dropped
        assert_eq!(bs.len(), 2);
        for b in &bs {
            assert_walk(b);
            assert!(b.pixels.iter().all(|&(_, v)| v == 8));
            assert_eq!(b.len(), 18);
        }
    }

    #[test]
    fn diagonal_staircase_is_one_monotone_branch() {
        // a 4-connected staircase from (2, 3) to (40, 20)
        let mut m = Mask::filled(45, 25, false);
        let (mut u, mut v) = (2usize, 3usize);
        m.set(u, v, true);
        while (u, v) != (40, 20) {
            // step in the direction that keeps closest to the straight line
            let ahead_u = ((u + 1) as f64 - 2.0) * 17.0 - (v as f64 - 3.0) * 38.0;
            let ahead_v = (u as f64 - 2.0) * 17.0 - ((v + 1) as f64 - 3.0) * 38.0;
            if v == 20 || (u < 40 && ahead_u.abs() <= ahead_v.abs()) {
                u += 1;
            } else {
                v += 1;
            }
            m.set(u, v, true);
        }
        assert!(junctions(&m).is_empty());
        let inside = Grid::filled(45, 25, 1.0_f32);
        let bs = branches(&m, &inside, &params(5));
        assert_eq!(bs.len(), 1);
        let b = &bs[0];
        assert_walk(b);
        assert_eq!(b.len(), m.count(), "every staircase pixel is walked");
        // monotone in both coordinates, all 4-steps
        let mut p = b.pixels.clone();
        if p[0] != (2, 3) {
            p.reverse();
        }
        assert_eq!((p[0], p[p.len() - 1]), ((2, 3), (40, 20)));
        assert!(p.windows(2).all(|s| s[1].0 >= s[0].0 && s[1].1 >= s[0].1));
        assert!((b.length_px() - (b.len() - 1) as f64).abs() < 1e-12);

        // an 8-connected digital line: diagonal steps, still monotone
        let mut m = Mask::filled(45, 25, false);
        line(&mut m, (40, 2), (3, 22));
        let bs = branches(&m, &inside, &params(5));
        assert_eq!(bs.len(), 1);
        assert_walk(&bs[0]);
        assert_eq!(bs[0].len(), m.count());
        let mut p = bs[0].pixels.clone();
        if p[0] != (40, 2) {
            p.reverse();
        }
        assert!(p.windows(2).all(|s| s[1].0 < s[0].0 && s[1].1 >= s[0].1));
    }

    #[test]
    fn short_components_and_degenerate_inputs() {
        let mut m = Mask::filled(20, 5, false);
        line(&mut m, (1, 1), (4, 1)); // 4 px
        line(&mut m, (8, 3), (18, 3)); // 11 px
        let inside = Grid::filled(20, 5, 1.0_f32);
        let bs = branches(&m, &inside, &params(5));
        assert_eq!(bs.len(), 1);
        assert_eq!(bs[0].len(), 11);
        // wrong-sized distance map: min_excision_px is used; no panic
        let tiny = Grid::filled(1, 1, 100.0_f32);
        assert_eq!(branches(&m, &tiny, &params(1)).len(), 2);
        assert!(branches(&Mask::filled(0, 0, false), &tiny, &params(1)).is_empty());
        assert_eq!(
            longest_branch(&Mask::filled(3, 3, false), &tiny, &params(0)),
            None
        );
        // a huge excision radius clears everything around a junction
        let mut t = Mask::filled(30, 30, false);
        line(&mut t, (0, 15), (29, 15));
        line(&mut t, (15, 15), (15, 29));
        let huge = SkeletonParams {
            min_branch_px: 1,
            excision_scale: 1e12,
            min_excision_px: f64::NAN,
        };
        assert!(branches(&t, &Grid::filled(30, 30, 1.0_f32), &huge).is_empty());
        // a single pixel is a branch of one pixel and zero length
        let mut one = Mask::filled(3, 3, false);
        one.set(1, 1, true);
        let b = longest_branch(&one, &inside, &params(1)).unwrap();
        assert_eq!((b.pixels.clone(), b.length_px()), (vec![(1, 1)], 0.0));
    }

    /// Distance from a point to an arc of a circle (centre `c`, radius `r`, angles `t0..t1`).
    fn dist_to_arc(p: (f64, f64), c: (f64, f64), r: f64, t0: f64, t1: f64) -> f64 {
        let (x, y) = (p.0 - c.0, p.1 - c.1);
        let t = y.atan2(x);
        if (t0..=t1).contains(&t) {
            (x.hypot(y) - r).abs()
        } else {
            let end = |t: f64| (x - r * t.cos()).hypot(y - r * t.sin());
            end(t0).min(end(t1))
        }
    }

    #[test]
    fn curved_band_pipeline_follows_the_centreline() {
        use std::f64::consts::PI;
        let (c, r) = ((110.0, 130.0), 90.0);
        let (t0, t1) = (-5.0 * PI / 6.0, -PI / 6.0);
        let mask = Mask::from_fn(220, 140, |u, v| {
            dist_to_arc((u as f64, v as f64), c, r, t0, t1) <= 7.0
        });
        let skeleton = zhang_suen(&mask);
        let inside = distance_to_background(&mask);
        let bs = branches(&skeleton, &inside, &params(10));
        assert_eq!(
            bs.len(),
            1,
            "{:?}",
            bs.iter().map(Branch::len).collect::<Vec<_>>()
        );
        let b = &bs[0];
        assert_walk(b);
        for &(u, v) in &b.pixels {
            let d = dist_to_arc((u as f64, v as f64), c, r, t0, t1);
            assert!(d <= 1.5, "({u}, {v}) is {d} px off the centreline");
        }
        let arc_len = r * (t1 - t0);
        assert!(
            b.length_px() >= 0.85 * arc_len,
            "{} of {arc_len}",
            b.length_px()
        );
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(48))]

        #[test]
        fn thinned_bands_give_one_ordered_branch(
            r in 30.0..80.0f64,
            t0 in -3.0..0.0f64,
            span in 0.8..2.2f64,
            half_width in 3.0..8.0f64,
        ) {
            let c = (100.0, 100.0);
            let t1 = (t0 + span).min(std::f64::consts::PI);
            let mask = Mask::from_fn(200, 200, |u, v| {
                dist_to_arc((u as f64, v as f64), c, r, t0, t1) <= half_width
            });
            let skeleton = zhang_suen(&mask);
            let inside = distance_to_background(&mask);
            let bs = branches(&skeleton, &inside, &params(10));
            prop_assert_eq!(bs.len(), 1);
            let b = &bs[0];
            assert_walk(b);
            for &(u, v) in &b.pixels {
                let d = dist_to_arc((u as f64, v as f64), c, r, t0, t1);
                prop_assert!(d <= 1.5, "({}, {}) is {} px off", u, v, d);
            }
            prop_assert!(b.length_px() >= r * (t1 - t0) - 6.0 * half_width - 4.0);
        }
    }

    #[test]
    fn extend_ends_reaches_the_end_of_a_thick_bar() {
        // A 9-px-thick horizontal bar from u = 10 to u = 69.
        let mask = Grid::from_fn(80, 30, |u, v| {
            (10..70).contains(&u) && (11..20).contains(&v)
        });
        let skel = crate::thinning::zhang_suen(&mask);
        let (lo, hi) = skel
            .foreground()
            .fold((usize::MAX, 0), |(lo, hi), (u, _)| (lo.min(u), hi.max(u)));
        assert!(lo > 10 && hi < 69, "thinning keeps the ends: {lo}..{hi}");
        let ext = extend_ends(&skel, &mask, 10);
        let (lo2, hi2) = ext
            .foreground()
            .fold((usize::MAX, 0), |(lo, hi), (u, _)| (lo.min(u), hi.max(u)));
        assert_eq!((lo2, hi2), (10, 69));
        // Nothing outside the mask, nothing of the skeleton lost, still one thin line.
        assert!(ext.foreground().all(|(u, v)| *mask.at(u, v)));
        assert!(skel.foreground().all(|(u, v)| *ext.at(u, v)));
        assert!(ext.count() <= skel.count() + (lo - lo2) + (hi2 - hi) + 2);
    }
}
