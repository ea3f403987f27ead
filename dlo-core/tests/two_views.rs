//! Known-answer tests of the depth-affine initialisation and of the refinement on a scene built
//! here: a known 3D curve seen by rectified pinhole cameras, masks drawn from its projection.

#![allow(clippy::unwrap_used, clippy::expect_used)] // test helpers panic on failure by design

use dlo_core::bspline::BSpline;
use dlo_core::camera::{Camera, Distortion};
use dlo_core::clock::StepClock;
use dlo_core::config::{Config, RefineSolver};
use dlo_core::edt::distance_to_foreground;
use dlo_core::estimator::{Estimator, SurfaceError, ViewUse};
use dlo_core::grid::{Grid, Mask};
use dlo_core::init::{estimate_affine, AffineEstimate, DepthKind};
use dlo_core::metrics::evaluate;
use dlo_core::pipeline::{Frame, Reconstructor, RelativeDepth};
use dlo_core::pose::{look_at, CameraOptical, Pose, World};
use dlo_core::refine::{refine, RefineView};
use dlo_core::thinning::zhang_suen;
use nalgebra::{Point2, Point3, Vector3};

fn camera() -> Camera {
    Camera::new(640, 480, 460.0, 460.0, 320.0, 240.0, Distortion::NONE).unwrap()
}

/// An S-shaped curve lying on a table at z = 0.45.
fn truth() -> Vec<Point3<f64>> {
    (0..=700)
        .map(|i| {
            let t = i as f64 / 700.0;
            Point3::new(
                0.45 + 0.3 * t,
                0.12 * (std::f64::consts::TAU * t).sin(),
                0.45,
            )
        })
        .collect()
}

/// A mask of the curve's projection as a band of half-width `r_px`, and its depth map.
fn render(
    cam: &Camera,
    pose: &Pose<World, CameraOptical>,
    pts: &[Point3<f64>],
    r_px: i64,
) -> (Mask, Grid<f32>) {
    let mut mask = Grid::filled(640, 480, false);
    let mut depth = Grid::filled(640, 480, f32::NAN);
    let inv = pose.inverse();
    for p in pts {
        let c = inv.transform_point(p);
        let Some(uv) = cam.project_pinhole(&c) else {
            continue;
        };
        for dv in -r_px..=r_px {
            for du in -r_px..=r_px {
                let (u, v) = (uv.x.round() as i64 + du, uv.y.round() as i64 + dv);
                if du * du + dv * dv <= r_px * r_px && mask.contains(u, v) {
                    mask.set(u as usize, v as usize, true);
                    // Depth of the curve point seen along that pixel's ray: close enough for a band
                    // a few px wide.
                    depth.set(u as usize, v as usize, c.z as f32);
                }
            }
        }
    }
    (mask, depth)
}

/// The worst relative error of the depths `est` gives `rel` over the frame-0 mask, against the
/// true depths (pixels the affine maps to no valid depth count as 100 %).
fn worst_relative_error(
    depth0: &Grid<f32>,
    mask0: &Mask,
    rel: &Grid<f32>,
    est: &AffineEstimate,
) -> f64 {
    mask0
        .foreground()
        .step_by(7)
        .map(|(u, v)| {
            let z_true = f64::from(*depth0.at(u, v));
            est.affine
                .depth(f64::from(*rel.at(u, v)))
                .map_or(1.0, |z| (z - z_true).abs() / z_true)
        })
        .fold(0.0, f64::max)
}

/// The two views of the affine tests: frame 0's mask and true depths, frame 1's skeleton distance.
struct TwoViews {
    cam: Camera,
    pose0: Pose<World, CameraOptical>,
    pose1: Pose<World, CameraOptical>,
    mask0: Mask,
    depth0: Grid<f32>,
    dt1: Grid<f32>,
}

fn two_views() -> TwoViews {
    let cam = camera();
    let pts = truth();
    let pose0 = look_at(Point3::new(0.2, 0.0, 0.85), Point3::new(0.6, 0.0, 0.45));
    let pose1 = look_at(Point3::new(0.3, 0.08, 1.0), Point3::new(0.6, 0.0, 0.45));
    let (mask0, depth0) = render(&cam, &pose0, &pts, 3);
    let (mask1, _) = render(&cam, &pose1, &pts, 3);
    let dt1 = distance_to_foreground(&mask1).unwrap();
    TwoViews {
        cam,
        pose0,
        pose1,
        mask0,
        depth0,
        dt1,
    }
}

