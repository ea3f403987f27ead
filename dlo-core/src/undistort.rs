//! Cached undistortion of whole images (thesis section 3.3, step 3).
//!
//! The pipeline works on rectified images (pinhole model, Eq. 4.3), while the hand camera
//! delivers raw, lens-distorted ones. Rectifying an image means, for every pixel of the
//! rectified output (same size and same K, zero distortion), looking up where that pixel lies in
//! the raw image and resampling there. That lookup only depends on the intrinsics, so — as the
//! thesis notes — it is computed once and reused for every frame: [`UndistortMap::new`] stores,
//! per output pixel, the raw source coordinate as an `f32` pair.
//!
//! The source coordinate of a rectified pixel is Eq. 3.1 evaluated directly
//! ([`Camera::distort_pixel`]); no Newton iteration is needed to build the map. Resampling is
//! bilinear with pixel centres at integer coordinates (docs/formats.md, "Conventions"). A neighbour
//! whose bilinear weight is zero is not read, so with zero distortion the map is exactly the
//! identity, down to the last row and column.
//!
//! ```
//! use dlo_core::camera::{Camera, Distortion};
//! use dlo_core::grid::Mask;
//! use dlo_core::undistort::UndistortMap;
//!
//! let d = Distortion::from_array([-0.28, 0.07, 1e-4, -2e-4, 0.0]);
//! let cam = Camera::new(64, 48, 52.0, 52.0, 32.0, 24.0, d).unwrap();
//! let map = UndistortMap::new(&cam); // once per camera
//! let raw = Mask::filled(64, 48, true);
//! let rectified = map.remap_mask(&raw).unwrap(); // per frame
//! assert_eq!((rectified.width(), rectified.height()), (64, 48));
//! // a wrong-sized image is an error, not a panic
//! assert!(map.remap_mask(&Mask::filled(32, 24, true)).is_err());
//! ```

use crate::camera::Camera;
use crate::grid::{contains_value, Grid, Mask};
use crate::rounding::floor_f32;
use nalgebra::{Point2, Vector2};

/// Source coordinates this close to an integer (pixels) are snapped onto it, so that rounding
/// in `K · K⁻¹` does not turn an exact pixel centre into a blend with a neighbour.
const SNAP_PX: f64 = 1e-9;

/// Why a remap was refused. Nothing is written to the output when an error is returned.
#[derive(Debug, Clone, thiserror::Error, PartialEq)]
pub enum RemapError {
    /// The image's size differs from the map's (the camera it was built for).
    #[error(
        "image is {got:?} (width, height) but the undistortion map was built for {expected:?}: \
         build the map from this image's camera"
    )]
    SizeMismatch {
        /// The map's `(width, height)`.
        expected: (usize, usize),
        /// The image's `(width, height)`.
        got: (usize, usize),
    },
    /// An interleaved RGB buffer does not hold `width · height · 3` bytes.
    #[error(
        "RGB buffer `{buffer}` has {got} bytes but the map needs {expected} \
         (width · height · 3, interleaved 8-bit): pass an image of the map's size"
    )]
    BufferLength {
        /// Which buffer: `"src"` or `"out"`.
        buffer: &'static str,
        /// `width · height · 3`.
        expected: usize,
        /// The buffer's length.
        got: usize,
    },
}

/// Per output (rectified) pixel, the raw source pixel coordinate; see the module docs.
#[derive(Debug, Clone, PartialEq)]
pub struct UndistortMap {
    width: usize,
    height: usize,
    /// Row-major `[u, v]` raw coordinates, one per output pixel. A remap computes each
    /// pixel's bilinear neighbours from it ([`UndistortMap::taps_at`]) rather than reading them
    /// from a table: the table (32 bytes a pixel, 9.8 MB at 640 × 480) cost more to build and
    /// fault in than the few operations it saved a remap, which blends only the pixels around
    /// the DLO (issue 14).
    source: Vec<[f32; 2]>,
    /// Per [`TILE`] × [`TILE`] tile of the output (row-major, `⌈width / TILE⌉` a row), the
    /// ranges `[columns, rows]`, each `(first, last)`, of the source that holds every pixel its
    /// pixels' taps read: their bilinear corners and the pixels right of and below them, whether
    /// or not those neighbours have non-zero weight or lie inside the source ([`NO_SOURCE`] when
    /// no pixel of the tile has a finite source). [`UndistortMap::remap_mask`] skips a tile
    /// whose ranges hold no foreground: most of the mask's bounding box, away from the DLO. A
    /// superset costs four `min`/`max` per pixel in the map's one pass (issue 14: per output
    /// row and column, as before, it left the whole bounding box to blend).
    tiles: Vec<[(i64, i64); 2]>,
}

/// The side of the map's output tiles and of the source blocks [`UndistortMap::remap_mask`]
/// marks as holding foreground (pixels).
const TILE: usize = 8;

/// The range of a tile of the map none of whose pixels has a finite source: it meets no range
/// of the source image.
const NO_SOURCE: (i64, i64) = (i64::MAX, i64::MIN);

/// One bilinear neighbour: its row-major index ([`OUTSIDE`] when it lies outside the source
/// image) and weight.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Tap {
    index: u32,
    weight: f32,
}

/// Index of a neighbour outside the source image.
const OUTSIDE: u32 = u32::MAX;

impl Tap {
    #[inline]
    fn inside(&self) -> bool {
        self.index != OUTSIDE
    }
}

/// The corner of source coordinate `s`'s bilinear neighbours: the top-left neighbour's column
/// and row (the others are at `+1`), or `None` for a non-finite coordinate. Saturating casts:
/// anything huge is simply outside.
#[inline]
fn corner(s: [f32; 2]) -> Option<(i64, i64)> {
    let [sx, sy] = s;
    (sx.is_finite() && sy.is_finite()).then(|| (floor_f32(sx) as i64, floor_f32(sy) as i64))
}

