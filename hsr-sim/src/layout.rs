//! The thesis' scenario matrix (section 5.2): three DLOs × three table textures × six starting
//! configurations, each scene generated reproducibly from a seed.
//!
//! # Geometry
//! A strand is laid out as a planar curve whose curvature `κ(s)` along the arc length follows the
//! configuration (an arc, an S, a meander, a coil, a spiral, an α-loop with one crossing), with
//! random amplitudes and phases from the seed, clamped to the strand's tightest bend radius and
//! integrated in 1-mm steps, so the length is exact. The curve is placed at a random position and
//! heading on the table top (3 cm from the edges) and rejected and redrawn if it leaves the table,
//! touches itself where the configuration has no crossing, or crosses itself where it should not.
//!
//! The strand lies on the table; where it crosses itself or another strand, the later part rests
//! on the earlier one: its centre is lifted by one diameter at the crossing, blended back to the
//! table over [`CROSSING_RAMP_M`] on either side with a raised cosine (whose vertical bend radius,
//! ≥ 6 cm, is never tighter than the strand allows).
//!
//! The tube carries its rigid attachments (thesis 5.2): a drip chamber at its first end and two
//! roller clamps along it, where the tube is held straight. Double-Tube adds a second 0.5 m tube
//! that lies apart from the first.

use nalgebra::{Point3, Vector2, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::scene::{Dlo, DloSpec, Table, STEP_M};

/// The DLOs of the thesis (5.2).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum DloKind {
    /// Cable: 0.8 m, Ø 7.5 mm, grey/white.
    Cable,
    /// Transparent IV tube: 0.8 m, Ø 5 mm, with a drip chamber and two roller clamps.
    Tube,
    /// The tube plus a second 0.5 m tube of the same diameter.
    DoubleTube,
}

impl DloKind {
    /// All, in the thesis' table order.
    pub const ALL: [DloKind; 3] = [DloKind::Cable, DloKind::Tube, DloKind::DoubleTube];

    /// The name used on the command line and in reports.
    pub fn name(self) -> &'static str {
        match self {
            DloKind::Cable => "cable",
            DloKind::Tube => "tube",
            DloKind::DoubleTube => "double-tube",
        }
    }

    /// The name as the thesis writes it.
    pub fn title(self) -> &'static str {
        match self {
            DloKind::Cable => "Cable",
            DloKind::Tube => "Tube",
            DloKind::DoubleTube => "Double-Tube",
        }
    }

    /// Parses [`DloKind::name`].
    pub fn parse(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|k| k.name() == name)
    }

    /// Whether the DLO is transparent.
    pub fn transparent(self) -> bool {
        !matches!(self, DloKind::Cable)
    }

    /// The segmentation prompt of thesis 5.3.
    pub fn prompt(self) -> &'static str {
        match self {
            DloKind::Cable => "white bent string.",
            _ => "transparent intravenous line . medical plastic hose .",
        }
    }
}

/// The table textures of the thesis (5.2).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Texture {
    /// A plain black cotton tablecloth.
    Black,
    /// The table's light-brown wood-grain laminate.
    Wood,
    /// A densely patterned multicoloured tablecloth.
    Tablecloth,
}

impl Texture {
    /// All, in the thesis' table order.
    pub const ALL: [Texture; 3] = [Texture::Black, Texture::Wood, Texture::Tablecloth];

    /// The name used on the command line and in reports.
    pub fn name(self) -> &'static str {
        match self {
            Texture::Black => "black",
            Texture::Wood => "wood",
            Texture::Tablecloth => "tablecloth",
        }
    }

    /// The name as the thesis writes it.
    pub fn title(self) -> &'static str {
        match self {
            Texture::Black => "Black",
            Texture::Wood => "Wood",
            Texture::Tablecloth => "Tablecloth",
        }
    }

    /// Parses [`Texture::name`].
    pub fn parse(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|k| k.name() == name)
    }
}

