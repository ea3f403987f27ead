//! The spline state that the spline-optimiser publishes after each initialisation or refinement:
//! a clamped cubic B-spline (explicit knots and control points, docs/formats.md, "Conventions") and the
//! grasp derived from it, in fixed-capacity arrays so that it is one flat `Copy` value.

use iceoryx2::prelude::ZeroCopySend;

use crate::geometry::Pose7;
use crate::kinds::SplineStatus;
use crate::{flag, SchemaError, SCHEMA_VERSION};

/// The bits of [`SplineState::rejected`]: which of the quality gate's checks failed
/// (`dlo_core::quality`).
pub mod quality {
    /// A control point is not finite.
    pub const NON_FINITE: u32 = 1;
    /// The views lack parallax: the depth is not observable.
    pub const PARALLAX: u32 = 1 << 1;
    /// The anchor view's depth is missing on the DLO.
    pub const DEPTH: u32 = 1 << 2;
    /// A mask is not a thin object.
    pub const THIN_MASK: u32 = 1 << 3;
    /// A view disagrees with the estimate near the grasp point.
    pub const VIEW_RESIDUAL: u32 = 1 << 4;
    /// The length is outside the DLO's range.
    pub const LENGTH: u32 = 1 << 5;
    /// The estimate bends tighter than a DLO near the grasp point.
    pub const BEND: u32 = 1 << 6;

    /// Every bit with its name, in order.
    pub const NAMES: [(u32, &str); 7] = [
        (NON_FINITE, "non-finite"),
        (PARALLAX, "no parallax"),
        (DEPTH, "depth missing"),
        (THIN_MASK, "not a thin object"),
        (VIEW_RESIDUAL, "a view disagrees"),
        (LENGTH, "implausible length"),
        (BEND, "a kink"),
    ];

    /// The names of the bits set in `bits`, in order (an unknown bit is not named).
    pub fn names(bits: u32) -> impl Iterator<Item = &'static str> {
        NAMES
            .into_iter()
            .filter(move |(bit, _)| bits & bit != 0)
            .map(|(_, name)| name)
    }
}

/// Degree of the splines (cubic).
pub const SPLINE_DEGREE: u32 = 3;
/// Capacity of [`SplineState::control_points`] (the thesis uses 20).
pub const MAX_CONTROL_POINTS: usize = 64;
/// Capacity of [`SplineState::knots`]: a clamped cubic spline with [`MAX_CONTROL_POINTS`]
/// control points has `MAX_CONTROL_POINTS + SPLINE_DEGREE + 1` knots.
pub const MAX_KNOTS: usize = MAX_CONTROL_POINTS + SPLINE_DEGREE as usize + 1;
/// Capacity of [`SplineState::frame_ids`]: the frames a state was fitted to (two initial frames
/// and one per refinement cycle; the thesis uses six).
pub const MAX_FRAMES: usize = 16;

/// The grasp derived from a spline.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("dlograsp/GraspState/v2")]
pub struct GraspState {
    /// 1 if the grasp is valid, 0 if not (no grasp computed yet).
    pub valid: u32,
    /// Always 0: explicit padding, so the layout has no uninitialised bytes.
    pub reserved: u32,
    /// Grasp point on the DLO centreline in the world, metres.
    pub position: [f64; 3],
    /// Wrist yaw from the spline tangent at the grasp point, radians.
    pub yaw_rad: f64,
    /// Commanded pose of `hand_palm_link` in the world.
    pub world_from_palm: Pose7,
    /// The control law's target: the palm pose hovering above the grasp point, pointing down,
    /// no wrist yaw (thesis 4.3). rt-loop moves the fraction γ of the way towards it per cycle.
    pub hover_world_from_palm: Pose7,
}

impl GraspState {
    /// No grasp.
    pub const NONE: GraspState = GraspState {
        valid: 0,
        reserved: 0,
        position: [0.0; 3],
        yaw_rad: 0.0,
        world_from_palm: Pose7::IDENTITY,
        hover_world_from_palm: Pose7::IDENTITY,
    };

    /// A valid grasp: the grasp point, the wrist yaw, the grasp's palm pose and the control
    /// law's hover target.
    pub fn new(
        position: [f64; 3],
        yaw_rad: f64,
        world_from_palm: Pose7,
        hover_world_from_palm: Pose7,
    ) -> Self {
        GraspState {
            valid: flag(true),
            reserved: 0,
            position,
            yaw_rad,
            world_from_palm,
            hover_world_from_palm,
        }
    }

    /// Whether the grasp is valid.
    pub fn is_valid(&self) -> bool {
        self.valid != 0
    }
}

