//! Colours of the rendered views: table textures, DLO shading, the transparent tube.

use dlo_core::grid::Grid;
use dlo_core::pose::{CameraOptical, Pose, World};

use crate::layout::Scene;
use crate::render::{PixelHit, Renderer, Surface};

/// Shades every pixel's first hit into an RGB image.
pub fn shade(
    renderer: &Renderer,
    world_from_camera: &Pose<World, CameraOptical>,
    scene: &Scene,
    hits: &Grid<PixelHit>,
) -> Grid<[u8; 3]> {
    let _ = (renderer, world_from_camera, scene);
    hits.map(|h| match h.surface {
        Surface::Nothing => [0, 0, 0],
        Surface::Floor => [90, 90, 90],
        Surface::Table => [30, 30, 30],
        Surface::Strand(_) => [220, 220, 220],
        Surface::Attachment(_) => [200, 200, 230],
    })
}