#[test]
fn disparity_affine_is_recovered_from_two_views() {
    let TwoViews {
        cam,
        pose0,
        pose1,
        mask0,
        depth0,
        dt1,
    } = two_views();
    // Disparity with an unknown affine: d = 2 / Z + 0.3.
    let rel = depth0.map(|&z| {
        if z.is_finite() {
            2.0 / z + 0.3
        } else {
            f32::NAN
        }
    });
    let worst_error = |kind: DepthKind| -> f64 {
        let est =
            estimate_affine(&cam, &rel, &mask0, &pose0, &dt1, &pose1, kind, 1500, false).unwrap();
        assert!(est.chamfer_px.is_finite());
        worst_relative_error(&depth0, &mask0, &rel, &est)
    };
    // The disparity model recovers the depths within 1.5 %.
    let worst = worst_error(DepthKind::Disparity);
    assert!(worst < 0.015, "worst relative depth error {worst}");
    // Treating that disparity as depth (the thesis' model) cannot reach the same depths.
    let worst_d = worst_error(DepthKind::Depth);
    assert!(
        worst_d > 2.0 * worst,
        "depth model {worst_d} vs disparity model {worst}"
    );
}

#[test]
fn the_order_preserving_search_recovers_the_disparity_and_never_mirrors_it() {
    let TwoViews {
        cam,
        pose0,
        pose1,
        mask0,
        depth0,
        dt1,
    } = two_views();
    let estimate = |rel: &Grid<f32>, order_preserving: bool| {
        let kind = DepthKind::Disparity;
        estimate_affine(
            &cam,
            rel,
            &mask0,
            &pose0,
            &dt1,
            &pose1,
            kind,
            1500,
            order_preserving,
        )
        .unwrap()
    };
    let worst =
        |rel: &Grid<f32>, est: &AffineEstimate| worst_relative_error(&depth0, &mask0, rel, est);
    let disparity = |sign: f32| {
        depth0.map(|&z| {
            if z.is_finite() {
                sign * (2.0 / z) + 5.0
            } else {
                f32::NAN
            }
        })
    };
    // Depth Anything's order (nearer is larger): recovered within 1.5 %, α = 1/2.
    let rel = disparity(1.0);
    let est = estimate(&rel, true);
    assert!(worst(&rel, &est) < 0.015, "{est:?}");
    assert!((est.affine.alpha - 0.5).abs() < 0.01, "{est:?}");
    // A map in the reverse order (nearer is smaller): the free search fits it with α < 0, the
    // order-preserving one cannot, whatever the Chamfer cost says.
    let reversed = disparity(-1.0);
    let free = estimate(&reversed, false);
    assert!(
        free.affine.alpha < 0.0 && worst(&reversed, &free) < 0.015,
        "{free:?}"
    );
    let kept = estimate(&reversed, true);
    assert!(kept.affine.alpha > 0.0, "{kept:?}");
    assert!(worst(&reversed, &kept) > 0.05, "{kept:?}");
}

/// A view's pose, skeleton distance map and subsampled skeleton pixels.
type View = (Pose<World, CameraOptical>, Grid<f32>, Vec<(f64, f64)>);

