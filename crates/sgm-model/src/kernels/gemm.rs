//! Strided matrix products for the host mixers (the four projections of Eqs. 1-2's mixer and
//! their gradients), through the `gemm` crate.
//!
//! ```text
//! out [m, n] (+)= a [m, k] · b [k, n] (+ bias [n] on every row)
//! ```
//!
//! Every operand is a [`Mat`]: a slice with a row and a column stride, so that a transpose
//! (`a.t()`) or a leading column block of a wider matrix (Δ's rank-q input inside `x_proj`'s
//! output) costs no copy. The backward's products are `aᵀ·b` with k the token count (the
//! weight gradients) and `a·bᵀ` (the input gradients); both are these calls with swapped
//! strides. [`gemm`] runs on one thread (the inference mixer calls it per block of rows, one
//! block per core); [`gemm_par`] splits the output rows over rayon's threads, each running the
//! whole k sum of its rows, so that its result does not depend on the thread count.
//!
//! Dimension legend: m output rows, k summed dimension, n output columns.

use rayon::prelude::*;

/// A read-only `rows × cols` matrix view: element `(r, c)` is `data[r·rs + c·cs]`.
#[derive(Debug, Clone, Copy)]
pub struct Mat<'a> {
    /// The backing values.
    pub data: &'a [f32],
    /// Rows.
    pub rows: usize,
    /// Columns.
    pub cols: usize,
    /// Row stride.
    pub rs: usize,
    /// Column stride.
    pub cs: usize,
}

impl<'a> Mat<'a> {
    /// A row-major `[rows, cols]` matrix.
    pub fn new(data: &'a [f32], rows: usize, cols: usize) -> Self {
        Self::strided(data, rows, cols, cols)
    }

    /// The leading `cols` columns of a row-major matrix whose rows are `rs` apart.
    pub fn strided(data: &'a [f32], rows: usize, cols: usize, rs: usize) -> Self {
        Self {
            data,
            rows,
            cols,
            rs,
            cs: 1,
        }
    }

    /// The transpose (no copy).
    pub fn t(self) -> Self {
        Self {
            rows: self.cols,
            cols: self.rows,
            rs: self.cs,
            cs: self.rs,
            ..self
        }
    }

    /// Rows `from..from + rows` of this matrix.
    fn row_block(self, from: usize, rows: usize) -> Self {
        assert!(from + rows <= self.rows, "gemm: rows out of range");
        let start = (from * self.rs).min(self.data.len());
        Self {
            data: &self.data[start..],
            rows,
            ..self
        }
    }

    /// Panics unless every element lies inside `data`.
    fn check(&self, what: &str) {
        if self.rows == 0 || self.cols == 0 {
            return;
        }
        let last = (self.rows - 1) * self.rs + (self.cols - 1) * self.cs;
        assert!(
            last < self.data.len(),
            "gemm: {what} [{} x {}] at strides ({}, {}) needs {} elements, has {}",
            self.rows,
            self.cols,
            self.rs,
            self.cs,
            last + 1,
            self.data.len()
        );
    }
}

/// `out = a · b (+ bias)`, or `out += a · b` with `accumulate` (no bias then), on this thread.
/// `out` is row-major `[a.rows, b.cols]` with rows `out_rs` (≥ b.cols) apart.
///
/// # Panics
/// When the shapes do not chain, or a slice is shorter than its shape and strides need.
pub fn gemm(
    out: &mut [f32],
    out_rs: usize,
    a: Mat<'_>,
    b: Mat<'_>,
    bias: Option<&[f32]>,
    accumulate: bool,
) {
    let (m, k, n) = (a.rows, a.cols, b.cols);
    assert_eq!(b.rows, k, "gemm: [{m} x {k}] · [{} x {n}]", b.rows);
    assert!(out_rs >= n, "gemm: output row stride {out_rs} < n = {n}");
    assert!(
        !(accumulate && bias.is_some()),
        "gemm: a bias is added once, not accumulated"
    );
    a.check("a");
    b.check("b");
    if m == 0 || n == 0 {
        return;
    }
    check_out(out, m, n, out_rs);
    let read_dst = match bias {
        Some(bias) => {
            assert_eq!(bias.len(), n, "gemm: bias must be [{n}]");
            for r in 0..m {
                out[r * out_rs..r * out_rs + n].copy_from_slice(bias);
            }
            true
        }
        None => accumulate,
    };
    if k == 0 {
        if !read_dst {
            for r in 0..m {
                out[r * out_rs..r * out_rs + n].fill(0.0);
            }
        }
        return;
    }
    // SAFETY: `check` and the asserts above bound every index the call makes: `a` is read at
    // r·rs + j·cs for r < m, j < k, `b` at j·rs + c·cs for j < k, c < n, and `out` written at
    // r·out_rs + c, all within the slices' lengths; `out` is borrowed mutably, so it aliases
    // neither input. With `read_dst` the product is added to `out`'s current values.
    #[allow(unsafe_code)]
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            out.as_mut_ptr(),
            1,
            out_rs as isize,
            read_dst,
            a.data.as_ptr(),
            a.cs as isize,
            a.rs as isize,
            b.data.as_ptr(),
            b.cs as isize,
            b.rs as isize,
            1.0,
            1.0,
            false,
            false,
            false,
            gemm::Parallelism::None,
        );
    }
}

