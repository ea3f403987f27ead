//! Robust centreline extraction for imperfect masks (our additions to thesis 4.1.2).
//!
//! Real masks have ragged boundaries, gaps where a transparent tube vanishes into the background,
//! and blobs. Zhang–Suen turns a ragged boundary into many short spurs, every spur root becomes a
//! junction, and the thesis' excision then cuts the centreline into short pieces, of which only
//! the longest survives. Three steps make the centreline robust:
//!
//! 1. [`majority_filter`]: a 3×3 majority vote on the mask removes boundary speckle and pinholes
//!    (a band at least 2 px wide survives it).
//! 2. [`prune_spurs`]: skeleton branches from an end to a junction shorter than a threshold are
//!    removed before junctions are excised, so only real branchings remain.
//! 3. [`chain_branches`]: after excision, branch pieces whose ends face each other across a short
//!    gap (a mask gap, or an excised crossing) are joined in order, preferring the straightest
//!    continuation, so a DLO broken by a gap or crossing itself is still one ordered centreline.

use crate::grid::{Grid, Mask};
use crate::skeleton::{groups, is_junction, neighbour_code, Branch, RING};

/// 3×3 majority filter: a pixel is set when at least 5 of the 9 pixels of its window are
/// (pixels outside the image count as unset). Separable: column sums of 3, then row sums of 3,
/// each written as whole-row additions of bytes that the compiler vectorises.
pub fn majority_filter(mask: &Mask) -> Mask {
    let (w, h) = (mask.width(), mask.height());
    if w == 0 || h == 0 {
        return mask.clone();
    }
    let data: &[u8] = bytemuck::cast_slice(mask.data());
    // columns[v·w + u]: the set pixels among (u, v − 1), (u, v), (u, v + 1)
    let mut columns = data.to_vec();
    for v in 0..h {
        let row = &mut columns[v * w..(v + 1) * w];
        if v > 0 {
            for (c, &above) in row.iter_mut().zip(&data[(v - 1) * w..v * w]) {
                *c += above;
            }
        }
        if v + 1 < h {
            for (c, &below) in row.iter_mut().zip(&data[(v + 1) * w..(v + 2) * w]) {
                *c += below;
            }
        }
    }
    let mut out = vec![false; w * h];
    for (row, o) in columns.chunks_exact(w).zip(out.chunks_exact_mut(w)) {
        if w == 1 {
            o[0] = row[0] >= 5;
            continue;
        }
        o[0] = row[0] + row[1] >= 5;
        o[w - 1] = row[w - 2] + row[w - 1] >= 5;
        for (o, c) in o[1..w - 1].iter_mut().zip(row.windows(3)) {
            *o = c[0] + c[1] + c[2] >= 5;
        }
    }
    Grid::from_vec(w, h, out).unwrap_or_else(|| mask.clone())
}

/// Removes, twice over, every skeleton path from an end to a junction shorter than `max_px`.
pub fn prune_spurs(skeleton: &Mask, max_px: usize) -> Mask {
    let mut out = skeleton.clone();
    for _ in 0..2 {
        let ends: Vec<(usize, usize)> = out
            .foreground()
            .filter(|&(u, v)| groups(neighbour_code(&out, u, v)) == 1)
            .collect();
        for (eu, ev) in ends {
            if !*out.at(eu, ev) {
                continue;
            }
            let mut path = vec![(eu, ev)];
            let mut reached_junction = false;
            while path.len() <= max_px {
                let Some(&(cu, cv)) = path.last() else { break };
                let next: Vec<(usize, usize)> = RING
                    .iter()
                    .map(|(du, dv)| (cu as i64 + du, cv as i64 + dv))
                    .filter(|&(x, y)| out.contains(x, y) && *out.at(x as usize, y as usize))
                    .map(|(x, y)| (x as usize, y as usize))
                    .filter(|p| !path.contains(p))
                    .collect();
                let Some(&first) = next.first() else { break };
                if next
                    .iter()
                    .any(|&(x, y)| is_junction(neighbour_code(&out, x, y)))
                {
                    reached_junction = true;
                    break;
                }
                // Prefer the 4-neighbour on a staircase.
                let step = next
                    .iter()
                    .copied()
                    .find(|&(x, y)| x == cu || y == cv)
                    .unwrap_or(first);
                path.push(step);
            }
            if reached_junction && path.len() < max_px {
                for (u, v) in path {
                    out.set(u, v, false);
                }
            }
        }
    }
    out
}

fn end_direction(pixels: &[(usize, usize)], at_start: bool, lookback: usize) -> (f64, f64) {
    let n = pixels.len();
    let k = lookback.min(n - 1);
    let (end, inner) = if at_start {
        (pixels[0], pixels[k])
    } else {
        (pixels[n - 1], pixels[n - 1 - k])
    };
    let (du, dv) = (end.0 as f64 - inner.0 as f64, end.1 as f64 - inner.1 as f64);
    let norm = (du * du + dv * dv).sqrt().max(1e-9);
    (du / norm, dv / norm)
}

