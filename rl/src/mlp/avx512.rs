//! The MLP's products on AVX-512, without packing. The layers are small (a
//! 60 × 60 weight matrix, 256 samples): a general GEMM copies both operands
//! into panels on every call, and on these shapes that copying costs as much
//! as the arithmetic. Here the left operand is read in place, a column at a
//! time (a weight matrix is column-major, so its columns are contiguous and
//! stay in L1), and each element of the right operand is broadcast from
//! wherever its strides put it, so `W X`, `δ Xᵀ` (a transposed view) and
//! `Wᵀ δ` (from a transposed copy of `W`) all go through one kernel.
//!
//! A tile of C is up to 64 rows (four 16-lane registers, the last masked) by
//! [`NR`] columns: 24 accumulators, four registers of A and a broadcast fit
//! the 32 vector registers. Only called where `avx512f` was detected.

#![allow(unsafe_op_in_unsafe_fn)]

use std::arch::x86_64::*;

/// Columns of C per tile.
const NR: usize = 6;
/// Lanes per register.
const L: usize = 16;

/// A strided read-only matrix: element (i, j) at `ptr + i·rs + j·cs`.
#[derive(Clone, Copy)]
pub(super) struct Strided {
    pub ptr: *const f32,
    pub rs: usize,
    pub cs: usize,
}

/// What is done to each element of C before it is stored: a layer's bias
/// (one per row) added, then its ReLU. Fused here, the forward pass never
/// reads its output back for them.
#[derive(Clone, Copy)]
pub(super) struct Epilogue {
    /// m biases, or null.
    pub bias: *const f32,
    pub relu: bool,
}

impl Epilogue {
    pub const NONE: Epilogue = Epilogue {
        bias: std::ptr::null(),
        relu: false,
    };
}

/// `c (m × n, column-major, leading dimension m) = epi(a · b)`, with `a`
/// (m × k) column-contiguous (`a.rs == 1`) and `b` (k × n) of any strides.
///
/// # Safety
/// `avx512f` must be available; `a`, `b` must address m × k and k × n valid
/// elements through their strides, `c` must hold m × n, and a bias m elements.
#[target_feature(enable = "avx512f")]
pub(super) unsafe fn gemm(
    m: usize,
    n: usize,
    k: usize,
    a: Strided,
    b: Strided,
    c: *mut f32,
    epi: Epilogue,
) {
    debug_assert_eq!(a.rs, 1);
    let mut i0 = 0;
    while i0 < m {
        let rows = (m - i0).min(4 * L);
        let rv = rows.div_ceil(L);
        let last = rows - (rv - 1) * L;
        let mask: __mmask16 = if last == L {
            0xffff
        } else {
            (1u16 << last) - 1
        };
        let ab = Strided {
            ptr: a.ptr.add(i0),
            ..a
        };
        let cb = c.add(i0);
        let eb = Epilogue {
            bias: if epi.bias.is_null() {
                epi.bias
            } else {
                epi.bias.add(i0)
            },
            ..epi
        };
        let mut j0 = 0;
        while j0 < n {
            let cols = (n - j0).min(NR);
            let bj = Strided {
                ptr: b.ptr.add(j0 * b.cs),
                ..b
            };
            let cj = cb.add(j0 * m);
            match (rv, cols) {
                (4, NR) => tile::<4, NR>(k, ab, bj, cj, m, mask, eb),
                (3, NR) => tile::<3, NR>(k, ab, bj, cj, m, mask, eb),
                (2, NR) => tile::<2, NR>(k, ab, bj, cj, m, mask, eb),
                (1, NR) => tile::<1, NR>(k, ab, bj, cj, m, mask, eb),
                (r, c) => tile_dyn(r, c, k, ab, bj, cj, m, mask, eb),
            }
            j0 += cols;
        }
        i0 += rows;
    }
}

/// Column tails: fewer than [`NR`] columns, one to four row registers.
#[target_feature(enable = "avx512f")]
#[allow(clippy::too_many_arguments)]
unsafe fn tile_dyn(
    rv: usize,
    cols: usize,
    k: usize,
    a: Strided,
    b: Strided,
    c: *mut f32,
    ldc: usize,
    mask: __mmask16,
    epi: Epilogue,
) {
    macro_rules! by_cols {
        ($r:literal) => {
            match cols {
                1 => tile::<$r, 1>(k, a, b, c, ldc, mask, epi),
                2 => tile::<$r, 2>(k, a, b, c, ldc, mask, epi),
                3 => tile::<$r, 3>(k, a, b, c, ldc, mask, epi),
                4 => tile::<$r, 4>(k, a, b, c, ldc, mask, epi),
                _ => tile::<$r, 5>(k, a, b, c, ldc, mask, epi),
            }
        };
    }
    match rv {
        1 => by_cols!(1),
        2 => by_cols!(2),
        3 => by_cols!(3),
        _ => by_cols!(4),
    }
}

/// One tile: `RV` row registers (the last under `mask`) by `C` columns,
/// accumulated over all of k from the bias (or zero), then stored.
#[target_feature(enable = "avx512f")]
#[inline]
unsafe fn tile<const RV: usize, const C: usize>(
    k: usize,
    a: Strided,
    b: Strided,
    c: *mut f32,
    ldc: usize,
    mask: __mmask16,
    epi: Epilogue,
) {
    let mut init = [_mm512_setzero_ps(); RV];
    if !epi.bias.is_null() {
        for (r, v) in init.iter_mut().enumerate() {
            *v = if r + 1 == RV {
                _mm512_maskz_loadu_ps(mask, epi.bias.add(r * L))
            } else {
                _mm512_loadu_ps(epi.bias.add(r * L))
            };
        }
    }
    let mut acc = [init; C];
    for p in 0..k {
        let ap = a.ptr.add(p * a.cs);
        let mut av = [_mm512_setzero_ps(); RV];
        for (r, v) in av.iter_mut().enumerate() {
            *v = if r + 1 == RV {
                _mm512_maskz_loadu_ps(mask, ap.add(r * L))
            } else {
                _mm512_loadu_ps(ap.add(r * L))
            };
        }
        let bp = b.ptr.add(p * b.rs);
        for (j, col) in acc.iter_mut().enumerate() {
            let bv = _mm512_set1_ps(*bp.add(j * b.cs));
            for (s, &x) in col.iter_mut().zip(&av) {
                *s = _mm512_fmadd_ps(x, bv, *s);
            }
        }
    }
    let zero = _mm512_setzero_ps();
    for (j, col) in acc.iter().enumerate() {
        let cp = c.add(j * ldc);
        for (r, &s) in col.iter().enumerate() {
            let v = if epi.relu { _mm512_max_ps(s, zero) } else { s };
            if r + 1 == RV {
                _mm512_mask_storeu_ps(cp.add(r * L), mask, v);
            } else {
                _mm512_storeu_ps(cp.add(r * L), v);
            }
        }
    }
}
