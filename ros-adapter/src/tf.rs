//! A small TF buffer: the transforms of `/tf` and `/tf_static`, looked up through chains at a
//! stamp.
//!
//! rosrust has no TF library, and the adapter needs little of one: `map → camera` and
//! `map → palm` at an image's stamp. TF is a forest: every frame has at most one parent, and
//! each edge (`parent_from_child`) is either static (valid at all times) or a time series.
//! [`TfBuffer::lookup`] walks both frames up to their common ancestor and composes the edges,
//! each taken at the stamp: a dynamic edge is interpolated between the two samples around the
//! stamp (translation linearly, rotation by slerp). It never extrapolates: a stamp before the
//! first or after the last sample of an edge is refused ([`TfError::Extrapolation`]; the
//! caller waits for TF to catch up and gives up after its own timeout), and a stamp whose
//! nearest samples are farther than `max_age_ns` away is stale ([`TfError::Stale`]: TF
//! stopped or has a gap). The buffer keeps `cache_ns` of history per edge.
//!
//! Stamps are ROS times in nanoseconds. The module is pure: no ROS, no I/O.
//!
//! ```
//! use nalgebra::{Isometry3, Translation3, UnitQuaternion};
//! use ros_adapter::tf::TfBuffer;
//!
//! let mut tf = TfBuffer::new(10_000_000_000);
//! let at = |x: f64| Isometry3::from_parts(Translation3::new(x, 0.0, 0.0), UnitQuaternion::identity());
//! tf.insert("map", "base", 0, at(0.0), false).unwrap();
//! tf.insert("map", "base", 100, at(1.0), false).unwrap();
//! tf.insert("base", "camera", 0, at(0.5), true).unwrap();
//! let map_from_camera = tf.lookup("map", "camera", 50, 100).unwrap();
//! assert!((map_from_camera.translation.x - 1.0).abs() < 1e-12);
//! assert!(tf.lookup("map", "camera", 101, 100).is_err()); // no extrapolation
//! ```

use std::collections::{HashMap, VecDeque};

use dlo_core::pose::slerp;
use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion};

/// How far from 1 a quaternion's norm may be (TF publishers normalise in `f64`).
const UNIT_TOLERANCE: f64 = 1e-6;

/// Most frames from a frame up to its root (a longer walk is a cycle in the data).
const MAX_DEPTH: usize = 64;

/// A lookup failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TfError {
    /// No transform has named the frame yet: check the frame name in `[ros]` and that its
    /// publisher runs.
    #[error("TF has no frame `{frame}`")]
    UnknownFrame {
        /// The frame.
        frame: String,
    },
    /// The two frames are in different TF trees (a missing link between them).
    #[error("TF does not connect `{target}` and `{source_frame}`")]
    NotConnected {
        /// The target frame.
        target: String,
        /// The source frame.
        source_frame: String,
    },
    /// The stamp lies outside the samples of an edge: TF has not reached it yet (wait) or it
    /// is older than the cache.
    #[error("TF `{parent}` → `{child}`: stamp {stamp_ns} ns outside the samples [{first_ns}, {last_ns}] (no extrapolation)")]
    Extrapolation {
        /// The edge's parent.
        parent: String,
        /// The edge's child.
        child: String,
        /// The stamp asked for.
        stamp_ns: i64,
        /// The first sample.
        first_ns: i64,
        /// The last sample.
        last_ns: i64,
    },
    /// The nearest samples of an edge are farther from the stamp than the maximum age: TF has
    /// a gap there.
    #[error("TF `{parent}` → `{child}`: the nearest samples are {gap_ns} ns from stamp {stamp_ns} ns (more than {max_age_ns} ns)")]
    Stale {
        /// The edge's parent.
        parent: String,
        /// The edge's child.
        child: String,
        /// The stamp asked for.
        stamp_ns: i64,
        /// The larger distance from the stamp to a sample used.
        gap_ns: i64,
        /// The limit.
        max_age_ns: i64,
    },
    /// The parents of a frame form a cycle (bad TF data).
    #[error("TF frames above `{frame}` form a cycle")]
    Cycle {
        /// Where the walk started.
        frame: String,
    },
}

/// A transform was refused by [`TfBuffer::insert`].
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TfInsertError {
    /// A frame id is empty, or the transform links a frame to itself.
    #[error("TF transform `{parent}` → `{child}`: frame ids must be non-empty and differ")]
    Frames {
        /// The parent frame id.
        parent: String,
        /// The child frame id.
        child: String,
    },
    /// The translation or rotation holds NaN or infinity, or the rotation is not a unit
    /// quaternion.
    #[error("TF transform `{parent}` → `{child}`: {reason}")]
    Value {
        /// The parent frame id.
        parent: String,
        /// The child frame id.
        child: String,
        /// What is wrong.
        reason: &'static str,
    },
}