/// The four bilinear neighbours of source coordinate `s` in a `width` × `height` image, at
/// [`corner`] and `+1`. A non-finite coordinate gives four outside taps of weight 1 (so every
/// remap treats the pixel as having no source). Taps of zero weight must be ignored by the
/// caller.
#[inline]
fn taps(s: [f32; 2], width: usize, height: usize) -> [Tap; 4] {
    let Some((x0, y0)) = corner(s) else {
        let none = Tap {
            index: OUTSIDE,
            weight: 1.0,
        };
        return [none; 4];
    };
    let [sx, sy] = s;
    let (ax, ay) = (sx - floor_f32(sx), sy - floor_f32(sy));
    let tap = |dx: i64, dy: i64, weight: f32| {
        let (x, y) = (x0.saturating_add(dx), y0.saturating_add(dy));
        let inside = x >= 0 && y >= 0 && (x as u64) < width as u64 && (y as u64) < height as u64;
        Tap {
            index: if inside {
                u32::try_from(y as usize * width + x as usize).unwrap_or(OUTSIDE)
            } else {
                OUTSIDE
            },
            weight,
        }
    };
    [
        tap(0, 0, (1.0 - ax) * (1.0 - ay)),
        tap(1, 0, ax * (1.0 - ay)),
        tap(0, 1, (1.0 - ax) * ay),
        tap(1, 1, ax * ay),
    ]
}

/// `x`, snapped to the nearest integer when within [`SNAP_PX`] of it.
///
/// Bit for bit `r = x.round(); if (x - r).abs() < SNAP_PX { r } else { x }`, without libm's
/// `round` and without a branch, so that the map's loop over a row is vectorised (issue 14).
/// Below 2^51, `(x + 1.5·2^52) − 1.5·2^52` is `x` rounded to the nearest integer (ties to even:
/// a tie lies half a pixel from both integers and is never snapped, so the tie rule of `round`
/// does not matter), and a zero takes `x`'s sign as `round`'s does. From 2^51 on every `f64` is
/// an integer or half of one, whose snap is itself; NaN and ±∞ fail the magnitude test and
/// are kept as they are.
#[inline]
fn snap(x: f64) -> f64 {
    /// 1.5 · 2^52: adding it leaves no fraction bit for any `|x| < 2^51`.
    const ROUNDING: f64 = 6_755_399_441_055_744.0;
    /// 2^51.
    const ROUNDABLE: f64 = 2_251_799_813_685_248.0;
    let r = ((x + ROUNDING) - ROUNDING).copysign(x);
    if x.abs() < ROUNDABLE && (x - r).abs() < SNAP_PX {
        r
    } else {
        x
    }
}

/// `range` widened to hold the corners `⌊lo⌋ ..= ⌊hi⌋` of a tile's taps and the pixels right
/// of (below) them: `(first, last)`, with `last` saturating.
#[inline]
fn widen_to(range: &mut (i64, i64), lo: f32, hi: f32) {
    range.0 = range.0.min(floor_f32(lo) as i64);
    range.1 = range.1.max((floor_f32(hi) as i64).saturating_add(1));
}

impl UndistortMap {
    /// Builds the map for `camera`: output size = camera size, output K = camera K.
    ///
    /// One pass over the rows computes each row's source coordinates and, while the row is in
    /// cache, its tiles' ranges of bilinear neighbours. The source
    /// coordinate is [`Camera::distort_pixel`]'s, bit for bit, with K⁻¹ taken once per column
    /// and once per row (a coordinate of K⁻¹ depends only on the same coordinate of the pixel)
    /// instead of two divisions per pixel.
    pub fn new(camera: &Camera) -> Self {
        let (width, height) = (camera.width(), camera.height());
        let identity = camera.distortion().is_zero();
        let mut source = Vec::with_capacity(width * height);
        let xs: Vec<f64> = (0..width)
            .map(|u| camera.pixel_to_normalized(Point2::new(u as f64, 0.0)).x)
            .collect();
        let tiles_wide = width.div_ceil(TILE);
        let mut tiles = vec![[NO_SOURCE; 2]; tiles_wide * height.div_ceil(TILE)];
        // a row's distorted positions first, in a loop of its own that the compiler vectorises
        let mut raw_row = vec![Point2::origin(); if identity { 0 } else { width }];
        for v in 0..height {
            let y = camera.pixel_to_normalized(Point2::new(0.0, v as f64)).y;
            for (raw, &x) in raw_row.iter_mut().zip(&xs) {
                *raw = camera.distort_normalized_to_pixel(Vector2::new(x, y));
            }
            let start = source.len();
            if identity {
                source.extend((0..width).map(|u| [u as f32, v as f32]));
            } else {
                source.extend(
                    raw_row
                        .iter()
                        .map(|raw| [snap(raw.x) as f32, snap(raw.y) as f32]),
                );
            }
            // The tiles' ranges from each tile's smallest and largest finite source coordinate:
            // `⌊·⌋` is monotone, so the least and greatest corner of a tile's pixels are those
            // of its least and greatest coordinate, and one `widen` per tile and row gives the
            // ranges that widening by every pixel's corner gave.
            let tile_row = &mut tiles[v / TILE * tiles_wide..(v / TILE + 1) * tiles_wide];
            for (tile, chunk) in tile_row.iter_mut().zip(source[start..].chunks(TILE)) {
                let mut lo = [f32::INFINITY; 2];
                let mut hi = [f32::NEG_INFINITY; 2];
                for s in chunk {
                    if s[0].is_finite() && s[1].is_finite() {
                        for d in 0..2 {
                            lo[d] = lo[d].min(s[d]);
                            hi[d] = hi[d].max(s[d]);
                        }
                    }
                }
                if lo[0] <= hi[0] {
                    widen_to(&mut tile[0], lo[0], hi[0]);
                    widen_to(&mut tile[1], lo[1], hi[1]);
                }
            }
        }
        Self {
            width,
            height,
            source,
            tiles,
        }
    }