/// How far [`chain_branches`] reaches across a gap, and how straight the continuation must be.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JoinLimits {
    /// A gap up to this long (px) is bridged when the pieces' directions and the gap's turn by
    /// at most `max_turn_rad` (a mask gap, an excised crossing).
    pub max_gap_px: f64,
    /// The turn allowed across a short gap (rad).
    pub max_turn_rad: f64,
    /// A longer gap, up to this (px; at most `max_gap_px` = off), is bridged only by a straight
    /// continuation: the gap's chord within `straight_turn_rad` of both pieces' directions at
    /// their ends. A rigid part on the DLO (a tube's roller clamp or drip chamber, 45-70 mm: more
    /// than the short gap at a hand camera's distance) hides it over its length and holds it
    /// straight there; a piece of another strand or a blob rarely lies on that line.
    pub straight_gap_px: f64,
    /// The turn allowed across a long gap (rad), at each end.
    pub straight_turn_rad: f64,
}

/// Joins branch pieces into one ordered centreline, starting from the longest: at each end of
/// the chain, the piece whose nearer end lies within the [`JoinLimits`] and whose direction
/// continues the chain's is appended, the one with the smallest gap plus turn penalty first,
/// until none fits.
pub fn chain_branches(mut pieces: Vec<Branch>, limits: &JoinLimits) -> Option<Branch> {
    pieces.retain(|b| b.len() >= 2);
    pieces.sort_by_key(|b| std::cmp::Reverse(b.len()));
    let mut remaining = pieces.into_iter();
    let mut chain = remaining.next()?.pixels;
    let mut rest: Vec<Vec<(usize, usize)>> = remaining.map(|b| b.pixels).collect();
    const LOOKBACK: usize = 6;
    let cos_max = limits.max_turn_rad.cos();
    let cos_straight = limits.straight_turn_rad.cos();
    let reach = limits.max_gap_px.max(limits.straight_gap_px);
    loop {
        let mut best: Option<(f64, usize, bool, bool)> = None; // (score, piece, at chain start, piece reversed)
        for at_start in [false, true] {
            let end = if at_start {
                chain[0]
            } else {
                chain[chain.len() - 1]
            };
            let out_dir = end_direction(&chain, at_start, LOOKBACK);
            for (i, piece) in rest.iter().enumerate() {
                for piece_start in [true, false] {
                    let p_end = if piece_start {
                        piece[0]
                    } else {
                        piece[piece.len() - 1]
                    };
                    let gap = (p_end.0 as f64 - end.0 as f64, p_end.1 as f64 - end.1 as f64);
                    let dist = (gap.0 * gap.0 + gap.1 * gap.1).sqrt();
                    if dist > reach {
                        continue;
                    }
                    // The piece's end must face back towards the chain.
                    let p_dir = end_direction(piece, piece_start, LOOKBACK);
                    let facing = -(p_dir.0 * out_dir.0 + p_dir.1 * out_dir.1);
                    let along = if dist > 1.0 {
                        (gap.0 * out_dir.0 + gap.1 * out_dir.1) / dist
                    } else {
                        1.0
                    };
                    if dist <= limits.max_gap_px {
                        if facing < cos_max || along < cos_max {
                            continue;
                        }
                    } else {
                        // The chord, seen from the piece's end, points back along its direction.
                        let into = -(gap.0 * p_dir.0 + gap.1 * p_dir.1) / dist;
                        if along < cos_straight || into < cos_straight {
                            continue;
                        }
                    }
                    let turn = facing.clamp(-1.0, 1.0).acos() + along.clamp(-1.0, 1.0).acos();
                    let score = dist + 20.0 * turn;
                    if best.is_none_or(|b| score < b.0) {
                        // Appending at the chain's end needs the piece to start at its near end.
                        let reversed = if at_start { piece_start } else { !piece_start };
                        best = Some((score, i, at_start, reversed));
                    }
                }
            }
        }
        let Some((_, i, at_start, reversed)) = best else {
            break;
        };
        let mut piece = rest.swap_remove(i);
        if reversed {
            piece.reverse();
        }
        if at_start {
            piece.extend_from_slice(&chain);
            chain = piece;
        } else {
            chain.extend(piece);
        }
    }
    Some(Branch { pixels: chain })
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::{Just, Strategy};

    fn line(u0: usize, u1: usize, v: usize) -> Branch {
        Branch {
            pixels: (u0..=u1).map(|u| (u, v)).collect(),
        }
    }

    #[test]
    fn majority_filter_removes_speckle_and_keeps_bands() {
        let mut m = Grid::from_fn(40, 20, |_, v| (8..12).contains(&v));
        m.set(5, 2, true); // speckle
        m.set(20, 9, false); // pinhole
        let f = majority_filter(&m);
        assert!(!*f.at(5, 2));
        assert!(*f.at(20, 9));
        assert!((1..39).all(|u| (8..12).all(|v| *f.at(u, v))));
    }

    fn assert_majority_is_the_window_count(m: &Mask) {
        let f = majority_filter(m);
        assert_eq!((f.width(), f.height()), (m.width(), m.height()));
        for v in 0..m.height() as i64 {
            for u in 0..m.width() as i64 {
                let n = (-1..=1)
                    .flat_map(|dv| (-1..=1).map(move |du| (u + du, v + dv)))
                    .filter(|&(x, y)| m.contains(x, y) && *m.at(x as usize, y as usize))
                    .count();
                assert_eq!(*f.at(u as usize, v as usize), n >= 5, "({u}, {v})");
            }
        }
    }

    proptest::proptest! {
        #[test]
        fn majority_filter_is_the_window_count_on_any_mask(
            (w, h, bits) in (1usize..30, 1usize..20).prop_flat_map(|(w, h)| {
                (Just(w), Just(h), proptest::collection::vec(proptest::bool::weighted(0.55), w * h))
            }),
        ) {
            assert_majority_is_the_window_count(&Mask::from_vec(w, h, bits).unwrap());
        }
    }

    #[test]
    fn majority_filter_matches_the_window_count() {
        let m = Grid::from_fn(23, 17, |u, v| (u * 7 + v * 13 + u * v) % 5 < 2);
        assert_majority_is_the_window_count(&m);
    }

    #[test]
    fn short_spurs_go_long_branches_stay() {
        // A long horizontal line with a 4-px spur up and a 30-px branch down.
        let mut s = Grid::from_fn(100, 60, |u, v| v == 20 && (5..95).contains(&u));
        for v in 16..20 {
            s.set(30, v, true);
        }
        for v in 21..51 {
            s.set(70, v, true);
        }
        let p = prune_spurs(&s, 10);
        assert!((16..20).all(|v| !*p.at(30, v)), "spur kept");
        assert!((21..51).all(|v| *p.at(70, v)), "branch removed");
        assert!((5..95).all(|u| *p.at(u, 20)), "main line damaged");
    }

    #[test]
    fn chain_joins_collinear_pieces_across_gaps_and_skips_side_pieces() {
        let pieces = vec![
            line(0, 40, 10),
            line(52, 90, 10),
            // Faces away (vertical, far below): not joined.
            Branch {
                pixels: (30..45).map(|v| (46, v)).collect(),
            },
            line(100, 130, 11),
        ];
        let c = chain_branches(pieces, &short(15.0, 0.8)).unwrap();
        assert_eq!(c.pixels.first(), Some(&(0, 10)));
        assert_eq!(c.pixels.last(), Some(&(130, 11)));
        assert_eq!(c.len(), 41 + 39 + 31);
        // Ordered: u never decreases.
        assert!(c.pixels.windows(2).all(|w| w[1].0 > w[0].0));
    }

    fn short(max_gap_px: f64, max_turn_rad: f64) -> JoinLimits {
        JoinLimits {
            max_gap_px,
            max_turn_rad,
            straight_gap_px: 0.0,
            straight_turn_rad: 0.0,
        }
    }

    #[test]
    fn a_long_gap_is_bridged_only_by_a_straight_continuation() {
        let limits = JoinLimits {
            max_gap_px: 40.0,
            max_turn_rad: 0.9,
            straight_gap_px: 100.0,
            straight_turn_rad: 0.35,
        };
        // A 70 px gap on the line (a clamp hiding the tube): joined, in order.
        let c = chain_branches(vec![line(0, 60, 20), line(131, 200, 20)], &limits).unwrap();
        assert_eq!(c.len(), 61 + 70);
        assert_eq!((c.pixels[0], c.pixels[c.len() - 1]), ((0, 20), (200, 20)));
        // The same without the straight reach: only the longer piece.
        let c = chain_branches(vec![line(0, 60, 20), line(131, 200, 20)], &short(40.0, 0.9));
        assert_eq!(c.unwrap().len(), 70);
        // Parallel but 35 px to the side (atan(35/70) = 27° off the line): another strand.
        let c = chain_branches(vec![line(0, 60, 20), line(131, 200, 55)], &limits).unwrap();
        assert_eq!(c.len(), 70);
        // On the line's continuation but turned 40° (its end does not point back): not joined.
        let turned = Branch {
            pixels: (0..50).map(|k| (131 + k, 20 + (k * 5) / 6)).collect(),
        };
        let c = chain_branches(vec![line(0, 80, 20), turned.clone()], &limits).unwrap();
        assert_eq!(c.len(), 81);
        // The same turn across a short gap is a bend the short limit accepts.
        let near = Branch {
            pixels: turned.pixels.iter().map(|&(u, v)| (u - 40, v)).collect(),
        };
        let c = chain_branches(vec![line(0, 80, 20), near], &limits).unwrap();
        assert_eq!(c.len(), 81 + 50);
    }

    #[test]
    fn chain_orients_reversed_pieces() {
        let mut back = line(50, 80, 5);
        back.pixels.reverse();
        let c = chain_branches(vec![line(0, 45, 5), back], &short(10.0, 0.5)).unwrap();
        assert!(c
            .pixels
            .windows(2)
            .all(|w| w[1].0 == w[0].0 + 1 || w[1].0 == w[0].0 + 5));
        assert_eq!(c.len(), 46 + 31);
    }
}
