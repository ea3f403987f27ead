//! Voxel carving (dlo-core `carve`) on simulated captures against the known truth.

#![allow(clippy::unwrap_used, clippy::expect_used)]

mod sim {

    use dlo_core::carve::*;
    use dlo_core::grid::Mask;
    use dlo_core::metrics::evaluate;
    use dlo_core::pose::{CameraOptical, Pose, World};
    use hsr_sim::render::Renderer;
    use hsr_sim::rig::Rig;
    use hsr_sim::scene::Table;
    use hsr_sim::{synthesize, SynthOptions};
    use nalgebra::Point3;

    /// The thesis' procedure: the episode's views plus two carve-only views from the sides of
    /// the table, exact masks and poses; the reference is within a fraction of a millimetre of
    /// the true centreline and covers it.
    #[test]
    fn episode_plus_two_side_views_recovers_the_centreline() {
        let syn = synthesize(&SynthOptions::default()).unwrap();
        let table = Table::default();
        let rig = Rig::default();
        let renderer = Renderer::new(&syn.camera);
        let centre = Point3::new(table.centre.x, table.centre.y, table.height_m);
        let extra: Vec<(Pose<World, CameraOptical>, Mask)> = [
            Point3::new(0.55, -0.42, 0.78),
            Point3::new(0.55, 0.42, 0.78),
        ]
        .iter()
        .map(|eye| {
            let pose = rig.camera(&rig.palm_looking(*eye, centre));
            (pose, renderer.render(&pose, &syn.dlo, &table).mask)
        })
        .collect();
        let episode: Vec<CarveView<'_>> = syn
            .frames
            .iter()
            .map(|f| CarveView {
                camera: &syn.camera,
                mask: &f.mask,
                world_from_camera: f.world_from_camera,
            })
            .collect();
        let mut views = episode.clone();
        views.extend(extra.iter().map(|(pose, mask)| CarveView {
            camera: &syn.camera,
            mask,
            world_from_camera: *pose,
        }));
        assert_eq!(views.len(), 8);
        let params = CarveParams::for_table(
            (table.centre.x, table.centre.y),
            table.side_m,
            table.height_m,
        );
        let carved = carve(&views, &params).unwrap();
        // The tube (Ø 7.5 mm, 0.8 m: 35 cm³, ≈ 4400 voxels of 8 mm³) and a tight hull around it.
        let volume_cm3 = carved.voxels.len() as f64 * 8e-3;
        assert!(volume_cm3 > 30.0 && volume_cm3 < 60.0, "{volume_cm3} cm³");
        let fit = fit_reference(&carved, None, &ReferenceParams::default()).unwrap();
        let m = evaluate(&fit.spline, &syn.reference, None);
        // Measured: median 0.16 mm, max 0.98 mm, coverage 1.000, length 0.798 / 0.800 m.
        assert!(m.error.median < 0.0005, "{m:?}");
        assert!(m.error.max < 0.002, "{m:?}");
        assert!(m.coverage > 0.98, "{m:?}");
        assert!((m.length_ratio - 1.0).abs() < 0.01, "{m:?}");
        assert!(
            fit.used_fraction > 0.99 && fit.off_path_fraction < 0.02,
            "{fit:?}"
        );
        // Without the side views all views look from the robot's side: the hull is about three
        // times larger, elongated along the viewing direction, and its axis is off by millimetres
        // (measured: median 3.3 mm, coverage 0.78) — why the thesis added the two views.
        let loose = carve(&episode, &params).unwrap();
        assert!(loose.voxels.len() > 2 * carved.voxels.len());
        let m6 = evaluate(
            &fit_reference(&loose, None, &ReferenceParams::default())
                .unwrap()
                .spline,
            &syn.reference,
            None,
        );
        assert!(m6.error.median > 4.0 * m.error.median, "{m6:?}");
    }
}
