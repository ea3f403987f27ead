//! Named, validated configurations of the reconstruction.
//!
//! Two configurations ship with the project as TOML files under `configs/`: `thesis`, which
//! reproduces the settings of the thesis' section 5.3, and `default`, ours. A user copies one, edits
//! it and passes the file; unknown keys are errors so that a typo cannot silently fall back to a
//! default. Parsing a string is all this module does (no file I/O).

use serde::Deserialize;

/// The `thesis` configuration (section 5.3), as shipped in `configs/thesis.toml`.
pub const THESIS_TOML: &str = include_str!("../../configs/thesis.toml");
/// Our `default` configuration, as shipped in `configs/default.toml`.
pub const DEFAULT_TOML: &str = include_str!("../../configs/default.toml");

/// Why a configuration was refused.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The TOML does not parse or has an unknown, missing or mistyped key; the message names it.
    #[error("{0}")]
    Toml(#[from] toml::de::Error),
    /// A value is outside its valid range; fix the named key.
    #[error("invalid value for `{key}`: {reason}")]
    Invalid {
        /// The dotted key, e.g. `refine.lambda_curve`.
        key: &'static str,
        /// What the valid range is.
        reason: &'static str,
    },
}

/// A complete, validated configuration. Build it with [`Config::from_toml_str`],
/// [`Config::thesis`] or [`Config::default_config`].
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Config {
    /// The configuration's name, reported with every result.
    pub name: String,
    /// Initial B-spline fit.
    pub fit: FitConfig,
    /// Skeleton graph.
    pub skeleton: SkeletonConfig,
    /// Depth-affine recovery.
    pub depth: DepthConfig,
    /// Refinement.
    pub refine: RefineConfig,
    /// Grasp point and pose.
    pub grasp: GraspConfig,
    /// Look-and-move control law.
    pub control: ControlConfig,
    /// The quality gate ([`crate::quality`]); absent: on, with its defaults.
    #[serde(default)]
    pub quality: crate::quality::QualityConfig,
}

/// Smoothing least-squares fit of the initial spline (thesis 3.5, 5.3).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FitConfig {
    /// Number of control points (thesis: 20).
    pub control_points: usize,
    /// FITPACK smoothing `s` in m² (thesis: 1e-5).
    pub smoothing: f64,
}

/// Skeleton graph parameters (thesis 4.1.2).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SkeletonConfig {
    /// Components shorter than this (px) are discarded.
    pub min_branch_px: usize,
    /// Excision radius as a multiple of the mask's inside distance at the junction.
    pub excision_scale: f64,
    /// Lower bound of the excision radius (px).
    pub min_excision_px: f64,
    /// Extend each skeleton end through the mask to its boundary (Zhang–Suen stops short).
    pub extend_ends: bool,
    /// 3×3 majority filter on the mask before thinning (boundary speckle, pinholes).
    pub majority_filter: bool,
    /// Remove end-to-junction spurs shorter than this before junction excision (px; 0 = off).
    pub prune_spurs_px: usize,
    /// Join branch pieces across gaps up to this long into one centreline (px; 0 = only the
    /// longest branch, as the thesis).
    pub join_gap_px: f64,
    /// Join pieces across longer gaps, up to this long (px), where the gap continues both pieces
    /// in a straight line (a rigid attachment hiding a tube; 0 or at most `join_gap_px` = off,
    /// and unused where `join_gap_px` is 0).
    #[serde(default)]
    pub join_straight_gap_px: f64,
}

/// How the unknown affine of the relative depth is applied.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum AffineModel {
    /// `D' = αD + β` on the model output whatever it is (thesis Eq. 4.4).
    Depth,
    /// Follow the capture: `Z = αD + β` for depth, `1/Z = αd + β` for disparity.
    Capture,
}

