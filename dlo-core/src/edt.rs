//! Exact Euclidean distance transforms of a binary mask (thesis section 3.6, Eq. 3.3).
//!
//! Two uses in the pipeline: the distance *to the foreground* of a mask or skeleton is the data
//! term of the Chamfer distance (Eq. 3.4, sampled with Eq. 3.5 in [`crate::sampling`]); the
//! distance *to the background* at a skeleton junction approximates half the local tube width
//! and sets the excision radius (thesis 4.1.2, [`crate::skeleton`]).
//!
//! Both are the exact transform of Felzenszwalb and Huttenlocher ("Distance Transforms of Sampled
//! Functions"): squared distances are separable, so a 1-D transform along every column followed
//! by one along every row gives the exact 2-D result. The column pass is the 1-D distance to the
//! nearest site (two sweeps, run row by row so that memory is read in order); the row pass
//! computes the lower envelope of the parabolas `(u − q)² + f(q)` rooted at every column's
//! result. Both are linear in the number of pixels. Squared distances are integers, and the
//! envelope's intersections are kept as exact fractions, so the only rounding is the final
//! square root to f32.
//!
//! ```
//! use dlo_core::edt::distance_to_foreground;
//! use dlo_core::grid::Mask;
//! let mut m = Mask::filled(5, 5, false);
//! m.set(0, 0, true);
//! let d = distance_to_foreground(&m).unwrap();
//! assert_eq!(*d.at(3, 4), 5.0);
//! ```

use crate::grid::{Grid, Mask};

/// Why [`distance_to_foreground`] cannot produce a distance map.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum EdtError {
    /// The mask has no foreground pixel, so distances to it are undefined; check the
    /// segmentation (an empty or all-background mask) before computing distances.
    #[error("the mask has no foreground pixel, so distances to it are undefined")]
    EmptyMask,
}

/// Eq. 3.3: for every pixel, the distance (px) to the nearest foreground pixel (0 on the
/// foreground).
///
/// # Errors
/// [`EdtError::EmptyMask`] when the mask has no foreground pixel (including a 0×0 mask).
pub fn distance_to_foreground(mask: &Mask) -> Result<Grid<f32>, EdtError> {
    let bounds = mask.bounding_box().ok_or(EdtError::EmptyMask)?;
    Ok(distance_to_sites(mask, true, bounds))
}

/// For every foreground pixel, the distance (px) to the nearest in-image background pixel (0 on
/// the background); if the mask has no background pixel at all, foreground pixels get
/// `f32::INFINITY`.
///
/// Pixels outside the image do not count as background: a foreground pixel on the image border
/// gets the distance to the nearest background pixel inside the image.
///
/// Only the foreground's bounding box, one pixel wider on each side (within the image), is
/// transformed (issue 14): for a foreground pixel `p` and any background pixel `b`, clamping `b`
/// to that window moves it no further from `p` (which lies in the window), and a clamped `b`
/// lands on the ring outside the bounding box, which is background. So the nearest background
/// pixel is always inside the window, and the window's transform is the image's, bit for bit.
/// Every pixel outside the window is background (0). The window has no background only when it
/// is the whole image and the whole image is foreground.
pub fn distance_to_background(mask: &Mask) -> Grid<f32> {
    let (w, h) = (mask.width(), mask.height());
    let Some((u0, v0, u1, v1)) = mask.bounding_box() else {
        return Grid::filled(w, h, 0.0);
    };
    let (a0, b0) = (u0.saturating_sub(1), v0.saturating_sub(1));
    let (a1, b1) = ((u1 + 1).min(w - 1), (v1 + 1).min(h - 1));
    let window = mask.crop(a0, b0, a1 - a0 + 1, b1 - b0 + 1);
    let inside = if crate::grid::contains_value(window.data(), false) {
        distance_to_sites(&window, false, (0, 0, a1 - a0, b1 - b0))
    } else {
        Grid::filled(window.width(), window.height(), f32::INFINITY)
    };
    let mut out = Grid::filled(w, h, 0.0);
    out.paste(&inside, a0, b0);
    out
}