/// Output rows per task of [`gemm_par`]: enough for the product to run near its peak.
const PAR_ROWS: usize = 64;

/// [`gemm`] with the output rows split over rayon's threads (blocks of at least
/// [`PAR_ROWS`] rows; each element's k sum runs on one thread, in one order).
///
/// # Panics
/// As [`gemm`].
pub fn gemm_par(
    out: &mut [f32],
    out_rs: usize,
    a: Mat<'_>,
    b: Mat<'_>,
    bias: Option<&[f32]>,
    accumulate: bool,
) {
    let (m, n) = (a.rows, b.cols);
    let rows = m
        .div_ceil(4 * rayon::current_num_threads().max(1))
        .max(PAR_ROWS);
    if m <= rows || n == 0 {
        return gemm(out, out_rs, a, b, bias, accumulate);
    }
    let need = check_out(out, m, n, out_rs);
    out[..need]
        .par_chunks_mut(rows * out_rs)
        .enumerate()
        .for_each(|(block, out)| {
            let from = block * rows;
            let a = a.row_block(from, rows.min(m - from));
            gemm(out, out_rs, a, b, bias, accumulate);
        });
}

/// `out [m, n] = a [m, k] · w [k, n] (+ bias [n] on every row)`, all row-major; row t of `a`
/// starts at `t · a_stride` (≥ k: a leading column block of a wider matrix). One thread: the
/// callers run blocks in parallel.
///
/// # Panics
/// When a slice is shorter than its shape needs.
#[allow(clippy::too_many_arguments)]
pub fn gemm_rows(
    m: usize,
    k: usize,
    n: usize,
    a: &[f32],
    a_stride: usize,
    w: &[f32],
    bias: Option<&[f32]>,
    out: &mut [f32],
) {
    assert!(a_stride >= k, "gemm: row stride {a_stride} < k = {k}");
    assert_eq!(w.len(), k * n, "gemm: w must be [{k}, {n}]");
    assert_eq!(out.len(), m * n, "gemm: out must be [{m}, {n}]");
    let (a, w) = (Mat::strided(a, m, k, a_stride), Mat::new(w, k, n));
    gemm(out, n, a, w, bias, false);
}

/// The elements an `[m, n]` output at row stride `out_rs` spans (m, n > 0); panics when `out`
/// is shorter.
fn check_out(out: &[f32], m: usize, n: usize, out_rs: usize) -> usize {
    let need = (m - 1) * out_rs + n;
    assert!(
        out.len() >= need,
        "gemm: out [{m} x {n}] at row stride {out_rs} needs {need} elements, has {}",
        out.len()
    );
    need
}