/// A spline estimate of the DLO in the world frame, with its grasp.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("dlograsp/SplineState/v2")]
pub struct SplineState {
    /// [`SCHEMA_VERSION`] of the writer.
    pub schema_version: u32,
    /// A [`SplineStatus`] value.
    pub status: u32,
    /// Episode number.
    pub episode: u64,
    /// Monotonic stamp when the state was finished, nanoseconds.
    pub stamp_ns: u64,
    /// Look-and-move cycle within the episode (0: initialisation).
    pub cycle: u32,
    /// Number of valid entries of `frame_ids`.
    pub n_frames: u32,
    /// `frame_id`s of the frames the spline was fitted to, oldest first.
    pub frame_ids: [u64; MAX_FRAMES],
    /// Number of valid entries of `control_points`.
    pub n_control: u32,
    /// Number of valid entries of `knots` (`n_control + degree + 1`).
    pub n_knots: u32,
    /// Control points in the world frame, metres.
    pub control_points: [[f64; 3]; MAX_CONTROL_POINTS],
    /// The full clamped knot vector.
    pub knots: [f64; MAX_KNOTS],
    /// Final cost of the optimisation.
    pub cost: f64,
    /// Optimiser iterations used.
    pub iterations: u32,
    /// Spline degree, always [`SPLINE_DEGREE`].
    pub degree: u32,
    /// Why the quality gate refused the estimate: [`quality`] bits, 0 unless the status is
    /// [`SplineStatus::Rejected`].
    pub rejected: u32,
    /// How many views the estimator dropped so far for disagreeing with the others.
    pub dropped_views: u32,
    /// The frame whose mask this state answers (the newest the optimiser received). It is the
    /// last of `frame_ids` unless that view was skipped or dropped: the state then repeats the
    /// spline of the others, and the rt-loop still knows which frame it answers.
    pub answers_frame: u64,
    /// The grasp derived from this spline.
    pub grasp: GraspState,
}

impl SplineState {
    /// A state without a spline: no control points, no knots, no grasp, status `Invalid`.
    pub const EMPTY: SplineState = SplineState {
        schema_version: SCHEMA_VERSION,
        status: SplineStatus::Invalid as u32,
        episode: 0,
        stamp_ns: 0,
        cycle: 0,
        n_frames: 0,
        frame_ids: [0; MAX_FRAMES],
        n_control: 0,
        n_knots: 0,
        control_points: [[0.0; 3]; MAX_CONTROL_POINTS],
        knots: [0.0; MAX_KNOTS],
        cost: 0.0,
        iterations: 0,
        degree: SPLINE_DEGREE,
        rejected: 0,
        dropped_views: 0,
        answers_frame: 0,
        grasp: GraspState::NONE,
    };

    /// A state holding the given clamped cubic spline, status `Initialised`, other fields zero.
    ///
    /// Fails if either slice exceeds its capacity (the error names the field) or if
    /// `knots.len() != control.len() + SPLINE_DEGREE + 1`.
    pub fn from_parts(knots: &[f64], control: &[[f64; 3]]) -> Result<Self, SchemaError> {
        if control.len() > MAX_CONTROL_POINTS {
            return Err(SchemaError::Capacity {
                field: "SplineState::control_points",
                len: control.len(),
                capacity: MAX_CONTROL_POINTS,
            });
        }
        if knots.len() > MAX_KNOTS {
            return Err(SchemaError::Capacity {
                field: "SplineState::knots",
                len: knots.len(),
                capacity: MAX_KNOTS,
            });
        }
        if knots.len() != control.len() + SPLINE_DEGREE as usize + 1 {
            return Err(SchemaError::KnotCount {
                knots: knots.len(),
                control_points: control.len(),
            });
        }
        let mut state = SplineState::EMPTY;
        state.status = SplineStatus::Initialised.as_u32();
        state.control_points[..control.len()].copy_from_slice(control);
        state.knots[..knots.len()].copy_from_slice(knots);
        // Both lengths are bounded by the capacities checked above, far below u32::MAX.
        state.n_control = control.len() as u32;
        state.n_knots = knots.len() as u32;
        Ok(state)
    }

    /// Sets the frames the spline was fitted to; fails if there are more than [`MAX_FRAMES`].
    pub fn set_frame_ids(&mut self, frame_ids: &[u64]) -> Result<(), SchemaError> {
        if frame_ids.len() > MAX_FRAMES {
            return Err(SchemaError::Capacity {
                field: "SplineState::frame_ids",
                len: frame_ids.len(),
                capacity: MAX_FRAMES,
            });
        }
        self.frame_ids = [0; MAX_FRAMES];
        self.frame_ids[..frame_ids.len()].copy_from_slice(frame_ids);
        self.n_frames = frame_ids.len() as u32;
        Ok(())
    }