    /// Width of the input and output images.
    pub fn width(&self) -> usize {
        self.width
    }

    /// Height of the input and output images.
    pub fn height(&self) -> usize {
        self.height
    }

    /// Where all four bilinear neighbours of source coordinate `s` lie inside the image, the
    /// row-major index of the top-left one and the fractions `(ax, ay)` of [`taps`], bit for
    /// bit; `None` otherwise (and for NaN).
    ///
    /// `⌊sx⌋ ∈ [0, w − 2]` exactly when `sx ∈ [0, w − 1)` (`w − 1` exact in f32 below 2^24), and
    /// there the truncating cast is the floor; the sign is copied as [`floor_f32`] does, so that
    /// `−0.0` gives its fractions' bits too. The indices fit u32 where every pixel's does.
    #[inline(always)]
    fn interior(&self, s: [f32; 2]) -> Option<(usize, f32, f32)> {
        let [sx, sy] = s;
        let (w, h) = (self.width, self.height);
        let inside = sx >= 0.0
            && sy >= 0.0
            && sx < (w - 1) as f32
            && sy < (h - 1) as f32
            && w <= 1 << 24
            && h <= 1 << 24
            && self.source.len() <= u32::MAX as usize;
        if !inside {
            return None;
        }
        let (x0, y0) = (sx as usize, sy as usize);
        let ax = sx - (x0 as f32).copysign(sx);
        let ay = sy - (y0 as f32).copysign(sy);
        Some((y0 * w + x0, ax, ay))
    }

    /// The bilinear neighbours of row-major output pixel `i`: [`taps`] of its source, bit for
    /// bit, with the common case ([`UndistortMap::interior`]) built without testing each one.
    #[inline]
    fn taps_at(&self, i: usize) -> [Tap; 4] {
        let s = self.source[i];
        let w = self.width;
        let Some((base, ax, ay)) = self.interior(s) else {
            return taps(s, w, self.height);
        };
        let tap = |offset: usize, weight: f32| Tap {
            index: (base + offset) as u32,
            weight,
        };
        [
            tap(0, (1.0 - ax) * (1.0 - ay)),
            tap(1, ax * (1.0 - ay)),
            tap(w, (1.0 - ax) * ay),
            tap(w + 1, ax * ay),
        ]
    }

    /// The raw source coordinate `[u, v]` of output pixel `(u, v)`, or `None` outside the image.
    pub fn source(&self, u: usize, v: usize) -> Option<[f32; 2]> {
        (u < self.width && v < self.height).then(|| self.source[v * self.width + u])
    }

    fn check_grid<T>(&self, src: &Grid<T>) -> Result<(), RemapError> {
        let got = (src.width(), src.height());
        if got == (self.width, self.height) {
            Ok(())
        } else {
            Err(RemapError::SizeMismatch {
                expected: (self.width, self.height),
                got,
            })
        }
    }

    /// Bilinear resampling of a float image (e.g. depth) into the rectified image. Where a
    /// source neighbour with non-zero weight is outside the source image or non-finite, the
    /// output is `fill` (no blending of valid depth with invalid depth).
    pub fn remap_f32(&self, src: &Grid<f32>, fill: f32) -> Result<Grid<f32>, RemapError> {
        let (w, h) = (self.width, self.height);
        self.remap_f32_in(src, fill, (0, 0, w.saturating_sub(1), h.saturating_sub(1)))
    }

    /// [`UndistortMap::remap_f32`] on the output pixels of `window` (`(u0, v0, u1, v1)`, both
    /// corners inclusive, as [`Mask::bounding_box`] gives), bit for bit, and `fill` on every
    /// other pixel: for a consumer that reads only there (the initialisation reads frame 0's
    /// depth on its mask and skeleton), the rest of the image is not resampled.
    pub fn remap_f32_in(
        &self,
        src: &Grid<f32>,
        fill: f32,
        window: (usize, usize, usize, usize),
    ) -> Result<Grid<f32>, RemapError> {
        self.check_grid(src)?;
        let data = src.data();
        let (w, h) = (self.width, self.height);
        let (u0, v0, u1, v1) = window;
        let blend = |i: usize| {
            let mut acc = 0.0f32;
            for t in self.taps_at(i) {
                if t.weight > 0.0 {
                    if !t.inside() {
                        return fill;
                    }
                    let value = data[t.index as usize];
                    if !value.is_finite() {
                        return fill;
                    }
                    acc += t.weight * value;
                }
            }
            acc
        };
        // `fill` everywhere, then the window's pixels (issue 14: a test per pixel of the image
        // was a fifth of the work for a window of a quarter of it)
        let mut out = Grid::filled(w, h, fill);
        for (v, row) in out.data_mut().chunks_exact_mut(w.max(1)).enumerate() {
            if v < v0 || v > v1 {
                continue;
            }
            for (u, o) in row
                .iter_mut()
                .enumerate()
                .take(u1.saturating_add(1))
                .skip(u0)
            {
                *o = blend(v * w + u);
            }
        }
        Ok(out)
    }

