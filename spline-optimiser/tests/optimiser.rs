//! The optimiser's own decisions, without shared memory: what it publishes for each mask, that
//! an unusable view is skipped without touching the estimate, and that its states carry exactly
//! the spline of the offline reconstruction of the same views.

#![allow(clippy::unwrap_used, clippy::expect_used)] // tests panic on failure by design

use dlo_core::clock::StepClock;
use dlo_core::config::Config;
use dlo_core::grid::Mask;
use dlo_core::pipeline::reconstruct;
use dlo_ipc::convert::{camera_to_wire, pose_to_wire, spline_from_state};
use hsr_sim::synth::{synthesize, SynthOptions, Synthetic};
use shm_schema::kinds::ImageEncoding;
use shm_schema::{DepthKind, FrameHeader, Pose7, SplineState, SplineStatus};
use spline_optimiser::{MaskError, Optimiser, Step};

fn episode() -> Synthetic {
    synthesize(&SynthOptions {
        seed: 3,
        ..SynthOptions::default()
    })
    .unwrap()
}

fn header(ep: &Synthetic, i: usize) -> FrameHeader {
    FrameHeader::new(
        100 + i as u64,
        0,
        ep.camera.width() as u32,
        ep.camera.height() as u32,
        ImageEncoding::Rgb8,
        pose_to_wire(&ep.frames[i].world_from_camera),
        camera_to_wire(&ep.camera),
    )
}

fn bytes(mask: &Mask) -> Vec<u8> {
    mask.data()
        .iter()
        .map(|&p| if p { 255 } else { 0 })
        .collect()
}

fn state(step: Step) -> SplineState {
    match step {
        Step::State(s) => *s,
        Step::Kept => panic!("no state"),
    }
}

fn optimiser(ep: &Synthetic) -> Optimiser {
    let mut o = Optimiser::new(Config::default_config(), 7);
    o.depth(
        header(ep, 0).frame_id,
        DepthKind::Disparity,
        ep.depth.values.clone(),
    );
    o
}

#[test]
fn states_follow_the_views_and_match_the_offline_reconstruction() {
    let ep = episode();
    let mut o = optimiser(&ep);
    let empty = vec![0u8; ep.camera.width() * ep.camera.height()];
    let mut states = Vec::new();
    for i in 0..ep.frames.len() {
        // The segmenter finds nothing in frame 3.
        let mask = if i == 3 {
            empty.clone()
        } else {
            bytes(&ep.frames[i].mask)
        };
        let step = o.mask(&header(&ep, i), &mask).unwrap();
        if i == 0 {
            assert_eq!(step, Step::Kept, "the anchor publishes nothing");
            continue;
        }
        states.push(state(step));
    }
    let statuses: Vec<_> = states.iter().map(|s| s.status().unwrap()).collect();
    assert_eq!(statuses[0], SplineStatus::Initialised);
    assert!(statuses[1..].iter().all(|s| *s == SplineStatus::Refined));
    // The skipped view repeats the spline with no work and names only the used frames.
    let (before, skipped) = (&states[1], &states[2]);
    assert_eq!(skipped.control_points(), before.control_points());
    assert_eq!(skipped.iterations, 0);
    assert!(skipped.cost.is_nan());
    assert_eq!(skipped.frame_ids(), [100, 101, 102]);
    assert!(states[3].iterations > 0 && states[3].cost.is_finite());
    assert_eq!(states[4].frame_ids(), [100, 101, 102, 104, 105]);
    assert!(states.iter().all(|s| s.episode == 7));
    let reasons: Vec<String> = o
        .estimator()
        .unwrap()
        .skipped()
        .map(ToString::to_string)
        .collect();
    assert_eq!(reasons, ["frame 3: the mask has no DLO pixel"]);

    // The same views offline: the identical spline.
    let mut frames = ep.frames.clone();
    frames[3].mask = Mask::filled(ep.camera.width(), ep.camera.height(), false);
    let offline = reconstruct(
        ep.camera.clone(),
        &frames,
        &ep.depth,
        Config::default_config(),
        &StepClock::new(0),
    )
    .unwrap();
    assert_eq!(spline_from_state(&states[4]).unwrap(), offline.spline);
}

#[test]
fn no_usable_first_view_is_an_invalid_state() {
    let ep = episode();
    let mut o = optimiser(&ep);
    let empty = vec![0u8; ep.camera.width() * ep.camera.height()];
    let s = state(o.mask(&header(&ep, 0), &empty).unwrap());
    assert_eq!(s.status().unwrap(), SplineStatus::Invalid);
    assert_eq!(s.frame_ids(), [100]);
}

#[test]
fn an_undecodable_view_is_skipped_and_a_misfit_one_refused() {
    let ep = episode();
    let mut o = optimiser(&ep);
    for i in 0..2 {
        o.mask(&header(&ep, i), &bytes(&ep.frames[i].mask)).unwrap();
    }
    // A non-finite pose: the view is skipped, the estimate stands.
    let mut h = header(&ep, 2);
    h.world_from_camera = Pose7 {
        translation: [f64::NAN, 0.0, 0.0],
        ..h.world_from_camera
    };
    let s = state(o.mask(&h, &bytes(&ep.frames[2].mask)).unwrap());
    assert_eq!(s.iterations, 0);
    let record = o.estimator().unwrap().last_record().unwrap();
    assert!(
        matches!(
            &record.used,
            dlo_core::estimator::ViewUse::Skipped { stage: "input", .. }
        ),
        "{record:?}"
    );
    // A mask of another size than the episode's camera cannot be any view of it.
    let mut h = header(&ep, 3);
    h.width /= 2;
    h.height /= 2;
    let small = vec![255u8; (h.width * h.height) as usize];
    let e = o.mask(&h, &small).unwrap_err();
    assert!(matches!(e, MaskError::Input { frame: 103, .. }), "{e}");
    assert!(e.to_string().contains("frame 103"), "{e}");
}
