//! Resizing as the exports' reference code does it (`cv2.resize`), ImageNet normalisation into
//! the models' NCHW tensors, and the bilinear upsampling of their outputs to the camera image.
//!
//! Written here rather than taken from an image crate: the reference code resizes with OpenCV's
//! `INTER_LINEAR` and `INTER_CUBIC`, which sample at half-pixel centres *without* widening the
//! kernel when shrinking, and the crates' resizers (`image`, `fast_image_resize`) filter over
//! the source footprint instead. The models were trained and exported with OpenCV's rule, so
//! it is kept exactly (in `f32`; OpenCV rounds the resized `u8` image, within ½ of a grey level).
//! Both passes are separable with precomputed taps, and the normalisation is fused into the
//! second pass. The horizontal pass runs on a source row only when the vertical pass first
//! needs it, into a ring of as many rows as the filter has taps, so that the rows stay in the
//! cache and each is filtered once; the vertical pass is a plain loop over contiguous rows that
//! the compiler vectorises. The sums are taken in the same order as the textbook two-pass
//! formula, so the results are those of that formula to the bit.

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

    /// The taps of output `d` as arrays (`N` = [`Taps::n`]).
    #[inline]
    fn of<const N: usize>(&self, d: usize) -> ([usize; N], [f32; N]) {
        let (i, w) = (&self.index[d * N..][..N], &self.weight[d * N..][..N]);
        (std::array::from_fn(|k| i[k]), std::array::from_fn(|k| w[k]))
    }

    /// Every output's taps, in order.
    fn all<const N: usize>(&self) -> impl Iterator<Item = (&[usize], &[f32])> {
        self.index.chunks_exact(N).zip(self.weight.chunks_exact(N))
    }
}

/// The horizontal pass's rows, each computed when the vertical pass first asks for it: slot
/// `r % n` holds source row `r`. A vertical window is `n` consecutive source rows (repeated at a
/// clamped edge) and moves down monotonically, so the rows of one window never share a slot and
/// each source row is filtered at most once.
#[derive(Debug, Clone, Default)]
struct RowRing {
    /// Values per row.
    len: usize,
    data: Vec<f32>,
    holds: Vec<Option<usize>>,
}

impl RowRing {
    fn reset(&mut self, n: usize, len: usize) {
        self.len = len;
        self.data.clear();
        self.data.resize(n * len, 0.0);
        self.holds.clear();
        self.holds.resize(n, None);
    }

    /// Makes sure source row `r` is held, filling its slot with `fill` if not.
    fn ensure(&mut self, r: usize, fill: impl FnOnce(usize, &mut [f32])) {
        let slot = r % self.holds.len();
        if self.holds[slot] != Some(r) {
            fill(r, &mut self.data[slot * self.len..][..self.len]);
            self.holds[slot] = Some(r);
        }
    }

    /// Source row `r` (held).
    fn row(&self, r: usize) -> &[f32] {
        &self.data[(r % self.holds.len()) * self.len..][..self.len]
    }
}

