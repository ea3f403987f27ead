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

    /// The foreground pixels as `(u, v)`, in row-major order.
    pub fn foreground(&self) -> impl Iterator<Item = (usize, usize)> + '_ {
        let w = self.width;
        self.data
            .iter()
            .enumerate()
            .filter(|(_, &b)| b)
            .map(move |(i, _)| (i % w, i / w))
    }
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
    fn mask_foreground_lists_set_pixels() {
        let mut m = Mask::filled(4, 3, false);
        m.set(1, 0, true);
        m.set(3, 2, true);
        assert_eq!(m.count(), 2);
        assert_eq!(m.foreground().collect::<Vec<_>>(), vec![(1, 0), (3, 2)]);
    }
}