/// The six starting configurations (Fig. 5.2 shows the coil, the spiral and the crossing).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Layout {
    /// One gentle bend.
    Arc,
    /// Two opposite bends.
    SCurve,
    /// A meander of several bends.
    Wave,
    /// Most of a turn and a bit more of a ring, the end passing inside the start.
    Coil,
    /// An inward spiral of about one and a half turns.
    Spiral,
    /// An α-loop: the strand crosses over itself once.
    Crossing,
}

impl Layout {
    /// All six.
    pub const ALL: [Layout; 6] = [
        Layout::Arc,
        Layout::SCurve,
        Layout::Wave,
        Layout::Coil,
        Layout::Spiral,
        Layout::Crossing,
    ];

    /// The name used on the command line and in reports.
    pub fn name(self) -> &'static str {
        match self {
            Layout::Arc => "arc",
            Layout::SCurve => "s-curve",
            Layout::Wave => "wave",
            Layout::Coil => "coil",
            Layout::Spiral => "spiral",
            Layout::Crossing => "crossing",
        }
    }

    /// Parses [`Layout::name`].
    pub fn parse(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|k| k.name() == name)
    }

    /// Whether the strand crosses itself.
    pub fn crosses(self) -> bool {
        matches!(self, Layout::Crossing)
    }
}

/// What a rigid attachment is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AttachmentKind {
    /// The drip chamber at the tube's first end.
    DripChamber,
    /// A roller clamp on the tube.
    RollerClamp,
}

/// A rigid attachment: a capsule (the points within `radius_m` of the segment `a`–`b`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Attachment {
    /// What it is.
    pub kind: AttachmentKind,
    /// One end of the axis.
    pub a: Point3<f64>,
    /// The other end of the axis.
    pub b: Point3<f64>,
    /// Radius, m.
    pub radius_m: f64,
}

/// Which scene to generate.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct SceneSpec {
    /// The DLO.
    pub kind: DloKind,
    /// The table texture.
    pub texture: Texture,
    /// The starting configuration.
    pub layout: Layout,
    /// The seed of the random choices.
    pub seed: u64,
}

impl SceneSpec {
    /// A short identifier, e.g. `cable-black-coil-s1`.
    pub fn id(&self) -> String {
        format!(
            "{}-{}-{}-s{}",
            self.kind.name(),
            self.texture.name(),
            self.layout.name(),
            self.seed
        )
    }

    /// Parses an identifier written by [`SceneSpec::id`], e.g. `cable-black-s-curve-s1`.
    pub fn parse_id(id: &str) -> Result<SceneSpec, String> {
        let bad = |why: &str| {
            format!("scene `{id}`: {why} (expected <dlo>-<texture>-<layout>-s<seed>, e.g. cable-black-s-curve-s1)")
        };
        let (rest, seed) = id.rsplit_once("-s").ok_or_else(|| bad("no -s<seed>"))?;
        let seed: u64 = seed.parse().map_err(|_| bad("the seed is not a number"))?;
        let kind = DloKind::ALL
            .into_iter()
            .find(|k| rest.starts_with(&format!("{}-", k.name())))
            .ok_or_else(|| bad("unknown DLO (cable, tube, double-tube)"))?;
        let rest = &rest[kind.name().len() + 1..];
        let texture = Texture::ALL
            .into_iter()
            .find(|t| rest.starts_with(&format!("{}-", t.name())))
            .ok_or_else(|| bad("unknown texture (black, wood, tablecloth)"))?;
        let layout = Layout::parse(&rest[texture.name().len() + 1..])
            .ok_or_else(|| bad("unknown layout (arc, s-curve, wave, coil, spiral, crossing)"))?;
        Ok(SceneSpec {
            kind,
            texture,
            layout,
            seed,
        })
    }

    /// The 54 scenes of the thesis' matrix (DLO × texture × configuration), all with `seed`.
    pub fn matrix(seed: u64) -> Vec<SceneSpec> {
        let mut out = Vec::with_capacity(54);
        for kind in DloKind::ALL {
            for texture in Texture::ALL {
                for layout in Layout::ALL {
                    out.push(SceneSpec {
                        kind,
                        texture,
                        layout,
                        seed,
                    });
                }
            }
        }
        out
    }
}

