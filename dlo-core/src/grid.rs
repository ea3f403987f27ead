//! Row-major 2D grids: masks, distance maps, depth maps.
//!
//! Pixel `(u, v)` is column `u`, row `v`; the pixel centre sits at integer coordinates
//! (docs/formats.md, "Conventions"), so index `v * width + u` holds the value at `(u, v)`.

/// A dense row-major grid of `T` with `width` columns and `height` rows.
#[derive(Debug, Clone, PartialEq)]
pub struct Grid<T> {
    width: usize,
    height: usize,
    data: Vec<T>,
}

/// A binary mask: `true` marks a foreground (DLO / skeleton) pixel.
pub type Mask = Grid<bool>;

impl<T: Clone> Grid<T> {
    /// A `width` × `height` grid filled with `value`.
    pub fn filled(width: usize, height: usize, value: T) -> Self {
        Self {
            width,
            height,
            data: vec![value; width * height],
        }
    }
}

impl<T> Grid<T> {
    /// Wraps row-major `data`; `None` when `data.len() != width * height`.
    pub fn from_vec(width: usize, height: usize, data: Vec<T>) -> Option<Self> {
        (data.len() == width * height).then_some(Self {
            width,
            height,
            data,
        })
    }

    /// A grid whose value at `(u, v)` is `f(u, v)`.
    pub fn from_fn(width: usize, height: usize, mut f: impl FnMut(usize, usize) -> T) -> Self {
        let mut data = Vec::with_capacity(width * height);
        for v in 0..height {
            for u in 0..width {
                data.push(f(u, v));
            }
        }
        Self {
            width,
            height,
            data,
        }
    }

    /// Number of columns.
    pub fn width(&self) -> usize {
        self.width
    }

    /// Number of rows.
    pub fn height(&self) -> usize {
        self.height
    }

    /// The row-major values.
    pub fn data(&self) -> &[T] {
        &self.data
    }

    /// The row-major values, mutable.
    pub fn data_mut(&mut self) -> &mut [T] {
        &mut self.data
    }

    /// Consumes the grid, returning its row-major values.
    pub fn into_vec(self) -> Vec<T> {
        self.data
    }

    /// Whether `(u, v)` (signed) lies inside the grid.
    pub fn contains(&self, u: i64, v: i64) -> bool {
        u >= 0 && v >= 0 && (u as usize) < self.width && (v as usize) < self.height
    }

    /// The value at column `u`, row `v`, or `None` outside the grid.
    pub fn get(&self, u: usize, v: usize) -> Option<&T> {
        (u < self.width && v < self.height).then(|| &self.data[v * self.width + u])
    }

    /// The value at column `u`, row `v`. Panics outside the grid (an indexing bug).
    #[inline]
    pub fn at(&self, u: usize, v: usize) -> &T {
        &self.data[v * self.width + u]
    }

    /// Sets the value at column `u`, row `v`. Panics outside the grid (an indexing bug).
    #[inline]
    pub fn set(&mut self, u: usize, v: usize, value: T) {
        self.data[v * self.width + u] = value;
    }

    /// The `width` × `height` window of the grid whose top-left pixel is `(u0, v0)`. Panics
    /// when the window does not lie inside the grid (an indexing bug).
    pub fn crop(&self, u0: usize, v0: usize, width: usize, height: usize) -> Grid<T>
    where
        T: Clone,
    {
        assert!(u0 + width <= self.width && v0 + height <= self.height);
        let mut data = Vec::with_capacity(width * height);
        for v in v0..v0 + height {
            let start = v * self.width + u0;
            data.extend_from_slice(&self.data[start..start + width]);
        }
        Grid {
            width,
            height,
            data,
        }
    }

    /// Copies `window` into the grid with its top-left pixel at `(u0, v0)`. Panics when it does
    /// not fit (an indexing bug).
    pub fn paste(&mut self, window: &Grid<T>, u0: usize, v0: usize)
    where
        T: Clone,
    {
        assert!(u0 + window.width <= self.width && v0 + window.height <= self.height);
        if window.width == 0 {
            return;
        }
        for (r, row) in window.data.chunks_exact(window.width).enumerate() {
            let start = (v0 + r) * self.width + u0;
            self.data[start..start + window.width].clone_from_slice(row);
        }
    }

    /// A grid of the same size with `f` applied to every value.
    pub fn map<U>(&self, f: impl FnMut(&T) -> U) -> Grid<U> {
        Grid {
            width: self.width,
            height: self.height,
            data: self.data.iter().map(f).collect(),
        }
    }
}

impl Mask {
    /// Number of foreground pixels.
    pub fn count(&self) -> usize {
        self.data.iter().filter(|&&b| b).count()
    }

    /// The smallest rectangle holding every foreground pixel, as `(u0, v0, u1, v1)` with both
    /// corners inclusive, or `None` for a mask without foreground.
    pub fn bounding_box(&self) -> Option<(usize, usize, usize, usize)> {
        let w = self.width;
        if w == 0 {
            return None;
        }
        let mut rows = self.data.chunks_exact(w).enumerate();
        let (v0, mut u0, mut u1) = rows
            .by_ref()
            .find_map(|(v, row)| Some((v, first_set(row)?, last_set(row)?)))?;
        let mut v1 = v0;
        for (v, row) in rows {
            if !any_set(row) {
                continue;
            }
            v1 = v;
            // only the columns outside the box so far can widen it
            if let Some(u) = first_set(&row[..u0]) {
                u0 = u;
            }
            if let Some(u) = last_set(&row[u1 + 1..]) {
                u1 += 1 + u;
            }
        }
        Some((u0, v0, u1, v1))
    }