    /// Resampling of a mask: bilinear on 0/1, then foreground where the result is `>= 0.5`.
    /// Neighbours outside the source image count as background.
    ///
    /// Only the output pixels whose row's source rows and column's source columns (the map's
    /// ranges, which hold every neighbour a pixel reads) meet the source foreground's bounding
    /// box are computed: any other reads no foreground pixel, so its blend is 0 and it is
    /// background — the same mask as computing every pixel.
    pub fn remap_mask(&self, src: &Mask) -> Result<Mask, RemapError> {
        self.check_grid(src)?;
        let data = src.data();
        let (w, h) = (self.width, self.height);
        let mut out = Mask::filled(w, h, false);
        let Some((c0, r0, c1, r1)) = src.bounding_box() else {
            return Ok(out);
        };
        // Which TILE × TILE blocks of the source hold foreground (only the bounding box's).
        let (blocks_wide, blocks_high) = (w.div_ceil(TILE), h.div_ceil(TILE));
        let mut occupied = vec![false; blocks_wide * blocks_high];
        for r in r0..=r1 {
            let row = &data[r * w..(r + 1) * w];
            let marks = &mut occupied[r / TILE * blocks_wide..(r / TILE + 1) * blocks_wide];
            for b in c0 / TILE..=c1 / TILE {
                if !marks[b] {
                    marks[b] = contains_value(&row[b * TILE..((b + 1) * TILE).min(w)], true);
                }
            }
        }
        // The blocks a source range `[lo, hi]` meets inside `[box_lo, box_hi]` (the bounding
        // box), or `None`; `NO_SOURCE` meets nothing.
        let blocks = |range: (i64, i64), box_lo: usize, box_hi: usize| {
            let lo = range.0.max(box_lo as i64);
            let hi = range.1.min(box_hi as i64);
            (lo <= hi).then_some((lo as usize / TILE, hi as usize / TILE))
        };
        let tiles_wide = w.div_ceil(TILE);
        let pixels = out.data_mut();
        for (t, &[columns, rows]) in self.tiles.iter().enumerate() {
            // a tile none of whose taps reads a foreground pixel is background, as its blends
            // are 0: skipped
            let (Some((bx0, bx1)), Some((by0, by1))) =
                (blocks(columns, c0, c1), blocks(rows, r0, r1))
            else {
                continue;
            };
            if !(by0..=by1).any(|by| {
                occupied[by * blocks_wide + bx0..=by * blocks_wide + bx1]
                    .iter()
                    .any(|&b| b)
            }) {
                continue;
            }
            let (tu, tv) = (t % tiles_wide * TILE, t / tiles_wide * TILE);
            for v in tv..(tv + TILE).min(h) {
                for u in tu..(tu + TILE).min(w) {
                    let i = v * w + u;
                    if let Some((base, _, _)) = self.interior(self.source[i]) {
                        // most pixels read no foreground: background, as their blend is 0
                        if !(data[base] | data[base + 1] | data[base + w] | data[base + w + 1]) {
                            continue;
                        }
                    }
                    let mut acc = 0.0f32;
                    for t in self.taps_at(i) {
                        if t.weight > 0.0 && t.inside() && data[t.index as usize] {
                            acc += t.weight;
                        }
                    }
                    pixels[i] = acc >= 0.5;
                }
            }
        }
        Ok(out)
    }

