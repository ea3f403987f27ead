//! Resizing as the exports' reference code does it (`cv2.resize`), ImageNet normalisation into
//! the models' NCHW tensors, and the bilinear upsampling of their outputs to the camera image.
//!
//! Written here rather than taken from an image crate: the reference code resizes with OpenCV's
//! `INTER_LINEAR` and `INTER_CUBIC`, which sample at half-pixel centres *without* widening the
//! kernel when shrinking, and the crates' resizers (`image`, `fast_image_resize`) filter over
//! the source footprint instead. The models were trained and exported with OpenCV's rule, so
//! it is kept exactly (in `f32`; OpenCV rounds the resized `u8` image, within ½ of a grey level).
//! Both passes are separable with precomputed taps, and the normalisation is fused into the
//! second pass.

/// ImageNet mean of the RGB channels (of values in `[0, 1]`).
pub const IMAGENET_MEAN: [f32; 3] = [0.485, 0.456, 0.406];
/// ImageNet standard deviation of the RGB channels.
pub const IMAGENET_STD: [f32; 3] = [0.229, 0.224, 0.225];

/// The interpolation of a resize, as OpenCV names it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Filter {
    /// `INTER_LINEAR`: two taps, half-pixel centres, the edge clamped.
    Linear,
    /// `INTER_CUBIC`: four taps of Keys' kernel with a = −0.75, the edge replicated.
    Cubic,
}

/// The taps of one axis: for each output index, `n` source indices and weights.
#[derive(Debug, Clone)]
struct Taps {
    n: usize,
    index: Vec<usize>,
    weight: Vec<f32>,
}

impl Taps {
    fn new(src: usize, dst: usize, filter: Filter) -> Taps {
        let scale = src as f64 / dst as f64;
        let last = src as i64 - 1;
        let clamp = |i: i64| i.clamp(0, last) as usize;
        let n = match filter {
            Filter::Linear => 2,
            Filter::Cubic => 4,
        };
        let mut index = Vec::with_capacity(dst * n);
        let mut weight = Vec::with_capacity(dst * n);
        for d in 0..dst {
            let f = (d as f64 + 0.5) * scale - 0.5;
            let mut s = f.floor() as i64;
            let mut t = f - s as f64;
            match filter {
                Filter::Linear => {
                    if s < 0 {
                        s = 0;
                        t = 0.0;
                    }
                    if s >= last {
                        s = last;
                        t = 0.0;
                    }
                    index.extend([clamp(s), clamp(s + 1)]);
                    weight.extend([(1.0 - t) as f32, t as f32]);
                }
                Filter::Cubic => {
                    const A: f64 = -0.75;
                    let w0 =
                        ((A * (t + 1.0) - 5.0 * A) * (t + 1.0) + 8.0 * A) * (t + 1.0) - 4.0 * A;
                    let w1 = ((A + 2.0) * t - (A + 3.0)) * t * t + 1.0;
                    let w2 = ((A + 2.0) * (1.0 - t) - (A + 3.0)) * (1.0 - t) * (1.0 - t) + 1.0;
                    let w3 = 1.0 - w0 - w1 - w2;
                    index.extend([clamp(s - 1), clamp(s), clamp(s + 1), clamp(s + 2)]);
                    weight.extend([w0 as f32, w1 as f32, w2 as f32, w3 as f32]);
                }
            }
        }
        Taps { n, index, weight }
    }

    #[inline]
    fn of(&self, d: usize) -> (&[usize], &[f32]) {
        let r = d * self.n..(d + 1) * self.n;
        (&self.index[r.clone()], &self.weight[r])
    }
}

/// A resize of RGB8 images of one size into a normalised NCHW `f32` tensor of another, its taps
/// computed once (the camera's size does not change within a run).
#[derive(Debug, Clone)]
pub struct ImageResize {
    src: (usize, usize),
    dst: (usize, usize),
    x: Taps,
    y: Taps,
    row: Vec<f32>,
}

impl ImageResize {
    /// A resize from `src` = (width, height) to `dst` = (width, height) with `filter`.
    pub fn new(src: (usize, usize), dst: (usize, usize), filter: Filter) -> ImageResize {
        ImageResize {
            src,
            dst,
            x: Taps::new(src.0, dst.0, filter),
            y: Taps::new(src.1, dst.1, filter),
            row: Vec::new(),
        }
    }

