//! Wider vectors for the Taylor-model kernels where the CPU has them,
//! chosen at run time: the binary stays portable (no CPU-specific flags
//! on any crate), and the tubes stay the same bits on every CPU.
//!
//! Why the bits cannot change: a kernel's AVX2 copy is the same Rust code
//! compiled with AVX2 enabled ([`dispatch!`]). Without fast-math, LLVM
//! neither reorders floating-point operations nor contracts `a * b + c`
//! into a fused multiply-add (FMA is not enabled), so the wider registers
//! only do the same operations, in the same order, on more lanes at a
//! time. Tested: `tm::poly::tests::kernels_are_the_same_bits_with_and_without_avx2`
//! and `tm::affine::tests::propagate_is_the_same_bits_with_and_without_avx2`
//! on random inputs; and the digests of all 16 tubes of the 4×4 build at
//! MODEL.md's guard are those of the build before these copies, and of
//! the whole crate built with `+avx2`.
//!
//! Measured (4×4 at MODEL.md's guard, `tm_split … all`, one flight at a
//! time, 3 alternating runs each): the whole crate compiled with `-C
//! target-feature=+avx2` takes 12% less CPU (4.49 → 3.94 s); these
//! copies of the products' and scans' loops, the coefficient sums and
//! scalings and the error generators' propagation take 6.5% less (4.20
//! s), and the flights' difference from the hover (`opening::delta_run`)
//! another 3%. The rest of that gain is spread thin (copies the compiler inlines
//! with wider moves, nalgebra's products elsewhere); a kernel is worth a
//! copy here only where its loops are a few percent of the build.

/// Does this CPU have AVX2 (cached by the standard library)?
#[cfg(target_arch = "x86_64")]
#[inline]
pub(crate) fn avx2() -> bool {
    std::arch::is_x86_feature_detected!("avx2")
}

/// `dispatch!(body(args…), body_avx2(args…))`: the second where the CPU
/// has AVX2, else the first. `body_avx2` is `body` inlined into an
/// `unsafe fn` with `#[target_feature(enable = "avx2")]` (unsafe: the
/// crate's `rust-version` predates safe functions with target features;
/// its one obligation is the CPU check made here).
macro_rules! dispatch {
    ($plain:expr, $avx2:expr) => {{
        #[cfg(target_arch = "x86_64")]
        {
            if $crate::simd::avx2() {
                // SAFETY: the CPU has AVX2 (checked just above), all that
                // the function's `target_feature` asks.
                return unsafe { $avx2 };
            }
        }
        $plain
    }};
}
pub(crate) use dispatch;