    /// The foreground pixels as `(u, v)`, in row-major order. A row's pixels are found by the
    /// `memchr` crate's search for the next set byte, which passes over a row without
    /// foreground (most of a mask's) in one vectorised scan: a skeleton has one or two set
    /// bytes in a row of hundreds (issue 14: its spur pruning scanned its window byte by byte).
    pub fn foreground(&self) -> impl Iterator<Item = (usize, usize)> + '_ {
        let w = self.width;
        self.data
            .chunks_exact(w.max(1))
            .enumerate()
            .flat_map(|(v, row)| memchr::memchr_iter(1, as_bytes(row)).map(move |u| (u, v)))
    }
}

/// Whether any of `pixels` is `value`: `memchr` over the bytes (a bool is one byte, 0 or 1),
/// where `[bool]::contains` compares one element at a time. Most of a mask's rows are all
/// background, and a bounding box or an EDT's check reads each of them whole. The `memchr`
/// crate's search uses the CPU's widest vectors where the standard library's uses SSE2 words.
pub(crate) fn contains_value(pixels: &[bool], value: bool) -> bool {
    memchr::memchr(u8::from(value), as_bytes(pixels)).is_some()
}

/// A mask's pixels as the bytes they are (a bool is one byte, 0 or 1).
fn as_bytes(pixels: &[bool]) -> &[u8] {
    bytemuck::cast_slice(pixels)
}

/// The index of the first foreground pixel of `pixels`, by `memchr`.
fn first_set(pixels: &[bool]) -> Option<usize> {
    memchr::memchr(1, as_bytes(pixels))
}

/// The index of the last foreground pixel of `pixels`, by `memchr`.
fn last_set(pixels: &[bool]) -> Option<usize> {
    memchr::memrchr(1, as_bytes(pixels))
}

/// Whether any of `pixels` is foreground ([`contains_value`]).
fn any_set(pixels: &[bool]) -> bool {
    contains_value(pixels, true)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn row_major_indexing() {
        let g = Grid::from_fn(3, 2, |u, v| 10 * v + u);
        assert_eq!(g.data(), &[0, 1, 2, 10, 11, 12]);
        assert_eq!(*g.at(2, 1), 12);
        assert_eq!(g.get(3, 0), None);
        assert!(g.contains(2, 1) && !g.contains(-1, 0) && !g.contains(0, 2));
    }

    #[test]
    fn crop_paste_and_bounding_box() {
        let g = Grid::from_fn(5, 4, |u, v| 10 * v + u);
        let c = g.crop(1, 2, 3, 2);
        assert_eq!(c.data(), &[21, 22, 23, 31, 32, 33]);
        let mut z = Grid::filled(5, 4, 0);
        z.paste(&c, 1, 2);
        assert_eq!(z.crop(1, 2, 3, 2), c);
        assert_eq!(z.data().iter().filter(|&&x| x != 0).count(), 6);

        let mut m = Mask::filled(7, 6, false);
        assert_eq!(m.bounding_box(), None);
        m.set(3, 1, true);
        assert_eq!(m.bounding_box(), Some((3, 1, 3, 1)));
        m.set(0, 4, true);
        m.set(6, 2, true);
        assert_eq!(m.bounding_box(), Some((0, 1, 6, 4)));
        assert_eq!(Mask::filled(0, 3, true).bounding_box(), None);
    }

    proptest::proptest! {
        #[test]
        fn the_bounding_box_holds_the_foreground_exactly(
            w in 1usize..40,
            h in 1usize..30,
            set in proptest::collection::vec((0usize..40, 0usize..30), 0..12),
        ) {
            let mut m = Mask::filled(w, h, false);
            for &(u, v) in &set {
                if u < w && v < h {
                    m.set(u, v, true);
                }
            }
            let fg: Vec<(usize, usize)> = m.foreground().collect();
            let expected = (!fg.is_empty()).then(|| {
                let u0 = fg.iter().map(|p| p.0).min().unwrap();
                let u1 = fg.iter().map(|p| p.0).max().unwrap();
                (u0, fg[0].1, u1, fg[fg.len() - 1].1)
            });
            proptest::prop_assert_eq!(m.bounding_box(), expected);
            // The row-skipping foreground is the pixel-by-pixel scan it replaced, in order.
            let scanned: Vec<(usize, usize)> = m
                .data()
                .iter()
                .enumerate()
                .filter(|(_, &b)| b)
                .map(|(i, _)| (i % w, i / w))
                .collect();
            proptest::prop_assert_eq!(&fg, &scanned);

            proptest::prop_assert_eq!(contains_value(m.data(), true), !fg.is_empty());
            proptest::prop_assert_eq!(contains_value(m.data(), false), fg.len() < w * h);
        }
    }

    #[test]
    fn mask_foreground_lists_set_pixels() {
        let mut m = Mask::filled(4, 3, false);
        m.set(1, 0, true);
        m.set(3, 2, true);
        assert_eq!(m.count(), 2);
        assert_eq!(m.foreground().collect::<Vec<_>>(), vec![(1, 0), (3, 2)]);
    }
}