/// `out[x] = (Σ_k w[k] · rows[k][x]) · scale + shift`, the sum in tap order from the first
/// product.
#[inline]
fn vertical<const N: usize>(
    rows: [&[f32]; N],
    w: [f32; N],
    scale: f32,
    shift: f32,
    out: &mut [f32],
) {
    let n = out.len();
    let rows = rows.map(|r| &r[..n]);
    for (x, o) in out.iter_mut().enumerate() {
        let acc = (1..N).fold(w[0] * rows[0][x], |acc, k| acc + w[k] * rows[k][x]);
        *o = acc * scale + shift;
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
    /// One source row as `f32`, a pixel's R, G, B and a pad (one load and one multiply per
    /// tap for the three channels).
    src_row: Vec<[f32; 4]>,
    /// Horizontally filtered rows, planar: R, G, B of the output width each.
    rows: RowRing,
}

impl ImageResize {
    /// A resize from `src` = (width, height) to `dst` = (width, height) with `filter`.
    pub fn new(src: (usize, usize), dst: (usize, usize), filter: Filter) -> ImageResize {
        ImageResize {
            src,
            dst,
            x: Taps::new(src.0, dst.0, filter),
            y: Taps::new(src.1, dst.1, filter),
            src_row: Vec::new(),
            rows: RowRing::default(),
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
        match self.x.n {
            2 => self.run_taps::<2>(rgb, out),
            _ => self.run_taps::<4>(rgb, out),
        }
    }

    fn run_taps<const N: usize>(&mut self, rgb: &[u8], out: &mut Vec<f32>) {
        let (sw, sh) = self.src;
        let (dw, dh) = self.dst;
        debug_assert_eq!(rgb.len(), sw * sh * 3);
        debug_assert_eq!((self.x.n, self.y.n), (N, N));
        let scale: [f32; 3] = std::array::from_fn(|c| 1.0 / (255.0 * IMAGENET_STD[c]));
        let shift: [f32; 3] = std::array::from_fn(|c| -IMAGENET_MEAN[c] / IMAGENET_STD[c]);
        // Every value is written below: only a new size fills (the first frame).
        out.resize(3 * dw * dh, 0.0);
        self.rows.reset(N, 3 * dw);
        self.src_row.resize(sw, [0.0; 4]);
        let (x_taps, src_row) = (&self.x, &mut self.src_row);
        // Horizontal pass of source row `y`: interleaved RGB8 in, planar R | G | B out.
        let mut horizontal = |y: usize, planes: &mut [f32]| {
            let row_in = &rgb[y * sw * 3..(y + 1) * sw * 3];
            for (f, v) in src_row.iter_mut().zip(row_in.chunks_exact(3)) {
                *f = [f32::from(v[0]), f32::from(v[1]), f32::from(v[2]), 0.0];
            }
            let (r, gb) = planes.split_at_mut(dw);
            let (g, b) = gb.split_at_mut(dw);
            for (((r, g), b), (idx, w)) in r.iter_mut().zip(g).zip(b).zip(x_taps.all::<N>()) {
                // The sum in tap order, starting from the first product (not from 0.0, which
                // the compiler must keep: it turns −0 into +0).
                let tap = |k: usize| src_row[idx[k]].map(|v| w[k] * v);
                let mut acc = tap(0);
                for k in 1..N {
                    let p = tap(k);
                    acc = std::array::from_fn(|c| acc[c] + p[c]);
                }
                *r = acc[0];
                *g = acc[1];
                *b = acc[2];
            }
        };
        // Vertical pass, normalised, into the planes.
        let (r_plane, rest) = out.split_at_mut(dw * dh);
        let (g_plane, b_plane) = rest.split_at_mut(dw * dh);
        let mut planes = [r_plane, g_plane, b_plane];
        for d in 0..dh {
            let (idx, w) = self.y.of::<N>(d);
            for &i in &idx {
                self.rows.ensure(i, &mut horizontal);
            }
            for (c, plane) in planes.iter_mut().enumerate() {
                let rows = idx.map(|i| &self.rows.row(i)[c * dw..(c + 1) * dw]);
                vertical(
                    rows,
                    w,
                    scale[c],
                    shift[c],
                    &mut plane[d * dw..(d + 1) * dw],
                );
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
    rows: RowRing,
    out_row: Vec<f32>,
}

impl PlaneResize {
    /// A resize from `src` = (width, height) to `dst` = (width, height).
    pub fn new(src: (usize, usize), dst: (usize, usize)) -> PlaneResize {
        PlaneResize {
            src,
            dst,
            x: Taps::new(src.0, dst.0, Filter::Linear),
            y: Taps::new(src.1, dst.1, Filter::Linear),
            rows: RowRing::default(),
            out_row: Vec::new(),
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
        self.rows.reset(2, dw);
        self.out_row.resize(dw, 0.0);
        let x_taps = &self.x;
        let horizontal = |y: usize, out: &mut [f32]| {
            let row_in = &plane[y * sw..(y + 1) * sw];
            for (v, (idx, w)) in out.iter_mut().zip(x_taps.all::<2>()) {
                *v = w[0] * row_in[idx[0]] + w[1] * row_in[idx[1]];
            }
        };
        for d in 0..dh {
            let (idx, w) = self.y.of::<2>(d);
            for &i in &idx {
                self.rows.ensure(i, horizontal);
            }
            let rows = idx.map(|i| self.rows.row(i));
            vertical(rows, w, 1.0, 0.0, &mut self.out_row);
            for (x, &v) in self.out_row.iter().enumerate() {
                emit(d * dw + x, v);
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

    /// The textbook two-pass sums, straight from the taps (every source row, no ring).
    fn two_pass(rgb: &[u8], src: (usize, usize), dst: (usize, usize), filter: Filter) -> Vec<f32> {
        let (x, y) = (
            Taps::new(src.0, dst.0, filter),
            Taps::new(src.1, dst.1, filter),
        );
        let n = x.n;
        let row: Vec<[f32; 3]> = (0..src.1 * dst.0)
            .map(|i| {
                let (sy, dx) = (i / dst.0, i % dst.0);
                let mut acc = [0.0f32; 3];
                for k in 0..n {
                    let p = (sy * src.0 + x.index[dx * n + k]) * 3;
                    for (c, a) in acc.iter_mut().enumerate() {
                        *a += x.weight[dx * n + k] * f32::from(rgb[p + c]);
                    }
                }
                acc
            })
            .collect();
        let mut out = vec![0.0; 3 * dst.0 * dst.1];
        for (c, (mean, std)) in IMAGENET_MEAN.into_iter().zip(IMAGENET_STD).enumerate() {
            let scale = 1.0 / (255.0 * std);
            let shift = -mean / std;
            for dy in 0..dst.1 {
                for dx in 0..dst.0 {
                    let mut acc = 0.0f32;
                    for k in 0..n {
                        acc += y.weight[dy * n + k] * row[y.index[dy * n + k] * dst.0 + dx][c];
                    }
                    out[(c * dst.1 + dy) * dst.0 + dx] = acc * scale + shift;
                }
            }
        }
        out
    }

    #[test]
    fn the_row_ring_gives_the_two_pass_sums_to_the_bit() {
        // Growing and shrinking on each axis (a shrink skips source rows), both filters, the
        // same resize run twice (the ring is reset between frames).
        let (sw, sh) = (40usize, 30usize);
        let rgb: Vec<u8> = (0..sw * sh * 3).map(|i| (i * 37 % 251) as u8).collect();
        for dst in [(64, 48), (17, 11), (23, 57), (61, 9), (40, 30)] {
            for filter in [Filter::Linear, Filter::Cubic] {
                let want = two_pass(&rgb, (sw, sh), dst, filter);
                let mut r = ImageResize::new((sw, sh), dst, filter);
                let mut out = Vec::new();
                for _ in 0..2 {
                    r.run(&rgb, &mut out);
                    assert_eq!(out.len(), want.len());
                    let differ = out
                        .iter()
                        .zip(&want)
                        .filter(|(a, b)| a.to_bits() != b.to_bits());
                    assert_eq!(differ.count(), 0, "{dst:?} {filter:?}");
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
