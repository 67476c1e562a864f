//! The kernels under the MLP's passes: products of strided views (transposes
//! without copies), the fused bias-and-activation, the activation's derivative,
//! and a vectorisable dot product. Pure functions on slices and views.

use super::Activation;
use crate::simd::wide;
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

wide!(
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
                        *v = tanh_approx(*v + bi);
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
);

wide!(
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
);

wide!(
    /// `db ← Σ_columns δ`: the bias gradient, δ column-major with `db.len()` rows.
    pub(super) fn col_sums(delta: &[f32], db: &mut [f32]) {
        db.fill(0.0);
        for col in delta.chunks_exact(db.len()) {
            for (s, &d) in db.iter_mut().zip(col) {
                *s += d;
            }
        }
    }
);

wide!(
    /// `t ← (1 − ε) t + ε e`, element by element.
    pub(super) fn lerp(t: &mut [f32], e: &[f32], eps: f32) {
        for (tp, &ep) in t.iter_mut().zip(e) {
            *tp = (1.0 - eps) * *tp + eps * ep;
        }
    }
);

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
    if !mul_wide(out, a, b, None) {
        mul_portable(out, a, b);
    }
}

/// A layer's forward: `out = f(w x + b)`, the bias and a ReLU fused into the
/// AVX-512 kernel's stores where it runs.
pub(super) fn layer_forward(
    out: &mut DMatrix<f32>,
    w: &DMatrix<f32>,
    x: &DMatrix<f32>,
    bias: &[f32],
    act: Activation,
) {
    if mul_wide(out, &view(w), &view(x), Some((bias, act))) {
        if act == Activation::Tanh {
            tanh_all(out.as_mut_slice());
        }
    } else {
        mul_portable(out, &view(w), &view(x));
        bias_act(out.as_mut_slice(), bias, act);
    }
}

wide!(
    /// `z ← tanh z` in a form the compiler vectorises (libm's `tanhf` is a
    /// call per element); see [`tanh_approx`].
    fn tanh_all(z: &mut [f32]) {
        for v in z.iter_mut() {
            *v = tanh_approx(*v);
        }
    }
);

/// tanh as Cephes' `tanhf` computes it, branch-free: an odd polynomial below
/// |x| = 0.625, `1 − 2/(e^{2|x|} + 1)` above, within 1e-6 of libm's (tested).
/// Training uses it; the robot's single-sample forward keeps libm's.
#[inline(always)]
pub(super) fn tanh_approx(x: f32) -> f32 {
    let a = x.abs();
    let z = x * x;
    let small =
        ((((-5.704_988_7e-3 * z + 2.063_909e-2) * z - 5.373_971_6e-2) * z + 1.333_144_2e-1) * z
            - 3.333_328e-1)
            * z
            * x
            + x;
    let large = (1.0 - 2.0 / (exp_approx(2.0 * a) + 1.0)).copysign(x);
    let t = if a < 0.625 { small } else { large };
    if x.is_nan() {
        x
    } else {
        t
    }
}

/// e^x as Cephes' `expf`: x = n ln 2 + r, |r| ≤ ln 2 / 2, a degree-6
/// polynomial in r, times 2ⁿ built in the exponent bits. x is clamped to
/// [−87.3, 88.3], where 2ⁿ stays a normal float.
#[inline(always)]
fn exp_approx(x: f32) -> f32 {
    let x = x.clamp(-87.3, 88.3);
    let n = (x * std::f32::consts::LOG2_E + 0.5).floor();
    let r = x - n * 0.693_359_4 - n * -2.121_944_4e-4;
    let p = ((((1.987_569_2e-4 * r + 1.398_199_9e-3) * r + 8.333_452e-3) * r + 4.166_579_6e-2) * r
        + 1.666_666_5e-1)
        * r
        + 5e-1;
    let y = p * r * r + r + 1.0;
    y * f32::from_bits(((n as i32 + 127) as u32) << 23)
}

/// The AVX-512 product, where it applies: a left operand of at least half a
/// register's rows, read down its columns (see `avx512`). With `bias_act`,
/// the bias is added and a ReLU applied (a tanh is the caller's). False if
/// it does not apply here.
fn mul_wide(
    out: &mut DMatrix<f32>,
    a: &DMatrixView<'_, f32, Dyn, Dyn>,
    b: &DMatrixView<'_, f32, Dyn, Dyn>,
    bias_act: Option<(&[f32], Activation)>,
) -> bool {
    let (m, k) = a.shape();
    let n = b.ncols();
    #[cfg(target_arch = "x86_64")]
    {
        let (ars, acs) = a.strides();
        let bias_ok = bias_act.is_none_or(|(bias, _)| bias.len() == m);
        if ars == 1 && m >= 8 && n > 0 && k > 0 && bias_ok && crate::simd::enabled() {
            let (brs, bcs) = b.strides();
            let (sa, sb) = (
                super::avx512::Strided {
                    ptr: a.as_ptr(),
                    rs: 1,
                    cs: acs,
                },
                super::avx512::Strided {
                    ptr: b.as_ptr(),
                    rs: brs,
                    cs: bcs,
                },
            );
            let epi = match bias_act {
                Some((bias, act)) => super::avx512::Epilogue {
                    bias: bias.as_ptr(),
                    relu: act == Activation::Relu,
                },
                None => super::avx512::Epilogue::NONE,
            };
            debug_assert_eq!(out.shape(), (m, n));
            // SAFETY: avx512f was detected; the views address m × k and k × n
            // elements of their matrices through these strides, `out` is m × n
            // and the bias m long.
            unsafe { super::avx512::gemm(m, n, k, sa, sb, out.as_mut_ptr(), epi) };
            return true;
        }
    }
    let _ = (m, n, k, bias_act);
    false
}

/// `out = a · b` without the AVX-512 kernel.
fn mul_portable(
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
    let ((ars, acs), (brs, bcs)) = (a.strides(), b.strides());
    let (ad, bd) = (view_data(a), view_data(b));
    mul_small(
        out.as_mut_slice(),
        [m, n, k],
        ad,
        [ars, acs],
        bd,
        [brs, bcs],
    );
}

wide!(
    /// Small products: index the underlying column-major storage directly so the inner
    /// loop is contiguous (dot form when both operands are contiguous along k, axpy form
    /// along the rows of `out` otherwise).
    fn mul_small(
        o: &mut [f32],
        mnk: [usize; 3],
        ad: &[f32],
        a_strides: [usize; 2],
        bd: &[f32],
        b_strides: [usize; 2],
    ) {
        let [m, n, k] = mnk;
        let ([ars, acs], [brs, bcs]) = (a_strides, b_strides);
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
);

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

/// `wt ← wᵀ`, reshaping `wt` only when needed.
pub(super) fn transpose_into(w: &DMatrix<f32>, wt: &mut DMatrix<f32>) {
    ensure_shape(wt, w.ncols(), w.nrows());
    w.transpose_to(wt);
}

/// Plain (unit row stride) view of a matrix, to pair with [`transposed`] in [`mul_views`].
#[inline]
pub(super) fn view(m: &DMatrix<f32>) -> DMatrixView<'_, f32, Dyn, Dyn> {
    let (r, c) = m.shape();
    DMatrixView::from_slice_with_strides(m.as_slice(), r, c, 1, r)
}