/// A generated scene.
#[derive(Debug, Clone, PartialEq)]
pub struct Scene {
    /// What was asked for.
    pub spec: SceneSpec,
    /// The table.
    pub table: Table,
    /// The strands; the first is the main DLO (the 0.8 m cable or tube).
    pub strands: Vec<Dlo>,
    /// Rigid attachments (tubes only).
    pub attachments: Vec<Attachment>,
}

/// Length over which a strand resting on another returns to the table, m.
pub const CROSSING_RAMP_M: f64 = 0.05;

/// Length of the second tube of Double-Tube, m (thesis 5.2).
pub const SECOND_TUBE_M: f64 = 0.5;

/// Distance kept from the table edges, m.
const EDGE_MARGIN_M: f64 = 0.03;

/// Drip chamber: length and radius, m.
const DRIP_CHAMBER: (f64, f64) = (0.07, 0.009);

/// Roller clamp: length and radius, m.
const ROLLER_CLAMP: (f64, f64) = (0.045, 0.009);

impl Scene {
    /// Generates the scene of `spec` on the thesis' table. Deterministic for a spec.
    pub fn generate(spec: SceneSpec) -> Scene {
        let table = Table::default();
        let mut rng = ChaCha8Rng::seed_from_u64(
            spec.seed
                .wrapping_mul(0x9E37_79B9_7F4A_7C15)
                .wrapping_add(((spec.kind as u64) << 16) | ((spec.layout as u64) << 8)),
        );
        let main_spec = match spec.kind {
            DloKind::Cable => DloSpec::cable(),
            _ => DloSpec::tube(),
        };
        let rigid: Vec<(f64, f64, AttachmentKind)> = if spec.kind.transparent() {
            let c1 = rng.random_range(0.25..0.35) * main_spec.length_m;
            let c2 = rng.random_range(0.55..0.65) * main_spec.length_m;
            let h = ROLLER_CLAMP.0 / 2.0 + 0.005;
            vec![
                (c1 - h, c1 + h, AttachmentKind::RollerClamp),
                (c2 - h, c2 + h, AttachmentKind::RollerClamp),
            ]
        } else {
            Vec::new()
        };
        let ranges: Vec<(f64, f64)> = rigid.iter().map(|r| (r.0, r.1)).collect();
        let main = lay_out_strand(
            &main_spec,
            spec.layout,
            &table,
            &ranges,
            &[],
            spec.kind.transparent(),
            &mut rng,
        );
        let mut planar = vec![main];
        if spec.kind == DloKind::DoubleTube {
            let second_spec = DloSpec {
                length_m: SECOND_TUBE_M,
                ..DloSpec::tube()
            };
            let layout = if rng.random_bool(0.5) {
                Layout::Arc
            } else {
                Layout::Wave
            };
            let second =
                lay_out_strand(&second_spec, layout, &table, &[], &planar, false, &mut rng);
            planar.push(second);
        }
        let diameters: Vec<f64> = planar
            .iter()
            .enumerate()
            .map(|(i, _)| {
                if i == 0 {
                    main_spec.diameter_m
                } else {
                    DloSpec::tube().diameter_m
                }
            })
            .collect();
        let strands = rest_on_table(&planar, &diameters, &table);
        let mut attachments = Vec::new();
        if spec.kind.transparent() {
            let c = &strands[0].centreline;
            let t0 = (c[1] - c[0]).normalize();
            let (len, r) = DRIP_CHAMBER;
            let lift = Vector3::new(0.0, 0.0, r - strands[0].radius_m());
            attachments.push(Attachment {
                kind: AttachmentKind::DripChamber,
                a: c[0] - t0 * (len + 0.004) + lift,
                b: c[0] - t0 * 0.004 + lift,
                radius_m: r,
            });
            for (s0, s1, kind) in &rigid {
                let (len, r) = ROLLER_CLAMP;
                let mid = ((s0 + s1) / 2.0 / STEP_M).round() as usize;
                let mid = mid.min(c.len() - 2);
                let t = (c[mid + 1] - c[mid]).normalize();
                let lift = Vector3::new(0.0, 0.0, r - strands[0].radius_m());
                attachments.push(Attachment {
                    kind: *kind,
                    a: c[mid] - t * (len / 2.0) + lift,
                    b: c[mid] + t * (len / 2.0) + lift,
                    radius_m: r,
                });
            }
        }
        Scene {
            spec,
            table,
            strands,
            attachments,
        }
    }

