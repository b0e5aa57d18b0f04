//! Safe wrapper over the `gemm` crate's matrix product (row-major f32 matrices).

use gemm::Parallelism;

/// A row-major matrix operand: `data` holds `rows × cols` values; `transposed` means the operand
/// is the transpose of the stored matrix (stored as `cols × rows`).
#[derive(Clone, Copy)]
pub(crate) struct Mat<'a> {
    pub data: &'a [f32],
    /// Rows of the operand (after transposition).
    pub rows: usize,
    /// Columns of the operand (after transposition).
    pub cols: usize,
    pub transposed: bool,
}

impl<'a> Mat<'a> {
    /// A plain row-major `rows × cols` operand.
    pub fn new(data: &'a [f32], rows: usize, cols: usize) -> Self {
        Self { data, rows, cols, transposed: false }
    }
    /// The transpose of a stored row-major `stored_rows × stored_cols` matrix.
    pub fn t(data: &'a [f32], stored_rows: usize, stored_cols: usize) -> Self {
        Self { data, rows: stored_cols, cols: stored_rows, transposed: true }
    }
    /// (row stride, column stride) in elements.
    fn strides(&self) -> (isize, isize) {
        if self.transposed {
            (1, self.rows as isize)
        } else {
            (self.cols as isize, 1)
        }
    }
}

/// `c = a·b` (or `c += a·b` when `accumulate`), `c` row-major `a.rows × b.cols`.
pub(crate) fn matmul(c: &mut [f32], a: Mat<'_>, b: Mat<'_>, accumulate: bool, threads: usize) {
    let (m, k, n) = (a.rows, a.cols, b.cols);
    assert_eq!(b.rows, k, "inner dimensions");
    assert_eq!(a.data.len(), m * k, "lhs size");
    assert_eq!(b.data.len(), k * n, "rhs size");
    assert_eq!(c.len(), m * n, "dst size");
    if m == 0 || n == 0 {
        return;
    }
    if k == 0 {
        if !accumulate {
            c.fill(0.0);
        }
        return;
    }
    let (a_rs, a_cs) = a.strides();
    let (b_rs, b_cs) = b.strides();
    let par = if threads > 1 && m * n * k > 64 * 64 * 64 { Parallelism::Rayon(threads) } else { Parallelism::None };
    // SAFETY: the asserts above guarantee that every index the kernel touches — row i < m,
    // column j < n, inner l < k with the strides computed for these exact shapes — lies inside
    // the three slices; `c` is borrowed mutably and does not alias `a` or `b`.
    #[allow(unsafe_code)]
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            c.as_mut_ptr(),
            1,
            n as isize,
            accumulate,
            a.data.as_ptr(),
            a_cs,
            a_rs,
            b.data.as_ptr(),
            b_cs,
            b_rs,
            1.0,
            1.0,
            false,
            false,
            false,
            par,
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn naive(a: &[f32], b: &[f32], m: usize, k: usize, n: usize) -> Vec<f32> {
        let mut c = vec![0.0; m * n];
        for i in 0..m {
            for j in 0..n {
                for l in 0..k {
                    c[i * n + j] += a[i * k + l] * b[l * n + j];
                }
            }
        }
        c
    }

    fn transpose(x: &[f32], r: usize, c: usize) -> Vec<f32> {
        let mut t = vec![0.0; r * c];
        for i in 0..r {
            for j in 0..c {
                t[j * r + i] = x[i * c + j];
            }
        }
        t
    }

    #[test]
    fn matches_naive_product_in_all_layouts() {
        let (m, k, n) = (37, 29, 71);
        let a: Vec<f32> = (0..m * k).map(|i| ((i * 7919) % 13) as f32 - 6.0).collect();
        let b: Vec<f32> = (0..k * n).map(|i| ((i * 104729) % 11) as f32 - 5.0).collect();
        let want = naive(&a, &b, m, k, n);
        let at = transpose(&a, m, k);
        let bt = transpose(&b, k, n);
        for (la, lb) in [
            (Mat::new(&a, m, k), Mat::new(&b, k, n)),
            (Mat::t(&at, k, m), Mat::new(&b, k, n)),
            (Mat::new(&a, m, k), Mat::t(&bt, n, k)),
            (Mat::t(&at, k, m), Mat::t(&bt, n, k)),
        ] {
            let mut c = vec![0.0; m * n];
            matmul(&mut c, la, lb, false, 2);
            assert_eq!(c, want);
            matmul(&mut c, la, lb, true, 1);
            assert!(c.iter().zip(&want).all(|(x, y)| *x == 2.0 * y));
        }
    }
}
