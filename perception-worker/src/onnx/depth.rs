//! Depth Anything V2, as fabio-sim/Depth-Anything-ONNX exports it: `image` f32 [1, 3, H, W]
//! (ImageNet-normalised RGB) → `depth` [1, H, W], a relative *disparity* (inverse depth up to
//! scale and shift, after a ReLU).
//!
//! The input size follows the export: a static 518 × 518 export gets a plain resize; a dynamic
//! one the official `image2tensor` rule, the aspect kept with the lower side at 518 and both
//! sides multiples of 14. Both bicubic, as the reference. The output is upsampled bilinearly to
//! the camera image.

use std::path::Path;
use std::time::Instant;

use dlo_core::grid::Grid;
use ort::session::Session;
use ort::value::TensorRef;

use super::image::{Filter, ImageResize, PlaneResize};
use super::runtime::{self, Dim, Elem, Signature, TensorSpec};
use super::{ModelError, StageTimes};

/// The export's signature.
pub const SIGNATURE: Signature = Signature {
    export: "Depth Anything V2 (fabio-sim/Depth-Anything-ONNX: image [1,3,518,518] -> depth [1,518,518])",
    inputs: &[TensorSpec {
        name: "image",
        elem: Elem::F32,
        dims: &[Dim::Is(1), Dim::Is(3), Dim::Is(518), Dim::Is(518)],
    }],
    outputs: &[TensorSpec {
        name: "depth",
        elem: Elem::F32,
        dims: &[Dim::Is(1), Dim::Any, Dim::Any],
    }],
};

/// The side the network sees (its patch grid: 37 × 14).
pub const SIDE: usize = 518;
const PATCH: usize = 14;

/// The input size (width, height) for an image of `w` × `h`: [`SIDE`]² for a static export;
/// for a dynamic one, the aspect kept, the lower side at [`SIDE`], both multiples of 14
/// (rounded to the nearest, up where that would fall below [`SIDE`]).
pub fn input_size(w: usize, h: usize, dynamic: bool) -> (usize, usize) {
    if !dynamic {
        return (SIDE, SIDE);
    }
    let scale = (SIDE as f64 / h as f64).max(SIDE as f64 / w as f64);
    let side = |x: f64| {
        let p = PATCH as f64;
        let mut y = (x / p).round() * p;
        if y < SIDE as f64 {
            y = (x / p).ceil() * p;
        }
        y as usize
    };
    (side(scale * w as f64), side(scale * h as f64))
}

/// A loaded Depth Anything V2.
pub struct DepthModel {
    session: Session,
    dynamic: bool,
    resize: Option<ImageResize>,
    up: Option<PlaneResize>,
    input: Vec<f32>,
    name: String,
}

impl DepthModel {
    /// Wraps a session of `file`, checking its signature.
    pub fn new(session: Session, file: &Path) -> Result<DepthModel, runtime::RuntimeError> {
        let declared = runtime::check(&session, &SIGNATURE, file)?;
        let dims = &declared.inputs[0];
        Ok(DepthModel {
            session,
            dynamic: dims[2] < 0 || dims[3] < 0,
            resize: None,
            up: None,
            input: Vec::new(),
            name: file.display().to_string(),
        })
    }

    /// Whether the export takes any image size (the keep-aspect rule applies).
    pub fn is_dynamic(&self) -> bool {
        self.dynamic
    }

    /// The relative disparity of `rgb` (`w` × `h` RGB8) at the image's resolution.
    pub fn run(
        &mut self,
        rgb: &[u8],
        w: usize,
        h: usize,
        times: &mut StageTimes,
    ) -> Result<Grid<f32>, ModelError> {
        let t0 = Instant::now();
        let size = input_size(w, h, self.dynamic);
        if self.resize.as_ref().map(|r| (r.src(), r.dst())) != Some(((w, h), size)) {
            self.resize = Some(ImageResize::new((w, h), size, Filter::Cubic));
        }
        let resize = self.resize.as_mut().ok_or(ModelError::Internal("resize"))?;
        resize.run(rgb, &mut self.input);
        let tensor = TensorRef::from_array_view(([1usize, 3, size.1, size.0], &self.input[..]))
            .map_err(|e| ModelError::run(&self.name, e))?;
        let t1 = Instant::now();
        let outputs = self
            .session
            .run(ort::inputs!["image" => tensor])
            .map_err(|e| ModelError::run(&self.name, e))?;
        let t2 = Instant::now();
        let (shape, values) = outputs["depth"]
            .try_extract_tensor::<f32>()
            .map_err(|e| ModelError::run(&self.name, e))?;
        let dims: Vec<i64> = shape.iter().copied().collect();
        let [1, oh, ow] = dims[..] else {
            return Err(ModelError::OutputShape {
                model: self.name.clone(),
                tensor: "depth",
                shape: dims,
                expected: "[1, H, W]",
            });
        };
        let (ow, oh) = (ow as usize, oh as usize);
        if values.iter().any(|v| !v.is_finite()) {
            return Err(ModelError::NotFinite {
                model: self.name.clone(),
                tensor: "depth",
            });
        }
        if self.up.as_ref().map(PlaneResize::src) != Some((ow, oh)) {
            self.up = Some(PlaneResize::new((ow, oh), (w, h)));
        }
        let up = self.up.as_mut().ok_or(ModelError::Internal("upsample"))?;
        let mut grid = Grid::filled(w, h, 0.0f32);
        let data = grid.data_mut();
        up.run(values, |i, v| data[i] = v);
        let t3 = Instant::now();
        times.add(t1 - t0, t2 - t1, t3 - t2);
        Ok(grid)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_official_rule_keeps_the_aspect_with_the_lower_side_at_518() {
        // 640 x 480: scale 518/480, width 690.7 -> 686 (49 x 14), height 518 (37 x 14).
        assert_eq!(input_size(640, 480, true), (686, 518));
        assert_eq!(input_size(480, 640, true), (518, 686));
        assert_eq!(input_size(518, 518, true), (518, 518));
        // 1280 x 720: 920.9 -> 924 (66 x 14)
        assert_eq!(input_size(1280, 720, true), (924, 518));
        for (w, h) in [(160, 120), (641, 479), (1000, 333)] {
            let (iw, ih) = input_size(w, h, true);
            assert!(iw % 14 == 0 && ih % 14 == 0 && iw.min(ih) >= 518, "{w}x{h}");
        }
        assert_eq!(input_size(640, 480, false), (518, 518));
    }
}