    /// The source size (width, height).
    pub fn src(&self) -> (usize, usize) {
        self.src
    }

    /// The tensor's size (width, height).
    pub fn dst(&self) -> (usize, usize) {
        self.dst
    }

    /// Resizes `rgb` (row-major RGB8 of the source size) into `out` (`3 × h × w`, channel-major,
    /// ImageNet-normalised: `(v / 255 − mean) / std`), reusing `out`'s allocation.
    pub fn run(&mut self, rgb: &[u8], out: &mut Vec<f32>) {
        let (sw, sh) = self.src;
        let (dw, dh) = self.dst;
        debug_assert_eq!(rgb.len(), sw * sh * 3);
        // Horizontal pass: every source row to the output width, interleaved RGB.
        self.row.clear();
        self.row.resize(sh * dw * 3, 0.0);
        for (y, row_out) in self.row.chunks_exact_mut(dw * 3).enumerate() {
            let row_in = &rgb[y * sw * 3..(y + 1) * sw * 3];
            for (d, px) in row_out.chunks_exact_mut(3).enumerate() {
                let (idx, w) = self.x.of(d);
                let mut acc = [0.0f32; 3];
                for (&i, &wi) in idx.iter().zip(w) {
                    let p = &row_in[i * 3..i * 3 + 3];
                    acc[0] += wi * p[0] as f32;
                    acc[1] += wi * p[1] as f32;
                    acc[2] += wi * p[2] as f32;
                }
                px.copy_from_slice(&acc);
            }
        }
        // Vertical pass, normalised, into the planes.
        let scale: [f32; 3] = std::array::from_fn(|c| 1.0 / (255.0 * IMAGENET_STD[c]));
        let shift: [f32; 3] = std::array::from_fn(|c| -IMAGENET_MEAN[c] / IMAGENET_STD[c]);
        out.clear();
        out.resize(3 * dw * dh, 0.0);
        let (r_plane, rest) = out.split_at_mut(dw * dh);
        let (g_plane, b_plane) = rest.split_at_mut(dw * dh);
        for d in 0..dh {
            let (idx, w) = self.y.of(d);
            let base = d * dw;
            for x in 0..dw {
                let mut acc = [0.0f32; 3];
                for (&i, &wi) in idx.iter().zip(w) {
                    let p = &self.row[(i * dw + x) * 3..(i * dw + x) * 3 + 3];
                    acc[0] += wi * p[0];
                    acc[1] += wi * p[1];
                    acc[2] += wi * p[2];
                }
                r_plane[base + x] = acc[0] * scale[0] + shift[0];
                g_plane[base + x] = acc[1] * scale[1] + shift[1];
                b_plane[base + x] = acc[2] * scale[2] + shift[2];
            }
        }
    }
}

/// A bilinear resize (`INTER_LINEAR`, half-pixel centres) of one `f32` plane, e.g. a model's
/// output to the camera image, its taps computed once.
#[derive(Debug, Clone)]
pub struct PlaneResize {
    src: (usize, usize),
    dst: (usize, usize),
    x: Taps,
    y: Taps,
    row: Vec<f32>,
}

impl PlaneResize {
    /// A resize from `src` = (width, height) to `dst` = (width, height).
    pub fn new(src: (usize, usize), dst: (usize, usize)) -> PlaneResize {
        PlaneResize {
            src,
            dst,
            x: Taps::new(src.0, dst.0, Filter::Linear),
            y: Taps::new(src.1, dst.1, Filter::Linear),
            row: Vec::new(),
        }
    }

    /// The source size (width, height).
    pub fn src(&self) -> (usize, usize) {
        self.src
    }