/// Column sums of a row-major `[rows, cols]` matrix, added to `acc` `[cols]`, rows in order.
pub fn add_column_sums(acc: &mut [f32], values: &[f32], cols: usize) {
    assert_eq!(acc.len(), cols, "column sums: acc must be [{cols}]");
    for row in values.chunks_exact(cols.max(1)) {
        for (a, &v) in acc.iter_mut().zip(row) {
            *a += v;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The plain triple loop over views.
    fn naive(a: Mat<'_>, b: Mat<'_>) -> Vec<f32> {
        let mut out = vec![0.0; a.rows * b.cols];
        for r in 0..a.rows {
            for c in 0..b.cols {
                out[r * b.cols + c] = (0..a.cols)
                    .map(|j| a.data[r * a.rs + j * a.cs] * b.data[j * b.rs + c * b.cs])
                    .sum();
            }
        }
        out
    }

    fn values(len: usize, seed: u32) -> Vec<f32> {
        (0..len)
            .map(|x| (((x as u32).wrapping_mul(2_654_435_761) ^ seed) % 1000) as f32 / 500.0 - 1.0)
            .collect()
    }

    #[test]
    fn products_of_transposed_and_strided_views_equal_the_triple_loop() {
        for (m, k, n) in [
            (1, 1, 1),
            (7, 5, 3),
            (33, 17, 48),
            (300, 9, 70),
            (5, 400, 6),
        ] {
            let a_store = values(m * k + 3 * m, 1);
            let b_store = values(k * n, 2);
            let bias = values(n, 3);
            // a as a strided block, and a as the transpose of a row-major [k, m].
            for a in [
                Mat::strided(&a_store, m, k, k + 3),
                Mat::new(&a_store[..m * k], k, m).t(),
            ] {
                for b in [Mat::new(&b_store, k, n), Mat::new(&b_store, n, k).t()] {
                    let want = naive(a, b);
                    for par in [false, true] {
                        let run = |out: &mut [f32], bias, acc| match par {
                            true => gemm_par(out, n, a, b, bias, acc),
                            false => gemm(out, n, a, b, bias, acc),
                        };
                        let mut out = vec![f32::NAN; m * n];
                        run(&mut out, Some(&bias), false);
                        for (t, (got, want)) in out.iter().zip(&want).enumerate() {
                            let want = want + bias[t % n];
                            assert!((got - want).abs() < 1e-4, "[{m},{k},{n}] at {t}");
                        }
                        // Accumulating adds the product once more.
                        run(&mut out, None, true);
                        for (t, (got, want)) in out.iter().zip(&want).enumerate() {
                            let want = 2.0 * want + bias[t % n];
                            assert!((got - want).abs() < 1e-4, "[{m},{k},{n}] += at {t}");
                        }
                    }
                }
            }
        }
    }

    #[test]
    fn gemm_rows_equals_the_triple_loop_with_strides_and_bias() {
        for (m, k, n, stride) in [(1, 1, 1, 1), (7, 5, 3, 5), (130, 64, 9, 70)] {
            let a = values((m - 1) * stride + k, 1);
            let w = values(k * n, 2);
            let bias = values(n, 3);
            let want = naive(Mat::strided(&a, m, k, stride), Mat::new(&w, k, n));
            let mut out = vec![f32::NAN; m * n];
            gemm_rows(m, k, n, &a, stride, &w, Some(&bias), &mut out);
            for (t, (got, want)) in out.iter().zip(&want).enumerate() {
                assert!(
                    (got - (want + bias[t % n])).abs() < 1e-4,
                    "[{m},{k},{n}] at {t}"
                );
            }
            gemm_rows(m, k, n, &a, stride, &w, None, &mut out);
            for (got, want) in out.iter().zip(&want) {
                assert!((got - want).abs() < 1e-4);
            }
        }
    }

    #[test]
    fn a_strided_output_keeps_the_columns_between_its_rows() {
        let (m, k, n, rs) = (130, 4, 3, 5);
        let a = values(m * k, 4);
        let b = values(k * n, 5);
        let mut out = vec![7.0; (m - 1) * rs + n];
        gemm_par(
            &mut out,
            rs,
            Mat::new(&a, m, k),
            Mat::new(&b, k, n),
            None,
            false,
        );
        let want = naive(Mat::new(&a, m, k), Mat::new(&b, k, n));
        for r in 0..m {
            for c in 0..rs {
                let got = out.get(r * rs + c).copied();
                match c < n {
                    true => assert!((got.unwrap() - want[r * n + c]).abs() < 1e-4),
                    false => assert!(got.is_none_or(|v| v == 7.0), "row {r} col {c}"),
                }
            }
        }
    }

    #[test]
    #[should_panic(expected = "gemm: b")]
    fn a_short_operand_is_named() {
        let mut out = vec![0.0; 4];
        gemm(
            &mut out,
            2,
            Mat::new(&[1.0; 4], 2, 2),
            Mat::new(&[1.0; 3], 2, 2),
            None,
            false,
        );
    }
}