    /// The main strand (the 0.8 m cable or tube).
    pub fn main_strand(&self) -> &Dlo {
        &self.strands[0]
    }
}

/// The curvature profile of a configuration, drawn from `rng`.
struct Profile {
    layout: Layout,
    length: f64,
    a: [f64; 6],
}

impl Profile {
    fn draw(layout: Layout, length: f64, rng: &mut ChaCha8Rng) -> Self {
        let sign = if rng.random_bool(0.5) { 1.0 } else { -1.0 };
        let a = match layout {
            Layout::Arc => [
                sign * rng.random_range(1.8..3.2) / length,
                rng.random_range(-1.5..1.5),
                rng.random_range(0.0..std::f64::consts::TAU),
                0.0,
                0.0,
                0.0,
            ],
            Layout::SCurve => [
                sign * rng.random_range(7.0..10.0),
                rng.random_range(-0.3..0.3),
                rng.random_range(-1.0..1.0),
                0.0,
                0.0,
                0.0,
            ],
            Layout::Wave => [
                rng.random_range(-4.0..4.0),
                rng.random_range(0.6..1.6),
                rng.random_range(-9.0..9.0),
                rng.random_range(0.6..1.6),
                rng.random_range(-4.5..4.5),
                rng.random_range(0.0..std::f64::consts::TAU),
            ],
            Layout::Coil => {
                let r0 = rng.random_range(0.10..0.12);
                [sign, r0, r0 - rng.random_range(0.025..0.035), 0.0, 0.0, 0.0]
            }
            Layout::Spiral => [
                sign,
                rng.random_range(0.12..0.14),
                rng.random_range(0.048..0.056),
                0.0,
                0.0,
                0.0,
            ],
            Layout::Crossing => {
                let r = rng.random_range(0.055..0.075);
                let turn = std::f64::consts::TAU - rng.random_range(0.5..1.1);
                let loop_len = turn * r;
                let lead = rng.random_range(0.3..0.7) * (length - loop_len);
                [
                    sign,
                    r,
                    lead,
                    lead + loop_len,
                    rng.random_range(-1.0..1.0),
                    0.0,
                ]
            }
        };
        Profile { layout, length, a }
    }

    fn kappa(&self, s: f64) -> f64 {
        let a = &self.a;
        let l = self.length;
        use std::f64::consts::PI;
        match self.layout {
            Layout::Arc => a[0] + a[1] * (2.0 * PI * s / l + a[2]).sin(),
            Layout::SCurve => a[0] * (2.0 * PI * s / l + a[1]).sin() + a[2],
            Layout::Wave => {
                a[0] + a[2] * (a[1] * PI * s / l).sin()
                    + a[4] * (2.0 * a[3] * PI * s / l + a[5]).sin()
            }
            Layout::Coil | Layout::Spiral => a[0] / (a[1] + (a[2] - a[1]) * s / l),
            Layout::Crossing => {
                if s >= a[2] && s <= a[3] {
                    a[0] / a[1]
                } else {
                    a[4]
                }
            }
        }
    }
}

