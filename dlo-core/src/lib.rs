#![warn(missing_docs)]
//! The math of DLOGrasp: reconstructing a deformable linear object (cable, tube) as a 3D cubic
//! B-spline from hand-camera masks and known poses, and planning its grasp — the method of the
//! thesis "Cable Manipulation by a Mobile Robot" (chapters 3–4), with our fixes for its weaknesses.
//!
//! This crate does no I/O and no IPC: processes and the CLI feed it decoded masks and poses.
//!
//! | module | thesis |
//! |---|---|
//! | [`camera`], [`undistort`] | 3.3 pinhole + Brown–Conrady |
//! | [`pose`] | typed rigid poses, slerp (4.3) |
//! | [`bspline`], [`fit`] | 3.5 B-splines, smoothing fit |
//! | [`thinning`], [`edt`], [`sampling`] | 3.4 Zhang–Suen, 3.6 EDT and Chamfer |
//! | [`skeleton`] | 4.1.2 skeleton graph |
//! | [`init`] | 4.1.1 depth affine, 4.1.2 initial spline |
//! | [`refine`] | 4.4 refinement |
//! | [`grasp`] | 4.2, 4.3, 4.5 grasp and control law |
//! | [`metrics`] | 5.5 evaluation |
//! | [`estimator`] | the episode: initialisation, one refinement per view, skipped views, the grasp |
//! | [`pipeline`] | the method's steps ([`pipeline::Reconstructor`]) and the offline reconstruction |
//!
//! ```
//! use dlo_core::bspline::BSpline;
//! use nalgebra::Point3;
//! let s = BSpline::clamped_uniform((0..5).map(|i| Point3::new(0.1 * i as f64, 0.0, 0.45)).collect()).unwrap();
//! assert!((s.arc_length() - 0.4).abs() < 1e-9);
//! ```

pub mod align;
pub mod bspline;
pub mod camera;
pub mod carve;
pub mod centreline;
pub mod clock;
pub mod config;
pub mod edt;
pub mod estimator;
pub mod fit;
pub mod grasp;
pub mod grid;
pub mod init;
pub mod metrics;
pub mod pipeline;
pub mod pose;
pub mod quality;
pub mod refine;
pub mod rounding;
pub mod sampling;
pub mod skeleton;
pub mod solver;
pub mod thinning;
pub mod undistort;
