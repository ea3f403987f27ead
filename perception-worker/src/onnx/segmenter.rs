//! SAM 2 / 2.1, as vietanhdev/samexporter exports it: an encoder `image` [1, 3, 1024, 1024] →
//! `high_res_feats_0` [1, 32, 256, 256], `high_res_feats_1` [1, 64, 128, 128], `image_embed`
//! [1, 256, 64, 64]; a decoder of those three plus `point_coords` [1, N, 2] (in the 1024
//! frame), `point_labels` [1, N], `mask_input` [1, 1, 256, 256], `has_mask_input` `[1]` →
//! `masks` [1, 3, 256, 256] (logits) and `iou_predictions` [1, 3].
//!
//! As the reference: the image resized straight to the encoder's size (bilinear),
//! ImageNet-normalised; a box as two points labelled 2 and 3, positive points 1, negative 0,
//! scaled from the camera image to the encoder frame; no mask input; the mask of the highest
//! predicted IoU, its logits upsampled bilinearly to the camera image and thresholded at 0.

use std::path::Path;
use std::time::Instant;

use dlo_core::grid::{Grid, Mask};
use ort::session::Session;
use ort::value::TensorRef;

use super::image::{Filter, ImageResize, PlaneResize};
use super::runtime::{self, Dim, Elem, Signature, TensorSpec};
use super::{ModelError, StageTimes};

/// The encoder's signature.
pub const ENCODER_SIGNATURE: Signature = Signature {
    export: "a SAM 2 image encoder (samexporter export_sam2.py)",
    inputs: &[TensorSpec {
        name: "image",
        elem: Elem::F32,
        dims: &[Dim::Is(1), Dim::Is(3), Dim::Is(1024), Dim::Is(1024)],
    }],
    outputs: &[
        TensorSpec {
            name: "high_res_feats_0",
            elem: Elem::F32,
            dims: &[Dim::Is(1), Dim::Is(32), Dim::Is(256), Dim::Is(256)],
        },
        TensorSpec {
            name: "high_res_feats_1",
            elem: Elem::F32,
            dims: &[Dim::Is(1), Dim::Is(64), Dim::Is(128), Dim::Is(128)],
        },
        TensorSpec {
            name: "image_embed",
            elem: Elem::F32,
            dims: &[Dim::Is(1), Dim::Is(256), Dim::Is(64), Dim::Is(64)],
        },
    ],
};

/// The decoder's signature.
pub const DECODER_SIGNATURE: Signature = Signature {
    export: "a SAM 2 mask decoder (samexporter export_sam2.py)",
    inputs: &[
        TensorSpec {
            name: "image_embed",
            elem: Elem::F32,
            dims: &[Dim::Is(1), Dim::Is(256), Dim::Is(64), Dim::Is(64)],
        },
        TensorSpec {
            name: "high_res_feats_0",
            elem: Elem::F32,
            dims: &[Dim::Is(1), Dim::Is(32), Dim::Is(256), Dim::Is(256)],
        },
        TensorSpec {
            name: "high_res_feats_1",
            elem: Elem::F32,
            dims: &[Dim::Is(1), Dim::Is(64), Dim::Is(128), Dim::Is(128)],
        },
        TensorSpec {
            name: "point_coords",
            elem: Elem::F32,
            dims: &[Dim::Is(1), Dim::Any, Dim::Is(2)],
        },
        TensorSpec {
            name: "point_labels",
            elem: Elem::F32,
            dims: &[Dim::Is(1), Dim::Any],
        },
        TensorSpec {
            name: "mask_input",
            elem: Elem::F32,
            dims: &[Dim::Is(1), Dim::Is(1), Dim::Is(256), Dim::Is(256)],
        },
        TensorSpec {
            name: "has_mask_input",
            elem: Elem::F32,
            dims: &[Dim::Is(1)],
        },
    ],
    outputs: &[
        TensorSpec {
            name: "masks",
            elem: Elem::F32,
            dims: &[Dim::Is(1), Dim::Any, Dim::Any, Dim::Any],
        },
        TensorSpec {
            name: "iou_predictions",
            elem: Elem::F32,
            dims: &[Dim::Is(1), Dim::Any],
        },
    ],
};