#[test]
fn refinement_pulls_a_displaced_spline_onto_the_skeletons() {
    let cam = camera();
    let pts = truth();
    let eyes = [
        Point3::new(0.2, 0.0, 0.85),
        Point3::new(0.3, 0.1, 1.0),
        Point3::new(0.45, -0.15, 0.9),
        Point3::new(0.55, 0.1, 0.95),
    ];
    let views: Vec<View> = eyes
        .iter()
        .map(|&eye| {
            let pose = look_at(eye, Point3::new(0.6, 0.0, 0.45));
            let (mask, _) = render(&cam, &pose, &pts, 3);
            let skel = zhang_suen(&mask);
            let px = skel
                .foreground()
                .step_by(5)
                .map(|(u, v)| (u as f64, v as f64))
                .collect();
            (pose, distance_to_foreground(&skel).unwrap(), px)
        })
        .collect();
    let reference = reference_through(&pts);
    // Start 8 mm off, with a wobble.
    let start_ctrl: Vec<Point3<f64>> = (0..20)
        .map(|i| {
            let t = i as f64 / 19.0;
            let p = Point3::new(
                0.45 + 0.3 * t,
                0.12 * (std::f64::consts::TAU * t).sin(),
                0.45,
            );
            p + Vector3::new(0.004, -0.005, 0.004 + 0.002 * (7.0 * t).sin())
        })
        .collect();
    let start = BSpline::clamped_uniform(start_ctrl).unwrap();
    let before = evaluate(&start, &reference, None);
    let rv: Vec<RefineView<'_>> = views
        .iter()
        .map(|(pose, dt, px)| RefineView {
            camera_from_world: pose.inverse(),
            skeleton_distance: dt,
            skeleton_pixels: px,
        })
        .collect();
    // `default` with the thesis' solver and budget
    let mut lbfgs = Config::default_config();
    lbfgs.name = "default with L-BFGS".into();
    lbfgs.refine.solver = RefineSolver::Lbfgs;
    lbfgs.refine.rigid = Config::thesis().refine.rigid;
    lbfgs.refine.coarse = Config::thesis().refine.coarse;
    lbfgs.refine.fine = Config::thesis().refine.fine;
    assert_eq!(
        Config::default_config().refine.solver,
        RefineSolver::LevenbergMarquardt
    );
    let mut evaluations = Vec::new();
    for config in [Config::thesis(), Config::default_config(), lbfgs] {
        let (refined, report) = refine(&start, &cam, &rv, &config.refine);
        evaluations.push(report.stages.iter().map(|s| s.evaluations).sum::<u64>());
        eprintln!(
            "{}: {:.2} mm -> {:.2} mm, {report:?}",
            config.name,
            before.error.median * 1e3,
            evaluate(&refined, &reference, None).error.median * 1e3
        );
        let after = evaluate(&refined, &reference, None);
        assert!(
            report.chamfer_after_px < report.chamfer_before_px / 3.0,
            "{report:?}"
        );
        assert!(
            after.error.median < before.error.median / 3.0 && after.error.median < 0.002,
            "{}: {:.2} mm -> {:.2} mm",
            config.name,
            before.error.median * 1e3,
            after.error.median * 1e3
        );
        assert_eq!(report.stages.len(), 3);
        // Projections of the refined spline lie on the skeletons.
        let (pose, dt, _) = &views[3];
        let inv = pose.inverse();
        for u in refined.resample_n(50) {
            let c = inv.transform_point(&refined.point(u));
            let uv: Point2<f64> = cam.project_pinhole(&c).unwrap();
            let s = dlo_core::sampling::sample_bilinear(dt, uv.x, uv.y);
            assert!(
                s.value < 3.0,
                "{}: sample {u} is {} px off",
                config.name,
                s.value
            );
        }
    }
    // `default`'s Gauss–Newton steps get there in fewer evaluations than L-BFGS's line searches.
    assert!(evaluations[1] < evaluations[2], "{evaluations:?}");
}

/// An estimator that has seen the S-curve from the four eyes of the refinement test, with exact
/// poses, and the reference spline of the curve.
fn estimator_of_the_s_curve(config: Config) -> (Estimator, BSpline) {
    let cam = camera();
    let pts = truth();
    let mut estimator = Estimator::new(Reconstructor::new(cam.clone(), config));
    let eyes = [
        Point3::new(0.2, 0.0, 0.85),
        Point3::new(0.3, 0.1, 1.0),
        Point3::new(0.45, -0.15, 0.9),
        Point3::new(0.55, 0.1, 0.95),
    ];
    for (i, eye) in eyes.into_iter().enumerate() {
        let pose = look_at(eye, Point3::new(0.6, 0.0, 0.45));
        let (mask, depth) = render(&cam, &pose, &pts, 3);
        // Depth Anything's kind: inverse depth, here with a scale and shift the method must find
        let disparity = RelativeDepth {
            frame: 0,
            kind: DepthKind::Disparity,
            values: Grid::from_fn(640, 480, |u, v| {
                let z = *depth.at(u, v);
                if z.is_finite() {
                    3.0 / z + 0.5
                } else {
                    0.5
                }
            }),
        };
        let frame = Frame {
            mask,
            world_from_camera: pose,
        };
        let record = estimator
            .push(&frame, (i == 0).then_some(&disparity), &StepClock::new(0))
            .unwrap();
        assert!(
            !matches!(record.used, ViewUse::Skipped { .. }),
            "view {i}: {record:?}"
        );
    }
    let reference = reference_through(&pts);
    (estimator, reference)
}