/// An edge of the forest: `parent_from_child`, static or sampled.
#[derive(Debug, Clone)]
struct Edge {
    parent: String,
    samples: Samples,
}

#[derive(Debug, Clone)]
enum Samples {
    Static(Isometry3<f64>),
    /// Sorted by stamp, unique stamps.
    Dynamic(VecDeque<(i64, Isometry3<f64>)>),
}

/// The transforms received, by child frame.
#[derive(Debug, Clone)]
pub struct TfBuffer {
    edges: HashMap<String, Edge>,
    cache_ns: i64,
}

/// A transform from plain numbers, checked: finite, unit quaternion `[x, y, z, w]`.
pub fn isometry(
    translation: [f64; 3],
    rotation_xyzw: [f64; 4],
) -> Result<Isometry3<f64>, &'static str> {
    if !translation
        .iter()
        .chain(&rotation_xyzw)
        .all(|v| v.is_finite())
    {
        return Err("not finite");
    }
    let [x, y, z, w] = rotation_xyzw;
    let q = Quaternion::new(w, x, y, z);
    if (q.norm() - 1.0).abs() > UNIT_TOLERANCE {
        return Err("rotation is not a unit quaternion");
    }
    Ok(Isometry3::from_parts(
        Translation3::new(translation[0], translation[1], translation[2]),
        UnitQuaternion::new_normalize(q),
    ))
}

/// `a` and `b` blended by `s` in [0, 1]: translation linearly, rotation by the method's slerp
/// (`dlo_core::pose::slerp`, the shorter arc, stable for nearly equal rotations).
fn interpolate(a: &Isometry3<f64>, b: &Isometry3<f64>, s: f64) -> Isometry3<f64> {
    let t = a.translation.vector.lerp(&b.translation.vector, s);
    Isometry3::from_parts(Translation3::from(t), slerp(&a.rotation, &b.rotation, s))
}

impl TfBuffer {
    /// An empty buffer keeping `cache_ns` of history per dynamic edge.
    pub fn new(cache_ns: i64) -> Self {
        TfBuffer {
            edges: HashMap::new(),
            cache_ns,
        }
    }

    /// Adds `parent_from_child` at `stamp_ns` (ignored for a static one). A new parent for a
    /// child replaces its edge; a sample at a stamp already held replaces it; samples older
    /// than the cache before the newest are dropped.
    pub fn insert(
        &mut self,
        parent: &str,
        child: &str,
        stamp_ns: i64,
        parent_from_child: Isometry3<f64>,
        is_static: bool,
    ) -> Result<(), TfInsertError> {
        let parent = parent.trim_start_matches('/');
        let child = child.trim_start_matches('/');
        if parent.is_empty() || child.is_empty() || parent == child {
            return Err(TfInsertError::Frames {
                parent: parent.into(),
                child: child.into(),
            });
        }
        let iso = parent_from_child;
        let edge = self.edges.entry(child.to_string()).or_insert_with(|| Edge {
            parent: parent.to_string(),
            samples: Samples::Dynamic(VecDeque::new()),
        });
        if edge.parent != parent {
            edge.parent = parent.to_string();
            edge.samples = Samples::Dynamic(VecDeque::new());
        }
        if is_static {
            edge.samples = Samples::Static(iso);
            return Ok(());
        }
        if let Samples::Static(_) = edge.samples {
            edge.samples = Samples::Dynamic(VecDeque::new());
        }
        if let Samples::Dynamic(samples) = &mut edge.samples {
            match samples.binary_search_by_key(&stamp_ns, |(s, _)| *s) {
                Ok(i) => samples[i].1 = iso,
                Err(i) => samples.insert(i, (stamp_ns, iso)),
            }
            let newest = samples.back().map_or(stamp_ns, |(s, _)| *s);
            while samples
                .front()
                .is_some_and(|(s, _)| newest.saturating_sub(*s) > self.cache_ns)
            {
                samples.pop_front();
            }
        }
        Ok(())
    }

    /// Adds a transform given as plain numbers, checked ([`isometry`]).
    pub fn insert_raw(
        &mut self,
        parent: &str,
        child: &str,
        stamp_ns: i64,
        translation: [f64; 3],
        rotation_xyzw: [f64; 4],
        is_static: bool,
    ) -> Result<(), TfInsertError> {
        let iso = isometry(translation, rotation_xyzw).map_err(|reason| TfInsertError::Value {
            parent: parent.into(),
            child: child.into(),
            reason,
        })?;
        self.insert(parent, child, stamp_ns, iso, is_static)
    }

