//! Zhang–Suen thinning of a binary mask to a one-pixel-wide skeleton (thesis section 3.4).
//!
//! The skeleton of the DLO mask stands in for its 2D centreline (thesis 4.1.2). The algorithm is
//! the classic one of Zhang and Suen exactly as the thesis states it: with the 3×3 window of
//! Table 3.1 (`P2` north, then clockwise `P3` north-east … `P9` north-west), `B(P1)` the number
//! of set neighbours and `A(P1)` the number of 0→1 transitions in the cyclic sequence
//! `P2, P3, …, P9, P2`, each iteration runs two sub-iterations; a foreground pixel is marked when
//!
//! * sub-iteration 1: (a) `2 ≤ B ≤ 6`, (b) `A = 1`, (c) `P2·P4·P6 = 0`, (d) `P4·P6·P8 = 0`;
//! * sub-iteration 2: (a), (b), (c') `P2·P4·P8 = 0`, (d') `P2·P6·P8 = 0`;
//!
//! and all marked pixels are removed at once at the end of the sub-iteration. Iterations repeat
//! until one (both sub-iterations) removes nothing. Pixels outside the image count as background.
//!
//! Being the textbook algorithm, it shares its known quirks: a 2×2 block and a two-pixel-thick
//! diagonal line vanish completely (every pixel satisfies the conditions at once), and so does a
//! small round blob that thins down to a 2×2 block; and the skeleton of a band stops short of
//! the band's rounded ends, by one to about three half-widths depending on the end's direction.
//! DLO masks are long bands 10–20 px wide, so none of this removes a DLO.
//!
//! # Speed
//! A naive implementation scans the whole image in every sub-iteration. Here the conditions are a
//! 256-entry lookup table on the 8-bit neighbourhood code, and each sub-iteration only examines a
//! list of candidates: a pixel is re-examined only when one of its neighbours was deleted since it
//! was last examined under the same sub-iteration's conditions (a pixel's verdict depends only on
//! its 3×3 window, so an unchanged window gives an unchanged verdict). Within a sub-iteration all
//! candidates are examined against the same image before any is deleted, so the result is
//! bit-for-bit that of the full-scan algorithm (the tests compare both).
//!
//! ```
//! use dlo_core::grid::Mask;
//! use dlo_core::thinning::zhang_suen;
//! // a 3-px-thick bar thins to a 1-px line on its middle row
//! let bar = Mask::from_fn(12, 5, |u, v| (1..=10).contains(&u) && (1..=3).contains(&v));
//! let skeleton = zhang_suen(&bar);
//! assert!(skeleton.foreground().all(|(_, v)| v == 2));
//! ```

use crate::grid::Mask;

/// Bit of each neighbour in the 8-bit neighbourhood code, in the thesis' order `P2 … P9`.
const P2: u8 = 1 << 0; // north
const P3: u8 = 1 << 1; // north-east
const P4: u8 = 1 << 2; // east
const P5: u8 = 1 << 3; // south-east
const P6: u8 = 1 << 4; // south
const P7: u8 = 1 << 5; // south-west
const P8: u8 = 1 << 6; // west
const P9: u8 = 1 << 7; // north-west
const _: () = assert!(P2 | P3 | P4 | P5 | P6 | P7 | P8 | P9 == u8::MAX);

/// Whether all neighbours in `bits` are set.
const fn has_all(code: u8, bits: u8) -> bool {
    code & bits == bits
}

/// Whether a pixel with neighbourhood `code` is marked in sub-iteration `sub` (0 or 1).
const fn deletable(code: u8, sub: usize) -> bool {
    let b = code.count_ones();
    // A(P1): 0→1 transitions in P2, P3, ..., P9, P2 (bit k followed by bit k+1 mod 8)
    let a = (!code & code.rotate_right(1)).count_ones();
    if b < 2 || b > 6 || a != 1 {
        return false;
    }
    if sub == 0 {
        !has_all(code, P2 | P4 | P6) && !has_all(code, P4 | P6 | P8)
    } else {
        !has_all(code, P2 | P4 | P8) && !has_all(code, P2 | P6 | P8)
    }
}

