//! Accuracy on clean synthetic captures (issue: six views along a look-and-move approach, exact
//! poses, masks rendered from a known tube): `default` must reach a median reconstruction error of
//! at most 2 mm with at least 90 % coverage on every scene. `thesis` runs on the same scenes and
//! is printed beside it (`cargo test --test accuracy -- --nocapture`).

#![allow(clippy::unwrap_used, clippy::expect_used)] // test helpers panic on failure by design

use dlo_core::config::Config;
use dlo_core::metrics::Metrics;
use hsr_sim::{write_synthetic_capture, DloSpec, SynthOptions};

fn run_scene(dir: &std::path::Path, options: &SynthOptions, config: Config) -> Metrics {
    let capture = dir.join(format!(
        "capture-{}-{}",
        options.seed, options.dlo.diameter_m
    ));
    if !capture.join("frames.json").exists() {
        write_synthetic_capture(&capture, options).unwrap();
    }
    let out = dir.join(format!(
        "{}-{}-{}.json",
        config.name, options.seed, options.dlo.diameter_m
    ));
    dlograsp::reconstruct::run(&capture, &out, config, None).unwrap();
    dlograsp::evaluate::run(&out, &capture.join("reference.json")).unwrap()
}

#[test]
fn default_reaches_2_mm_median_and_90_percent_coverage_on_clean_scenes() {
    let dir = tempfile::tempdir().unwrap();
    let scenes: Vec<SynthOptions> = (1..=5)
        .map(|seed| SynthOptions {
            seed,
            ..SynthOptions::default()
        })
        .chain((6..=7).map(|seed| SynthOptions {
            seed,
            dlo: DloSpec::tube(),
            ..SynthOptions::default()
        }))
        .collect();
    println!("scene | config | median mm | q75 mm | coverage % | length ratio | grasp |z| mm");
    for options in &scenes {
        for config in [Config::thesis(), Config::default_config()] {
            let name = config.name.clone();
            let m = run_scene(dir.path(), options, config);
            let gz = m.grasp.map_or(f64::NAN, |g| g.vector.z.abs() * 1e3);
            println!(
                "{} | {name} | {:.2} | {:.2} | {:.1} | {:.3} | {:.2}",
                options.seed,
                m.error.median * 1e3,
                m.error.q75 * 1e3,
                m.coverage * 100.0,
                m.length_ratio,
                gz
            );
            if name == "default" {
                assert!(
                    m.error.median <= 0.002,
                    "scene {}: median {:.2} mm",
                    options.seed,
                    m.error.median * 1e3
                );
                assert!(
                    m.coverage >= 0.90,
                    "scene {}: coverage {:.1} %",
                    options.seed,
                    m.coverage * 100.0
                );
            }
        }
    }
}

#[test]
fn default_stays_robust_to_mask_noise_where_thesis_loses_the_dlo() {
    // Ragged boundaries, a gap and a false-positive blob in every view; exact poses (pose errors
    // are reported separately in the issue notes: with the views' short baselines a 0.1° error
    // already moves the depth by millimetres).
    let noise = hsr_sim::NoiseSpec {
        position_sigma_m: 0.0,
        rotation_sigma_rad: 0.0,
        ..hsr_sim::NoiseSpec::moderate()
    };
    let dir = tempfile::tempdir().unwrap();
    println!("scene | config | median mm | coverage % | length ratio");
    for seed in 1..=3 {
        let options = SynthOptions {
            seed,
            noise: Some(noise),
            ..SynthOptions::default()
        };
        let thesis = run_scene(dir.path(), &options, Config::thesis());
        let default = run_scene(dir.path(), &options, Config::default_config());
        for (name, m) in [("thesis", &thesis), ("default", &default)] {
            println!(
                "{seed} | {name} | {:.2} | {:.1} | {:.3}",
                m.error.median * 1e3,
                m.coverage * 100.0,
                m.length_ratio
            );
        }
        assert!(
            default.error.median <= 0.003,
            "scene {seed}: {:?}",
            default.error
        );
        assert!(
            (0.9..=1.1).contains(&default.length_ratio),
            "scene {seed}: {}",
            default.length_ratio
        );
        assert!(
            default.coverage >= 0.75,
            "scene {seed}: {}",
            default.coverage
        );
        assert!(default.coverage > thesis.coverage, "scene {seed}");
    }
}
