//! `--report DIR`: per frame a PNG of the rectified mask with its skeleton and the projected
//! spline before (initial spline, blue) and after refinement (final spline, red); a JSON and a
//! markdown summary with per-stage timings.
//!
//! Drawing is a handful of filled discs on an RGB buffer; a drawing crate would add more than it
//! saves here.

use std::path::Path;

use anyhow::Context;
use dlo_capture::write_atomic;
use dlo_core::bspline::BSpline;
use dlo_core::camera::Camera;
use dlo_core::config::Config;
use dlo_core::pipeline::{PreparedView, Reconstruction};
use image::{ImageEncoder, Rgb, RgbImage};

const BEFORE: Rgb<u8> = Rgb([40, 120, 255]);
const AFTER: Rgb<u8> = Rgb([255, 60, 40]);
const SKELETON: Rgb<u8> = Rgb([255, 255, 255]);
const MASK: Rgb<u8> = Rgb([70, 70, 70]);

pub(crate) fn disc(img: &mut RgbImage, u: f64, v: f64, r: i64, color: Rgb<u8>) {
    let (cu, cv) = (u.round() as i64, v.round() as i64);
    for dv in -r..=r {
        for du in -r..=r {
            let (x, y) = (cu + du, cv + dv);
            if du * du + dv * dv <= r * r
                && x >= 0
                && y >= 0
                && (x as u32) < img.width()
                && (y as u32) < img.height()
            {
                img.put_pixel(x as u32, y as u32, color);
            }
        }
    }
}

fn draw_spline(
    img: &mut RgbImage,
    camera: &Camera,
    view: &PreparedView,
    spline: &BSpline,
    color: Rgb<u8>,
) {
    let camera_from_world = view.world_from_camera.inverse();
    for u in spline.resample_by_arc_length(0.002) {
        let p = camera_from_world.transform_point(&spline.point(u));
        if p.z > 0.01 {
            if let Some(uv) = camera.project_pinhole(&p) {
                disc(img, uv.x, uv.y, 1, color);
            }
        }
    }
}

/// The overlay of one view.
pub fn overlay(
    camera: &Camera,
    view: &PreparedView,
    before: &BSpline,
    after: &BSpline,
) -> RgbImage {
    let (w, h) = (view.mask.width() as u32, view.mask.height() as u32);
    let mut img = RgbImage::new(w, h);
    for (u, v) in view.mask.foreground() {
        img.put_pixel(u as u32, v as u32, MASK);
    }
    for (u, v) in view.skeleton.foreground() {
        img.put_pixel(u as u32, v as u32, SKELETON);
    }
    draw_spline(&mut img, camera, view, before, BEFORE);
    draw_spline(&mut img, camera, view, after, AFTER);
    img
}

pub(crate) fn png_bytes(img: &RgbImage) -> anyhow::Result<Vec<u8>> {
    let mut bytes = Vec::new();
    image::codecs::png::PngEncoder::new(&mut bytes).write_image(
        img.as_raw(),
        img.width(),
        img.height(),
        image::ExtendedColorType::Rgb8,
    )?;
    Ok(bytes)
}

/// Writes the report folder.
pub fn write(
    dir: &Path,
    r: &Reconstruction,
    config: &Config,
    compute_ms: f64,
) -> anyhow::Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("{}", dir.display()))?;
    let rect = &r.camera;
    for view in &r.views {
        let img = overlay(rect, view, &r.init.spline, &r.spline);
        write_atomic(
            &dir.join(format!("frame-{:03}.png", view.frame)),
            &png_bytes(&img)?,
        )?;
    }
    let diag = crate::reconstruct::diagnostics(r, config);
    let summary = serde_json::json!({
        "config": config.name,
        "compute_ms": compute_ms,
        "length_m": r.spline.arc_length(),
        "grasp": {"position": [r.grasp.position.x, r.grasp.position.y, r.grasp.position.z], "yaw_rad": r.grasp.yaw_rad},
        "diagnostics": diag,
    });
    let mut bytes = serde_json::to_vec_pretty(&summary)?;
    bytes.push(b'\n');
    write_atomic(&dir.join("summary.json"), &bytes)?;
    let mut md = format!(
        "# Reconstruction report\n\nConfiguration `{}`; {} frames; {} refinement cycles; \
         spline length {:.1} mm; whole reconstruction {:.1} ms (decoding excluded).\n\n\
         Overlays `frame-NNN.png`: rectified mask (grey), skeleton (white), initial spline (blue), \
         final spline (red).\n\n## Depth affine\n\n{:?}: α = {:.5}, β = {:.5}, Chamfer {:.2} px over {} points.\n\n\
         ## Cycles\n\n| frame | Chamfer before (px) | after (px) | length (mm) |\n|---|---|---|---|\n",
        config.name,
        r.views.len(),
        r.cycles.len(),
        r.spline.arc_length() * 1000.0,
        compute_ms,
        r.init.affine.affine.kind,
        r.init.affine.affine.alpha,
        r.init.affine.affine.beta,
        r.init.affine.chamfer_px,
        r.init.affine.points,
    );
    for c in &r.cycles {
        md += &format!(
            "| {} | {:.2} | {:.2} | {:.1} |\n",
            c.frame,
            c.refine.chamfer_before_px,
            c.refine.chamfer_after_px,
            c.spline.arc_length() * 1000.0
        );
    }
    md += "\n## Timings\n\n| stage | ms |\n|---|---|\n";
    for t in &r.timings {
        md += &format!("| {} | {:.2} |\n", t.stage, t.ns as f64 / 1e6);
    }
    write_atomic(&dir.join("summary.md"), md.as_bytes())?;
    Ok(())
}