/// Lays out one planar strand (z = 0 for now) of `spec` in `layout`, straight over `rigid` arc
/// ranges, at least 2.5 cm away from the strands in `avoid`, and — when `chamber` — with room for
/// the drip chamber before its first end. Rejection-sampled; the last resort is a plain arc.
fn lay_out_strand(
    spec: &DloSpec,
    layout: Layout,
    table: &Table,
    rigid: &[(f64, f64)],
    avoid: &[Vec<Vector2<f64>>],
    chamber: bool,
    rng: &mut ChaCha8Rng,
) -> Vec<Vector2<f64>> {
    let n = (spec.length_m / STEP_M).round() as usize + 1;
    let kappa_max = 1.0 / spec.min_bend_radius_m;
    let room = table.side_m / 2.0 - EDGE_MARGIN_M;
    for _attempt in 0..5_000 {
        let profile = Profile::draw(layout, spec.length_m, rng);
        let mut heading = rng.random_range(0.0..std::f64::consts::TAU);
        let mut p = Vector2::zeros();
        let mut pts = Vec::with_capacity(n);
        pts.push(p);
        for i in 1..n {
            let s = (i as f64 - 0.5) * STEP_M;
            let kappa = if rigid.iter().any(|&(a, b)| s >= a && s <= b) {
                0.0
            } else {
                profile.kappa(s).clamp(-kappa_max, kappa_max)
            };
            heading += kappa * STEP_M;
            p += Vector2::new(heading.cos(), heading.sin()) * STEP_M;
            pts.push(p);
        }
        let mut extent = pts.clone();
        if chamber {
            let t0 = (pts[1] - pts[0]).normalize();
            extent.push(pts[0] - t0 * (DRIP_CHAMBER.0 + 0.01));
        }
        let (mut lo, mut hi) = (extent[0], extent[0]);
        for q in &extent {
            lo = lo.inf(q);
            hi = hi.sup(q);
        }
        let size = hi - lo;
        if size.x > 2.0 * room || size.y > 2.0 * room {
            continue;
        }
        // A random place on the table where the whole strand fits.
        let centre = table.centre
            + Vector2::new(
                rng.random_range(-1.0..=1.0) * (room - size.x / 2.0),
                rng.random_range(-1.0..=1.0) * (room - size.y / 2.0),
            );
        let shift = centre - (lo + hi) / 2.0;
        for q in &mut pts {
            *q += shift;
        }
        let ok = if layout.crosses() {
            crossing_ok(&pts, spec.diameter_m)
        } else {
            !self_touches(&pts, spec.diameter_m * 3.0, None)
        };
        let apart = avoid.iter().all(|other| min_distance(&pts, other) >= 0.025);
        if ok && apart {
            return pts;
        }
    }
    crate::scene::arc(spec.length_m, table, n)
}

fn min_distance(a: &[Vector2<f64>], b: &[Vector2<f64>]) -> f64 {
    let mut best = f64::INFINITY;
    for p in a.iter().step_by(4) {
        for q in b.iter().step_by(4) {
            best = best.min((p - q).norm());
        }
    }
    best
}

/// Whether two points more than `4·gap` apart along the curve come closer than `gap`; points
/// within `exempt` (a sample index and a radius in samples) are ignored.
fn self_touches(pts: &[Vector2<f64>], gap: f64, exempt: Option<(&[usize], usize)>) -> bool {
    let skip = ((gap * 4.0) / STEP_M).ceil() as usize;
    let stride = 5;
    let near_exempt =
        |i: usize| exempt.is_some_and(|(centres, r)| centres.iter().any(|&c| i.abs_diff(c) <= r));
    for i in (0..pts.len()).step_by(stride) {
        for j in ((i + skip)..pts.len()).step_by(stride) {
            if (pts[i] - pts[j]).norm() < gap && !(near_exempt(i) && near_exempt(j)) {
                return true;
            }
        }
    }
    false
}