/// The encoder's side.
pub const SIDE: usize = 1024;
/// The low-resolution mask side.
pub const MASK_SIDE: usize = 256;

/// What SAM 2 is asked to segment, in camera pixels.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SegmentPrompt {
    /// `[x1, y1, x2, y2]`.
    pub box_px: [f32; 4],
    /// Points on the object.
    pub positive: Vec<[f32; 2]>,
    /// Points beside it.
    pub negative: Vec<[f32; 2]>,
}

impl SegmentPrompt {
    /// A box alone.
    pub fn from_box(box_px: [f32; 4]) -> SegmentPrompt {
        SegmentPrompt {
            box_px,
            ..SegmentPrompt::default()
        }
    }

    /// The decoder's `point_coords` (in the `side` × `side` encoder frame of an image `w` ×
    /// `h`) and `point_labels`: the box corners labelled 2 and 3, then the positive points 1,
    /// the negative 0.
    pub fn points(&self, (w, h): (usize, usize), (ew, eh): (usize, usize)) -> (Vec<f32>, Vec<f32>) {
        let (sx, sy) = (ew as f32 / w as f32, eh as f32 / h as f32);
        let b = self.box_px;
        let mut coords = vec![b[0] * sx, b[1] * sy, b[2] * sx, b[3] * sy];
        let mut labels = vec![2.0, 3.0];
        for (list, label) in [(&self.positive, 1.0), (&self.negative, 0.0)] {
            for p in list {
                coords.extend([p[0] * sx, p[1] * sy]);
                labels.push(label);
            }
        }
        (coords, labels)
    }
}

/// A loaded SAM 2 encoder and decoder.
pub struct Segmenter {
    encoder: Session,
    decoder: Session,
    size: (usize, usize),
    resize: Option<ImageResize>,
    up: Option<PlaneResize>,
    input: Vec<f32>,
    no_mask: Vec<f32>,
    names: (String, String),
}

impl Segmenter {
    /// Wraps the two sessions, checking their signatures.
    pub fn new(
        encoder: Session,
        encoder_file: &Path,
        decoder: Session,
        decoder_file: &Path,
    ) -> Result<Segmenter, runtime::RuntimeError> {
        runtime::check(&encoder, &ENCODER_SIGNATURE, encoder_file)?;
        runtime::check(&decoder, &DECODER_SIGNATURE, decoder_file)?;
        Ok(Segmenter {
            encoder,
            decoder,
            size: (SIDE, SIDE),
            resize: None,
            up: None,
            input: Vec::new(),
            no_mask: vec![0.0; MASK_SIDE * MASK_SIDE],
            names: (
                encoder_file.display().to_string(),
                decoder_file.display().to_string(),
            ),
        })
    }

    /// The mask of `prompt` in `rgb` (`w` × `h`): encoder, then decoder, timed separately.
    pub fn run(
        &mut self,
        rgb: &[u8],
        w: usize,
        h: usize,
        prompt: &SegmentPrompt,
        encoder_times: &mut StageTimes,
        decoder_times: &mut StageTimes,
    ) -> Result<Mask, ModelError> {
        let t0 = Instant::now();
        if self.resize.as_ref().map(|r| (r.src(), r.dst())) != Some(((w, h), self.size)) {
            self.resize = Some(ImageResize::new((w, h), self.size, Filter::Linear));
        }
        let resize = self.resize.as_mut().ok_or(ModelError::Internal("resize"))?;
        resize.run(rgb, &mut self.input);
        let (enc, dec) = (&self.names.0, &self.names.1);
        let image =
            TensorRef::from_array_view(([1usize, 3, self.size.1, self.size.0], &self.input[..]))
                .map_err(|e| ModelError::run(enc, e))?;
        let t1 = Instant::now();
        let mut features = self
            .encoder
            .run(ort::inputs!["image" => image])
            .map_err(|e| ModelError::run(enc, e))?;
        let t2 = Instant::now();
        let mut take = |name: &'static str| {
            features
                .remove(name)
                .ok_or_else(|| ModelError::OutputShape {
                    model: enc.clone(),
                    tensor: name,
                    shape: Vec::new(),
                    expected: "present",
                })
        };
        let (f0, f1, embed) = (
            take("high_res_feats_0")?,
            take("high_res_feats_1")?,
            take("image_embed")?,
        );
        encoder_times.add(t1 - t0, t2 - t1, t2.elapsed());