    /// Resizes `plane` (row-major, the source size) and hands every output value with its
    /// index to `emit`, row by row.
    pub fn run(&mut self, plane: &[f32], mut emit: impl FnMut(usize, f32)) {
        let (sw, sh) = self.src;
        let (dw, dh) = self.dst;
        debug_assert_eq!(plane.len(), sw * sh);
        self.row.clear();
        self.row.resize(sh * dw, 0.0);
        for (y, row_out) in self.row.chunks_exact_mut(dw).enumerate() {
            let row_in = &plane[y * sw..(y + 1) * sw];
            for (d, v) in row_out.iter_mut().enumerate() {
                let (idx, w) = self.x.of(d);
                *v = w[0] * row_in[idx[0]] + w[1] * row_in[idx[1]];
            }
        }
        for d in 0..dh {
            let (idx, w) = self.y.of(d);
            let (a, b) = (
                &self.row[idx[0] * dw..][..dw],
                &self.row[idx[1] * dw..][..dw],
            );
            for x in 0..dw {
                emit(d * dw + x, w[0] * a[x] + w[1] * b[x]);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// An image whose channels are affine in the pixel centre: R = 2u + 10, G = 200 − v, B = u + v.
    fn ramp(w: usize, h: usize) -> Vec<u8> {
        let mut rgb = Vec::with_capacity(w * h * 3);
        for v in 0..h {
            for u in 0..w {
                rgb.extend([(2 * u + 10) as u8, (200 - v) as u8, (u + v) as u8]);
            }
        }
        rgb
    }

    fn normalised(c: usize, value: f32) -> f32 {
        (value / 255.0 - IMAGENET_MEAN[c]) / IMAGENET_STD[c]
    }

    #[test]
    fn a_resize_keeps_an_affine_image_affine_in_half_pixel_coordinates() {
        // 100 x 80 -> 37 x 61 (shrink x, grow y), both filters: away from the clamped edge
        // the value at output pixel (x, y) is the ramp at source ((x+½)·sx − ½, (y+½)·sy − ½).
        // Bilinear is exact on affine images; OpenCV's cubic (Keys, a = −0.75, not −0.5) is
        // not: it shifts a ramp by up to 0.047 px (3/64 at t = ¼), i.e. 0.1 grey level here.
        for (filter, tolerance) in [(Filter::Linear, 1e-4), (Filter::Cubic, 4e-3)] {
            let (sw, sh, dw, dh) = (100usize, 80usize, 37usize, 61usize);
            let mut r = ImageResize::new((sw, sh), (dw, dh), filter);
            let mut out = Vec::new();
            r.run(&ramp(sw, sh), &mut out);
            assert_eq!(out.len(), 3 * dw * dh);
            let (sx, sy) = (sw as f32 / dw as f32, sh as f32 / dh as f32);
            for y in 3..dh - 3 {
                for x in 3..dw - 3 {
                    let u = (x as f32 + 0.5) * sx - 0.5;
                    let v = (y as f32 + 0.5) * sy - 0.5;
                    let want = [2.0 * u + 10.0, 200.0 - v, u + v];
                    for c in 0..3 {
                        let got = out[c * dw * dh + y * dw + x];
                        assert!(
                            (got - normalised(c, want[c])).abs() < tolerance,
                            "{filter:?} c{c} ({x},{y}): {got} vs {}",
                            normalised(c, want[c])
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn the_edges_are_clamped_as_opencv_does() {
        // Upsampling 2 -> 4 columns: OpenCV's INTER_LINEAR gives 10, 12.5, 17.5, 20.
        let rgb = [10u8, 0, 0, 20, 0, 0];
        let mut r = ImageResize::new((2, 1), (4, 1), Filter::Linear);
        let mut out = Vec::new();
        r.run(&rgb, &mut out);
        let want = [10.0, 12.5, 17.5, 20.0].map(|v| normalised(0, v));
        for (g, w) in out[..4].iter().zip(want) {
            assert!((g - w).abs() < 1e-5, "{:?} vs {want:?}", &out[..4]);
        }
    }

    #[test]
    fn a_plane_upsampled_keeps_affine_values_and_its_constant() {
        let (sw, sh, dw, dh) = (16usize, 12usize, 64usize, 48usize);
        let plane: Vec<f32> = (0..sw * sh)
            .map(|i| (i % sw) as f32 * 3.0 - (i / sw) as f32)
            .collect();
        let mut r = PlaneResize::new((sw, sh), (dw, dh));
        let mut out = vec![f32::NAN; dw * dh];
        r.run(&plane, |i, v| out[i] = v);
        for y in 4..dh - 4 {
            for x in 4..dw - 4 {
                let u = (x as f32 + 0.5) * 0.25 - 0.5;
                let v = (y as f32 + 0.5) * 0.25 - 0.5;
                assert!((out[y * dw + x] - (3.0 * u - v)).abs() < 1e-4);
            }
        }
        assert!(out.iter().all(|v| v.is_finite()));
    }
}