/// Proper intersections of the polyline with itself, as (i, j, angle) of the segments (i < j).
fn self_crossings(pts: &[Vector2<f64>]) -> Vec<(usize, usize, f64)> {
    let stride = 3;
    let segs: Vec<usize> = (0..pts.len().saturating_sub(stride))
        .step_by(stride)
        .collect();
    let mut out = Vec::new();
    for (ai, &i) in segs.iter().enumerate() {
        let (p, p2) = (pts[i], pts[i + stride]);
        for &j in segs.iter().skip(ai + 2) {
            let (q, q2) = (pts[j], pts[j + stride]);
            let r = p2 - p;
            let s = q2 - q;
            let denom = r.perp(&s);
            if denom.abs() < 1e-15 {
                continue;
            }
            let t = (q - p).perp(&s) / denom;
            let u = (q - p).perp(&r) / denom;
            if (0.0..1.0).contains(&t) && (0.0..1.0).contains(&u) {
                let angle = (r.dot(&s) / (r.norm() * s.norm())).clamp(-1.0, 1.0).acos();
                out.push((i, j, angle.min(std::f64::consts::PI - angle)));
            }
        }
    }
    out
}

/// The α-loop: exactly one crossing, at 35° or more, and no other contact.
fn crossing_ok(pts: &[Vector2<f64>], diameter: f64) -> bool {
    let crossings = self_crossings(pts);
    let [(i, j, angle)] = crossings[..] else {
        return false;
    };
    if angle < 35f64.to_radians() {
        return false;
    }
    let window = (CROSSING_RAMP_M / STEP_M) as usize;
    !self_touches(pts, diameter * 3.0, Some((&[i, j], window)))
}

/// Puts the planar strands on the table top: each point's centre one radius above the top, lifted
/// by the diameter below it where it lies on an earlier part of any strand (see the module docs).
fn rest_on_table(planar: &[Vec<Vector2<f64>>], diameters: &[f64], table: &Table) -> Vec<Dlo> {
    let ramp = (CROSSING_RAMP_M / STEP_M).round() as isize;
    let mut done: Vec<Dlo> = Vec::new();
    for (k, pts) in planar.iter().enumerate() {
        let d = diameters[k];
        let base = table.height_m + d / 2.0;
        // Where this strand lies on something laid down before it: the lift needed there.
        let mut need = vec![0.0f64; pts.len()];
        for (i, p) in pts.iter().enumerate() {
            for q in &pts[..i.saturating_sub(ramp as usize * 2)] {
                if (p - q).norm() < d {
                    need[i] = need[i].max(d);
                }
            }
            for other in &done {
                for q in &other.centreline {
                    if (p - q.xy().coords).norm() < (d + other.diameter_m) / 2.0 {
                        need[i] = need[i].max(q.z - table.height_m + other.radius_m());
                    }
                }
            }
        }
        let lifted: Vec<f64> = (0..pts.len() as isize)
            .map(|i| {
                let mut z = 0.0f64;
                for di in -ramp..=ramp {
                    let j = i + di;
                    if j < 0 || j >= pts.len() as isize {
                        continue;
                    }
                    let h = need[j as usize];
                    if h > 0.0 {
                        let x = di as f64 / ramp as f64;
                        let w = 0.5 * (1.0 + (std::f64::consts::PI * x).cos());
                        z = z.max(h * w);
                    }
                }
                z
            })
            .collect();
        done.push(Dlo {
            centreline: pts
                .iter()
                .zip(&lifted)
                .map(|(p, z)| Point3::new(p.x, p.y, base + z))
                .collect(),
            diameter_m: d,
        });
    }
    done
}

#[cfg(test)]
mod tests {
    use super::*;

    fn planar_crossings(d: &Dlo) -> usize {
        let pts: Vec<Vector2<f64>> = d.centreline.iter().map(|p| p.xy().coords).collect();
        self_crossings(&pts).len()
    }

