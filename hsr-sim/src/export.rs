//! Exports a simulated episode as a capture folder (docs/formats.md), so that `reconstruct` and
//! `evaluate` can replay it offline: the reported masks and poses, the rendered RGB images, frame
//! 0's relative disparity, the ground truth (`reference.json`, and `reference-<k>.json` for further
//! strands) and `episode.json` with what only the simulator knows (true poses, the scene, the
//! outcome).

use std::path::Path;

use dlo_capture::{
    write_atomic, CaptureError, CaptureWriter, FrameRecord, GraspRecord, SplineFile,
};
use dlo_core::pose::{CameraOptical, Pose, World};

use crate::episode::{Episode, EpisodeEnd};
use crate::layout::Scene;

fn pose_json(p: &Pose<World, CameraOptical>) -> serde_json::Value {
    let t = p.translation();
    let q = p.rotation();
    serde_json::json!({
        "translation": [t.x, t.y, t.z],
        "rotation_xyzw": [q.i, q.j, q.k, q.w],
    })
}

/// Writes `episode` of `scene` into `dir` (created if needed). The RGB images are written when the
/// episode kept them (`keep_images`).
pub fn write_episode(dir: &Path, scene: &Scene, episode: &Episode) -> Result<(), CaptureError> {
    std::fs::create_dir_all(dir).map_err(|e| CaptureError::Io {
        path: dir.to_path_buf(),
        error: e,
    })?;
    let rgb: Vec<Option<Vec<u8>>> = episode
        .views
        .iter()
        .map(|v| {
            v.rgb
                .as_ref()
                .map(|g| g.data().iter().flatten().copied().collect())
        })
        .collect();
    let records: Vec<FrameRecord<'_>> = episode
        .views
        .iter()
        .zip(&rgb)
        .map(|(v, rgb)| FrameRecord {
            mask: &v.frame.mask,
            rgb: rgb.as_deref(),
            world_from_camera: v.frame.world_from_camera,
        })
        .collect();
    CaptureWriter::new(dir).write(
        &episode.camera,
        &records,
        Some((
            episode.depth.frame,
            &episode.depth.values,
            episode.depth.kind,
        )),
        Some(scene.spec.kind.prompt()),
    )?;
    for (k, reference) in episode.references.iter().enumerate() {
        let name = if k == 0 {
            "reference.json".to_string()
        } else {
            format!("reference-{k}.json")
        };
        SplineFile::new(
            reference,
            None,
            serde_json::json!({
                "source": "hsr-sim ground truth",
                "scene": scene.spec.id(),
                "strand": k,
                "length_m": scene.strands.get(k).map(|s| s.length_m()),
                "diameter_m": scene.strands.get(k).map(|s| s.diameter_m),
            }),
        )
        .write(&dir.join(name))?;
    }
    let (outcome, stop) = match &episode.end {
        EpisodeEnd::Grasped(o) => (
            serde_json::json!({
                "success": o.success(),
                "failure": o.failure.map(|f| f.name()),
                "tip_height_m": o.tip_height_m,
                "lateral_m": if o.lateral_m.is_finite() { Some(o.lateral_m) } else { None },
                "yaw_error_rad": if o.yaw_error_rad.is_finite() { Some(o.yaw_error_rad) } else { None },
            }),
            serde_json::Value::Null,
        ),
        EpisodeEnd::Stopped { stage, reason } => (
            serde_json::Value::Null,
            serde_json::json!({"stage": stage, "reason": reason}),
        ),
    };
    let truth = serde_json::json!({
        "scene": {
            "id": scene.spec.id(),
            "dlo": scene.spec.kind.name(),
            "texture": scene.spec.texture.name(),
            "layout": scene.spec.layout.name(),
            "seed": scene.spec.seed,
        },
        "true_world_from_camera": episode.views.iter().map(|v| pose_json(&v.true_world_from_camera)).collect::<Vec<_>>(),
        "depth_affine": {"a": episode.affine.0, "b": episode.affine.1, "kind": "disparity"},
        "grasp": episode.grasp.as_ref().map(GraspRecord::from_grasp),
        "outcome": outcome,
        "stopped": stop,
        "skipped_views": episode.skipped,
        "matched_strand": episode.matched_strand,
        // the surface the descent felt, and what holding the estimate to it did (`spline.json`
        // is the views' estimate, before it: what the capture replays to)
        "contact": episode.surface.as_ref().map(|f| serde_json::json!({
            "surface_z_m": f.surface_z_m,
            "radius_m": f.radius_m,
            "before_z_m": f.before_z_m,
            "after_z_m": f.after_z_m,
        })),
    });
    let mut bytes = serde_json::to_vec_pretty(&truth).unwrap_or_default();
    bytes.push(b'\n');
    write_atomic(&dir.join("episode.json"), &bytes)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::episode::{EpisodeSettings, Simulator};
    use crate::layout::{DloKind, Layout, SceneSpec, Texture};
    use dlo_core::clock::StepClock;
    use dlo_core::config::Config;
    use dlo_core::pipeline::{reconstruct, Reconstructor};

    #[test]
    fn an_exported_episode_replays_offline_to_the_same_spline() {
        let sim = Simulator::default();
        let config = Config::default_config();
        let method = Reconstructor::new(sim.camera().clone(), config.clone());
        let scene = Scene::generate(SceneSpec {
            kind: DloKind::DoubleTube,
            texture: Texture::Wood,
            layout: Layout::Wave,
            seed: 2,
        });
        let settings = EpisodeSettings {
            keep_images: true,
            ..EpisodeSettings::default()
        };
        let episode = sim.run_episode(&scene, &method, &settings, &StepClock::new(0));
        let dir = tempfile::tempdir().unwrap();
        write_episode(dir.path(), &scene, &episode).unwrap();
        let capture = dlo_capture::load_capture(dir.path()).unwrap();
        assert_eq!(capture.frames.len(), 6);
        assert!(capture.frames.iter().all(|f| f.image.is_some()));
        let frames = capture.load_frames().unwrap();
        for (f, v) in frames.iter().zip(&episode.views) {
            assert_eq!(f.mask, v.frame.mask);
            assert_eq!(f.world_from_camera, v.frame.world_from_camera);
        }
        let depth = capture.load_depth().unwrap();
        let offline = reconstruct(
            capture.camera.clone(),
            &frames,
            &depth,
            config,
            &StepClock::new(0),
        )
        .unwrap();
        assert_eq!(Some(&offline.spline), episode.views_spline());
        // Both references and the simulator's truth are there.
        let r0 = SplineFile::read(&dir.path().join("reference.json")).unwrap();
        assert_eq!(r0.spline().unwrap(), episode.references[0]);
        assert!(dir.path().join("reference-1.json").exists());
        let truth: serde_json::Value =
            serde_json::from_slice(&std::fs::read(dir.path().join("episode.json")).unwrap())
                .unwrap();
        assert_eq!(truth["true_world_from_camera"].as_array().unwrap().len(), 6);
        assert_eq!(truth["scene"]["id"], scene.spec.id());
    }
}
