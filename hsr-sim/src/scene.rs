//! The table and the DLO lying on it.

use nalgebra::{Point3, Vector2};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// An Ikea Lack table: 0.55 × 0.55 m, top at 0.45 m, centred at `centre` (x, y) in `map`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Table {
    /// Centre of the top (x, y), m.
    pub centre: Vector2<f64>,
    /// Side length, m.
    pub side_m: f64,
    /// Height of the top, m.
    pub height_m: f64,
}

impl Default for Table {
    /// The thesis' table (5.2), its centre 0.6 m in front of the base (`map` origin), so that the
    /// 0.43 m base stands about 0.1 m from the near edge.
    fn default() -> Self {
        Self {
            centre: Vector2::new(0.6, 0.0),
            side_m: 0.55,
            height_m: 0.45,
        }
    }
}

impl Table {
    /// Whether (x, y) lies on the table top.
    pub fn contains(&self, x: f64, y: f64) -> bool {
        let h = self.side_m / 2.0;
        (x - self.centre.x).abs() <= h && (y - self.centre.y).abs() <= h
    }
}

/// What kind of DLO to lay out.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DloSpec {
    /// Length, m.
    pub length_m: f64,
    /// Diameter, m.
    pub diameter_m: f64,
    /// Tightest bend radius of the centreline, m.
    pub min_bend_radius_m: f64,
}

impl DloSpec {
    /// The thesis' cable: 0.8 m, Ø 7.5 mm.
    pub fn cable() -> Self {
        Self {
            length_m: 0.8,
            diameter_m: 0.0075,
            min_bend_radius_m: 0.04,
        }
    }

    /// The thesis' tube: 0.8 m, Ø 5 mm.
    pub fn tube() -> Self {
        Self {
            length_m: 0.8,
            diameter_m: 0.005,
            min_bend_radius_m: 0.03,
        }
    }
}

/// A DLO lying on the table: its centreline sampled every millimetre.
#[derive(Debug, Clone, PartialEq)]
pub struct Dlo {
    /// Centreline points, 1 mm apart, m.
    pub centreline: Vec<Point3<f64>>,
    /// Diameter, m.
    pub diameter_m: f64,
}

impl Dlo {
    /// Radius, m.
    pub fn radius_m(&self) -> f64 {
        self.diameter_m / 2.0
    }

    /// Polyline length, m.
    pub fn length_m(&self) -> f64 {
        self.centreline
            .windows(2)
            .map(|w| (w[1] - w[0]).norm())
            .sum()
    }
}

/// Arc-length step of the generated centreline, m.
pub const STEP_M: f64 = 0.001;

/// Lays out a DLO on `table` from `seed`: a smooth planar curve whose curvature is a sum of a few
/// random sinusoids in arc length, bounded by the bend radius, that stays 3 cm inside the table
/// edge and does not touch itself. Rejection-sampled; deterministic for a seed.
pub fn generate_dlo(spec: &DloSpec, table: &Table, seed: u64) -> Dlo {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let n = (spec.length_m / STEP_M).round() as usize + 1;
    let kappa_max = 1.0 / spec.min_bend_radius_m;
    let z = table.height_m + spec.diameter_m / 2.0;
    let margin = 0.03;
    let mut best: Option<Vec<Vector2<f64>>> = None;
    for _attempt in 0..10_000 {
        // Curvature profile.
        let terms: Vec<(f64, f64, f64)> = (0..3)
            .map(|k| {
                let freq = (k + 1) as f64 * std::f64::consts::PI / spec.length_m
                    * rng.random_range(0.6..1.6);
                let amp = rng.random_range(-1.0..1.0) * 9.0 / (k + 1) as f64;
                let phase = rng.random_range(0.0..std::f64::consts::TAU);
                (freq, amp, phase)
            })
            .collect();
        let bias = rng.random_range(-4.0..4.0);
        let mut heading = rng.random_range(0.0..std::f64::consts::TAU);
        let mut p = Vector2::zeros();
        let mut pts = Vec::with_capacity(n);
        pts.push(p);
        for i in 1..n {
            let s = i as f64 * STEP_M;
            let kappa: f64 = (bias
                + terms
                    .iter()
                    .map(|(f, a, ph)| a * (f * s + ph).sin())
                    .sum::<f64>())
            .clamp(-kappa_max, kappa_max);
            heading += kappa * STEP_M;
            p += Vector2::new(heading.cos(), heading.sin()) * STEP_M;
            pts.push(p);
        }
        // Fit inside the table: centre the bounding box.
        let (mut lo, mut hi) = (pts[0], pts[0]);
        for q in &pts {
            lo = lo.inf(q);
            hi = hi.sup(q);
        }
        let size = hi - lo;
        let room = table.side_m - 2.0 * margin;
        if size.x > room || size.y > room {
            continue;
        }
        let shift = table.centre - (lo + hi) / 2.0;
        for q in &mut pts {
            *q += shift;
        }
        if self_touches(&pts, spec.diameter_m * 3.0) {
            continue;
        }
        best = Some(pts);
        break;
    }
    // The layout always succeeds within a few hundred attempts for the shipped specs; fall back to
    // an arc if it did not.
    let pts = best.unwrap_or_else(|| arc(spec.length_m, table, n));
    Dlo {
        centreline: pts.iter().map(|q| Point3::new(q.x, q.y, z)).collect(),
        diameter_m: spec.diameter_m,
    }
}

/// A half circle of `length` about the table centre, `n` points: the last resort of a layout.
pub(crate) fn arc(length: f64, table: &Table, n: usize) -> Vec<Vector2<f64>> {
    let r = length / std::f64::consts::PI;
    (0..n)
        .map(|i| {
            let a = std::f64::consts::PI * i as f64 / (n - 1) as f64;
            table.centre + Vector2::new(-r * a.cos(), r * a.sin() - r / 2.0)
        })
        .collect()
}

/// Whether two points more than `gap`·π apart along the curve come closer than `gap`.
fn self_touches(pts: &[Vector2<f64>], gap: f64) -> bool {
    let skip = ((gap * 4.0) / STEP_M).ceil() as usize;
    let stride = 5;
    for i in (0..pts.len()).step_by(stride) {
        for j in ((i + skip)..pts.len()).step_by(stride) {
            if (pts[i] - pts[j]).norm() < gap {
                return true;
            }
        }
    }
    false
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dlo_has_its_length_lies_on_the_table_and_is_reproducible() {
        let t = Table::default();
        for seed in 0..5 {
            let d = generate_dlo(&DloSpec::cable(), &t, seed);
            assert!((d.length_m() - 0.8).abs() < 0.002, "{}", d.length_m());
            for p in &d.centreline {
                assert!(t.contains(p.x, p.y));
                assert!((p.z - 0.45 - 0.00375).abs() < 1e-12);
            }
            assert_eq!(d, generate_dlo(&DloSpec::cable(), &t, seed));
        }
        assert_ne!(
            generate_dlo(&DloSpec::cable(), &t, 1),
            generate_dlo(&DloSpec::cable(), &t, 2)
        );
    }

    #[test]
    fn bends_are_no_tighter_than_the_spec() {
        let spec = DloSpec::tube();
        let d = generate_dlo(&spec, &Table::default(), 7);
        let c = &d.centreline;
        for i in 1..c.len() - 1 {
            let a = (c[i] - c[i - 1]).normalize();
            let b = (c[i + 1] - c[i]).normalize();
            let kappa = a.cross(&b).norm() / STEP_M;
            assert!(kappa <= 1.0 / spec.min_bend_radius_m + 1e-6);
        }
    }
}