    /// The valid control points. A length field beyond the capacity (corrupt memory) is clamped.
    pub fn control_points(&self) -> &[[f64; 3]] {
        &self.control_points[..(self.n_control as usize).min(MAX_CONTROL_POINTS)]
    }

    /// The valid knots (clamped to the capacity like [`Self::control_points`]).
    pub fn knots(&self) -> &[f64] {
        &self.knots[..(self.n_knots as usize).min(MAX_KNOTS)]
    }

    /// The valid frame ids (clamped to the capacity like [`Self::control_points`]).
    pub fn frame_ids(&self) -> &[u64] {
        &self.frame_ids[..(self.n_frames as usize).min(MAX_FRAMES)]
    }

    /// The status, checked.
    pub fn status(&self) -> Result<SplineStatus, SchemaError> {
        SplineStatus::try_from(self.status)
    }
}

impl Default for SplineState {
    fn default() -> Self {
        SplineState::EMPTY
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn clamped_knots(n_control: usize) -> Vec<f64> {
        let inner = n_control - SPLINE_DEGREE as usize - 1;
        let mut k = vec![0.0; 4];
        k.extend((1..=inner).map(|i| i as f64 / (inner + 1) as f64));
        k.extend([1.0; 4]);
        k
    }

    #[test]
    fn from_parts_keeps_the_spline_and_zeroes_the_rest() {
        let control: Vec<[f64; 3]> = (0..20).map(|i| [i as f64, 2.0 * i as f64, -0.5]).collect();
        let knots = clamped_knots(20);
        assert_eq!(knots.len(), 24);
        let s = SplineState::from_parts(&knots, &control).unwrap();
        assert_eq!(s.control_points(), &control[..]);
        assert_eq!(s.knots(), &knots[..]);
        assert_eq!(s.n_control, 20);
        assert_eq!(s.n_knots, 24);
        assert_eq!(s.degree, 3);
        assert_eq!(s.schema_version, SCHEMA_VERSION);
        assert_eq!(s.status(), Ok(SplineStatus::Initialised));
        assert!(s.control_points[20..].iter().all(|p| *p == [0.0; 3]));
        assert!(s.knots[24..].iter().all(|k| *k == 0.0));
        assert!(!s.grasp.is_valid());
    }

    #[test]
    fn full_capacity_fits() {
        let control = vec![[1.0, 2.0, 3.0]; MAX_CONTROL_POINTS];
        let knots = clamped_knots(MAX_CONTROL_POINTS);
        let s = SplineState::from_parts(&knots, &control).unwrap();
        assert_eq!(s.control_points().len(), 64);
        assert_eq!(s.knots().len(), 68);
    }

    #[test]
    fn capacity_errors_name_the_field() {
        let control = vec![[0.0; 3]; MAX_CONTROL_POINTS + 1];
        let knots = vec![0.0; MAX_CONTROL_POINTS + 5];
        let err = SplineState::from_parts(&knots, &control).unwrap_err();
        assert_eq!(
            err,
            SchemaError::Capacity {
                field: "SplineState::control_points",
                len: 65,
                capacity: 64
            }
        );
        assert!(err.to_string().contains("SplineState::control_points"));

        let err = SplineState::from_parts(&vec![0.0; 69], &[[0.0; 3]; 10]).unwrap_err();
        assert_eq!(
            err,
            SchemaError::Capacity {
                field: "SplineState::knots",
                len: 69,
                capacity: 68
            }
        );

        let mut s = SplineState::EMPTY;
        let err = s.set_frame_ids(&[1; MAX_FRAMES + 1]).unwrap_err();
        assert!(err.to_string().contains("SplineState::frame_ids"), "{err}");
        s.set_frame_ids(&[4, 5, 9]).unwrap();
        assert_eq!(s.frame_ids(), &[4, 5, 9]);
        s.set_frame_ids(&[7]).unwrap();
        assert_eq!(s.frame_ids(), &[7]);
        assert_eq!(s.frame_ids[1], 0, "stale ids are cleared");
    }

    #[test]
    fn knot_count_must_match_a_clamped_cubic() {
        let err = SplineState::from_parts(&[0.0; 10], &[[0.0; 3]; 5]).unwrap_err();
        assert_eq!(
            err,
            SchemaError::KnotCount {
                knots: 10,
                control_points: 5
            }
        );
        assert!(err.to_string().contains("needs 9 knots"), "{err}");
    }

    #[test]
    fn corrupt_lengths_are_clamped() {
        let mut s = SplineState::EMPTY;
        s.n_control = u32::MAX;
        s.n_knots = 1000;
        s.n_frames = 17;
        assert_eq!(s.control_points().len(), MAX_CONTROL_POINTS);
        assert_eq!(s.knots().len(), MAX_KNOTS);
        assert_eq!(s.frame_ids().len(), MAX_FRAMES);
    }
}