/// Depth-affine recovery (thesis 4.1.1).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DepthConfig {
    /// How the affine is applied.
    pub affine: AffineModel,
    /// At most this many masked frame-0 pixels enter the Chamfer cost (evenly subsampled).
    pub max_points: usize,
    /// Move back-projected points from the DLO's surface to its centreline by the radius the
    /// mask width gives (the thesis back-projects the surface).
    pub centreline_offset: bool,
    /// Search only affines that keep the relative depth's order (`α > 0`; see
    /// [`crate::init`]). Off in the thesis, whose bounds leave the sign free.
    #[serde(default)]
    pub order_preserving: bool,
}

/// Budget of one refinement stage (thesis 4.4: rigid → coarse → fine).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StageConfig {
    /// Spline samples `n_s` projected into every view.
    pub samples: usize,
    /// Iteration limit: L-BFGS iterations, or Levenberg–Marquardt trial steps (see
    /// [`RefineSolver`]).
    pub max_iters: u64,
}

/// Refinement objective and stages (thesis 4.4, 5.3).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RefineConfig {
    /// `λ_curve` (thesis: 0.05).
    pub lambda_curve: f64,
    /// `λ_drift` (thesis: 10).
    pub lambda_drift: f64,
    /// `η_d` of the view weights `w_l = η_d^(n−l)` (thesis: 1).
    pub view_decay: f64,
    /// Weight of the one-sided length-loss penalty (0 = off, as in the thesis).
    pub lambda_length: f64,
    /// Weight of the reverse (skeleton → spline) Chamfer term (0 = off, as in the thesis).
    pub lambda_coverage: f64,
    /// Scale (px) of the bounded loss of the reverse Chamfer term.
    pub coverage_scale_px: f64,
    /// Scale (px) of the bounded loss of the projection term; 0 = plain mean (thesis).
    pub robust_scale_px: f64,
    /// Weight of the support-plane term: a DLO resting on a table lies in a horizontal plane
    /// (world z up), so the samples' heights are pulled towards their mean with a bounded loss
    /// of scale `plane_scale_m` (0 = off, as in the thesis; absent in a file: 0).
    #[serde(default)]
    pub lambda_plane: f64,
    /// Scale (m) of the support-plane term's bounded loss: about how far a part of the DLO may
    /// rise off the table (a crossing: one diameter) before it pulls with a vanishing force.
    #[serde(default = "default_plane_scale_m")]
    pub plane_scale_m: f64,
    /// Correct the earlier views' poses against the spline (planar x, y, yaw; the newest view is
    /// the anchor) and refine again — see `align`. Off in the thesis.
    pub align_views: bool,
    /// σ of the view correction's translation prior, m.
    pub align_sigma_m: f64,
    /// σ of the view correction's yaw prior, degrees.
    pub align_sigma_deg: f64,
    /// The solver of every stage: L-BFGS (the thesis' SciPy L-BFGS-B, without bounds) when the
    /// file gives none.
    #[serde(default)]
    pub solver: RefineSolver,
    /// Levenberg–Marquardt ends a stage before its budget once it has stalled:
    /// [`STALL_STEPS`](crate::solver::STALL_STEPS) accepted steps in a row each lowered the cost
    /// by less than this fraction of it ([`crate::solver::Stall`]). 0 (when the file gives none):
    /// only the budget ends it. L-BFGS has its own tests.
    #[serde(default)]
    pub lm_stall_rel: f64,
    /// Translation-only stage.
    pub rigid: StageConfig,
    /// All control points, sparse samples.
    pub coarse: StageConfig,
    /// All control points, dense samples.
    pub fine: StageConfig,
}

fn default_plane_scale_m() -> f64 {
    0.005
}

/// The solver of the refinement's stages (`[refine] solver`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RefineSolver {
    /// L-BFGS with a Moré–Thuente line search ([`crate::solver::minimize`]); `max_iters` bounds its
    /// iterations. The thesis' solver.
    #[default]
    Lbfgs,
    /// Levenberg–Marquardt on the objective's Gauss–Newton Hessian
    /// ([`crate::solver::minimize_lm`]); `max_iters` bounds its trial steps, one evaluation each.
    LevenbergMarquardt,
}