/// `DELETABLE[sub][code]`: the conditions of sub-iteration `sub` for every neighbourhood code.
const DELETABLE: [[bool; 256]; 2] = {
    let mut table = [[false; 256]; 2];
    let mut code = 0;
    while code < 256 {
        table[0][code] = deletable(code as u8, 0);
        table[1][code] = deletable(code as u8, 1);
        code += 1;
    }
    table
};

/// Zhang–Suen thinning exactly as thesis 3.4 (two sub-iterations, conditions (a)-(d) /
/// (a),(b),(c'),(d')); pixels outside the image count as background.
///
/// The result is a subset of `mask`. See the module docs for the candidate-list scheme that keeps
/// it fast on large images with a thin foreground.
pub fn zhang_suen(mask: &Mask) -> Mask {
    let (w, h) = (mask.width(), mask.height());
    if w == 0 || h == 0 {
        return mask.clone();
    }
    // padded copy: a one-pixel background frame makes every neighbour access in-bounds
    let pw = w + 2;
    let mut img = vec![0u8; pw * (h + 2)];
    for v in 0..h {
        let row = &mask.data()[v * w..(v + 1) * w];
        let start = (v + 1) * pw + 1;
        for (dst, &src) in img[start..start + w].iter_mut().zip(row) {
            *dst = u8::from(src);
        }
    }
    // neighbour offsets in the order of the code bits P2..P9
    let p = pw as isize;
    let offsets: [isize; 8] = [-p, -p + 1, 1, p + 1, p, p - 1, -1, -p - 1];
    let code_at = |img: &[u8], i: usize| -> u8 {
        let mut code = 0u8;
        for (bit, off) in offsets.iter().enumerate() {
            code |= img[i.wrapping_add_signed(*off)] << bit;
        }
        code
    };

    // Invariant: a foreground pixel that is not in `lists[s]` is not deletable under the
    // conditions of sub-iteration `s` in the current image. `queued` has bit `s` set while the
    // pixel is in `lists[s]`.
    let mut queued = vec![0u8; img.len()];
    let mut lists: [Vec<usize>; 2] = [Vec::new(), Vec::new()];
    for v in 1..=h {
        let start = v * pw + 1;
        // the foreground's bytes found by SIMD search (issue 14), in the same order
        for i in memchr::memchr_iter(1, &img[start..start + w]).map(|u| start + u) {
            let code = code_at(&img, i);
            for (s, list) in lists.iter_mut().enumerate() {
                if DELETABLE[s][code as usize] {
                    list.push(i);
                    queued[i] |= 1 << s;
                }
            }
        }
    }

    let mut marked = Vec::new();
    loop {
        let mut deleted_this_iteration = 0;
        for s in 0..2 {
            let candidates = std::mem::take(&mut lists[s]);
            marked.clear();
            for &i in &candidates {
                queued[i] &= !(1 << s);
                if img[i] != 0 && DELETABLE[s][code_at(&img, i) as usize] {
                    marked.push(i);
                }
            }
            // reuse the allocation of the list just examined
            lists[s] = candidates;
            lists[s].clear();
            for &i in &marked {
                img[i] = 0;
            }
            for &i in &marked {
                for off in offsets {
                    let n = i.wrapping_add_signed(off);
                    if img[n] == 0 {
                        continue;
                    }
                    for (t, list) in lists.iter_mut().enumerate() {
                        if queued[n] & (1 << t) == 0 {
                            queued[n] |= 1 << t;
                            list.push(n);
                        }
                    }
                }
            }
            deleted_this_iteration += marked.len();
        }
        if deleted_this_iteration == 0 {
            break;
        }
    }

    // row by row, in a loop the compiler vectorises (a closure per pixel was not)
    let mut out = Mask::filled(w, h, false);
    for (row, src) in out
        .data_mut()
        .chunks_exact_mut(w)
        .zip(img[pw + 1..].chunks(pw))
    {
        for (o, &b) in row.iter_mut().zip(src) {
            *o = b != 0;
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// Straight full-scan Zhang–Suen, written from the thesis text independently of the fast one.
    fn zhang_suen_reference(mask: &Mask) -> Mask {
        let (w, h) = (mask.width() as i64, mask.height() as i64);
        let mut img = mask.clone();
        let px = |img: &Mask, u: i64, v: i64| -> u32 {
            u32::from(img.contains(u, v) && *img.at(u as usize, v as usize))
        };
        loop {
            let mut changed = false;
            for sub in 0..2 {
                let mut marked = Vec::new();
                for v in 0..h {
                    for u in 0..w {
                        if px(&img, u, v) == 0 {
                            continue;
                        }
                        // (i, j) = (row, column); P2 = (i-1, j), P3 = (i-1, j+1), ...
                        let p = [
                            px(&img, u, v - 1),     // P2
                            px(&img, u + 1, v - 1), // P3
                            px(&img, u + 1, v),     // P4
                            px(&img, u + 1, v + 1), // P5
                            px(&img, u, v + 1),     // P6
                            px(&img, u - 1, v + 1), // P7
                            px(&img, u - 1, v),     // P8
                            px(&img, u - 1, v - 1), // P9
                        ];
                        let b: u32 = p.iter().sum();
                        let a = (0..8).filter(|&k| p[k] == 0 && p[(k + 1) % 8] == 1).count();
                        let (p2, p4, p6, p8) = (p[0], p[2], p[4], p[6]);
                        let (c, d) = if sub == 0 {
                            (p2 * p4 * p6 == 0, p4 * p6 * p8 == 0)
                        } else {
                            (p2 * p4 * p8 == 0, p2 * p6 * p8 == 0)
                        };
                        if (2..=6).contains(&b) && a == 1 && c && d {
                            marked.push((u as usize, v as usize));
                        }
                    }
                }
                changed |= !marked.is_empty();
                for (u, v) in marked {
                    img.set(u, v, false);
                }
            }
            if !changed {
                return img;
            }
        }
    }

    fn from_rows(rows: &[&str]) -> Mask {
        let h = rows.len();
        let w = rows[0].len();
        Mask::from_fn(w, h, |u, v| rows[v].as_bytes()[u] == b'#')
    }

    fn to_rows(mask: &Mask) -> Vec<String> {
        (0..mask.height())
            .map(|v| {
                (0..mask.width())
                    .map(|u| if *mask.at(u, v) { '#' } else { '.' })
                    .collect()
            })
            .collect()
    }

    /// Number of 8-connected components.
    fn components(mask: &Mask) -> usize {
        let (w, h) = (mask.width() as i64, mask.height() as i64);
        let mut seen = Mask::filled(mask.width(), mask.height(), false);
        let mut count = 0;
        for (u, v) in mask.foreground() {
            if *seen.at(u, v) {
                continue;
            }
            count += 1;
            seen.set(u, v, true);
            let mut stack = vec![(u as i64, v as i64)];
            while let Some((cu, cv)) = stack.pop() {
                for dv in -1..=1 {
                    for du in -1..=1 {
                        let (nu, nv) = (cu + du, cv + dv);
                        if nu >= 0 && nv >= 0 && nu < w && nv < h {
                            let (nu_, nv_) = (nu as usize, nv as usize);
                            if *mask.at(nu_, nv_) && !*seen.at(nu_, nv_) {
                                seen.set(nu_, nv_, true);
                                stack.push((nu, nv));
                            }
                        }
                    }
                }
            }
        }
        count
    }

    /// Number of set 8-neighbours of a pixel.
    fn neighbours(mask: &Mask, u: usize, v: usize) -> usize {
        let mut n = 0;
        for dv in -1i64..=1 {
            for du in -1i64..=1 {
                let (nu, nv) = (u as i64 + du, v as i64 + dv);
                if (du, dv) != (0, 0) && mask.contains(nu, nv) && *mask.at(nu as usize, nv as usize)
                {
                    n += 1;
                }
            }
        }
        n
    }

    fn has_full_2x2(mask: &Mask) -> bool {
        (0..mask.height().saturating_sub(1)).any(|v| {
            (0..mask.width().saturating_sub(1)).any(|u| {
                *mask.at(u, v) && *mask.at(u + 1, v) && *mask.at(u, v + 1) && *mask.at(u + 1, v + 1)
            })
        })
    }

    #[test]
    fn lookup_table_matches_hand_checked_codes() {
        // isolated pixel and single neighbour: B < 2
        assert!(!DELETABLE[0][0] && !DELETABLE[0][P2 as usize]);
        // north edge of a blob (W, SW, S, SE, E set): deleted only in sub-iteration 2 (P2 = 0
        // there, but P4·P6·P8 = 1 forbids sub-iteration 1)
        let north_edge = (P4 | P5 | P6 | P7 | P8) as usize;
        assert!(!DELETABLE[0][north_edge] && DELETABLE[1][north_edge]);
        // south edge: sub-iteration 1 only
        let south_edge = (P8 | P9 | P2 | P3 | P4) as usize;
        assert!(DELETABLE[0][south_edge] && !DELETABLE[1][south_edge]);
        // middle of a 1-px line (W and E): A = 2
        assert!(!DELETABLE[0][(P4 | P8) as usize] && !DELETABLE[1][(P4 | P8) as usize]);
        // B = 7
        assert!(!DELETABLE[0][(!P9) as usize]);
    }

    #[test]
    fn thick_bar_thins_to_its_middle_row() {
        // hand-simulated: sub-iteration 1 removes the bottom row, the right column and the
        // top-left corner; sub-iteration 2 removes the top row and both ends of the middle row;
        // the remaining 1-px line of u = 2..=8 is stable.
        let bar = from_rows(&[
            "............",
            ".##########.",
            ".##########.",
            ".##########.",
            "............",
        ]);
        let expected = from_rows(&[
            "............",
            "............",
            "..#######...",
            "............",
            "............",
        ]);
        assert_eq!(to_rows(&zhang_suen(&bar)), to_rows(&expected));
    }

    #[test]
    fn bar_touching_the_image_border_treats_outside_as_background() {
        // the same bar shifted to the top-left corner of the image
        let bar = from_rows(&["##########.", "##########.", "##########.", "..........."]);
        let expected = from_rows(&["...........", ".#######...", "...........", "..........."]);
        assert_eq!(to_rows(&zhang_suen(&bar)), to_rows(&expected));
    }

    #[test]
    fn single_pixel_stays() {
        let m = from_rows(&["...", ".#.", "..."]);
        assert_eq!(zhang_suen(&m), m);
    }

    #[test]
    fn two_by_two_block_vanishes_as_in_the_original_algorithm() {
        // every pixel has B = 3, A = 1 and satisfies (c), (d) in sub-iteration 1
        let m = from_rows(&["....", ".##.", ".##.", "...."]);
        assert_eq!(zhang_suen(&m).count(), 0);
    }

    #[test]
    fn one_pixel_line_is_unchanged() {
        let m = from_rows(&["........", ".######.", "........"]);
        assert_eq!(zhang_suen(&m), m);
        let diag = from_rows(&["#....", ".#...", "..#..", "...#.", "....#"]);
        assert_eq!(zhang_suen(&diag), diag);
    }

    #[test]
    fn l_shape_thins_to_a_connected_thin_corner() {
        let m = from_rows(&[
            "..........",
            ".###......",
            ".###......",
            ".###......",
            ".###......",
            ".###......",
            ".########.",
            ".########.",
            ".########.",
            "..........",
        ]);
        let s = zhang_suen(&m);
        assert_eq!(zhang_suen_reference(&m), s);
        assert_eq!(components(&s), 1);
        assert!(!has_full_2x2(&s));
        let ends = s.foreground().filter(|&(u, v)| neighbours(&s, u, v) == 1);
        assert_eq!(ends.count(), 2);
        // the vertical arm stays on the column u = 2 and the horizontal one on the row v = 7
        assert!(
            s.foreground().all(|(u, v)| u == 2 || v == 7),
            "{:?}",
            to_rows(&s)
        );
        assert!(*s.at(2, 7) && *s.at(2, 3) && *s.at(6, 7));
    }

    #[test]
    fn plus_thins_to_a_cross_through_the_centre() {
        let m = from_rows(&[
            ".............",
            ".....###.....",
            ".....###.....",
            ".....###.....",
            ".....###.....",
            ".###########.",
            ".###########.",
            ".###########.",
            ".....###.....",
            ".....###.....",
            ".....###.....",
            ".....###.....",
            ".............",
        ]);
        let s = zhang_suen(&m);
        assert_eq!(zhang_suen_reference(&m), s);
        assert_eq!(components(&s), 1);
        assert!(!has_full_2x2(&s));
        assert!(*s.at(6, 6), "{:?}", to_rows(&s));
        assert!(
            s.foreground().all(|(u, v)| u == 6 || v == 6),
            "{:?}",
            to_rows(&s)
        );
        // four arms reaching out
        // four arms: like the bar, Zhang–Suen shortens north/west ends by one pixel and
        // south/east ends by two
        let expected = from_rows(&[
            ".............",
            ".............",
            "......#......",
            "......#......",
            "......#......",
            "......#......",
            "..########...",
            "......#......",
            "......#......",
            "......#......",
            ".............",
            ".............",
            ".............",
        ]);
        assert_eq!(to_rows(&s), to_rows(&expected));
    }

    #[test]
    fn empty_and_degenerate_images() {
        assert_eq!(zhang_suen(&Mask::filled(0, 0, false)).width(), 0);
        assert_eq!(zhang_suen(&Mask::filled(3, 0, false)).height(), 0);
        // 1-px-wide image column: already thin
        let col = Mask::filled(1, 5, true);
        assert_eq!(zhang_suen(&col), col);
    }

    /// Random masks made of discs along random polylines (thick strokes), plus salt noise.
    fn stroke_mask(
        w: usize,
        h: usize,
        strokes: &[(f64, f64, f64, f64, f64)],
        noise: &[(usize, usize)],
    ) -> Mask {
        let mut m = Mask::filled(w, h, false);
        for &(x0, y0, x1, y1, r) in strokes {
            for v in 0..h {
                for u in 0..w {
                    let (px, py) = (u as f64, v as f64);
                    let (dx, dy) = (x1 - x0, y1 - y0);
                    let len2 = dx * dx + dy * dy;
                    let t = if len2 > 0.0 {
                        (((px - x0) * dx + (py - y0) * dy) / len2).clamp(0.0, 1.0)
                    } else {
                        0.0
                    };
                    let (cx, cy) = (x0 + t * dx, y0 + t * dy);
                    if (px - cx).powi(2) + (py - cy).powi(2) <= r * r {
                        m.set(u, v, true);
                    }
                }
            }
        }
        for &(u, v) in noise {
            m.set(u % w, v % h, true);
        }
        m
    }

    fn stroke() -> impl Strategy<Value = (f64, f64, f64, f64, f64)> {
        (0.0..40.0, 0.0..30.0, 0.0..40.0, 0.0..30.0, 1.0..4.5)
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(96))]

        #[test]
        fn fast_matches_full_scan_reference(
            strokes in prop::collection::vec(stroke(), 1..5),
            noise in prop::collection::vec((0usize..40, 0usize..30), 0..40),
        ) {
            let m = stroke_mask(40, 30, &strokes, &noise);
            prop_assert_eq!(to_rows(&zhang_suen(&m)), to_rows(&zhang_suen_reference(&m)));
        }

        #[test]
        fn fast_matches_reference_on_random_noise(
            bits in prop::collection::vec(any::<bool>(), 24 * 17),
        ) {
            let m = Mask::from_vec(24, 17, bits).unwrap();
            prop_assert_eq!(to_rows(&zhang_suen(&m)), to_rows(&zhang_suen_reference(&m)));
        }

        #[test]
        fn result_is_a_thin_subset_with_the_same_components(
            strokes in prop::collection::vec(
                // elongated strokes (length ≥ 8 px) inside the image: a small round blob can
                // thin down to a 2×2 block, which the original algorithm deletes entirely
                (4.0..36.0f64, 4.0..26.0f64, 4.0..36.0f64, 4.0..26.0f64, 2.0..4.0f64)
                    .prop_filter("short stroke", |s: &(f64, f64, f64, f64, f64)| {
                        (s.2 - s.0).hypot(s.3 - s.1) >= 8.0
                    }),
                1..4,
            ),
        ) {
            let m = stroke_mask(40, 30, &strokes, &[]);
            let s = zhang_suen(&m);
            prop_assert!(s.foreground().all(|(u, v)| *m.at(u, v)), "result ⊄ mask");
            prop_assert_eq!(components(&s), components(&m));
            // idempotent: the skeleton is a fixed point
            prop_assert_eq!(zhang_suen(&s), s);
        }
    }
}
