//! Which code the learner's hot loops run: compiled for the build's baseline
//! (x86-64: SSE2, four lanes) or, where the processor has it, for AVX-512
//! (sixteen lanes), chosen once per call at run time so one binary serves
//! every node. [`wide!`] writes a loop once and gets both.

use std::cell::Cell;

thread_local! {
    static PORTABLE_ONLY: Cell<bool> = const { Cell::new(false) };
}

/// Use only the portable code (matrixmultiply and baseline loops), not the
/// AVX-512 paths, on this thread: for benchmarks that compare the two and
/// tests that check they agree (other threads, e.g. a learner training
/// meanwhile, keep their choice).
pub fn force_portable(on: bool) {
    PORTABLE_ONLY.with(|p| p.set(on));
}

/// Whether the AVX-512 paths run on this thread (detected, not switched off).
pub fn enabled() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        !PORTABLE_ONLY.with(Cell::get) && std::arch::is_x86_feature_detected!("avx512f")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// `wide!(vis fn name(args) { body })`: a function whose body is compiled
/// twice, for the baseline and with `avx512f` enabled, the latter taken when
/// [`enabled`]. The body must be safe code returning `()`; the compiler
/// vectorises it for whichever target it is compiled for.
macro_rules! wide {
    ($(#[$m:meta])* $vis:vis fn $name:ident($($a:ident: $t:ty),* $(,)?) $body:block) => {
        $(#[$m])*
        $vis fn $name($($a: $t),*) {
            #[inline(always)]
            fn imp($($a: $t),*) $body
            #[cfg(target_arch = "x86_64")]
            {
                #[target_feature(enable = "avx512f")]
                unsafe fn avx512($($a: $t),*) {
                    imp($($a),*)
                }
                if $crate::simd::enabled() {
                    // SAFETY: avx512f was detected at run time (`enabled`).
                    unsafe { avx512($($a),*) };
                    return;
                }
            }
            imp($($a),*)
        }
    };
}
pub(crate) use wide;
