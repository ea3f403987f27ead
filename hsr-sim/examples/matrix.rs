//! Runs the scenario matrix once per configuration, single-threaded, one line per episode — the
//! quick look used while tuning (`dlograsp bench` is the tool). The ablations of the README and the
//! issue notes were run with it:
//!
//! ```text
//! cargo run --release -p hsr-sim --example matrix -- [ID-SUBSTRING]
//!   EXACT_PERCEPTION=1  exact masks      EXACT_ROBOT=1  exact poses
//!   NO_ARM=1            no arm error     NO_DRIFT=1     no odometry drift
//!   ZERO=gaps,ends,blobs,attach,boundary,lowfreq   switch single perception errors off
//!   CONFIG=FILE         one configuration instead of thesis + default
//!   STAGES=1            per stage: median error / mean z offset (mm) and the pose errors
//! ```
use dlo_core::clock::MonotonicClock;
use dlo_core::config::Config;
use dlo_core::pipeline::Reconstructor;
use hsr_sim::{EpisodeSettings, Perception, RobotSpec, Scene, SceneSpec, Simulator};

fn main() {
    let filter = std::env::args().nth(1).unwrap_or_default();
    let sim = Simulator::default();
    let clock = MonotonicClock::new();
    let mut settings = EpisodeSettings::default();
    if std::env::var("EXACT_PERCEPTION").is_ok() {
        settings.perception = Perception::Exact;
    }
    if std::env::var("EXACT_ROBOT").is_ok() {
        settings.robot = RobotSpec::exact();
    }
    if std::env::var("NO_ARM").is_ok() {
        settings.robot.arm_sigma_m = 0.0;
        settings.robot.arm_sigma_rad = 0.0;
    }
    if std::env::var("NO_DRIFT").is_ok() {
        settings.robot.drift_translation_per_m = 0.0;
        settings.robot.drift_yaw_per_m = 0.0;
    }
    let mut configs = vec![Config::thesis(), Config::default_config()];
    if let Ok(path) = std::env::var("CONFIG") {
        let text = std::fs::read_to_string(&path).unwrap_or_default();
        configs = vec![Config::from_toml_str(&text).unwrap_or_else(|e| panic!("{path}: {e}"))];
    }
    for config in configs {
        let method = Reconstructor::new(sim.camera().clone(), config.clone());
        let mut ok = 0;
        let mut n = 0;
        for spec in SceneSpec::matrix(1) {
            if !spec.id().contains(&filter) {
                continue;
            }
            let scene = Scene::generate(spec);
            let mut settings = settings;
            if let Ok(zero) = std::env::var("ZERO") {
                let mut p = hsr_sim::PerceptionSpec::for_condition(spec.kind, spec.texture);
                for f in zero.split(',') {
                    match f {
                        "attach" => p.attachment_prob = 0.0,
                        "blobs" => p.blobs = 0.0,
                        "ends" => p.missed_end_prob = 0.0,
                        "gaps" => p.gaps_per_m = 0.0,
                        "boundary" => p.boundary_px = 0.0,
                        "lowfreq" => p.lowfreq_rel = 0.0,
                        _ => {}
                    }
                }
                settings.perception = hsr_sim::Perception::Custom(p);
            }
            let e = sim.run_episode(&scene, &method, &settings, &clock);
            n += 1;
            if std::env::var("STAGES").is_ok() {
                let r = &e.references[e.matched_strand];
                let per: Vec<String> = e
                    .splines
                    .iter()
                    .map(|sp| {
                        let m = dlo_core::metrics::evaluate(sp, r, None);
                        let dz: f64 = sp
                            .resample_n(50)
                            .iter()
                            .map(|&u| {
                                let p = sp.point(u);
                                p.z - r.closest_point(&p).point.z
                            })
                            .sum::<f64>()
                            / 50.0;
                        format!("{:.1}/{:+.1}", m.error.median * 1e3, dz * 1e3)
                    })
                    .collect();
                let drift: Vec<String> = e
                    .views
                    .iter()
                    .map(|v| {
                        let d = v.frame.world_from_camera.translation()
                            - v.true_world_from_camera.translation();
                        format!("{:.1}", d.norm() * 1e3)
                    })
                    .collect();
                println!(
                    "    stages med/dz {}   pose err mm {}",
                    per.join(" "),
                    drift.join(" ")
                );
            }
            ok += usize::from(e.success());
            let (med, cov, len, gz) =
                e.metrics
                    .as_ref()
                    .map_or((f64::NAN, f64::NAN, f64::NAN, f64::NAN), |m| {
                        (
                            m.error.median * 1e3,
                            m.coverage * 100.0,
                            m.length_ratio,
                            m.grasp.map_or(f64::NAN, |g| g.vector.z * 1e3),
                        )
                    });
            println!(
                "{:8} {:32} {:16} med {:6.2} mm cov {:5.1} % len {:5.2} gz {:6.2} mm {:.0} ms",
                config.name,
                spec.id(),
                e.outcome_name(),
                med,
                cov,
                len,
                gz,
                e.compute_ns() as f64 / 1e6
            );
        }
        println!("{}: {ok}/{n}", config.name);
    }
}