/// Which point of the spline is grasped.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum GraspPoint {
    /// `g((t_k + t_n)/2)` (thesis Eq. 4.5).
    ParameterMidpoint,
    /// The point halfway along the arc length.
    ArcLengthMidpoint,
}

/// Grasp (thesis 4.5, 5.1).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GraspConfig {
    /// Which point is grasped.
    pub point: GraspPoint,
    /// Fingertip offset along the palm z axis (thesis: 0.083 m).
    pub fingertip_offset_m: f64,
    /// How far below the estimated centreline the fingertips are sent at closure (m; thesis: 0).
    /// Aiming a little low centres the tolerance window, which spans from the arm's compliance
    /// below the table top to the DLO's top.
    pub tip_below_centre_m: f64,
    /// The contact-guarded descent (`[grasp.descent]`); absent, the gripper closes at the planned
    /// pose (the thesis).
    #[serde(default)]
    pub descent: Option<DescentConfig>,
}

/// The contact-guarded descent (docs/method.md, "The contact-guarded grasp"): the palm goes to
/// `start_above_m` above the planned pose, descends with open fingers until the wrist's force
/// sensor feels the table (or the DLO) under the fingertips, and closes with the fingertips
/// `press_m` below the surface it felt, wherever the estimate put the grasp point in height.
/// The planned pose fixes x, y and the wrist yaw; the contact fixes z.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DescentConfig {
    /// Where the descent starts, above the planned fingertip height (m). The approach to it is
    /// not guarded: it must exceed how far the estimate can lie below the true surface.
    pub start_above_m: f64,
    /// How far below the planned fingertip height the descent may go before it gives up with no
    /// contact and stops (m).
    pub max_below_m: f64,
    /// Descent speed (m/s).
    pub speed_m_s: f64,
    /// The force rise above the force at the start (the tare) that is a contact (N).
    pub contact_force_n: f64,
    /// The stiffness assumed between the fingertips and the surface (N/m: the arm's and the
    /// table's give together): the felt force over it is how far the fingertips are in.
    pub contact_stiffness_n_per_m: f64,
    /// How far below the felt surface the fingertips are when the fingers close (m): light
    /// contact, within the arm's give.
    pub press_m: f64,
    /// The felt surface's height uncertainty (m, 1 σ: the sensor's and the arm's at the grasp).
    /// After a contact, the estimate is refined once more with its mean height (the support
    /// plane's) held to the surface felt plus the DLO's radius by `((z̄ − z_felt)/σ)²`
    /// ([`crate::estimator::Estimator::feel_surface`]): the one height the cameras' short
    /// baselines cannot give. 0 (the default when a file names none): the estimate stays as the
    /// views made it.
    #[serde(default)]
    pub surface_sigma_m: f64,
}

/// Control law (thesis 4.3, 5.3).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControlConfig {
    /// Step fraction γ (thesis: 0.25).
    pub gamma: f64,
    /// Number of move–refine cycles (thesis: 4).
    pub cycles: usize,
}

fn check(ok: bool, key: &'static str, reason: &'static str) -> Result<(), ConfigError> {
    if ok {
        Ok(())
    } else {
        Err(ConfigError::Invalid { key, reason })
    }
}

fn positive(x: f64) -> bool {
    x.is_finite() && x > 0.0
}

fn non_negative(x: f64) -> bool {
    x.is_finite() && x >= 0.0
}

impl Config {
    /// Parses and validates a TOML configuration.
    pub fn from_toml_str(text: &str) -> Result<Self, ConfigError> {
        let config: Config = toml::from_str(text)?;
        config.validate()?;
        Ok(config)
    }

    /// The shipped `thesis` configuration.
    pub fn thesis() -> Self {
        Self::builtin(THESIS_TOML)
    }

    /// The shipped `default` configuration.
    pub fn default_config() -> Self {
        Self::builtin(DEFAULT_TOML)
    }

