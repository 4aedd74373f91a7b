//! A row-major matrix of one mini-batch: `rows` samples × `cols` features.

use crate::Float;
use crate::error::ShapeError;

/// A dense row-major matrix whose storage is reused when it is resized.
///
/// Rows are samples and columns features, as in PyTorch's `(batch, features)`.
#[derive(Default)]
pub struct Matrix<T = f32> {
    rows: usize,
    cols: usize,
    /// The elements in `data[..rows * cols]`; past them, what earlier,
    /// larger shapes left, kept so that a matrix alternating between a
    /// small and a large shape (a critic on 256 pairs, then on 7 936) is
    /// not refilled with zeros each time it grows back.
    data: Vec<T>,
}

impl<T: Clone> Clone for Matrix<T> {
    /// A copy of the elements alone, not of what larger shapes left.
    fn clone(&self) -> Self {
        Self {
            rows: self.rows,
            cols: self.cols,
            data: self.data[..self.rows * self.cols].to_vec(),
        }
    }
}

impl<T: PartialEq> PartialEq for Matrix<T> {
    fn eq(&self, other: &Self) -> bool {
        let len = self.rows * self.cols;
        (self.rows, self.cols) == (other.rows, other.cols) && self.data[..len] == other.data[..len]
    }
}

impl<T: std::fmt::Debug> std::fmt::Debug for Matrix<T> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Matrix")
            .field("rows", &self.rows)
            .field("cols", &self.cols)
            .field("data", &&self.data[..self.rows * self.cols])
            .finish()
    }
}

impl<T: Float> Matrix<T> {
    /// A `rows × cols` matrix of zeros.
    pub fn zeros(rows: usize, cols: usize) -> Self {
        Self {
            rows,
            cols,
            data: vec![T::ZERO; rows * cols],
        }
    }

    /// A `rows × cols` matrix from row-major `data`, which must hold exactly
    /// `rows * cols` elements.
    pub fn from_vec(rows: usize, cols: usize, data: Vec<T>) -> Result<Self, ShapeError> {
        if data.len() != rows * cols {
            return Err(ShapeError {
                expected: rows * cols,
                actual: data.len(),
            });
        }
        Ok(Self { rows, cols, data })
    }

    /// A `rows × cols` matrix whose element `(i, j)` is `f(i, j)`.
    pub fn from_fn(rows: usize, cols: usize, mut f: impl FnMut(usize, usize) -> T) -> Self {
        let mut data = Vec::with_capacity(rows * cols);
        for i in 0..rows {
            for j in 0..cols {
                data.push(f(i, j));
            }
        }
        Self { rows, cols, data }
    }

    /// Number of rows (samples).
    #[inline]
    pub fn rows(&self) -> usize {
        self.rows
    }

    /// Number of columns (features).
    #[inline]
    pub fn cols(&self) -> usize {
        self.cols
    }

    /// `(rows, cols)`.
    #[inline]
    pub fn shape(&self) -> (usize, usize) {
        (self.rows, self.cols)
    }

    /// All elements, row-major.
    #[inline]
    pub fn as_slice(&self) -> &[T] {
        &self.data[..self.rows * self.cols]
    }

    /// All elements, row-major, mutably.
    #[inline]
    pub fn as_mut_slice(&mut self) -> &mut [T] {
        &mut self.data[..self.rows * self.cols]
    }

    /// Row `i`.
    ///
    /// # Panics
    /// If `i >= rows`.
    #[inline]
    pub fn row(&self, i: usize) -> &[T] {
        assert!(i < self.rows, "row {i} out of bounds ({})", self.rows);
        &self.data[i * self.cols..(i + 1) * self.cols]
    }

    /// Row `i`, mutably.
    ///
    /// # Panics
    /// If `i >= rows`.
    #[inline]
    pub fn row_mut(&mut self, i: usize) -> &mut [T] {
        assert!(i < self.rows, "row {i} out of bounds ({})", self.rows);
        &mut self.data[i * self.cols..(i + 1) * self.cols]
    }

    /// Element `(i, j)`.
    ///
    /// # Panics
    /// If the index is out of bounds.
    #[inline]
    pub fn get(&self, i: usize, j: usize) -> T {
        assert!(i < self.rows, "row {i} out of bounds ({})", self.rows);
        assert!(j < self.cols, "column {j} out of bounds ({})", self.cols);
        self.data[i * self.cols + j]
    }

    /// Sets element `(i, j)`.
    ///
    /// # Panics
    /// If the index is out of bounds.
    #[inline]
    pub fn set(&mut self, i: usize, j: usize, value: T) {
        assert!(i < self.rows, "row {i} out of bounds ({})", self.rows);
        assert!(j < self.cols, "column {j} out of bounds ({})", self.cols);
        self.data[i * self.cols + j] = value;
    }

    /// Reshapes to `rows × cols`, reusing the storage: it allocates (and
    /// writes) only when the matrix grows past every size it has had.
    /// Contents are unspecified afterwards.
    pub fn resize(&mut self, rows: usize, cols: usize) {
        self.rows = rows;
        self.cols = cols;
        if self.data.len() < rows * cols {
            self.data.resize(rows * cols, T::ZERO);
        }
    }

    /// Sets every element to `value`.
    pub fn fill(&mut self, value: T) {
        self.as_mut_slice().fill(value);
    }

    /// Makes `self` a copy of `other`, reusing the storage.
    pub fn copy_from(&mut self, other: &Matrix<T>) {
        self.resize(other.rows, other.cols);
        self.as_mut_slice().copy_from_slice(other.as_slice());
    }

    /// The same matrix converted element-wise to another scalar type.
    pub fn cast<U: Float>(&self) -> Matrix<U> {
        Matrix {
            rows: self.rows,
            cols: self.cols,
            data: self
                .as_slice()
                .iter()
                .map(|&x| U::from_f64(x.to_f64()))
                .collect(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A matrix shrunk and grown back shows only its current shape: its
    /// slice, rows, equality and debug form ignore what the larger shape
    /// left in the storage.
    #[test]
    fn a_resized_matrix_shows_only_its_current_shape() {
        let mut m = Matrix::<f32>::from_fn(4, 3, |i, j| (i * 3 + j) as f32);
        m.resize(1, 3);
        assert_eq!(m.as_slice(), &[0.0, 1.0, 2.0]);
        assert_eq!(m.clone().data.len(), 3, "a clone copies the elements alone");
        assert_eq!(m, Matrix::from_vec(1, 3, vec![0.0, 1.0, 2.0]).unwrap());
        assert_eq!(
            format!("{m:?}"),
            "Matrix { rows: 1, cols: 3, data: [0.0, 1.0, 2.0] }"
        );
        assert!(std::panic::catch_unwind(|| m.row(1).len()).is_err());
        assert!(std::panic::catch_unwind(|| m.get(1, 0)).is_err());
        m.resize(2, 2);
        assert_eq!(m.as_slice().len(), 4);
        m.fill(7.0);
        m.resize(3, 3);
        assert_eq!(&m.as_slice()[..4], &[7.0; 4]);
        m.resize(5, 3);
        assert_eq!(m.as_slice().len(), 15);
        assert_eq!(m.row(4).len(), 3);
    }
}
