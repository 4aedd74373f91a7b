//! The one matrix product everything else is built on: `C (+)= A · B` over
//! strided views, single-threaded.
//!
//! Backend chosen by measurement on the project machine (2-core Sapphire
//! Rapids Xeon with AVX-512, one thread, f32, GFLOP/s, median of repeats,
//! `A`/`B` row-major unless marked ᵀ):
//!
//! | shape `m×k×n`                      | matrixmultiply 0.3.11 (avx512) | gemm 0.19 (x86-v4) |
//! |------------------------------------|------:|------:|
//! | 2048×2048×2048 (peak)              | 180 | 217 |
//! | 100×750×750, `Bᵀ` (forward)        | 141 | 161 |
//! | 100×750×750 (backward `dx`)        | 152 | 178 |
//! | 750×100×750, `Aᵀ` (backward `dW`)  | 187 | 202 |
//! | 100×14×750, `Bᵀ` (first layer)     | 119 | 130 |
//! | 1000×750×750, `Bᵀ` (1000-row pass) | 188 | 213 |
//! | 1000×750×3, `Bᵀ` (output head)     |  18 |  21 |
//!
//! `gemm` (pure Rust, runtime-dispatched AVX-512 kernels, its `rayon`
//! feature off) wins every shape that matters by 8–20 % and is used for both
//! `f32` and `f64`. Storing weights transposed does not help: it moves the
//! slow transposed operand from the forward product to the backward `dx`
//! product. Weights stay in PyTorch's `[out, in]` layout.

use crate::Float;

/// A read-only strided view: element `(i, j)` is `data[i * rs + j * cs]`.
#[derive(Clone, Copy)]
pub(crate) struct View<'a, T> {
    pub data: &'a [T],
    pub rows: usize,
    pub cols: usize,
    pub rs: usize,
    pub cs: usize,
}

/// A writable strided view: element `(i, j)` is `data[i * rs + j * cs]`.
pub(crate) struct ViewMut<'a, T> {
    pub data: &'a mut [T],
    pub rows: usize,
    pub cols: usize,
    pub rs: usize,
    pub cs: usize,
}

fn in_bounds(len: usize, rows: usize, cols: usize, rs: usize, cs: usize) -> bool {
    rows == 0 || cols == 0 || (rows - 1) * rs + (cols - 1) * cs < len
}

impl<'a, T> View<'a, T> {
    /// A view of `data` starting at `offset`.
    ///
    /// # Panics
    /// If the view reaches past the end of `data`.
    pub fn new(
        data: &'a [T],
        offset: usize,
        rows: usize,
        cols: usize,
        rs: usize,
        cs: usize,
    ) -> Self {
        let data = &data[offset.min(data.len())..];
        assert!(
            in_bounds(data.len(), rows, cols, rs, cs),
            "matrix view out of bounds"
        );
        Self {
            data,
            rows,
            cols,
            rs,
            cs,
        }
    }

    /// The transposed view.
    pub fn t(self) -> Self {
        Self {
            data: self.data,
            rows: self.cols,
            cols: self.rows,
            rs: self.cs,
            cs: self.rs,
        }
    }
}

impl<'a, T> ViewMut<'a, T> {
    /// A writable view of `data` starting at `offset`.
    ///
    /// # Panics
    /// If the view reaches past the end of `data`, or rows overlap.
    pub fn new(
        data: &'a mut [T],
        offset: usize,
        rows: usize,
        cols: usize,
        rs: usize,
        cs: usize,
    ) -> Self {
        let start = offset.min(data.len());
        let data = &mut data[start..];
        assert!(
            in_bounds(data.len(), rows, cols, rs, cs),
            "matrix view out of bounds"
        );
        assert!(
            rows <= 1 || cols <= 1 || rs >= cols * cs || cs >= rows * rs,
            "writable matrix view aliases itself"
        );
        Self {
            data,
            rows,
            cols,
            rs,
            cs,
        }
    }
}

/// Name of the GEMM implementation, for reports.
pub(crate) const BACKEND: &str = "gemm 0.19 (AVX-512, no threads)";

/// `c = a · b`, or `c += a · b` when `accumulate`.
///
/// # Panics
/// If the shapes do not agree.
pub(crate) fn matmul<T: Float>(
    c: ViewMut<'_, T>,
    a: View<'_, T>,
    b: View<'_, T>,
    accumulate: bool,
) {
    assert_eq!(a.cols, b.rows, "inner dimensions differ");
    assert_eq!((c.rows, c.cols), (a.rows, b.cols), "output shape differs");
    let (m, k, n) = (a.rows, a.cols, b.cols);
    if m == 0 || n == 0 {
        return;
    }
    if k == 0 {
        if !accumulate {
            for i in 0..m {
                for j in 0..n {
                    c.data[i * c.rs + j * c.cs] = T::ZERO;
                }
            }
        }
        return;
    }
    // SAFETY: the three views were bounds-checked on construction for these
    // dimensions and strides, and `c` is a unique borrow that does not alias
    // itself (checked in `ViewMut::new`), so it cannot alias `a` or `b`.
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            c.data.as_mut_ptr(),
            c.cs as isize,
            c.rs as isize,
            accumulate,
            a.data.as_ptr(),
            a.cs as isize,
            a.rs as isize,
            b.data.as_ptr(),
            b.cs as isize,
            b.rs as isize,
            T::ONE,
            T::ONE,
            false,
            false,
            false,
            gemm::Parallelism::None,
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn naive(m: usize, k: usize, n: usize, a: &[f64], b: &[f64]) -> Vec<f64> {
        let mut c = vec![0.0; m * n];
        for i in 0..m {
            for j in 0..n {
                for p in 0..k {
                    c[i * n + j] += a[i * k + p] * b[p * n + j];
                }
            }
        }
        c
    }

    #[test]
    fn matches_naive_product_for_every_layout() {
        for &(m, k, n) in &[(1, 1, 1), (7, 5, 3), (33, 17, 65), (100, 14, 75)] {
            let a: Vec<f64> = (0..m * k).map(|i| ((i * 7) % 11) as f64 - 5.0).collect();
            let b: Vec<f64> = (0..k * n).map(|i| ((i * 5) % 13) as f64 - 6.0).collect();
            let at: Vec<f64> = (0..m * k).map(|i| a[(i % m) * k + i / m]).collect();
            let bt: Vec<f64> = (0..k * n).map(|i| b[(i % k) * n + i / k]).collect();
            let want = naive(m, k, n, &a, &b);
            for (a_view, b_view) in [
                (View::new(&a, 0, m, k, k, 1), View::new(&b, 0, k, n, n, 1)),
                (
                    View::new(&at, 0, k, m, m, 1).t(),
                    View::new(&bt, 0, n, k, k, 1).t(),
                ),
            ] {
                let mut c = vec![1.0; m * n];
                matmul(ViewMut::new(&mut c, 0, m, n, n, 1), a_view, b_view, false);
                assert_eq!(c, want);
                matmul(ViewMut::new(&mut c, 0, m, n, n, 1), a_view, b_view, true);
                let twice: Vec<f64> = want.iter().map(|x| 2.0 * x).collect();
                assert_eq!(c, twice);
            }
        }
    }
}