    #[test]
    fn every_scene_is_reproducible_and_lies_on_the_table() {
        for spec in SceneSpec::matrix(1) {
            let scene = Scene::generate(spec);
            assert_eq!(scene, Scene::generate(spec), "{}", spec.id());
            let main = scene.main_strand();
            assert!((main.length_m() - 0.8).abs() < 0.003, "{}", spec.id());
            for strand in &scene.strands {
                for p in &strand.centreline {
                    assert!(scene.table.contains(p.x, p.y), "{}: {p:?}", spec.id());
                    assert!(p.z >= scene.table.height_m + strand.radius_m() - 1e-12);
                }
            }
            let expected_strands = if spec.kind == DloKind::DoubleTube {
                2
            } else {
                1
            };
            assert_eq!(scene.strands.len(), expected_strands, "{}", spec.id());
            if expected_strands == 2 {
                assert!((scene.strands[1].length_m() - SECOND_TUBE_M).abs() < 0.003);
            }
            let crossings = planar_crossings(main);
            if spec.layout == Layout::Crossing {
                assert_eq!(crossings, 1, "{}", spec.id());
            } else {
                assert_eq!(crossings, 0, "{}", spec.id());
            }
            // Attachments sit on the table, tubes only.
            assert_eq!(
                scene.attachments.len(),
                if spec.kind.transparent() { 3 } else { 0 }
            );
            for a in &scene.attachments {
                for e in [a.a, a.b] {
                    assert!(scene.table.contains(e.x, e.y), "{}", spec.id());
                    assert!((e.z - a.radius_m - scene.table.height_m).abs() < 1e-9);
                }
            }
        }
        assert_ne!(
            Scene::generate(SceneSpec::matrix(1)[0]),
            Scene::generate(SceneSpec::matrix(2)[0])
        );
    }

    #[test]
    fn bends_respect_the_bend_radius_and_crossings_rest_on_top() {
        for spec in SceneSpec::matrix(3) {
            let scene = Scene::generate(spec);
            let main = scene.main_strand();
            let r_min = if spec.kind == DloKind::Cable {
                DloSpec::cable().min_bend_radius_m
            } else {
                DloSpec::tube().min_bend_radius_m
            };
            let c = &main.centreline;
            for i in 1..c.len() - 1 {
                let a = c[i] - c[i - 1];
                let b = c[i + 1] - c[i];
                let kappa = a.normalize().cross(&b.normalize()).norm() / STEP_M;
                assert!(kappa <= 1.0 / r_min + 1.0, "{} at {i}: {kappa}", spec.id());
            }
            // No two parts of the strand interpenetrate: points whose plan positions are closer
            // than a diameter are a diameter apart in height (the upper rests on the lower).
            let d = main.diameter_m;
            for i in (0..c.len()).step_by(3) {
                for j in ((i + 60)..c.len()).step_by(3) {
                    if (c[i].xy() - c[j].xy()).norm() < 0.5 * d {
                        assert!(
                            (c[i].z - c[j].z).abs() > 0.9 * d,
                            "{}: {i} and {j} interpenetrate",
                            spec.id()
                        );
                    }
                }
            }
            if spec.layout == Layout::Crossing {
                let top = c.iter().map(|p| p.z).fold(f64::MIN, f64::max);
                assert!((top - (scene.table.height_m + 1.5 * d)).abs() < 1e-6);
            }
        }
    }

    #[test]
    fn scene_ids_round_trip() {
        for spec in SceneSpec::matrix(17) {
            assert_eq!(SceneSpec::parse_id(&spec.id()), Ok(spec));
        }
        let e = SceneSpec::parse_id("rope-black-arc-s1").unwrap_err();
        assert!(e.contains("unknown DLO"), "{e}");
        assert!(SceneSpec::parse_id("cable-black-arc").is_err());
        assert!(SceneSpec::parse_id("cable-black-loop-s2")
            .unwrap_err()
            .contains("layout"));
    }

    #[test]
    fn names_round_trip() {
        for k in DloKind::ALL {
            assert_eq!(DloKind::parse(k.name()), Some(k));
        }
        for t in Texture::ALL {
            assert_eq!(Texture::parse(t.name()), Some(t));
        }
        for l in Layout::ALL {
            assert_eq!(Layout::parse(l.name()), Some(l));
        }
        assert_eq!(SceneSpec::matrix(1).len(), 54);
        assert_eq!(DloKind::parse("rope"), None);
    }
}