/// Distance from every pixel to the nearest pixel whose mask value is `site`. Every such pixel
/// lies in `bounds`, `(u0, v0, u1, v1)` with both corners inclusive, and there is at least one.
///
/// The column pass runs over the box alone (issue 14): columns outside it hold no site, and a
/// row above the box is `k` rows further from every column's nearest site than the box's top
/// row (the nearest site of a column seen from above the box is its topmost), so its vertical
/// distances are the top row's plus `k`, and alike below. The row pass builds its envelope from
/// the box's columns and writes the whole row.
fn distance_to_sites(mask: &Mask, site: bool, bounds: (usize, usize, usize, usize)) -> Grid<f32> {
    let (w, h) = (mask.width(), mask.height());
    let (u0, v0, u1, v1) = bounds;
    debug_assert!(u0 <= u1 && u1 < w && v0 <= v1 && v1 < h);
    let (bw, bh) = (u1 - u0 + 1, v1 - v0 + 1);
    // Column pass, done row by row so that memory is walked contiguously: the 1-D distance to
    // the nearest site in the same column, `NONE` where the column has no site.
    const NONE: u32 = u32::MAX;
    let mut vertical = vec![NONE; bw * bh];
    for r in 0..bh {
        let (above, row) = vertical.split_at_mut(r * bw);
        let row = &mut row[..bw];
        let start = (v0 + r) * w + u0;
        let sites = &mask.data()[start..start + bw];
        let prev = r.checked_sub(1).map(|p| &above[p * bw..(p + 1) * bw]);
        for u in 0..bw {
            row[u] = if sites[u] == site {
                0
            } else {
                prev.map_or(NONE, |p| p[u].saturating_add(1))
            };
        }
    }
    for r in (0..bh.saturating_sub(1)).rev() {
        let (row, below) = vertical.split_at_mut((r + 1) * bw);
        let row = &mut row[r * bw..];
        for (d, &b) in row.iter_mut().zip(&below[..bw]) {
            *d = (*d).min(b.saturating_add(1));
        }
    }

    // Row pass: lower envelope of the parabolas (u - q)² + vertical(q)².
    let mut out = Grid::filled(w, h, 0.0_f32);
    let mut f = vec![0_i64; bw];
    let mut envelope = Envelope::with_capacity(bw);
    for (v, row) in out.data_mut().chunks_exact_mut(w).enumerate() {
        let (r, extra) = if v < v0 {
            (0, v0 - v)
        } else if v > v1 {
            (bh - 1, v - v1)
        } else {
            (v - v0, 0)
        };
        let extra = extra as i64;
        for (fq, &g) in f.iter_mut().zip(&vertical[r * bw..(r + 1) * bw]) {
            *fq = if g == NONE {
                MISSING
            } else {
                let g = i64::from(g) + extra;
                g * g
            };
        }
        envelope.transform(&f, u0, row);
    }
    out
}

/// Marks a position without a parabola in [`Envelope::transform`]'s input.
const MISSING: i64 = i64::MAX;

/// Scratch space of the 1-D lower-envelope transform, reused across rows.
///
/// Intersection abscissae are kept as exact fractions `num / den` (`den > 0`) and compared by
/// cross-multiplying, which avoids a division per pixel. With squared distances below `2·n²`
/// for an image side `n`, the products stay below `4·n³`, far inside `i64` for any image that
/// fits in memory.
struct Envelope {
    /// the parabolas forming the lower envelope, left to right
    parabolas: Vec<Parabola>,
}

/// One parabola `(q − root)² + height` of the lower envelope.
#[derive(Clone, Copy)]
struct Parabola {
    root: i64,
    height: i64,
    /// `height + root²`, the part of the intersection numerator that belongs to this parabola
    key: i64,
    /// the parabola is lowest from `start_num / start_den` on (unbounded for the first one)
    start_num: i64,
    start_den: i64,
}

impl Envelope {
    fn with_capacity(n: usize) -> Self {
        Self {
            parabolas: Vec::with_capacity(n),
        }
    }

