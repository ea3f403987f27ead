//! `Reconstructor::prepare` works on the mask's bounding box (issue 14): on the simulator's
//! masks its views are bit for bit those of the full-image steps it replaced.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use dlo_core::centreline::{majority_filter, prune_spurs};
use dlo_core::config::Config;
use dlo_core::edt::distance_to_foreground;
use dlo_core::pipeline::{Frame, Reconstructor};
use dlo_core::skeleton::extend_ends;
use dlo_core::thinning::zhang_suen;
use dlo_core::undistort::UndistortMap;
use hsr_sim::perception::NoiseSpec;
use hsr_sim::scene::DloSpec;
use hsr_sim::{synthesize, SynthOptions};

/// `pipeline`'s END_LOOKBACK_PX and MAX_COVERAGE_PIXELS.
const END_LOOKBACK_PX: usize = 8;
const MAX_COVERAGE_PIXELS: usize = 80;

#[test]
fn prepare_in_the_region_of_interest_is_the_full_image_result() {
    let mut checked = 0;
    for seed in 1..=3 {
        for (dlo, noise) in [
            (DloSpec::cable(), None),
            (DloSpec::tube(), Some(NoiseSpec::moderate())),
            (DloSpec::cable(), Some(NoiseSpec::moderate())),
        ] {
            let syn = synthesize(&SynthOptions {
                seed,
                dlo,
                noise,
                ..SynthOptions::default()
            })
            .expect("synthesize");
            let map = UndistortMap::new(&syn.camera);
            for config in [Config::thesis(), Config::default_config()] {
                let sk = config.skeleton;
                let r = Reconstructor::new(syn.camera.clone(), config);
                for (i, frame) in syn.frames.iter().enumerate() {
                    let view = r.prepare(i, frame);
                    let full = full_image(&map, &syn.camera, frame, &sk);
                    let (Ok(view), Some((mask, skeleton, distance, pixels))) = (&view, &full)
                    else {
                        assert_eq!(view.is_ok(), full.is_some(), "seed {seed} frame {i}");
                        continue;
                    };
                    assert!(view.mask == *mask, "seed {seed} frame {i}: mask");
                    assert!(
                        view.skeleton == *skeleton,
                        "seed {seed} frame {i}: skeleton"
                    );
                    let same_distance = view
                        .skeleton_distance
                        .data()
                        .iter()
                        .zip(distance.data())
                        .all(|(a, b)| a.to_bits() == b.to_bits());
                    assert!(same_distance, "seed {seed} frame {i}: distance");
                    assert_eq!(view.skeleton_pixels, *pixels, "seed {seed} frame {i}");
                    checked += 1;
                }
            }
        }
    }
    assert!(checked >= 90, "{checked} views compared");
}

#[allow(clippy::type_complexity)]
fn full_image(
    map: &UndistortMap,
    camera: &dlo_core::camera::Camera,
    frame: &Frame,
    sk: &dlo_core::config::SkeletonConfig,
) -> Option<(
    dlo_core::grid::Mask,
    dlo_core::grid::Mask,
    dlo_core::grid::Grid<f32>,
    Vec<(f64, f64)>,
)> {
    let mask = if camera.distortion().is_zero() {
        frame.mask.clone()
    } else {
        map.remap_mask(&frame.mask).unwrap()
    };
    let mask = if sk.majority_filter {
        majority_filter(&mask)
    } else {
        mask
    };
    if mask.count() == 0 {
        return None;
    }
    let mut skeleton = zhang_suen(&mask);
    if sk.prune_spurs_px > 0 {
        skeleton = prune_spurs(&skeleton, sk.prune_spurs_px);
    }
    if sk.extend_ends {
        skeleton = extend_ends(&skeleton, &mask, END_LOOKBACK_PX);
    }
    let distance = distance_to_foreground(&skeleton).ok()?;
    let all: Vec<(usize, usize)> = skeleton.foreground().collect();
    let stride = all.len().div_ceil(MAX_COVERAGE_PIXELS).max(1);
    let pixels = all
        .iter()
        .step_by(stride)
        .map(|&(u, v)| (u as f64, v as f64))
        .collect();
    Some((mask, skeleton, distance, pixels))
}