    /// Bilinear resampling of an interleaved 8-bit RGB image (`width · height · 3` bytes, row
    /// major) into `out` (same length), rounding to nearest. Neighbours outside the source
    /// image count as black (0).
    pub fn remap_rgb(&self, src: &[u8], out: &mut [u8]) -> Result<(), RemapError> {
        let expected = self.width * self.height * 3;
        if src.len() != expected {
            return Err(RemapError::BufferLength {
                buffer: "src",
                expected,
                got: src.len(),
            });
        }
        if out.len() != expected {
            return Err(RemapError::BufferLength {
                buffer: "out",
                expected,
                got: out.len(),
            });
        }
        for (i, px) in out.chunks_exact_mut(3).enumerate() {
            let mut acc = [0.0f32; 3];
            for t in self.taps_at(i) {
                if t.weight > 0.0 && t.inside() {
                    let i = 3 * t.index as usize;
                    for (a, &c) in acc.iter_mut().zip(&src[i..i + 3]) {
                        *a += t.weight * f32::from(c);
                    }
                }
            }
            for (o, a) in px.iter_mut().zip(acc) {
                // `as` saturates to 0..=255.
                *o = a.round() as u8;
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::Distortion;
    use crate::rounding::F64_INTEGRAL;
    use nalgebra::Point3;
    use proptest::prelude::*;

    /// The tiles' ranges as the map's build widened them before issue 14's ninth step: every
    /// pixel with a finite source widens its tile by its bilinear corner and the pixel after it.
    fn tiles_widened_by_every_pixel(map: &UndistortMap) -> Vec<[(i64, i64); 2]> {
        let w = map.width;
        let tiles_wide = w.div_ceil(TILE);
        let mut tiles = vec![[NO_SOURCE; 2]; tiles_wide * map.height.div_ceil(TILE)];
        for (i, &s) in map.source.iter().enumerate() {
            if let Some((x0, y0)) = corner(s) {
                let tile = &mut tiles[i / w / TILE * tiles_wide + i % w / TILE];
                for (range, lo) in tile.iter_mut().zip([x0, y0]) {
                    range.0 = range.0.min(lo);
                    range.1 = range.1.max(lo.saturating_add(1));
                }
            }
        }
        tiles
    }

    #[test]
    fn the_tiles_are_those_every_pixel_widens() {
        let cameras = [
            wide(640, 480),
            wide(53, 31),
            Camera::new(
                41,
                29,
                33.0,
                27.5,
                19.3,
                14.1,
                Distortion::from_array([0.12, -0.05, 3e-3, -2e-3, 0.01]),
            )
            .unwrap(),
            Camera::new(37, 23, 30.0, 28.0, 18.0, 11.0, Distortion::NONE).unwrap(),
            // strong distortion: sources far outside the image, on both sides
            Camera::new(
                61,
                45,
                20.0,
                20.0,
                30.0,
                22.0,
                Distortion::from_array([-0.9, 0.4, 0.0, 0.0, 0.3]),
            )
            .unwrap(),
        ];
        for cam in &cameras {
            let map = UndistortMap::new(cam);
            assert_eq!(map.tiles, tiles_widened_by_every_pixel(&map), "{cam:?}");
        }
    }

    fn wide(width: usize, height: usize) -> Camera {
        let d = Distortion::from_array([-0.28, 0.07, 1e-4, -2e-4, 0.0]);
        let f = 520.0 * width as f64 / 640.0;
        Camera::new(
            width,
            height,
            f,
            f,
            (width / 2) as f64,
            (height / 2) as f64,
            d,
        )
        .unwrap()
    }

    fn pattern_mask(w: usize, h: usize) -> Mask {
        Grid::from_fn(w, h, |u, v| {
            (u * 7 + v * 13) % 5 < 2 || u == w - 1 || v == h - 1
        })
    }

    #[test]
    fn zero_distortion_is_exact_identity() {
        let cam = wide(64, 48).rectified();
        let map = UndistortMap::new(&cam);
        let mask = pattern_mask(64, 48);
        assert_eq!(map.remap_mask(&mask).unwrap(), mask);
        let mut depth = Grid::from_fn(64, 48, |u, v| 0.37 * u as f32 + 1.1 * v as f32 + 0.01);
        depth.set(5, 7, f32::NAN);
        let out = map.remap_f32(&depth, -1.0).unwrap();
        for v in 0..48 {
            for u in 0..64 {
                let expected = if (u, v) == (5, 7) {
                    -1.0
                } else {
                    *depth.at(u, v)
                };
                assert_eq!(*out.at(u, v), expected, "({u}, {v})");
            }
        }
        let rgb: Vec<u8> = (0..64 * 48 * 3).map(|i| (i * 31 % 256) as u8).collect();
        let mut out = vec![0u8; rgb.len()];
        map.remap_rgb(&rgb, &mut out).unwrap();
        assert_eq!(out, rgb);
    }

    #[test]
    fn map_stores_the_distorted_position() {
        let cam = wide(640, 480);
        let map = UndistortMap::new(&cam);
        assert_eq!((map.width(), map.height()), (640, 480));
        for (u, v) in [(0, 0), (639, 479), (320, 240), (100, 400)] {
            let s = map.source(u, v).unwrap();
            let raw = cam.distort_pixel(Point2::new(u as f64, v as f64));
            assert!((s[0] as f64 - raw.x).abs() < 1e-4 && (s[1] as f64 - raw.y).abs() < 1e-4);
        }
        // barrel distortion pulls the rectified corner inwards in the raw image
        let s = map.source(0, 0).unwrap();
        assert!(s[0] > 20.0 && s[1] > 15.0, "{s:?}");
        assert_eq!(map.source(640, 0), None);
    }

    #[test]
    fn bilinear_reproduces_an_affine_ramp() {
        // Bilinear interpolation is exact on affine functions, so the output is the ramp at the
        // stored source coordinate wherever all needed neighbours are inside.
        let ramp = |x: f32, y: f32| 0.5 * x - 0.25 * y + 3.0;
        for cam in [
            wide(160, 120),
            // pincushion: the corners of the rectified image fall outside the raw one
            Camera::new(
                160,
                120,
                130.0,
                130.0,
                80.0,
                60.0,
                Distortion::from_array([0.3, 0.0, 0.0, 0.0, 0.0]),
            )
            .unwrap(),
        ] {
            let map = UndistortMap::new(&cam);
            let src = Grid::from_fn(160, 120, |u, v| ramp(u as f32, v as f32));
            let out = map.remap_f32(&src, f32::NAN).unwrap();
            let mut filled = 0;
            for v in 0..120 {
                for u in 0..160 {
                    let [sx, sy] = map.source(u, v).unwrap();
                    let inside = sx >= 0.0 && sy >= 0.0 && sx <= 159.0 && sy <= 119.0;
                    let o = *out.at(u, v);
                    if inside {
                        assert!((o - ramp(sx, sy)).abs() < 1e-3, "({u},{v}): {o}");
                    } else {
                        assert!(o.is_nan(), "({u},{v}) source {sx},{sy} gave {o}");
                        filled += 1;
                    }
                }
            }
            if cam.distortion().k1 > 0.0 {
                assert!(
                    filled > 100,
                    "pincushion corners should be filled: {filled}"
                );
            } else {
                assert_eq!(filled, 0, "barrel: every rectified pixel is seen");
            }
        }
    }

    #[test]
    fn non_finite_neighbour_gives_fill() {
        let cam = wide(160, 120);
        let map = UndistortMap::new(&cam);
        let mut src = Grid::filled(160, 120, 2.0f32);
        src.set(30, 20, f32::INFINITY);
        let out = map.remap_f32(&src, 0.0).unwrap();
        let hit = cam.undistort_pixel(Point2::new(30.0, 20.0));
        let (hu, hv) = (hit.x.round() as usize, hit.y.round() as usize);
        assert_eq!(*out.at(hu, hv), 0.0, "next to the bad raw pixel");
        let mut fills = 0;
        for v in 0..120 {
            for u in 0..160 {
                let o = *out.at(u, v);
                let far = (u as f64 - hit.x).abs() > 3.0 || (v as f64 - hit.y).abs() > 3.0;
                if far {
                    assert!((o - 2.0).abs() < 1e-5, "({u},{v}) = {o}");
                } else if o == 0.0 {
                    fills += 1;
                }
            }
        }
        assert!((1..=9).contains(&fills), "{fills}");
    }

    #[test]
    fn straight_world_line_is_straight_after_remap() {
        let cam = wide(640, 480);
        // World line z = 1, y = -0.35 + 0.05 x (normalised coordinates), near the top edge,
        // where barrel distortion bows it strongly in the raw image.
        let line_y = |x: f64| -0.35 + 0.05 * x;
        let mut raw = Mask::filled(640, 480, false);
        let steps = 18_000;
        for i in 0..=steps {
            let x = -0.9 + 1.8 * i as f64 / steps as f64;
            let p = cam.project(&Point3::new(x, line_y(x), 1.0)).unwrap();
            let u = p.x.round();
            for dv in -2..=2 {
                let row = p.y.round() + dv as f64;
                if (row - p.y).abs() <= 1.5 && raw.contains(u as i64, row as i64) {
                    raw.set(u as usize, row as usize, true);
                }
            }
        }
        let centroids = |m: &Mask| -> Vec<(f64, f64)> {
            (0..m.width())
                .filter_map(|u| {
                    let rows: Vec<f64> = (0..m.height())
                        .filter(|&v| *m.at(u, v))
                        .map(|v| v as f64)
                        .collect();
                    (!rows.is_empty())
                        .then(|| (u as f64, rows.iter().sum::<f64>() / rows.len() as f64))
                })
                .collect()
        };
        // The raw curve is far from its chord: the test can fail.
        let rc = centroids(&raw);
        let (a, b) = (rc[0], rc[rc.len() - 1]);
        let bow = rc
            .iter()
            .map(|&(u, v)| (v - (a.1 + (b.1 - a.1) * (u - a.0) / (b.0 - a.0))).abs())
            .fold(0.0, f64::max);
        assert!(bow > 10.0, "raw line should be curved, bow {bow}");

        let rect = UndistortMap::new(&cam).remap_mask(&raw).unwrap();
        let cc = centroids(&rect);
        assert!(
            cc.len() >= 600,
            "line should cross the image: {} columns",
            cc.len()
        );
        for (u, v) in cc {
            let ideal = cam.cy() + cam.fy() * line_y((u - cam.cx()) / cam.fx());
            assert!((v - ideal).abs() < 1.0, "column {u}: {v} vs {ideal}");
        }
    }

    #[test]
    fn rgb_bilinear_and_rounding() {
        let cam = wide(80, 60);
        let map = UndistortMap::new(&cam);
        let chan = |x: f32, y: f32, c: usize| 2.0 * x + y + 10.0 * c as f32;
        let mut src = vec![0u8; 80 * 60 * 3];
        for v in 0..60 {
            for u in 0..80 {
                for c in 0..3 {
                    src[3 * (v * 80 + u) + c] = chan(u as f32, v as f32, c) as u8;
                }
            }
        }
        let mut out = vec![0u8; src.len()];
        map.remap_rgb(&src, &mut out).unwrap();
        for v in 0..60 {
            for u in 0..80 {
                let [sx, sy] = map.source(u, v).unwrap();
                for c in 0..3 {
                    let expected = chan(sx, sy, c);
                    let got = out[3 * (v * 80 + u) + c] as f32;
                    assert!((got - expected).abs() <= 0.5 + 1e-3, "({u},{v},{c})");
                }
            }
        }
    }

    #[test]
    fn size_mismatch_is_an_error() {
        let map = UndistortMap::new(&wide(64, 48));
        let err = RemapError::SizeMismatch {
            expected: (64, 48),
            got: (48, 64),
        };
        assert_eq!(
            map.remap_mask(&Mask::filled(48, 64, false)),
            Err(err.clone())
        );
        assert_eq!(map.remap_f32(&Grid::filled(48, 64, 0.0), 0.0), Err(err));
        let mut out = vec![0u8; 64 * 48 * 3];
        assert_eq!(
            map.remap_rgb(&[0u8; 10], &mut out),
            Err(RemapError::BufferLength {
                buffer: "src",
                expected: 64 * 48 * 3,
                got: 10
            })
        );
        let src = out.clone();
        assert_eq!(
            map.remap_rgb(&src, &mut out[1..]),
            Err(RemapError::BufferLength {
                buffer: "out",
                expected: 64 * 48 * 3,
                got: 64 * 48 * 3 - 1
            })
        );
        assert!(err_message_names_sizes());
    }

    fn err_message_names_sizes() -> bool {
        let msg = RemapError::SizeMismatch {
            expected: (64, 48),
            got: (48, 64),
        }
        .to_string();
        msg.contains("(64, 48)") && msg.contains("(48, 64)")
    }

    /// Every output pixel blended, as `remap_mask` did before it skipped the pixels that read
    /// outside the source foreground's bounding box.
    fn remap_mask_every_pixel(map: &UndistortMap, src: &Mask) -> Mask {
        let data = src.data();
        Grid::from_fn(map.width, map.height, |u, v| {
            let mut acc = 0.0f32;
            for t in map.taps_at(v * map.width + u) {
                if t.weight > 0.0 && t.inside() && data[t.index as usize] {
                    acc += t.weight;
                }
            }
            acc >= 0.5
        })
    }

    #[test]
    fn remap_mask_in_the_bounding_box_is_the_full_remap_on_fixed_masks() {
        for (w, h) in [(64, 48), (7, 5), (1, 1)] {
            let map = UndistortMap::new(&wide(w, h));
            let mut masks = vec![
                Mask::filled(w, h, false),
                Mask::filled(w, h, true),
                pattern_mask(w, h),
            ];
            for (u, v) in [(0, 0), (w - 1, h - 1), (w / 2, h / 2), (0, h - 1)] {
                let mut m = Mask::filled(w, h, false);
                m.set(u, v, true);
                masks.push(m);
            }
            for m in &masks {
                assert_eq!(map.remap_mask(m).unwrap(), remap_mask_every_pixel(&map, m));
            }
        }
    }

    /// Every tap that a remap reads (non-zero weight, inside the source) lies in its row's and
    /// column's source ranges.
    fn assert_ranges_hold_the_taps(map: &UndistortMap) {
        let w = map.width;
        for i in 0..map.source.len() {
            let (u, v) = (i % w, i / w);
            for t in map
                .taps_at(i)
                .iter()
                .filter(|t| t.weight > 0.0 && t.inside())
            {
                let (x, y) = ((t.index as usize % w) as i64, (t.index as usize / w) as i64);
                let [columns, rows] = map.tiles[v / TILE * w.div_ceil(TILE) + u / TILE];
                assert!(
                    rows.0 <= y && y <= rows.1 && columns.0 <= x && x <= columns.1,
                    "({u}, {v}) reads ({x}, {y}) outside its tile's {columns:?} × {rows:?}"
                );
            }
        }
    }

    /// The simulator's capture camera (`dlograsp simulate`'s `camera.json`).
    fn capture() -> Camera {
        let d = Distortion::from_array([-0.28, 0.08, 0.0004, -0.0003, -0.01]);
        Camera::new(640, 480, 460.0, 460.0, 321.5, 238.5, d).unwrap()
    }

    /// A pincushion lens, whose rectified corners read outside the raw image.
    fn pincushion() -> Camera {
        let d = Distortion::from_array([0.3, 0.0, 0.0, 0.0, 0.0]);
        Camera::new(160, 120, 130.0, 130.0, 80.0, 60.0, d).unwrap()
    }

    #[test]
    fn source_is_the_snapped_distort_pixel_bit_for_bit() {
        // the build takes K⁻¹ once per column and once per row; `distort_pixel` per pixel
        for cam in [
            capture(),
            wide(640, 480),
            pincushion(),
            wide(64, 48).rectified(),
        ] {
            let map = UndistortMap::new(&cam);
            for v in 0..cam.height() {
                for u in 0..cam.width() {
                    let raw = cam.distort_pixel(Point2::new(u as f64, v as f64));
                    let expected = if cam.distortion().is_zero() {
                        [u as f32, v as f32]
                    } else {
                        [snap(raw.x) as f32, snap(raw.y) as f32]
                    };
                    let got = map.source(u, v).unwrap();
                    assert_eq!(
                        got.map(f32::to_bits),
                        expected.map(f32::to_bits),
                        "({u}, {v})"
                    );
                }
            }
        }
    }

    /// [`snap`] as it was written, with `round`.
    fn snap_by_round(x: f64) -> f64 {
        let r = x.round();
        if (x - r).abs() < SNAP_PX {
            r
        } else {
            x
        }
    }

    #[test]
    fn snap_is_the_round_based_snap_bit_for_bit() {
        let mut xs = vec![
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::NAN,
            f64::MAX,
            f64::MIN,
            f64::MIN_POSITIVE,
            5e-324,
        ];
        let integers = [
            0.0,
            1.0,
            2.0,
            320.0,
            639.0,
            1e6,
            2f64.powi(51),
            F64_INTEGRAL - 1.0,
        ];
        let offsets = [
            0.0, 1e-12, 5e-10, 9.99e-10, SNAP_PX, 1.01e-9, 3e-9, 0.25, 0.5, 0.75,
        ];
        for n in integers
            .into_iter()
            .chain([F64_INTEGRAL, 2.0 * F64_INTEGRAL])
        {
            for d in offsets {
                for x in [n + d, n - d, 0.5 + d, 0.5 - d] {
                    xs.extend([x, -x]);
                }
            }
        }
        let neighbours: Vec<f64> = xs
            .iter()
            .flat_map(|&x| [x.next_up(), x.next_down(), x.next_up().next_up()])
            .collect();
        xs.extend(neighbours);
        for x in xs {
            assert_eq!(snap(x).to_bits(), snap_by_round(x).to_bits(), "{x:e}");
        }
    }

    #[test]
    fn source_ranges_hold_every_tap_read() {
        for cam in [
            capture(),
            wide(64, 48),
            pincushion(),
            wide(64, 48).rectified(),
        ] {
            assert_ranges_hold_the_taps(&UndistortMap::new(&cam));
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]

        #[test]
        fn snap_is_the_round_based_snap_for_any_bits(bits in any::<u64>()) {
            let x = f64::from_bits(bits);
            prop_assert_eq!(snap(x).to_bits(), snap_by_round(x).to_bits(), "{:e}", x);
        }

        #[test]
        fn snap_is_the_round_based_snap_near_integers(
            n in -2_000_000i64..2_000_000, d in -3e-9f64..3e-9,
        ) {
            let x = n as f64 + d;
            prop_assert_eq!(snap(x).to_bits(), snap_by_round(x).to_bits(), "{:e}", x);
        }

        #[test]
        fn snap_is_the_round_based_snap_on_pixel_coordinates(x in -1e4f64..1e4) {
            prop_assert_eq!(snap(x).to_bits(), snap_by_round(x).to_bits(), "{:e}", x);
        }

        #[test]
        fn the_tiles_are_those_every_pixel_widens_for_any_lens(
            w in 1usize..70, h in 1usize..50,
            k in (-0.9f64..0.5, -0.3f64..0.4, -0.2f64..0.3),
            p in (-0.01f64..0.01, -0.01f64..0.01), f in 0.3f64..1.5,
        ) {
            let d = Distortion::from_array([k.0, k.1, p.0, p.1, k.2]);
            let f = f * w as f64;
            let cam = Camera::new(w, h, f, 0.9 * f, w as f64 / 2.0, h as f64 / 2.0, d).unwrap();
            let map = UndistortMap::new(&cam);
            prop_assert_eq!(&map.tiles, &tiles_widened_by_every_pixel(&map));
        }

        #[test]
        fn a_windowed_depth_remap_is_the_full_one_in_the_window_and_fill_outside(
            w in 1usize..40, h in 1usize..30, k1 in -0.3f64..0.05,
            a in (0usize..45, 0usize..35), b in (0usize..45, 0usize..35),
            holes in prop::collection::vec((0usize..40, 0usize..30), 0..6),
        ) {
            let d = Distortion::from_array([k1, 0.07, 1e-4, -2e-4, 0.0]);
            let f = 0.8 * w as f64;
            let cam = Camera::new(w, h, f, f, (w / 2) as f64, (h / 2) as f64, d).unwrap();
            let map = UndistortMap::new(&cam);
            let mut depth = Grid::from_fn(w, h, |u, v| 0.3 + 0.01 * u as f32 + 0.02 * v as f32);
            for (u, v) in holes {
                if u < w && v < h {
                    depth.set(u, v, f32::NAN);
                }
            }
            let window = (a.0.min(b.0), a.1.min(b.1), a.0.max(b.0), a.1.max(b.1));
            let full = map.remap_f32(&depth, f32::NAN).unwrap();
            let part = map.remap_f32_in(&depth, f32::NAN, window).unwrap();
            for v in 0..h {
                for u in 0..w {
                    let inside = u >= window.0 && u <= window.2 && v >= window.1 && v <= window.3;
                    let expected = if inside { *full.at(u, v) } else { f32::NAN };
                    prop_assert_eq!(part.at(u, v).to_bits(), expected.to_bits(), "({}, {})", u, v);
                }
            }
        }

        #[test]
        fn the_interior_taps_are_the_general_taps_bit_for_bit(
            w in 1usize..12, h in 1usize..10,
            coords in prop::collection::vec(
                prop_oneof![
                    // around and across the border, on and off integers
                    (-2.0f32..13.0, -2.0f32..11.0),
                    (-2i32..13, -2i32..11).prop_map(|(x, y)| (x as f32, y as f32)),
                    any::<(u32, u32)>().prop_map(|(x, y)| (f32::from_bits(x), f32::from_bits(y))),
                ],
                1..40,
            ),
        ) {
            let source: Vec<[f32; 2]> = (0..w * h).map(|i| {
                let (x, y) = coords[i % coords.len()];
                [x, y]
            }).collect();
            let map = UndistortMap {
                width: w,
                height: h,
                source,
                tiles: Vec::new(),
            };
            for (i, &s) in map.source.iter().enumerate() {
                let (fast, general) = (map.taps_at(i), taps(s, w, h));
                for (a, b) in fast.iter().zip(&general) {
                    prop_assert_eq!(a.index, b.index, "{:?} at {}", s, i);
                    prop_assert_eq!(a.weight.to_bits(), b.weight.to_bits(), "{:?} at {}", s, i);
                }
            }
        }

        #[test]
        fn remap_mask_in_the_bounding_box_is_the_full_remap(
            w in 1usize..70, h in 1usize..50,
            blobs in prop::collection::vec((0.0f64..1.0, 0.0f64..1.0, 0usize..9), 0..5),
            k1 in -0.3f64..0.05,
        ) {
            let d = Distortion::from_array([k1, 0.07, 1e-4, -2e-4, 0.0]);
            let f = 0.8 * w as f64;
            let cam = Camera::new(w, h, f, f, (w / 2) as f64, (h / 2) as f64, d).unwrap();
            let map = UndistortMap::new(&cam);
            let mut m = Mask::filled(w, h, false);
            for (x, y, r) in blobs {
                let (cu, cv) = ((x * w as f64) as i64, (y * h as f64) as i64);
                let r = r as i64;
                for v in cv - r..=cv + r {
                    for u in cu - r..=cu + r {
                        if m.contains(u, v) {
                            m.set(u as usize, v as usize, true);
                        }
                    }
                }
            }
            assert_ranges_hold_the_taps(&map);
            prop_assert_eq!(map.remap_mask(&m).unwrap(), remap_mask_every_pixel(&map, &m));
        }

        #[test]
        fn any_undistorted_camera_gives_identity(
            w in 1usize..40, h in 1usize..30,
            fx in 10.0f64..1000.0, fy in 10.0f64..1000.0,
            cx in -50.0f64..90.0, cy in -50.0f64..80.0,
            seed in any::<u64>(),
        ) {
            let cam = Camera::new(w, h, fx, fy, cx, cy, Distortion::NONE).unwrap();
            let map = UndistortMap::new(&cam);
            let mask = Grid::from_fn(w, h, |u, v| {
                (seed.rotate_left((u * 3 + v * 7) as u32 % 64) & 1) == 1
            });
            prop_assert_eq!(map.remap_mask(&mask).unwrap(), mask);
        }

        #[test]
        fn tiny_distortion_is_near_identity(
            k1 in -1e-7f64..1e-7, seed in any::<u64>(),
        ) {
            // Not the zero-distortion shortcut: sources a hair off the pixel centres (and off
            // the borders) still give the mask back unchanged.
            let d = Distortion::from_array([k1, 0.0, 0.0, 0.0, 0.0]);
            let cam = Camera::new(32, 24, 30.0, 30.0, 16.0, 12.0, d).unwrap();
            let map = UndistortMap::new(&cam);
            let mask = Grid::from_fn(32, 24, |u, v| {
                (seed.rotate_left((u * 5 + v * 11) as u32 % 64) & 1) == 1
            });
            let out = map.remap_mask(&mask).unwrap();
            prop_assert_eq!(out, mask);
        }
    }
}