    /// A shipped configuration by name (`thesis`, `default`).
    pub fn named(name: &str) -> Option<Self> {
        match name {
            "thesis" => Some(Self::thesis()),
            "default" => Some(Self::default_config()),
            _ => None,
        }
    }

    fn builtin(text: &str) -> Self {
        // The shipped files are validated by this crate's tests; failing here is a build defect.
        #[allow(clippy::expect_used)]
        Self::from_toml_str(text).expect("shipped configuration is valid")
    }

    fn validate(&self) -> Result<(), ConfigError> {
        let f = &self.fit;
        check(
            f.control_points >= 4,
            "fit.control_points",
            "at least 4 for a cubic spline",
        )?;
        check(
            non_negative(f.smoothing),
            "fit.smoothing",
            "a finite value >= 0 (m^2)",
        )?;
        let s = &self.skeleton;
        check(
            s.excision_scale.is_finite() && s.excision_scale >= 0.0,
            "skeleton.excision_scale",
            "a finite value >= 0",
        )?;
        check(
            non_negative(s.min_excision_px),
            "skeleton.min_excision_px",
            "a finite value >= 0 (px)",
        )?;
        check(
            self.depth.max_points >= 10,
            "depth.max_points",
            "at least 10",
        )?;
        check(
            non_negative(s.join_gap_px),
            "skeleton.join_gap_px",
            "a finite value >= 0 (px)",
        )?;
        check(
            non_negative(s.join_straight_gap_px),
            "skeleton.join_straight_gap_px",
            "a finite value >= 0 (px)",
        )?;
        let r = &self.refine;
        check(
            non_negative(r.lambda_curve),
            "refine.lambda_curve",
            "a finite value >= 0",
        )?;
        check(
            non_negative(r.lambda_drift),
            "refine.lambda_drift",
            "a finite value >= 0",
        )?;
        check(
            r.view_decay.is_finite() && r.view_decay > 0.0 && r.view_decay <= 1.0,
            "refine.view_decay",
            "in (0, 1]",
        )?;
        check(
            non_negative(r.lambda_length),
            "refine.lambda_length",
            "a finite value >= 0",
        )?;
        check(
            non_negative(r.lambda_coverage),
            "refine.lambda_coverage",
            "a finite value >= 0",
        )?;
        check(
            r.coverage_scale_px.is_finite() && r.coverage_scale_px > 0.0,
            "refine.coverage_scale_px",
            "a finite value > 0 (px)",
        )?;
        check(
            non_negative(r.robust_scale_px),
            "refine.robust_scale_px",
            "a finite value >= 0 (px)",
        )?;
        check(
            non_negative(r.lambda_plane),
            "refine.lambda_plane",
            "a finite value >= 0",
        )?;
        check(
            non_negative(r.lm_stall_rel) && r.lm_stall_rel < 1.0,
            "refine.lm_stall_rel",
            "a finite value >= 0 and < 1 (a fraction of the cost)",
        )?;
        check(
            r.plane_scale_m.is_finite() && r.plane_scale_m > 0.0,
            "refine.plane_scale_m",
            "a finite value > 0 (m)",
        )?;
        check(
            r.align_sigma_m.is_finite() && r.align_sigma_m > 0.0,
            "refine.align_sigma_m",
            "a finite value > 0 (m)",
        )?;
        check(
            r.align_sigma_deg.is_finite() && r.align_sigma_deg > 0.0,
            "refine.align_sigma_deg",
            "a finite value > 0 (degrees)",
        )?;
        for (stage, key_s) in [
            (&r.rigid, "refine.rigid.samples"),
            (&r.coarse, "refine.coarse.samples"),
            (&r.fine, "refine.fine.samples"),
        ] {
            check(stage.samples >= 2, key_s, "at least 2")?;
        }
        check(
            non_negative(self.grasp.fingertip_offset_m),
            "grasp.fingertip_offset_m",
            "a finite value >= 0 (m)",
        )?;
        check(
            self.grasp.tip_below_centre_m.is_finite()
                && self.grasp.tip_below_centre_m.abs() <= 0.02,
            "grasp.tip_below_centre_m",
            "a finite value within ±0.02 (m)",
        )?;
        if let Some(d) = &self.grasp.descent {
            check(
                positive(d.start_above_m) && d.start_above_m <= 0.2,
                "grasp.descent.start_above_m",
                "in (0, 0.2] (m)",
            )?;
            check(
                positive(d.max_below_m) && d.max_below_m <= 0.2,
                "grasp.descent.max_below_m",
                "in (0, 0.2] (m)",
            )?;
            check(
                positive(d.speed_m_s) && d.speed_m_s <= 0.1,
                "grasp.descent.speed_m_s",
                "in (0, 0.1] (m/s)",
            )?;
            check(
                positive(d.contact_force_n),
                "grasp.descent.contact_force_n",
                "a finite value > 0 (N)",
            )?;
            check(
                positive(d.contact_stiffness_n_per_m),
                "grasp.descent.contact_stiffness_n_per_m",
                "a finite value > 0 (N/m)",
            )?;
            check(
                d.press_m.is_finite() && d.press_m.abs() <= 0.01,
                "grasp.descent.press_m",
                "a finite value within ±0.01 (m)",
            )?;
            check(
                d.surface_sigma_m.is_finite()
                    && (d.surface_sigma_m == 0.0 || (1e-4..=0.05).contains(&d.surface_sigma_m)),
                "grasp.descent.surface_sigma_m",
                "0 (off) or in [0.0001, 0.05] (m)",
            )?;
        }
        let c = &self.control;
        check(
            c.gamma.is_finite() && c.gamma > 0.0 && c.gamma <= 1.0,
            "control.gamma",
            "in (0, 1]",
        )?;
        check(c.cycles >= 1, "control.cycles", "at least 1")?;
        let q = &self.quality;
        check(
            non_negative(q.min_parallax_deg) && q.min_parallax_deg < 90.0,
            "quality.min_parallax_deg",
            "in [0, 90) (degrees)",
        )?;
        check(
            positive(q.max_diameter_m),
            "quality.max_diameter_m",
            "> 0 (m)",
        )?;
        check(positive(q.min_depth_m), "quality.min_depth_m", "> 0 (m)")?;
        check(
            positive(q.max_view_residual_px),
            "quality.max_view_residual_px",
            "> 0 (px)",
        )?;
        check(
            non_negative(q.length_m[0])
                && q.length_m[1].is_finite()
                && q.length_m[0] < q.length_m[1],
            "quality.length_m",
            "[min, max] with 0 <= min < max (m)",
        )?;
        check(
            (0.0..=1.0).contains(&q.min_depth_coverage),
            "quality.min_depth_coverage",
            "in [0, 1]",
        )?;
        check(
            positive(q.grasp_window_m),
            "quality.grasp_window_m",
            "> 0 (m)",
        )?;
        check(
            non_negative(q.min_bend_radius_m),
            "quality.min_bend_radius_m",
            "a finite value >= 0 (m)",
        )?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn thesis_reproduces_section_5_3() {
        let c = Config::thesis();
        assert_eq!(c.name, "thesis");
        assert_eq!(c.fit.control_points, 20);
        assert_eq!(c.fit.smoothing, 1e-5);
        assert_eq!(c.control.gamma, 0.25);
        assert_eq!(c.control.cycles, 4);
        assert_eq!(c.refine.lambda_curve, 0.05);
        assert_eq!(c.refine.lambda_drift, 10.0);
        assert_eq!(c.refine.view_decay, 1.0);
        assert_eq!(c.refine.lambda_length, 0.0);
        assert_eq!(c.refine.lambda_coverage, 0.0);
        assert_eq!(c.refine.robust_scale_px, 0.0);
        assert_eq!(c.refine.lambda_plane, 0.0);
        // SciPy's L-BFGS-B, unbounded, with the thesis' budget
        assert_eq!(c.refine.solver, RefineSolver::Lbfgs);
        assert_eq!(c.refine.lm_stall_rel, 0.0);
        assert_eq!(
            (
                c.refine.rigid.max_iters,
                c.refine.coarse.max_iters,
                c.refine.fine.max_iters
            ),
            (30, 60, 60)
        );
        assert_eq!(c.grasp.point, GraspPoint::ParameterMidpoint);
        assert_eq!(c.grasp.fingertip_offset_m, 0.083);
        assert_eq!(c.depth.affine, AffineModel::Depth);
        assert!(!c.depth.centreline_offset);
        // The thesis' bounds leave the affine's sign free.
        assert!(!c.depth.order_preserving);
        assert!(!c.skeleton.extend_ends);
    }

    #[test]
    fn default_adds_the_fixes_and_shares_the_samples() {
        let d = Config::default_config();
        let t = Config::thesis();
        assert_eq!(d.name, "default");
        assert!(d.refine.lambda_length > 0.0);
        assert!(d.refine.lambda_plane > 0.0);
        assert_eq!(d.grasp.point, GraspPoint::ArcLengthMidpoint);
        assert_eq!(d.depth.affine, AffineModel::Capture);
        assert!(d.depth.order_preserving);
        // the same samples per stage; Levenberg–Marquardt's steps, each one evaluation, instead
        // of L-BFGS's iterations with their line searches
        assert_eq!(d.refine.solver, RefineSolver::LevenbergMarquardt);
        // which stops a stage once it creeps
        assert!(d.refine.lm_stall_rel > 0.0);
        for (ds, ts) in [
            (d.refine.rigid, t.refine.rigid),
            (d.refine.coarse, t.refine.coarse),
            (d.refine.fine, t.refine.fine),
        ] {
            assert_eq!(ds.samples, ts.samples);
            assert!(ds.max_iters < ts.max_iters);
        }
        assert_eq!(Config::named("default"), Some(d));
        assert_eq!(Config::named("nope"), None);
    }

    #[test]
    fn unknown_key_is_an_error_naming_it() {
        let text = DEFAULT_TOML.replace("lambda_curve", "lambda_curv");
        let err = Config::from_toml_str(&text).unwrap_err().to_string();
        assert!(err.contains("lambda_curv"), "{err}");
    }

    #[test]
    fn out_of_range_value_names_the_key() {
        let text = DEFAULT_TOML.replace("gamma = 0.25", "gamma = 1.5");
        let err = Config::from_toml_str(&text).unwrap_err().to_string();
        assert!(err.contains("control.gamma"), "{err}");
        let text = DEFAULT_TOML.replace("control_points = 20", "control_points = 3");
        let err = Config::from_toml_str(&text).unwrap_err().to_string();
        assert!(err.contains("fit.control_points"), "{err}");
        let text = DEFAULT_TOML.replace("surface_sigma_m = 0.0015", "surface_sigma_m = 0.2");
        let err = Config::from_toml_str(&text).unwrap_err().to_string();
        assert!(err.contains("grasp.descent.surface_sigma_m"), "{err}");
        let text = DEFAULT_TOML.replace("lm_stall_rel = 1e-4", "lm_stall_rel = 1.0");
        assert_ne!(text, DEFAULT_TOML);
        let err = Config::from_toml_str(&text).unwrap_err().to_string();
        assert!(err.contains("refine.lm_stall_rel"), "{err}");
    }

    #[test]
    fn a_descent_that_names_no_surface_sigma_leaves_the_estimate_to_the_views() {
        assert!(DEFAULT_TOML.contains("surface_sigma_m = 0.0015"));
        let d = Config::default_config().grasp.descent.unwrap();
        assert_eq!(d.surface_sigma_m, 0.0015);
        let text = DEFAULT_TOML.replace("surface_sigma_m = 0.0015", "");
        let c = Config::from_toml_str(&text).unwrap();
        assert_eq!(c.grasp.descent.unwrap().surface_sigma_m, 0.0);
        assert!(Config::thesis().grasp.descent.is_none());
    }
}