        let t3 = Instant::now();
        let (coords, labels) = prompt.points((w, h), self.size);
        let n = labels.len();
        let coords = TensorRef::from_array_view(([1usize, n, 2], &coords[..]))
            .map_err(|e| ModelError::run(dec, e))?;
        let labels = TensorRef::from_array_view(([1usize, n], &labels[..]))
            .map_err(|e| ModelError::run(dec, e))?;
        let mask_input =
            TensorRef::from_array_view(([1usize, 1, MASK_SIDE, MASK_SIDE], &self.no_mask[..]))
                .map_err(|e| ModelError::run(dec, e))?;
        let has_mask = TensorRef::from_array_view(([1usize], &[0.0f32][..]))
            .map_err(|e| ModelError::run(dec, e))?;
        let t4 = Instant::now();
        let outputs = self
            .decoder
            .run(ort::inputs![
                "image_embed" => embed,
                "high_res_feats_0" => f0,
                "high_res_feats_1" => f1,
                "point_coords" => coords,
                "point_labels" => labels,
                "mask_input" => mask_input,
                "has_mask_input" => has_mask,
            ])
            .map_err(|e| ModelError::run(dec, e))?;
        let t5 = Instant::now();
        let (ms, masks) = outputs["masks"]
            .try_extract_tensor::<f32>()
            .map_err(|e| ModelError::run(dec, e))?;
        let (is, ious) = outputs["iou_predictions"]
            .try_extract_tensor::<f32>()
            .map_err(|e| ModelError::run(dec, e))?;
        let (ms, is): (Vec<i64>, Vec<i64>) =
            (ms.iter().copied().collect(), is.iter().copied().collect());
        let (count, mh, mw) = match (&ms[..], &is[..]) {
            ([1, k, mh, mw], [1, ki]) if k == ki && *k > 0 => {
                (*k as usize, *mh as usize, *mw as usize)
            }
            _ => {
                return Err(ModelError::OutputShape {
                    model: dec.clone(),
                    tensor: "masks/iou_predictions",
                    shape: [ms, is].concat(),
                    expected: "[1, K, H, W] and [1, K]",
                })
            }
        };
        if ious.iter().any(|v| !v.is_finite()) {
            return Err(ModelError::NotFinite {
                model: dec.clone(),
                tensor: "iou_predictions",
            });
        }
        let best = (0..count)
            .max_by(|&a, &b| ious[a].total_cmp(&ious[b]))
            .unwrap_or(0);
        let logits = &masks[best * mh * mw..(best + 1) * mh * mw];
        if logits.iter().any(|v| !v.is_finite()) {
            return Err(ModelError::NotFinite {
                model: dec.clone(),
                tensor: "masks",
            });
        }
        if self.up.as_ref().map(PlaneResize::src) != Some((mw, mh)) {
            self.up = Some(PlaneResize::new((mw, mh), (w, h)));
        }
        let up = self.up.as_mut().ok_or(ModelError::Internal("upsample"))?;
        let mut mask: Mask = Grid::filled(w, h, false);
        let data = mask.data_mut();
        up.run(logits, |i, v| data[i] = v > 0.0);
        decoder_times.add(t4 - t3, t5 - t4, t5.elapsed());
        Ok(mask)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_box_and_points_go_to_the_encoder_frame_with_their_labels() {
        let p = SegmentPrompt {
            box_px: [64.0, 48.0, 320.0, 240.0],
            positive: vec![[160.0, 120.0]],
            negative: vec![[0.0, 480.0]],
        };
        let (coords, labels) = p.points((640, 480), (1024, 1024));
        let want = [102.4, 102.4, 512.0, 512.0, 256.0, 256.0, 0.0, 1024.0];
        for (g, w) in coords.iter().zip(want) {
            assert!((g - w).abs() < 1e-4, "{coords:?}");
        }
        assert_eq!(coords.len(), want.len());
        assert_eq!(labels, [2.0, 3.0, 1.0, 0.0]);
    }
}