    /// The frames from `frame` up to its root, with `root_from_frame`'s edges in order
    /// (child first).
    fn chain<'a>(&'a self, frame: &'a str) -> Result<Vec<(&'a str, &'a Edge)>, TfError> {
        let mut chain = Vec::new();
        let mut at = frame;
        while let Some(edge) = self.edges.get(at) {
            if chain.len() == MAX_DEPTH {
                return Err(TfError::Cycle {
                    frame: frame.into(),
                });
            }
            chain.push((at, edge));
            at = &edge.parent;
        }
        Ok(chain)
    }

    /// Whether any transform names `frame` (as child or parent).
    pub fn knows(&self, frame: &str) -> bool {
        self.edges.contains_key(frame) || self.edges.values().any(|e| e.parent == frame)
    }

    /// `parent_from_child` of one edge at `stamp_ns`.
    fn edge_at(
        child: &str,
        edge: &Edge,
        stamp_ns: i64,
        max_age_ns: i64,
    ) -> Result<Isometry3<f64>, TfError> {
        let samples = match &edge.samples {
            Samples::Static(iso) => return Ok(*iso),
            Samples::Dynamic(samples) => samples,
        };
        let names = || (edge.parent.clone(), child.to_string());
        let (first, last) = match (samples.front(), samples.back()) {
            (Some(f), Some(l)) => (f.0, l.0),
            _ => {
                return Err(TfError::UnknownFrame {
                    frame: child.into(),
                })
            }
        };
        if stamp_ns < first || stamp_ns > last {
            let (parent, child) = names();
            return Err(TfError::Extrapolation {
                parent,
                child,
                stamp_ns,
                first_ns: first,
                last_ns: last,
            });
        }
        let i = match samples.binary_search_by_key(&stamp_ns, |(s, _)| *s) {
            Ok(i) => return Ok(samples[i].1),
            Err(i) => i,
        };
        // first < stamp < last, so 0 < i < len.
        let (s0, a) = samples[i - 1];
        let (s1, b) = samples[i];
        let gap_ns = (stamp_ns - s0).max(s1 - stamp_ns);
        if gap_ns > max_age_ns {
            let (parent, child) = names();
            return Err(TfError::Stale {
                parent,
                child,
                stamp_ns,
                gap_ns,
                max_age_ns,
            });
        }
        let s = (stamp_ns - s0) as f64 / (s1 - s0) as f64;
        Ok(interpolate(&a, &b, s))
    }

    /// `target_from_source` at `stamp_ns`, through the frames' common ancestor; every dynamic
    /// edge on the way interpolated between samples at most `max_age_ns` from the stamp.
    pub fn lookup(
        &self,
        target: &str,
        source: &str,
        stamp_ns: i64,
        max_age_ns: i64,
    ) -> Result<Isometry3<f64>, TfError> {
        let target = target.trim_start_matches('/');
        let source = source.trim_start_matches('/');
        for frame in [target, source] {
            if !self.knows(frame) {
                return Err(TfError::UnknownFrame {
                    frame: frame.into(),
                });
            }
        }
        let up_source = self.chain(source)?;
        let up_target = self.chain(target)?;
        let frames = |chain: &[(&str, &Edge)], start: &str| -> Vec<String> {
            let mut f = vec![start.to_string()];
            f.extend(chain.iter().map(|(_, e)| e.parent.clone()));
            f
        };
        let source_frames = frames(&up_source, source);
        let target_frames = frames(&up_target, target);
        let Some(common) = source_frames.iter().find(|f| target_frames.contains(f)) else {
            return Err(TfError::NotConnected {
                target: target.into(),
                source_frame: source.into(),
            });
        };
        // ancestor_from_frame: the edges from the frame up to the ancestor, composed.
        let up_to = |chain: &[(&str, &Edge)], start: &str| -> Result<Isometry3<f64>, TfError> {
            let mut ancestor_from_frame = Isometry3::identity();
            let mut at = start.to_string();
            for (child, edge) in chain {
                if at == *common {
                    break;
                }
                let parent_from_child = Self::edge_at(child, edge, stamp_ns, max_age_ns)?;
                ancestor_from_frame = parent_from_child * ancestor_from_frame;
                at = edge.parent.clone();
            }
            Ok(ancestor_from_frame)
        };
        let ancestor_from_source = up_to(&up_source, source)?;
        let ancestor_from_target = up_to(&up_target, target)?;
        Ok(ancestor_from_target.inverse() * ancestor_from_source)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Point3, Vector3};
    use std::f64::consts::FRAC_PI_2;

    const CACHE: i64 = 10_000_000_000;

    fn at(x: f64, y: f64, z: f64, yaw: f64) -> Isometry3<f64> {
        Isometry3::from_parts(
            Translation3::new(x, y, z),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw),
        )
    }

    fn close(a: &Isometry3<f64>, b: &Isometry3<f64>) -> bool {
        (a.translation.vector - b.translation.vector).norm() < 1e-12
            && a.rotation.angle_to(&b.rotation) < 1e-12
    }

    /// map → odom (1 m along x) → base (turned 90° about z), base → camera static (0.5 m up,
    /// 0.2 m ahead), base → palm static.
    fn robot() -> TfBuffer {
        let mut tf = TfBuffer::new(CACHE);
        tf.insert("map", "odom", 0, at(1.0, 0.0, 0.0, 0.0), false)
            .unwrap();
        tf.insert("map", "odom", 1000, at(1.0, 0.0, 0.0, 0.0), false)
            .unwrap();
        tf.insert("odom", "base", 0, at(0.0, 0.0, 0.0, FRAC_PI_2), false)
            .unwrap();
        tf.insert("odom", "base", 1000, at(0.0, 0.0, 0.0, FRAC_PI_2), false)
            .unwrap();
        tf.insert("base", "camera", 0, at(0.2, 0.0, 0.5, 0.0), true)
            .unwrap();
        tf.insert("base", "palm", 0, at(0.2, 0.0, 0.4, 0.0), true)
            .unwrap();
        tf
    }

    #[test]
    fn a_chain_composes_parent_first() {
        let tf = robot();
        let map_from_camera = tf.lookup("map", "camera", 500, 1000).unwrap();
        // The camera's origin: 0.2 m ahead of a base turned to +y, 1 m along x, 0.5 m up.
        let origin = map_from_camera * Point3::origin();
        assert!(
            (origin - Point3::new(1.0, 0.2, 0.5)).norm() < 1e-12,
            "{origin}"
        );
        // Its x axis points along the map's y.
        let x = map_from_camera * Vector3::x();
        assert!((x - Vector3::y()).norm() < 1e-12, "{x}");
        // The inverse direction is the inverse transform.
        let camera_from_map = tf.lookup("camera", "map", 500, 1000).unwrap();
        assert!(close(&camera_from_map, &map_from_camera.inverse()));
    }

    #[test]
    fn siblings_meet_at_their_common_parent() {
        let tf = robot();
        let camera_from_palm = tf.lookup("camera", "palm", 500, 1000).unwrap();
        assert!(close(&camera_from_palm, &at(0.0, 0.0, -0.1, 0.0)));
        assert!(close(
            &tf.lookup("palm", "palm", 500, 1000).unwrap(),
            &Isometry3::identity()
        ));
    }

    #[test]
    fn a_dynamic_edge_is_interpolated_between_its_two_nearest_samples() {
        let mut tf = TfBuffer::new(CACHE);
        tf.insert("map", "base", 0, at(0.0, 0.0, 0.0, 0.0), false)
            .unwrap();
        tf.insert("map", "base", 100, at(1.0, 2.0, 0.0, FRAC_PI_2), false)
            .unwrap();
        tf.insert("map", "base", 200, at(5.0, 2.0, 0.0, FRAC_PI_2), false)
            .unwrap();
        let got = tf.lookup("map", "base", 25, 1000).unwrap();
        assert!(close(&got, &at(0.25, 0.5, 0.0, FRAC_PI_2 / 4.0)), "{got}");
        let got = tf.lookup("map", "base", 150, 1000).unwrap();
        assert!(close(&got, &at(3.0, 2.0, 0.0, FRAC_PI_2)), "{got}");
        // On a sample: that sample exactly.
        assert_eq!(
            tf.lookup("map", "base", 100, 1000).unwrap(),
            at(1.0, 2.0, 0.0, FRAC_PI_2)
        );
        // Samples out of order are sorted in.
        tf.insert("map", "base", 50, at(9.0, 0.0, 0.0, 0.0), false)
            .unwrap();
        let got = tf.lookup("map", "base", 75, 1000).unwrap();
        assert!(close(&got, &at(5.0, 1.0, 0.0, FRAC_PI_2 / 2.0)), "{got}");
    }

    #[test]
    fn interpolation_takes_the_short_way_round() {
        let mut tf = TfBuffer::new(CACHE);
        // +170° and -170° (= +190°): halfway is 180°, not 0°.
        let deg = std::f64::consts::PI / 180.0;
        tf.insert("map", "base", 0, at(0.0, 0.0, 0.0, 170.0 * deg), false)
            .unwrap();
        tf.insert("map", "base", 100, at(0.0, 0.0, 0.0, -170.0 * deg), false)
            .unwrap();
        let got = tf.lookup("map", "base", 50, 1000).unwrap();
        assert!(
            got.rotation
                .angle_to(&at(0.0, 0.0, 0.0, 180.0 * deg).rotation)
                < 1e-9
        );
    }

    #[test]
    fn extrapolation_is_refused_both_ways() {
        let tf = robot();
        for stamp in [-1, 1001] {
            let e = tf.lookup("map", "camera", stamp, 1000).unwrap_err();
            assert!(
                matches!(&e, TfError::Extrapolation { first_ns: 0, last_ns: 1000, stamp_ns, .. } if *stamp_ns == stamp),
                "{e}"
            );
        }
        // Static edges alone hold at any time.
        assert!(tf.lookup("base", "camera", -5, 1).is_ok());
    }

    #[test]
    fn samples_farther_than_the_maximum_age_are_stale() {
        let mut tf = TfBuffer::new(CACHE);
        tf.insert("map", "base", 0, at(0.0, 0.0, 0.0, 0.0), false)
            .unwrap();
        tf.insert("map", "base", 1000, at(1.0, 0.0, 0.0, 0.0), false)
            .unwrap();
        let e = tf.lookup("map", "base", 300, 400).unwrap_err();
        assert_eq!(
            e,
            TfError::Stale {
                parent: "map".into(),
                child: "base".into(),
                stamp_ns: 300,
                gap_ns: 700,
                max_age_ns: 400
            }
        );
        assert!(tf.lookup("map", "base", 300, 700).is_ok());
        assert!(tf.lookup("map", "base", 1000, 1).is_ok(), "on a sample");
    }

    #[test]
    fn unknown_and_unconnected_frames_are_named() {
        let mut tf = robot();
        assert_eq!(
            tf.lookup("map", "nowhere", 0, 10).unwrap_err(),
            TfError::UnknownFrame {
                frame: "nowhere".into()
            }
        );
        tf.insert("world", "other", 0, at(0.0, 0.0, 0.0, 0.0), true)
            .unwrap();
        let e = tf.lookup("map", "other", 0, 10).unwrap_err();
        assert!(matches!(e, TfError::NotConnected { .. }), "{e}");
        assert!(e.to_string().contains("`map`") && e.to_string().contains("`other`"));
    }

    #[test]
    fn bad_transforms_are_refused_and_the_cache_is_bounded() {
        let mut tf = TfBuffer::new(100);
        assert!(tf
            .insert_raw(
                "map",
                "base",
                0,
                [f64::NAN, 0.0, 0.0],
                [0.0, 0.0, 0.0, 1.0],
                false
            )
            .is_err());
        assert!(tf
            .insert_raw("map", "base", 0, [0.0; 3], [0.0, 0.0, 0.0, 2.0], false)
            .is_err());
        assert!(tf
            .insert_raw("map", "map", 0, [0.0; 3], [0.0, 0.0, 0.0, 1.0], false)
            .is_err());
        assert!(!tf.knows("base"));
        for stamp in [0, 50, 100, 150, 200] {
            tf.insert("/map", "base", stamp, at(0.0, 0.0, 0.0, 0.0), false)
                .unwrap();
        }
        // Kept: 100..=200 (within 100 ns of the newest); a leading `/` is dropped.
        let e = tf.lookup("map", "base", 99, 1000).unwrap_err();
        assert!(
            matches!(e, TfError::Extrapolation { first_ns: 100, .. }),
            "{e}"
        );
        assert!(tf.lookup("map", "/base", 120, 1000).is_ok());
    }

    #[test]
    fn a_cycle_in_the_data_is_an_error_not_a_hang() {
        let mut tf = TfBuffer::new(CACHE);
        tf.insert("a", "b", 0, at(0.0, 0.0, 0.0, 0.0), true)
            .unwrap();
        tf.insert("b", "a", 0, at(0.0, 0.0, 0.0, 0.0), true)
            .unwrap();
        tf.insert("b", "c", 0, at(0.0, 0.0, 0.0, 0.0), true)
            .unwrap();
        assert!(matches!(
            tf.lookup("c", "a", 0, 10),
            Err(TfError::Cycle { .. })
        ));
    }
}