#[test]
fn a_felt_surface_sets_the_height_at_the_grasp_point_to_it_plus_the_radius_from_the_masks() {
    let config = Config::default_config();
    let sigma = config.grasp.descent.unwrap().surface_sigma_m;
    assert!(sigma > 0.0, "default holds the estimate to the surface");
    let (mut estimator, reference) = estimator_of_the_s_curve(config);
    let before = estimator.spline().unwrap().clone();
    let u = dlo_core::grasp::grasp_parameter(&before, Config::default_config().grasp.point);
    // the masks are bands 3 px either side of the projection: 3.5 px to their edge, at a grasp
    // point 0.45–0.6 m from the cameras under f = 460 px, a radius of 3.4–4.6 mm
    let clock = StepClock::new(1000);
    // the table where the masks' radius puts it under the true centreline (z = 0.45): the height
    // there comes back to the centreline's, and the whole estimate nearer the curve
    let surface = 0.45 - 0.0038;
    let fix = estimator.feel_surface(surface, &clock).unwrap().clone();
    let after = estimator.spline().unwrap();
    let err0 = evaluate(&before, &reference, None).error.median;
    let err = evaluate(after, &reference, None).error.median;
    eprintln!(
        "radius {:.2} mm; z {:.2} -> {:.2} mm (target {:.2}); error {:.2} -> {:.2} mm",
        fix.radius_m * 1e3,
        fix.before_z_m * 1e3,
        fix.after_z_m * 1e3,
        (surface + fix.radius_m) * 1e3,
        err0 * 1e3,
        err * 1e3
    );
    assert!(
        (0.0034..0.0047).contains(&fix.radius_m),
        "radius {:.2} mm",
        fix.radius_m * 1e3
    );
    assert_eq!(fix.before_z_m, before.point(u).z);
    assert_eq!(fix.after_z_m, after.point(u).z);
    assert!(
        (fix.after_z_m - (surface + fix.radius_m)).abs() < 0.0003,
        "{:.2} mm off the target",
        (fix.after_z_m - surface - fix.radius_m) * 1e3
    );
    assert!(err < err0, "{:.2} -> {:.2} mm", err0 * 1e3, err * 1e3);
    assert_eq!(estimator.surface(), Some(&fix));
    assert_eq!(
        estimator.timings().last().map(|t| t.stage.as_str()),
        Some("surface")
    );

    // a surface felt 2 mm lower: the height follows it, the views cannot hold it
    let (mut low, _) = estimator_of_the_s_curve(Config::default_config());
    let lower = low.feel_surface(surface - 0.002, &clock).unwrap();
    assert!(
        (lower.after_z_m - (fix.after_z_m - 0.002)).abs() < 0.0005,
        "{:.2} mm",
        (lower.after_z_m - fix.after_z_m) * 1e3
    );
    assert_eq!(lower.radius_m, fix.radius_m);
}

#[test]
fn a_surface_the_estimator_cannot_use_leaves_the_estimate_as_it_was() {
    let clock = StepClock::new(0);
    let mut off = Config::default_config();
    off.grasp.descent.as_mut().unwrap().surface_sigma_m = 0.0;
    let (mut estimator, _) = estimator_of_the_s_curve(off);
    let before = estimator.spline().cloned();
    assert_eq!(
        estimator.feel_surface(0.44, &clock).unwrap_err(),
        SurfaceError::Off
    );
    assert_eq!(estimator.spline().cloned(), before);

    let (mut estimator, _) = estimator_of_the_s_curve(Config::default_config());
    let before = estimator.spline().cloned();
    assert!(matches!(
        estimator.feel_surface(f64::NAN, &clock),
        Err(SurfaceError::NotFinite(_))
    ));
    assert_eq!(estimator.spline().cloned(), before);
    assert!(estimator.surface().is_none());

    let mut empty = Estimator::new(Reconstructor::new(camera(), Config::default_config()));
    assert_eq!(
        empty.feel_surface(0.44, &clock).unwrap_err(),
        SurfaceError::NoEstimate
    );
}

/// The reference: an interpolating spline (40 control points, no smoothing) through the DLO's
/// true centreline points.
fn reference_through(pts: &[Point3<f64>]) -> dlo_core::bspline::BSpline {
    dlo_core::fit::fit_smoothing(
        pts,
        &dlo_core::fit::FitParams {
            n_control_points: 40,
            smoothing: 0.0,
        },
    )
    .unwrap()
    .spline
}
