//! The kernels under the MLP's passes: products of strided views (transposes
//! without copies), the fused bias-and-activation, the activation's derivative,
//! and a vectorisable dot product. Pure functions on slices and views.

use super::Activation;
use nalgebra::{DMatrix, DMatrixView, Dyn};

/// Reshapes a cache matrix only when its shape changed, so a warm step allocates nothing.
#[inline]
pub(super) fn ensure_shape(m: &mut DMatrix<f32>, r: usize, c: usize) {
    if m.shape() != (r, c) {
        *m = DMatrix::zeros(r, c);
    }
}

/// Transposed view of a column-major matrix (swapped strides, no copy): `gemm` hands the
/// strides to `matrixmultiply::sgemm`, so Aᵀ B costs the same as A B.
#[inline]
pub(super) fn transposed(m: &DMatrix<f32>) -> DMatrixView<'_, f32, Dyn, Dyn> {
    let (r, c) = m.shape();
    DMatrixView::from_slice_with_strides(m.as_slice(), c, r, r, 1)
}

/// `z ← f(z + b)` column by column. The activation is matched once, outside
/// the loops, so each arm is a plain loop the compiler vectorises (a match per
/// element kept the batched forward scalar: 17 % of an update's time).
pub(super) fn bias_act(z: &mut [f32], b: &[f32], act: Activation) {
    let rows = b.len();
    match act {
        Activation::Relu => {
            for col in z.chunks_exact_mut(rows) {
                for (v, &bi) in col.iter_mut().zip(b) {
                    *v = (*v + bi).max(0.0);
                }
            }
        }
        Activation::Tanh => {
            for col in z.chunks_exact_mut(rows) {
                for (v, &bi) in col.iter_mut().zip(b) {
                    *v = (*v + bi).tanh();
                }
            }
        }
        Activation::Identity => {
            for col in z.chunks_exact_mut(rows) {
                for (v, &bi) in col.iter_mut().zip(b) {
                    *v += bi;
                }
            }
        }
    }
}

/// `δ ← δ ⊙ f'(y)`, the activation matched once (see [`bias_act`]).
pub(super) fn act_grad(delta: &mut [f32], y: &[f32], act: Activation) {
    match act {
        Activation::Relu => {
            for (d, &yv) in delta.iter_mut().zip(y) {
                *d = if yv > 0.0 { *d } else { 0.0 };
            }
        }
        Activation::Tanh => {
            for (d, &yv) in delta.iter_mut().zip(y) {
                *d *= 1.0 - yv * yv;
            }
        }
        Activation::Identity => {}
    }
}

/// Dot product with eight independent accumulators: a plain `.sum()` of f32
/// must add in order, which keeps it scalar; lanes let it vectorise.
#[inline]
fn dot(a: &[f32], b: &[f32]) -> f32 {
    let n = a.len().min(b.len());
    let (a, b) = (&a[..n], &b[..n]);
    let mut acc = [0f32; 8];
    let (ac, bc) = (a.chunks_exact(8), b.chunks_exact(8));
    let (ar, br) = (ac.remainder(), bc.remainder());
    for (x, y) in ac.zip(bc) {
        for l in 0..8 {
            acc[l] += x[l] * y[l];
        }
    }
    let tail: f32 = ar.iter().zip(br).map(|(x, y)| x * y).sum();
    acc.iter().sum::<f32>() + tail
}

/// `out = a · b` for operands that may be strided views. Large products go to
/// `matrixmultiply` through nalgebra's `gemm`; when any dimension is ≤ 5 nalgebra falls back
/// to a column-slice path that mishandles non-unit row strides (debug UB check fires), so
/// those small products are done here with plain loops.
pub(super) fn mul_views(
    out: &mut DMatrix<f32>,
    a: &DMatrixView<'_, f32, Dyn, Dyn>,
    b: &DMatrixView<'_, f32, Dyn, Dyn>,
) {
    const SMALL: usize = 5;
    let (m, k) = a.shape();
    let n = b.ncols();
    if m > SMALL && n > SMALL && k > SMALL {
        out.gemm(1.0, a, b, 0.0);
        return;
    }
    // Small products: index the underlying column-major storage directly so the inner
    // loop is contiguous (dot form when both operands are contiguous along k, axpy form
    // along the rows of `out` otherwise).
    let ((ars, acs), (brs, bcs)) = (a.strides(), b.strides());
    let (ad, bd) = (view_data(a), view_data(b));
    let o = out.as_mut_slice();
    if acs == 1 && brs == 1 {
        for j in 0..n {
            let bj = &bd[j * bcs..j * bcs + k];
            for i in 0..m {
                let ai = &ad[i * ars..i * ars + k];
                o[i + j * m] = dot(ai, bj);
            }
        }
    } else if m == 1 && bcs == 1 {
        // A row vector times a row-contiguous (transposed) matrix, e.g. dW of a
        // width-1 output layer: accumulate whole rows of b, contiguous.
        o.fill(0.0);
        for p in 0..k {
            let ap = ad[p * acs];
            let brow = &bd[p * brs..p * brs + n];
            for (oj, &bv) in o.iter_mut().zip(brow) {
                *oj += ap * bv;
            }
        }
    } else {
        o.fill(0.0);
        for j in 0..n {
            let oj = &mut o[j * m..(j + 1) * m];
            for p in 0..k {
                let bpj = bd[p * brs + j * bcs];
                if ars == 1 {
                    let acol = &ad[p * acs..p * acs + m];
                    for (oi, &ai) in oj.iter_mut().zip(acol) {
                        *oi += ai * bpj;
                    }
                } else {
                    for (i, oi) in oj.iter_mut().enumerate() {
                        *oi += ad[i * ars + p * acs] * bpj;
                    }
                }
            }
        }
    }
}

/// The storage slice a view indexes into (all elements reachable through its strides).
fn view_data<'a>(v: &DMatrixView<'a, f32, Dyn, Dyn>) -> &'a [f32] {
    let (r, c) = v.shape();
    let (rs, cs) = v.strides();
    let len = if r == 0 || c == 0 {
        0
    } else {
        (r - 1) * rs + (c - 1) * cs + 1
    };
    // SAFETY: the view was built by `view`/`transposed` from a whole matrix slice, and
    // `len` is exactly the extent its strides address, so this is in bounds and borrowed
    // for the view's lifetime.
    unsafe { std::slice::from_raw_parts(v.as_ptr(), len) }
}

/// Plain (unit row stride) view of a matrix, to pair with [`transposed`] in [`mul_views`].
#[inline]
pub(super) fn view(m: &DMatrix<f32>) -> DMatrixView<'_, f32, Dyn, Dyn> {
    let (r, c) = m.shape();
    DMatrixView::from_slice_with_strides(m.as_slice(), r, c, 1, r)
}
