//! End-to-end tests of the simulator commands of the `dlograsp` binary: `simulate` writes a
//! closed-loop episode that `reconstruct` replays to the identical spline, `carve` recovers a
//! reference from it, and `bench` writes its report folder.

#![allow(clippy::unwrap_used, clippy::expect_used)] // test helpers panic on failure by design

mod common;

use std::path::Path;
use std::process::Output;

use common::{dlograsp, s};

fn ok(out: &Output) -> String {
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

fn json(path: &Path) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(path).unwrap()).unwrap()
}

#[test]
fn a_simulated_episode_replays_offline_exactly_and_carves() {
    let dir = tempfile::tempdir().unwrap();
    let capture = dir.path().join("episode");
    let line = ok(&dlograsp(&[
        "simulate",
        s(&capture),
        "--dlo",
        "tube",
        "--texture",
        "wood",
        "--layout",
        "coil",
        "--seed",
        "3",
    ]));
    assert!(line.contains("tube-wood-coil-s3"), "{line}");
    for f in [
        "camera.json",
        "frames.json",
        "reference.json",
        "episode.json",
        "spline.json",
    ] {
        assert!(capture.join(f).exists(), "{f}");
    }
    assert!(capture.join("rgb/005.png").exists());
    let truth = json(&capture.join("episode.json"));
    assert_eq!(truth["scene"]["layout"], "coil");

    // Replay: the offline reconstruction of the exported capture is the live run's spline.
    let replayed = dir.path().join("replayed.json");
    ok(&dlograsp(&[
        "reconstruct",
        s(&capture),
        "--out",
        s(&replayed),
    ]));
    let (live, again) = (json(&capture.join("spline.json")), json(&replayed));
    assert_eq!(live["control_points"], again["control_points"]);
    assert_eq!(live["knots"], again["knots"]);
    assert_eq!(live["grasp"]["position"], again["grasp"]["position"]);

    // carve: a reference from the six masks alone (no side views) lies near the truth.
    let carved = dir.path().join("carved.json");
    let line = ok(&dlograsp(&[
        "carve",
        s(&capture),
        "--out",
        s(&carved),
        "--voxel",
        "0.003",
    ]));
    assert!(line.contains("voxels"), "{line}");
    let m: serde_json::Value = serde_json::from_str(&ok(&dlograsp(&[
        "evaluate",
        s(&carved),
        s(&capture.join("reference.json")),
        "--json",
    ])))
    .unwrap();
    let median = m["error_m"]["median"].as_f64().unwrap();
    assert!(median < 0.012, "carved reference is {median} m off");
}

/// Simulates every layout of the Tube on the patterned tablecloth (where a quarter of the views
/// see nothing) for `seeds` with `config`, exports each episode, and replays every one that wrote
/// a spline offline. Returns how many of those had a skipped view.
fn tablecloth_tubes_replay_exactly(config: &str, seeds: &[u64]) -> usize {
    let dir = tempfile::tempdir().unwrap();
    let (mut replayed, mut with_skips) = (0, 0);
    for seed in seeds {
        for layout in ["arc", "s-curve", "wave", "coil", "spiral", "crossing"] {
            let capture = dir.path().join(format!("{layout}-s{seed}"));
            ok(&dlograsp(&[
                "simulate",
                s(&capture),
                "--dlo",
                "tube",
                "--texture",
                "tablecloth",
                "--layout",
                layout,
                "--seed",
                &seed.to_string(),
                "--config",
                config,
            ]));
            let live = capture.join("spline.json");
            if !live.exists() {
                continue; // stopped before the initialisation: nothing to replay
            }
            let offline = dir.path().join(format!("{layout}-s{seed}.json"));
            let run = dlograsp(&[
                "reconstruct",
                s(&capture),
                "--out",
                s(&offline),
                "--config",
                config,
            ]);
            let id = format!("{config} {layout} seed {seed}");
            // The quality gate refuses offline (exit 3) exactly the estimates it refused live.
            let refused_live = json(&capture.join("episode.json"))["stopped"]["stage"]
                .as_str()
                .is_some_and(|stage| stage.starts_with("quality"));
            let expected = if refused_live { 3 } else { 0 };
            assert_eq!(
                run.status.code(),
                Some(expected),
                "{id}: {}",
                String::from_utf8_lossy(&run.stderr)
            );
            let (live, again) = (json(&live), json(&offline));
            assert_eq!(live["control_points"], again["control_points"], "{id}");
            assert_eq!(live["knots"], again["knots"], "{id}");
            assert_eq!(live["grasp"], again["grasp"], "{id}");
            replayed += 1;
            let skipped = again["diagnostics"]["views"]
                .as_array()
                .unwrap()
                .iter()
                .filter(|v| v["use"] == "skipped")
                .count();
            with_skips += usize::from(skipped > 0);
        }
    }
    assert!(
        replayed >= 4,
        "{config}: only {replayed} episodes wrote a spline"
    );
    with_skips
}

#[test]
fn tablecloth_tube_episodes_with_skipped_views_replay_exactly_default() {
    let with_skips = tablecloth_tubes_replay_exactly("default", &[1, 2]);
    assert!(with_skips >= 2, "{with_skips} episodes had a skipped view");
}

#[test]
fn tablecloth_tube_episodes_with_skipped_views_replay_exactly_thesis() {
    let with_skips = tablecloth_tubes_replay_exactly("thesis", &[1]);
    assert!(with_skips >= 1, "{with_skips} episodes had a skipped view");
}

#[test]
fn bench_writes_its_report() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("bench");
    let stdout = ok(&dlograsp(&[
        "bench",
        "--out",
        s(&out),
        "--only",
        "cable-black-arc",
        "--jobs",
        "2",
        "--robot",
        "exact",
        "--perception",
        "exact",
    ]));
    assert!(
        stdout.contains("thesis") && stdout.contains("default"),
        "{stdout}"
    );
    for f in [
        "summary.md",
        "table.md",
        "episodes.csv",
        "episodes.json",
        "reconstruction_error.png",
        "grasp_error.png",
    ] {
        assert!(out.join(f).exists(), "{f}");
    }
    let episodes = json(&out.join("episodes.json"));
    let list = episodes.as_array().unwrap();
    assert_eq!(list.len(), 2, "one scene × two configurations");
    // With exact perception and poses the arc is grasped by both, within millimetres.
    for e in list {
        assert_eq!(e["success"], true, "{e}");
        assert!(e["error_mm"][2].as_f64().unwrap() < 3.0, "{e}");
    }
    let summary = std::fs::read_to_string(out.join("summary.md")).unwrap();
    assert!(
        summary.contains("27 / 42 (64 %)"),
        "the thesis' figures are beside ours"
    );
    let img = image::open(out.join("grasp_error.png")).unwrap();
    assert!(img.width() >= 800);
    // Bad arguments name the flag.
    let bad = dlograsp(&["bench", "--out", s(&out), "--only", "no-such-scene"]);
    assert!(!bad.status.success());
    assert!(String::from_utf8_lossy(&bad.stderr).contains("--only"));
    let bad = dlograsp(&["simulate", s(&dir.path().join("x")), "--layout", "knot"]);
    assert!(String::from_utf8_lossy(&bad.stderr).contains("--layout knot"));
}
