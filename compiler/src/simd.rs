//! Wider vectors for the Taylor-model kernels where the CPU has them,
//! chosen at run time: the binary stays portable (no CPU-specific flags
//! on any crate), and the tubes stay the same bits on every CPU.
//!
//! Why the bits cannot change: a kernel's AVX2 copy is the same Rust code
//! compiled with AVX2 enabled ([`kernel!`]). Without fast-math, LLVM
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

/// `kernel! { fn name(args…) -> R => name_avx2, name_body; }` (or a
/// method, with `&self` first): defines `name`, which calls `name_avx2`
/// where the CPU has AVX2 and `name_body` elsewhere, and `name_avx2`,
/// `name_body` inlined into an `unsafe fn` with `#[target_feature(enable
/// = "avx2")]`. `name_body` is the caller's, `#[inline(always)]`, so that
/// both copies are compiled from it. (Unsafe: the crate's `rust-version`
/// predates safe functions with target features; the one obligation is
/// the CPU check `name` makes.)
macro_rules! kernel {
    ($(#[$m:meta])* $vis:vis fn $name:ident(&self $(, $a:ident: $t:ty)* $(,)?) $(-> $r:ty)?
        => $avx:ident, $body:ident;) => {
        $(#[$m])*
        $vis fn $name(&self $(, $a: $t)*) $(-> $r)? {
            $crate::simd::kernel!(@pick self.$body($($a),*), self.$avx($($a),*))
        }
        #[cfg(target_arch = "x86_64")]
        #[target_feature(enable = "avx2")]
        unsafe fn $avx(&self $(, $a: $t)*) $(-> $r)? {
            self.$body($($a),*)
        }
    };
    ($(#[$m:meta])* $vis:vis fn $name:ident($($a:ident: $t:ty),* $(,)?) $(-> $r:ty)?
        => $avx:ident, $body:ident;) => {
        $(#[$m])*
        $vis fn $name($($a: $t),*) $(-> $r)? {
            $crate::simd::kernel!(@pick $body($($a),*), $avx($($a),*))
        }
        #[cfg(target_arch = "x86_64")]
        #[target_feature(enable = "avx2")]
        unsafe fn $avx($($a: $t),*) $(-> $r)? {
            $body($($a),*)
        }
    };
    (@pick $plain:expr, $avx2:expr) => {{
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
pub(crate) use kernel;
