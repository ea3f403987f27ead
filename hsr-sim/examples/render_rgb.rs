//! Writes the rendered RGB image of one view per texture × DLO (9 PNGs) into a folder, and
//! prints how long `appearance::shade` takes per view (the fastest of five runs).
//!
//! `cargo run -p hsr-sim --example render_rgb -- OUT_DIR [LAYOUT] [SEED] [second]`
//! (layout default `crossing`, seed 1; `second` renders frame 1's view instead of frame 0's).

use std::error::Error;
use std::path::PathBuf;
use std::time::Instant;

use hsr_sim::appearance::shade;
use hsr_sim::render::Renderer;
use hsr_sim::{hand_camera, DloKind, Layout, Rig, Scene, SceneSpec, Texture};
use nalgebra::Point3;

fn main() -> Result<(), Box<dyn Error>> {
    let mut args = std::env::args().skip(1);
    let out = PathBuf::from(
        args.next()
            .ok_or("usage: render_rgb OUT_DIR [LAYOUT] [SEED] [second]")?,
    );
    let layout = match args.next() {
        Some(name) => Layout::parse(&name).ok_or("unknown layout")?,
        None => Layout::Crossing,
    };
    let seed: u64 = match args.next() {
        Some(s) => s.parse()?,
        None => 1,
    };
    let second = args.next().as_deref() == Some("second");
    std::fs::create_dir_all(&out)?;
    let camera = hand_camera();
    let renderer = Renderer::new(&camera);
    let rig = Rig::default();
    let centre = Point3::new(0.6, 0.0, 0.45);
    let palm = if second {
        rig.second_palm(centre)
    } else {
        rig.initial_palm(centre)
    };
    let pose = rig.camera(&palm);
    for texture in Texture::ALL {
        for kind in DloKind::ALL {
            let spec = SceneSpec {
                kind,
                texture,
                layout,
                seed,
            };
            let scene = Scene::generate(spec);
            let view = renderer.render_scene(&pose, &scene);
            // The fastest of a few runs (the least disturbed by other processes).
            let ms = (0..5)
                .map(|_| {
                    let start = Instant::now();
                    std::hint::black_box(shade(&renderer, &pose, &scene, &view.hits));
                    start.elapsed().as_secs_f64() * 1e3
                })
                .fold(f64::INFINITY, f64::min);
            let Some(rgb) = &view.rgb else { continue };
            let (w, h) = (rgb.width(), rgb.height());
            let bytes: Vec<u8> = rgb.data().iter().flatten().copied().collect();
            let img = image::RgbImage::from_raw(w as u32, h as u32, bytes)
                .ok_or("image size mismatch")?;
            let path = out.join(format!("{}.png", spec.id()));
            img.save(&path)?;
            println!("{}: shade {ms:.1} ms (fastest of 5)", path.display());
        }
    }
    Ok(())
}