    /// `out[q] = √(min_p (q − offset − p)² + f[p])` over the `f[p] ≠ MISSING` (∞ where all
    /// are): `f[p]` is the parabola rooted at `offset + p` of the row `out`.
    fn transform(&mut self, f: &[i64], offset: usize, out: &mut [f32]) {
        let env = &mut self.parabolas;
        env.clear();
        for (q, &fq) in f.iter().enumerate() {
            if fq == MISSING {
                continue;
            }
            let qi = (offset + q) as i64;
            let key = fq + qi * qi;
            let mut start = (i64::MIN, 1);
            while let Some(last) = env.last() {
                // the parabolas rooted at last.root and q intersect at num / den
                let num = key - last.key;
                let den = 2 * (qi - last.root);
                // the last parabola is nowhere lowest any more when q overtakes it before its
                // start (the first one starts at −∞ and always stays)
                if env.len() > 1 && num * last.start_den <= last.start_num * den {
                    env.pop();
                } else {
                    start = (num, den);
                    break;
                }
            }
            env.push(Parabola {
                root: qi,
                height: fq,
                key,
                start_num: start.0,
                start_den: start.1,
            });
        }
        if env.is_empty() {
            out.fill(f32::INFINITY);
            return;
        }
        // parabola k is lowest on the integers q with start_k < q ≤ start_{k+1}; write each such
        // run in one branch-free loop
        let n = out.len() as i64;
        let mut from = 0usize;
        for (k, para) in env.iter().enumerate() {
            let to = match env.get(k + 1) {
                // first q past the next start, ⌊num / den⌋ + 1, clamped to the row. The f64
                // quotient of these integers (< 2^53) is correctly rounded, and a non-integer
                // num / den is at least 1/den from an integer, far more than the rounding, so the
                // floor is exact (and much cheaper than a 64-bit integer division)
                Some(next) => {
                    let start = next.start_num as f64 / next.start_den as f64;
                    // truncation is the floor for start ≥ 0 (and `floor` is a libm call on
                    // baseline x86-64); any start < 0 gives ⌊start⌋ + 1 ≤ 0
                    if start < 0.0 {
                        0
                    } else {
                        (start as i64 + 1).min(n) as usize
                    }
                }
                None => out.len(),
            };
            if to <= from {
                continue;
            }
            // exact below 2^24 (image sides up to ~2900 px), then correctly rounded; the same
            // integer converts to the same f32 from i32 as from i64, and in i32 the loop is
            // vectorised (no SSE2 conversion from i64): where q − root and the height fit, as
            // they do on any camera image (sides below 2^15 px)
            let narrow = n < 1 << 15 && para.height < 1 << 30;
            if let (true, Ok(root), Ok(height)) =
                (narrow, i32::try_from(para.root), i32::try_from(para.height))
            {
                for (q, o) in (from as i32..).zip(&mut out[from..to]) {
                    let dq = q - root;
                    *o = ((dq * dq + height) as f32).sqrt();
                }
            } else {
                for (q, o) in (from as i64..).zip(&mut out[from..to]) {
                    let dq = q - para.root;
                    *o = ((dq * dq + para.height) as f32).sqrt();
                }
            }
            from = to;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn brute_force(mask: &Mask, site: bool) -> Grid<f32> {
        let sites: Vec<(usize, usize)> =
            Grid::from_fn(mask.width(), mask.height(), |u, v| *mask.at(u, v) == site)
                .foreground()
                .collect();
        Grid::from_fn(mask.width(), mask.height(), |u, v| {
            sites
                .iter()
                .map(|&(a, b)| {
                    let (du, dv) = (a as f64 - u as f64, b as f64 - v as f64);
                    (du * du + dv * dv).sqrt()
                })
                .fold(f64::INFINITY, f64::min) as f32
        })
    }

    fn assert_close(a: &Grid<f32>, b: &Grid<f32>, tol: f32) {
        assert_eq!((a.width(), a.height()), (b.width(), b.height()));
        for (i, (x, y)) in a.data().iter().zip(b.data()).enumerate() {
            assert!(
                (x - y).abs() <= tol || (x.is_infinite() && x == y),
                "pixel {i}: {x} vs {y}"
            );
        }
    }

    #[test]
    fn single_pixel_gives_radial_distances() {
        let mut m = Mask::filled(9, 7, false);
        m.set(3, 2, true);
        let d = distance_to_foreground(&m).unwrap();
        for v in 0..7 {
            for u in 0..9 {
                let expected = ((u as f32 - 3.0).powi(2) + (v as f32 - 2.0).powi(2)).sqrt();
                assert!((d.at(u, v) - expected).abs() < 1e-6, "({u}, {v})");
            }
        }
        assert_eq!(*d.at(3, 2), 0.0);
        assert_eq!(*d.at(6, 6), 5.0);
        assert_eq!(*d.at(8, 2), 5.0);
    }

    #[test]
    fn half_plane_gives_column_distances() {
        // foreground: columns u >= 6
        let m = Mask::from_fn(10, 8, |u, _| u >= 6);
        let d = distance_to_foreground(&m).unwrap();
        let inside = distance_to_background(&m);
        for v in 0..8 {
            for u in 0..10 {
                let out = if u >= 6 { 0.0 } else { (6 - u) as f32 };
                let ins = if u >= 6 { (u - 5) as f32 } else { 0.0 };
                assert_eq!(*d.at(u, v), out, "({u}, {v})");
                assert_eq!(*inside.at(u, v), ins, "({u}, {v})");
            }
        }
    }

    #[test]
    fn band_half_width_from_distance_to_background() {
        // a horizontal band of rows 3..=9 (7 px wide): centre row is 4 px from the background
        let m = Mask::from_fn(20, 13, |_, v| (3..=9).contains(&v));
        let d = distance_to_background(&m);
        assert_eq!(*d.at(10, 6), 4.0);
        assert_eq!(*d.at(10, 3), 1.0);
        assert_eq!(*d.at(10, 0), 0.0);
        // the image border is not background
        assert_eq!(*d.at(0, 6), 4.0);
    }

    #[test]
    fn empty_mask_is_an_error() {
        assert_eq!(
            distance_to_foreground(&Mask::filled(4, 3, false)),
            Err(EdtError::EmptyMask)
        );
        assert_eq!(
            distance_to_foreground(&Mask::filled(0, 0, false)),
            Err(EdtError::EmptyMask)
        );
    }

    #[test]
    fn full_mask_has_infinite_inside_distance() {
        let d = distance_to_background(&Mask::filled(3, 2, true));
        assert!(d.data().iter().all(|x| *x == f32::INFINITY));
        let d = distance_to_foreground(&Mask::filled(3, 2, true)).unwrap();
        assert!(d.data().iter().all(|x| *x == 0.0));
        assert_eq!(distance_to_background(&Mask::filled(0, 0, true)).width(), 0);
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(128))]

        #[test]
        fn matches_brute_force(
            (w, h, bits) in (1usize..14, 1usize..14).prop_flat_map(|(w, h)| {
                (Just(w), Just(h), prop::collection::vec(prop::bool::weighted(0.15), w * h))
            }),
        ) {
            let m = Mask::from_vec(w, h, bits).unwrap();
            match distance_to_foreground(&m) {
                Ok(d) => assert_close(&d, &brute_force(&m, true), 1e-4),
                Err(e) => {
                    prop_assert_eq!(e, EdtError::EmptyMask);
                    prop_assert_eq!(m.count(), 0);
                }
            }
            let inside = distance_to_background(&m);
            if m.count() == w * h {
                prop_assert!(inside.data().iter().all(|x| *x == f32::INFINITY));
            } else {
                assert_close(&inside, &brute_force(&m, false), 1e-4);
            }
        }

        #[test]
        fn sparse_sites_match_brute_force(
            sites in prop::collection::vec((0usize..40, 0usize..25), 1..5),
        ) {
            let mut m = Mask::filled(40, 25, false);
            for &(u, v) in &sites {
                m.set(u, v, true);
            }
            assert_close(&distance_to_foreground(&m).unwrap(), &brute_force(&m, true), 1e-4);
        }

        /// The transforms restricted to the box of the sites (the foreground's) and to the
        /// foreground's widened box (the background's) are the whole image's, bit for bit:
        /// masks touching the border, filling it, or nearly empty.
        #[test]
        fn the_boxed_transforms_are_the_whole_images(
            (w, h, bits) in (1usize..24, 1usize..24).prop_flat_map(|(w, h)| {
                (Just(w), Just(h), prop::collection::vec(prop::bool::weighted(0.5), w * h))
            }),
            u0 in 0usize..24, v0 in 0usize..24, du in 0usize..24, dv in 0usize..24,
            invert in any::<bool>(),
        ) {
            // the random pixels within a random window, so that the foreground's box varies
            let m = Mask::from_fn(w, h, |u, v| {
                let inside = (u0..=u0 + du).contains(&u) && (v0..=v0 + dv).contains(&v);
                (inside && bits[v * w + u]) != invert
            });
            let whole = (0, 0, w - 1, h - 1);
            let bits_of = |g: &Grid<f32>| g.data().iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            if m.count() > 0 {
                let boxed = distance_to_foreground(&m).unwrap();
                prop_assert_eq!(bits_of(&boxed), bits_of(&distance_to_sites(&m, true, whole)));
            }
            let inside = distance_to_background(&m);
            if m.count() < w * h {
                prop_assert_eq!(bits_of(&inside), bits_of(&distance_to_sites(&m, false, whole)));
            } else {
                prop_assert!(inside.data().iter().all(|x| *x == f32::INFINITY));
            }
        }

        /// The transform is exact: the f32 square root of the smallest integer squared distance,
        /// bit for bit, whichever loop wrote it.
        #[test]
        fn is_the_rounded_root_of_the_integer_squared_distance(
            (w, h, sites) in (1usize..300, 1usize..12).prop_flat_map(|(w, h)| {
                (Just(w), Just(h), prop::collection::vec((0..w, 0..h), 1..6))
            }),
        ) {
            let mut m = Mask::filled(w, h, false);
            for &(u, v) in &sites {
                m.set(u, v, true);
            }
            let d = distance_to_foreground(&m).unwrap();
            for v in 0..h {
                for u in 0..w {
                    let d2 = sites
                        .iter()
                        .map(|&(a, b)| (a.abs_diff(u).pow(2) + b.abs_diff(v).pow(2)) as i64)
                        .min()
                        .unwrap();
                    prop_assert_eq!(d.at(u, v).to_bits(), (d2 as f32).sqrt().to_bits(), "({}, {})", u, v);
                }
            }
        }
    }
}
