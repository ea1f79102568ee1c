//! Taylor models in the 9 normalised initial variables `ξ ∈ [-1, 1]^9` and
//! the normalised time of a step `τ ∈ [0, 1]`: a polynomial of degree ≤
//! [`DEG`] (= 3) in `ξ` and ≤ [`KT`] in `τ` with double coefficients, plus an interval
//! remainder (Makino & Berz, *Taylor models and other validated functional
//! inclusion methods*, Int. J. Pure Appl. Math. 4(4), 2003).
//!
//! Invariant (the *enclosure property*): a `Tm` `(p, I)` stands for a set of
//! functions `f` on the domain with `f(ξ, τ) - p(ξ, τ) ∈ I` for every
//! `(ξ, τ)`. Every operation returns a `Tm` enclosing the exact real result
//! of the operation applied to any functions enclosed by the operands:
//!
//! * products drop the monomials of `ξ`-degree above the model's order
//!   (≤ [`DEG`]) or `τ`-degree > [`KT`] and bound them with `|monomial| ≤ 1`
//!   on the domain (by products of coefficient norms per degree);
//! * every coefficient is computed in round-to-nearest and its rounding
//!   error, at most `γ_n Σ |terms|` (Higham, *Accuracy and Stability of
//!   Numerical Algorithms*, Thm 3.5/§3.1) with `n ≤ 32` terms, is swept into
//!   the remainder: the total is at most `ERR · |a|₁ |b|₁`;
//! * intrinsic functions (`sin`, `cos`, `sqrt`, `atan`, `1/x`) are composed
//!   by Taylor's theorem with the Lagrange remainder about the constant
//!   coefficient `x₀` to the model's order `n`: `f(x₀ + δ) =
//!   Σ_{k≤n} f^{(k)}(x₀)/k! δ^k + f^{(n+1)}(ζ)/(n+1)! δ^{n+1}` with `ζ`
//!   between `x₀` and `x₀ + δ`, hence `ζ ∈ range(x)`; the coefficients are
//!   enclosed in
//!   interval arithmetic, their midpoints used and their radii swept into
//!   the remainder (Makino & Berz 2003, §4).

// Indexed loops over parallel coefficient arrays read closest to the
// formulas; negated comparisons (`!(x < y)`) are deliberate: they fail
// closed on NaN.
#![allow(clippy::needless_range_loop, clippy::neg_cmp_op_on_partial_ord)]

use crate::interval::Iv;
use crate::scalar::Scalar;
use core::ops::{Add, AddAssign, Div, Mul, Neg, Sub, SubAssign};

/// Number of `ξ` variables.
pub const NX: usize = 9;
/// Highest total degree in `ξ` kept.
pub const DEG: usize = 3;
/// Number of `ξ`-monomials of degree ≤ [`DEG`]: `C(NX + DEG, DEG)`.
pub const NM: usize = binom(NX + DEG, DEG);
/// Highest power of `τ` kept.
pub const KT: usize = 3;
/// Coefficients per model.
pub const NC: usize = NM * (KT + 1);

const fn binom(n: usize, k: usize) -> usize {
    let mut r = 1;
    let mut i = 0;
    while i < k {
        r = r * (n - i) / (i + 1);
        i += 1;
    }
    r
}

/// Rounding-error factor of a coefficient (≥ γ_64 = 64u/(1-64u)): a
/// coefficient of a product is a sum of at most `NX + 1` pairs of
/// `ξ`-monomials times at most `KT + 1` pairs of `τ`-powers (≤ 40 terms).
const ERR: f64 = 1e-14;
/// Relative rounding error of a sum of ≤ 1000 non-negative doubles
/// (≥ γ_1000 ≈ 1.1e-13).
const SUM: f64 = 1e-12;
/// Absolute underflow allowance per operation.
const TINY: f64 = 1e-290;

/// The monomials of `ξ` in graded order: index 0 is `1`, `1 + i` is `ξ_i`,
/// then the quadratic monomials `ξ_i ξ_j` (`i ≤ j`, lexicographic), then
/// the cubic ones (`i ≤ j ≤ k`), and so on up to [`DEG`].
struct Tables {
    /// Exponent vector of each monomial.
    exps: Vec<[u8; NX]>,
    /// Total degree of each monomial.
    deg: [u8; NM],
    /// Are all exponents even (range `[0, 1]` on the domain)?
    even: [bool; NM],
    /// For each monomial `a`, the pairs `(b, a·b)` with `deg a + deg b ≤ DEG`.
    partners: Vec<Vec<(u16, u16)>>,
}

fn tables() -> &'static Tables {
    use std::collections::HashMap;
    use std::sync::OnceLock;
    static T: OnceLock<Tables> = OnceLock::new();
    T.get_or_init(|| {
        // Non-decreasing index sequences of each degree, lexicographic.
        let mut exps: Vec<[u8; NX]> = vec![[0; NX]];
        let mut seqs: Vec<Vec<usize>> = vec![vec![]];
        for _d in 1..=DEG {
            let mut next = Vec::new();
            for s in &seqs {
                let lo = s.last().copied().unwrap_or(0);
                for i in lo..NX {
                    let mut t = s.clone();
                    t.push(i);
                    next.push(t);
                }
            }
            for s in &next {
                let mut e = [0u8; NX];
                for &i in s {
                    e[i] += 1;
                }
                exps.push(e);
            }
            seqs = next;
        }
        assert_eq!(exps.len(), NM);
        let index: HashMap<[u8; NX], usize> =
            exps.iter().enumerate().map(|(m, e)| (*e, m)).collect();
        let mut deg = [0u8; NM];
        let mut even = [false; NM];
        for (m, e) in exps.iter().enumerate() {
            deg[m] = e.iter().sum();
            even[m] = e.iter().all(|x| x % 2 == 0);
        }
        let partners = (0..NM)
            .map(|a| {
                (0..NM)
                    .filter(|&b| (deg[a] + deg[b]) as usize <= DEG)
                    .map(|b| {
                        let mut e = exps[a];
                        for i in 0..NX {
                            e[i] += exps[b][i];
                        }
                        (b as u16, index[&e] as u16)
                    })
                    .collect()
            })
            .collect();
        Tables {
            exps,
            deg,
            even,
            partners,
        }
    })
}

// The intrinsics below have Taylor coefficients up to order 4.
const _: () = assert!(DEG >= 1 && DEG <= 3);

/// An enclosure of `x^n` (`x^0 = 1`).
fn ipow(x: Iv, n: usize) -> Iv {
    match n {
        0 => Iv::point(1.0),
        1 => x,
        _ if n.is_multiple_of(2) => ipow(x, n / 2).sqr(),
        _ => x * ipow(x, n - 1),
    }
}

/// Total `ξ`-degree of monomial `m`.
pub fn degree_of(m: usize) -> usize {
    tables().deg[m] as usize
}

/// Index of the monomial with exponents `e` (`None` if its degree exceeds
/// [`DEG`]).
pub fn monomial_index(e: &[u8; NX]) -> Option<usize> {
    tables().exps.iter().position(|x| x == e)
}

/// Hull of the Bernstein coefficients of `Σ_k c_k τ^k` (KT = 3) in f64,
/// without error margin (the caller adds it).
#[inline]
fn bernstein_f64(c: &[f64]) -> (f64, f64) {
    let third = 1.0 / 3.0;
    let b0 = c[0];
    let b1 = c[0] + c[1] * third;
    let b2 = c[0] + (c[1] + c[1] + c[2]) * third;
    let b3 = c[0] + c[1] + c[2] + c[3];
    (b0.min(b1).min(b2.min(b3)), b0.max(b1).max(b2.max(b3)))
}

/// Taylor coefficients `f^{(k)}(x)/k!` over `x ∈ X` of the intrinsics
/// ([`TmN::compose`] and [`Guess`]'s use the same).
fn fact(k: usize) -> Iv {
    // k! is an exact small integer.
    Iv::point((1..=k).map(|i| i as f64).product::<f64>())
}
fn sin_coef(k: usize, x: Iv) -> Iv {
    // sin^{(k)} = sin, cos, -sin, -cos, ... (period 4).
    let d = match k % 4 {
        0 => x.sin(),
        1 => x.cos(),
        2 => -x.sin(),
        _ => -x.cos(),
    };
    d / fact(k)
}
fn cos_coef(k: usize, x: Iv) -> Iv {
    let d = match k % 4 {
        0 => x.cos(),
        1 => -x.sin(),
        2 => -x.cos(),
        _ => x.sin(),
    };
    d / fact(k)
}
fn sqrt_coef(k: usize, x: Iv) -> Iv {
    // sqrt^{(k)}(x)/k! = C(1/2, k) x^{1/2 - k}, C(1/2, k) exact dyadics.
    const BIN: [f64; 5] = [1.0, 0.5, -0.125, 0.0625, -0.0390625];
    Iv::point(BIN[k]) * (x.sqrt() / ipow(x, k))
}
fn atan_coef(k: usize, x: Iv) -> Iv {
    // atan^{(k)}(x)/k!, q = 1 + x²: 1/q, -x/q², (3x² - 1)/(3q³),
    // x(1 - x²)/q⁴.
    let one = Iv::point(1.0);
    let q = one + x.sqr();
    match k {
        0 => x.atan(),
        1 => one / q,
        2 => -(x / q.sqr()),
        3 => (Iv::point(3.0) * x.sqr() - one) / (Iv::point(3.0) * q * q.sqr()),
        _ => x * (one - x.sqr()) / q.sqr().sqr(),
    }
}
fn recip_coef(k: usize, x: Iv) -> Iv {
    // (1/x)^{(k)}/k! = (-1)^k / x^{k+1}.
    let v = Iv::point(1.0) / ipow(x, k + 1);
    if k % 2 == 1 {
        -v
    } else {
        v
    }
}

#[inline]
fn up(x: f64) -> f64 {
    x.next_up()
}

crate::simd::kernel! {
    /// `Σ |x|` in eight interleaved partial sums (one chain of dependent
    /// additions would cost a cycle count of four per coefficient; these
    /// vectorise). Any order of summing `n` non-negative terms has relative
    /// error ≤ γ_{n−1} (Higham, Thm 3.5): the bounds built on it allow for that.
    #[inline]
    fn abs_sum(xs: &[f64]) -> f64 => abs_sum_avx2, abs_sum_body;
}

#[inline(always)]
fn abs_sum_body(xs: &[f64]) -> f64 {
    let mut lanes = [0.0f64; 8];
    let mut chunks = xs.chunks_exact(8);
    for ch in &mut chunks {
        for l in 0..8 {
            lanes[l] += ch[l].abs();
        }
    }
    for (l, x) in chunks.remainder().iter().enumerate() {
        lanes[l] += x.abs();
    }
    lanes.iter().sum()
}

crate::simd::kernel! {
    /// `x *= s` for every coefficient.
    #[inline]
    fn scale(xs: &mut [f64], s: f64) => scale_avx2, scale_body;
}

#[inline(always)]
fn scale_body(xs: &mut [f64], s: f64) {
    for x in xs.iter_mut() {
        *x *= s;
    }
}

crate::simd::kernel! {
    /// `x += a · y` coefficient by coefficient (`a` = ±1: exact products).
    #[inline]
    fn axpy(xs: &mut [f64], ys: &[f64], a: f64) => axpy_avx2, axpy_body;
}

#[inline(always)]
fn axpy_body(xs: &mut [f64], ys: &[f64], a: f64) {
    for (x, y) in xs.iter_mut().zip(ys) {
        *x += a * y;
    }
}

/// A Taylor model: coefficients `c[m * (KT+1) + k]` of `ξ^m τ^k` and an
/// interval remainder.
///
/// `d ≤ DEG` is the model's truncation order: its coefficients of `ξ`-degree
/// above `d` are zero, and operations on it keep only `ξ`-degree ≤ `d`
/// (the lower of the operands' orders). A lower order is cheaper and looser;
/// the engine uses it where only a low-order part of the result is used.
/// Since monomials are in graded order, the live coefficients of an order-`d`
/// model are a prefix of `c`, and loops stop there.
#[derive(Clone, Copy, Debug)]
pub struct TmN<const N: usize, const T: usize = { KT + 1 }> {
    pub c: [f64; N],
    pub r: Iv,
    pub d: u8,
}

/// The flow's Taylor models: order up to [`DEG`].
pub type Tm = TmN<NC>;
/// Coefficients of a model of order ≤ 2.
pub const NC2: usize = binom(NX + 2, 2) * (KT + 1);
/// Coefficients of a model of order 0: a function of `τ` alone.
pub const NC0: usize = KT + 1;
/// Models in `τ` alone (the reference's).
pub type Tm0 = TmN<NC0>;
/// Coefficients of a model of order ≤ 1.
pub const NC1: usize = binom(NX + 1, 1) * (KT + 1);
/// Models of order ≤ 2 (a quarter of the size of [`Tm`]): the Jacobian's,
/// whose `Dual` values are ten models each, so that size is most of their
/// cost.
pub type Tm2 = TmN<NC2>;
/// Coefficients of a model of order ≤ 1, 2 or 3 stored without `τ`
/// ([`TmN::folded`]).
pub const NF1: usize = binom(NX + 1, 1);
pub const NF2: usize = binom(NX + 2, 2);
pub const NF3: usize = NM;

#[inline]
const fn at<const T: usize>(m: usize, k: usize) -> usize {
    m * T + k
}

/// `DEG_START[d]..DEG_START[d + 1]`: the monomials of degree `d`, as a
/// table ([`binom`] loops with divisions, and [`nm`] is called at run
/// time by every product and scan).
const DEG_START: [usize; DEG + 2] = {
    let mut s = [0; DEG + 2];
    let mut d = 0;
    while d <= DEG {
        s[d + 1] = binom(NX + d, d);
        d += 1;
    }
    s
};

/// Number of monomials of degree ≤ d: in graded order they are a prefix.
#[inline]
const fn nm(d: u8) -> usize {
    if d as usize <= DEG {
        DEG_START[d as usize + 1]
    } else {
        binom(NX + d as usize, d as usize)
    }
}

impl<const N: usize, const T: usize> TmN<N, T> {
    /// Monomials stored: a prefix of the graded order.
    const NMON: usize = N / T;
    /// Highest order the storage holds.
    const DMAX: u8 = {
        let mut d = 0u8;
        while (d as usize) < DEG && nm(d + 1) * T <= N {
            d += 1;
        }
        assert!(nm(d) * T == N, "storage is not a whole order");
        d
    };

    /// The highest order this storage holds.
    pub const fn max_order() -> u8 {
        Self::DMAX
    }

    pub fn zero() -> Self {
        TmN {
            c: [0.0; N],
            r: Iv::point(0.0),
            d: Self::DMAX,
        }
    }

    /// The same functions in storage of `M` coefficients, at order
    /// `min(d, self.d, max order of M)` (higher terms into the remainder).
    pub fn narrow<const M: usize>(&self, d: usize) -> TmN<M, T> {
        // (As `truncated` then copied, without the intermediate copy; the
        // higher terms' range only if there are any, as `truncated`.)
        let d = d.min(TmN::<M, T>::DMAX as usize).min(self.d as usize);
        let mut out = TmN::<M, T>::zero();
        let n = nm(d as u8) * T;
        out.c[..n].copy_from_slice(&self.c[..n]);
        out.r = self.r;
        out.d = d as u8;
        if self.c[n..nm(self.d) * T].iter().any(|&x| x != 0.0) {
            out.r = out.r + self.above_order(d);
        }
        out
    }

    /// The same functions as a model of order `min(d, self.d)`: the terms of
    /// higher `ξ`-degree are bounded over the domain (as in
    /// [`Self::poly_range`]) and moved into the remainder.
    pub fn truncated(&self, d: usize) -> Self {
        let d = d.min(self.d as usize);
        let mut out = *self;
        out.d = d as u8;
        let (a, b) = (nm(d as u8) * T, nm(self.d) * T);
        if self.c[a..b].iter().any(|&x| x != 0.0) {
            out.r = out.r + self.above_order(d);
            out.c[a..b].fill(0.0);
        }
        out
    }

    /// The same functions as a model constant in `τ`: each row's
    /// polynomial in `τ` replaced by its value at `τ = 1/2`, and its
    /// deviation from that value over `τ ∈ [0, 1]` (`|τ^k − 2^{−k}| ≤ 1 −
    /// 2^{−k}`, `|ξ^m| ≤ 1`) moved into the remainder. For what holds over
    /// a whole step whatever `τ` (the error propagation's Jacobian), whose
    /// products then have no `τ`-convolution.
    pub fn tau_folded(&self) -> Self {
        let mut out = *self;
        let bound = self.fold_rows(nm(self.d), |m, v| {
            out.c[at::<T>(m, 0)] = v;
            out.c[at::<T>(m, 1)..at::<T>(m, 0) + T].fill(0.0);
        });
        out.r = self.r + Iv::sym(bound);
        out
    }

    /// `self.narrow::<_>(d).tau_folded()` stored without `τ` (the same
    /// coefficients and remainder, bit for bit): a quarter of the storage,
    /// so that the products, copies and scans of what holds over a whole
    /// step (the error propagation's Jacobian, `delta`'s forcing) touch
    /// only the coefficients there are.
    pub fn folded<const M: usize>(&self, d: usize) -> TmN<M, 1> {
        let d = d.min(TmN::<M, 1>::DMAX as usize).min(self.d as usize);
        let mut out = TmN::<M, 1>::zero();
        out.d = d as u8;
        // `narrow`'s remainder, then `tau_folded`'s on the rows kept.
        let n = nm(d as u8) * T;
        out.r = self.r;
        if self.c[n..nm(self.d) * T].iter().any(|&x| x != 0.0) {
            out.r = out.r + self.above_order(d);
        }
        for m in 0..nm(d as u8) {
            out.c[m] = self.c[at::<T>(m, 0)];
        }
        let bound = self.fold_rows(nm(d as u8), |m, v| out.c[m] = v);
        out.r = out.r + Iv::sym(bound);
        out
    }

    /// The folding of [`Self::tau_folded`] on the first `rows` rows: each
    /// row with a power of `τ` gets its value at `τ = 1/2` (`put(m, v)`);
    /// returns the bound on the deviations from those values and on their
    /// rounding.
    fn fold_rows(&self, rows: usize, mut put: impl FnMut(usize, f64)) -> f64 {
        const _: () = assert!(KT == 3);
        const { assert!(T == KT + 1, "a model in τ") };
        // (The scalings by 2^{-k} are exact; TINY covers underflow.)
        let mut dev = 0.0f64;
        let mut terms = 0.0f64;
        for m in 0..rows {
            let c = self.row(m);
            if c[1] == 0.0 && c[2] == 0.0 && c[3] == 0.0 {
                continue;
            }
            put(m, c[0] + 0.5 * c[1] + 0.25 * c[2] + 0.125 * c[3]);
            terms += c[0].abs() + 0.5 * c[1].abs() + 0.25 * c[2].abs() + 0.125 * c[3].abs();
            dev += 0.5 * c[1].abs() + 0.75 * c[2].abs() + 0.875 * c[3].abs();
        }
        // Each new coefficient is a sum of four terms (relative error ≤
        // γ_3 ≤ ERR of their magnitudes); `dev` and `terms` are sums of
        // non-negative terms with one rounded product each (≤ SUM).
        up(up(dev * (1.0 + SUM)) + up(terms * (1.0 + SUM) * ERR)) + TINY
    }

    /// The range of the terms of `ξ`-degree above `d` (0 if none): the
    /// [`Self::poly_range`] of those rows alone.
    pub fn above_order(&self, d: usize) -> Iv {
        let d = d.min(self.d as usize);
        if self.c[nm(d as u8) * T..nm(self.d) * T]
            .iter()
            .all(|&x| x == 0.0)
        {
            return Iv::point(0.0);
        }
        self.scan_rows(nm(d as u8)..nm(self.d), true).3
    }

    /// The range of the model without its constant and linear
    /// coefficients at `τ⁰` (what `AffM::from_tms` bounds as the rest):
    /// the same bits as those coefficients zeroed and [`Self::range`]
    /// taken (a zero row adds nothing to a scan), without copying the
    /// model for a model without `τ` (81 per Jacobian).
    pub fn range_above_linear(&self) -> Iv {
        if T == 1 {
            let n = nm(self.d);
            self.scan_rows(nm(1).min(n)..n, true).3 + self.r
        } else {
            let mut t = *self;
            for m in 0..nm(1) {
                t.set_coef(m, 0, 0.0);
            }
            t.range()
        }
    }

    /// The exact constant `x`.
    pub fn constant(x: f64) -> Self {
        let mut t = Self::zero();
        t.c[0] = x;
        t
    }
    /// A model enclosing every value of the interval.
    pub fn from_iv(x: Iv) -> Self {
        let m = x.mid();
        let mut t = Self::constant(m);
        t.r = x - Iv::point(m);
        t
    }
    /// `c0 + c1 ξ_i` exactly.
    pub fn xi(i: usize, c0: f64, c1: f64) -> Self {
        let mut t = Self::constant(c0);
        t.c[at::<T>(1 + i, 0)] = c1;
        t
    }
    /// `c0 + c1 τ` exactly.
    pub fn tau(c0: f64, c1: f64) -> Self {
        const { assert!(T == KT + 1, "a model in τ") };
        let mut t = Self::constant(c0);
        t.c[at::<T>(0, 1)] = c1;
        t
    }
    /// The coefficients of `ξ^m` by power of `τ` (zero above the
    /// storage's: a model stored without `τ` is constant in it).
    #[inline]
    fn row(&self, m: usize) -> [f64; KT + 1] {
        core::array::from_fn(|k| if k < T { self.c[at::<T>(m, k)] } else { 0.0 })
    }
    pub fn coef(&self, m: usize, k: usize) -> f64 {
        self.c[at::<T>(m, k)]
    }
    pub fn set_coef(&mut self, m: usize, k: usize, v: f64) {
        self.c[at::<T>(m, k)] = v;
    }

    /// The polynomial part at a point (f64, not rigorous: for tests and
    /// diagnostics).
    pub fn eval(&self, xi: &[f64; NX], tau: f64) -> f64 {
        let tb = tables();
        let mut s = 0.0;
        for m in 0..Self::NMON {
            let mut ct = 0.0;
            for k in (0..T).rev() {
                ct = ct * tau + self.c[at::<T>(m, k)];
            }
            let mono: f64 = (0..NX).map(|i| xi[i].powi(tb.exps[m][i] as i32)).product();
            s += ct * mono;
        }
        s
    }

    /// Enclosure of the polynomial part over the domain (remainder excluded).
    ///
    /// For each `ξ`-monomial the coefficient `c(τ) = Σ_k c_k τ^k` is bounded
    /// over `τ ∈ [0, 1]` by its Bernstein coefficients (the range of a
    /// polynomial on `[0, 1]` lies in the hull of its Bernstein coefficients;
    /// e.g. Farouki & Rajan, CAGD 1987), computed in interval arithmetic;
    /// then `ξ^m c(τ)` lies in `c(τ)·[0, 1]` (constant or square) or in
    /// `±max|c(τ)|`.
    pub fn poly_range(&self) -> Iv {
        self.scan(true).3
    }

    /// Encloses `Σ_j a_j P_j − b` over the models' domain (`P_j = ps[j]`,
    /// doubles `a_j`, an interval `b`): the combination's coefficients in
    /// one pass, then its range. Why not the models' own sums and scalings:
    /// each of those copies and rescans a whole model, 81 of them per
    /// restart image (`tm::frame`); here each coefficient is one dot
    /// product of ≤ 9 terms, whose rounding is at most `γ_9 Σ_j |a_j|
    /// |P_j(m)|` (Higham, *Accuracy and Stability of Numerical
    /// Algorithms*, Thm 3.5), so with `|monomial| ≤ 1` the value's is at
    /// most `ERR Σ_j |a_j| Σ_m |P_j(m)|` (`ERR ≥ γ_11`; the sum itself,
    /// ≤ 9·880 terms, rounded up by `SUM`). The remainders combine in
    /// interval arithmetic.
    pub fn combination_range(ps: &[Self; 9], a: &[f64; 9], b: Iv) -> Iv {
        let mut out = Self::zero();
        out.d = 0;
        let mut l1 = 0.0f64;
        let mut rem = Iv::point(0.0);
        for j in 0..9 {
            if a[j] == 0.0 {
                continue;
            }
            let p = &ps[j];
            out.d = out.d.max(p.d);
            let live = p.live();
            axpy(&mut out.c[..live.len()], live, a[j]);
            l1 += a[j].abs() * abs_sum(live);
            rem = rem + Iv::point(a[j]) * p.r;
        }
        let round = up(up(l1 * (1.0 + SUM)) * ERR) + TINY;
        out.poly_range() + rem + Iv::sym(round) - b
    }

    /// One pass over the live coefficients: `Σ_{deg_ξ = d} |c|` for
    /// `d = 0..=DEG`, `Σ_m |c_{m,k}|` per τ power (both rounded up), which
    /// `ξ`-monomial rows are not all zero, and (if `range`) the
    /// [`Self::poly_range`] enclosure (otherwise `ENTIRE`).
    ///
    /// Range: in f64 with explicit error margins (cheaper than `Iv` ops):
    /// each Bernstein coefficient is a sum of ≤ 4 terms with one rounded
    /// division, error ≤ 4u Σ_k |c_k| ≤ ERR Σ_k |c_k|; the final sums have
    /// ≤ NM = 220 terms, error ≤ γ_220 Σ |terms| < SUM Σ |terms|.
    fn scan(&self, range: bool) -> ([f64; DEG + 1], [f64; KT + 1], [bool; NM], Iv) {
        self.scan_rows(0..nm(self.d), range)
    }

    crate::simd::kernel! {
        /// [`Self::scan`] of the monomial rows `rows` alone (the others as if
        /// zero).
        fn scan_rows(&self, rows: core::ops::Range<usize>, range: bool) -> Scan
            => scan_rows_avx2, scan_rows_body;
    }

    #[inline(always)]
    fn scan_rows_body(&self, rows: core::ops::Range<usize>, range: bool) -> Scan {
        let tb = tables();
        let mut nd = [0.0f64; DEG + 1];
        let mut nt = [0.0f64; KT + 1];
        let mut nz = [false; NM];
        let (mut lo, mut hi, mut mag) = (0.0f64, 0.0f64, 0.0f64);
        for m in rows {
            let cs: [f64; KT + 1] = self.row(m);
            let ab = cs.map(f64::abs);
            let row = ab[0] + ab[1] + ab[2] + ab[3];
            if row == 0.0 {
                continue;
            }
            for k in 0..=KT {
                nt[k] += ab[k];
            }
            nd[tb.deg[m] as usize] += row;
            nz[m] = true;
            if !range {
                continue;
            }
            let (blo, bhi) = if cs[1] == 0.0 && cs[2] == 0.0 && cs[3] == 0.0 {
                (cs[0], cs[0])
            } else {
                let (blo, bhi) = bernstein_f64(&cs);
                let e = ERR * row;
                (blo - e, bhi + e)
            };
            let (l, h) = if m == 0 {
                (blo, bhi)
            } else if tb.even[m] {
                (blo.min(0.0), bhi.max(0.0))
            } else {
                let a = blo.abs().max(bhi.abs());
                (-a, a)
            };
            lo += l;
            hi += h;
            mag += l.abs() + h.abs();
        }
        // A coefficient that is not finite leaves no range: its row's
        // bounds can come out as zeros (`f64::min` and `max` drop a NaN),
        // but its norm cannot, and a range built without it would not
        // hold the model.
        let rg = if range && nd.iter().all(|x| x.is_finite()) {
            let e = SUM * mag + TINY;
            Iv::new((lo - e).next_down(), (hi + e).next_up())
        } else {
            Iv::ENTIRE
        };
        // Sums of ≤ NC = 880 non-negative terms: relative error ≤ γ_880 < SUM.
        (
            nd.map(|x| up(x * (1.0 + SUM))),
            nt.map(|x| up(x * (1.0 + SUM))),
            nz,
            rg,
        )
    }

    /// Enclosure of the model over the domain.
    pub fn range(&self) -> Iv {
        self.poly_range() + self.r
    }

    pub fn is_finite(&self) -> bool {
        self.r.is_finite() && self.c.iter().all(|x| x.is_finite())
    }

    /// Value at `τ = 1` (a model in `ξ` only, stored with `k = 0`).
    pub fn at_tau_one(&self) -> Self {
        const { assert!(T == KT + 1, "a model in τ") };
        let mut out = Self::zero();
        let mut err = 0.0f64;
        for m in 0..Self::NMON {
            let mut s = 0.0;
            let mut a = 0.0;
            for k in 0..=KT {
                s += self.c[at::<T>(m, k)];
                a += self.c[at::<T>(m, k)].abs();
            }
            out.c[at::<T>(m, 0)] = s;
            err += a;
        }
        out.d = self.d;
        out.r = self.r + Iv::sym(up(err * ERR) + TINY);
        out
    }

    /// The polynomial continued over a next step `r` times as long,
    /// `P(ξ, 1 + r τ)` (Taylor shift in `τ`, then scaling: for `r = 1` the
    /// scalings are by 1, exact), with its `τ`-free part replaced by
    /// `start`'s: a first guess of the next step's flow (not rigorous: no
    /// remainder).
    pub fn continued_by(&self, start: &Self, r: f64) -> Self {
        let mut out = *start;
        out.continue_from(self, r);
        out
    }

    /// [`Self::continued_by`] in place: `self` is the start, `prev` the
    /// polynomial continued (the engine's guess written where it stays:
    /// the by-value form copied the nine models of every step's guess).
    pub fn continue_from(&mut self, prev: &Self, r: f64) {
        const _: () = assert!(KT == 3);
        const { assert!(T == KT + 1, "a model in τ") };
        self.r = Iv::point(0.0);
        let (r2, r3) = (r * r, r * r * r);
        for m in 0..nm(prev.d.min(self.d)) {
            let c: [f64; 4] = core::array::from_fn(|k| prev.c[at::<T>(m, k)]);
            self.c[at::<T>(m, 1)] = (c[1] + 2.0 * c[2] + 3.0 * c[3]) * r;
            self.c[at::<T>(m, 2)] = (c[2] + 3.0 * c[3]) * r2;
            self.c[at::<T>(m, 3)] = c[3] * r3;
        }
    }

    /// `∫_0^τ self(ξ, σ) dσ` over `τ ∈ [0, 1]`.
    pub fn integrate_tau(&self) -> Self {
        let mut out = *self;
        out.integrate_tau_assign();
        out
    }

    /// [`Self::integrate_tau`] in the model's own storage: the Picard
    /// operator's integrals, on nine models per application, once made a
    /// zeroed and a copied model each.
    pub fn integrate_tau_assign(&mut self) {
        const { assert!(T == KT + 1, "a model in τ") };
        const { assert!(KT == 3) };
        let mut drop = 0.0f64;
        let mut err = 0.0f64;
        for m in 0..Self::NMON {
            let row = at::<T>(m, 0);
            let c: [f64; 4] = core::array::from_fn(|k| self.c[row + k]);
            // (In the order of `k`, as the sums below always were.)
            let v = [c[0], c[1] / 2.0, c[2] / 3.0];
            err += v[0].abs();
            err += v[1].abs();
            err += v[2].abs();
            // ξ^m τ^{KT+1}/(KT+1): |.| ≤ |c|/(KT+1).
            drop += c[3].abs() / T as f64;
            self.c[row] = 0.0;
            self.c[row + 1..row + 4].copy_from_slice(&v);
        }
        // ∫_0^τ ρ(σ) dσ with ρ(σ) ∈ r and τ ∈ [0, 1] lies in hull(0, r).
        let ri = Iv::new(self.r.lo.min(0.0), self.r.hi.max(0.0));
        self.r = ri + Iv::sym(up(up(drop * (1.0 + SUM)) + err * ERR) + TINY);
    }

    /// `self * s` for a double `s`.
    fn scale_exact_err(&self, s: f64) -> Self {
        (*self).scaled(s)
    }

    /// [`Self::scale_exact_err`] of a model the caller gives up (no copy).
    fn scaled(mut self, s: f64) -> Self {
        self.scale_assign(s);
        self
    }

    /// [`Self::scaled`] in place.
    pub fn scale_assign(&mut self, s: f64) {
        let r = self.r;
        self.scale_coefs(s);
        let a = abs_sum(self.live());
        self.r = r * Iv::point(s) + Iv::sym(up(a * ERR) + TINY);
    }

    /// The live coefficients (order `d`: a prefix).
    #[inline]
    fn live(&self) -> &[f64] {
        &self.c[..nm(self.d) * T]
    }

    /// The coefficient operations of sums, differences and scalings, in
    /// round-to-nearest (their rounding is the callers' to bound), shared
    /// by [`TmN`] and [`Guess`] so that both compute the same polynomials.
    #[inline]
    fn scale_coefs(&mut self, s: f64) {
        let xs = &mut self.c[..nm(self.d) * T];
        scale(xs, s)
    }
    #[inline]
    fn add_coefs(&mut self, o: &Self, sign: f64) {
        // (`x + (−1)·y` is `x − y` exactly: negation is exact.)
        let n = nm(self.d) * T;
        let (xs, ys) = (&mut self.c[..n], &o.c[..n]);
        axpy(xs, ys, sign)
    }

    /// Adds an interval to the remainder.
    pub fn add_iv(&self, x: Iv) -> Self {
        let mut out = *self;
        out.r = out.r + x;
        out
    }

    /// The order of the Taylor expansions in compositions: the model's,
    /// or [`DEG`] for a model constant in `ξ` (whose `δ` is in `τ` alone:
    /// the reference's models, computed in the storage of order 0 at the
    /// accuracy in `τ` of order 3).
    fn compose_order(&self) -> usize {
        let n = nm(self.d) * T;
        if self.c[T..n].iter().all(|&x| x == 0.0) {
            DEG
        } else {
            self.d as usize
        }
    }

    /// Composition with a function `f` given its Taylor coefficients:
    /// `coef(k, X) ∋ f^{(k)}(x)/k!` for every `x ∈ X`. With `n` the model's
    /// order, `f(x₀ + δ) = Σ_{k≤n} f^{(k)}(x₀)/k! δ^k + f^{(n+1)}(ζ)/(n+1)! δ^{n+1}`
    /// (Taylor's theorem with the Lagrange remainder, pointwise, `ζ` in
    /// [`Self::lagrange_range`]).
    fn compose(&self, coef: impl Fn(usize, Iv) -> Iv) -> Self {
        let mut pw = [*self; DEG];
        let (dr, lr) = self.powers_in(&mut pw);
        self.compose_on(&pw, dr, lr, coef)
    }

    /// `δ = self − x₀` and its powers `δ^k` (`pw[k − 1]`, `k ≤ d`) in
    /// `pw`, which holds copies of `self` (a model is 7 KB: built in the
    /// caller's storage, since returning them copied all three, and so
    /// did copying `δ` into each first), and `(range(δ),
    /// Self::lagrange_range)`: what [`Self::compose_on`] needs of `self`,
    /// shared by the compositions of one argument (`sin_cos`).
    fn powers_in(&self, pw: &mut [Self; DEG]) -> (Iv, Iv) {
        // `δ = self − x₀` (those above the order are not used).
        for q in pw.iter_mut() {
            q.c[0] = 0.0;
        }
        // `δ` scanned once, for its range and every product (`pw[k - 1] *
        // δ`, bit for bit: the scan's range is `poly_range`).
        let sd = pw[0].scan(true);
        let dr = sd.3 + pw[0].r;
        for k in 1..self.compose_order() {
            let (done, rest) = pw.split_at_mut(k);
            let (a, d) = (&done[k - 1], &done[0]);
            rest[0] = if a.d != d.d {
                *a * d
            } else {
                a.mul_scanned(&a.scan(!zero_r(d.r)), d, &sd)
            };
        }
        (dr, self.lagrange_range())
    }

    /// [`Self::compose`] given `self`'s [`Self::powers`].
    fn compose_on(&self, pw: &[Self; DEG], dr: Iv, lr: Iv, coef: impl Fn(usize, Iv) -> Iv) -> Self {
        let n = self.compose_order();
        let x0 = Iv::point(self.c[0]);
        let f1 = coef(1, x0);
        let mut out = pw[0].scale_exact_err(f1.mid());
        let f0 = coef(0, x0);
        let mut rad_terms = Iv::sym(f0.rad()) + Iv::sym(f1.rad()) * dr;
        for k in 2..=n {
            let fk = coef(k, x0);
            out += &pw[k - 1].scale_exact_err(fk.mid());
            rad_terms = rad_terms + Iv::sym(fk.rad()) * ipow(dr, k);
        }
        // f0 + ... : c[0] of the sum is 0 (δ has no constant term, and
        // neither have its powers), so setting it is exact.
        out.c[0] = f0.mid();
        let rem = coef(n + 1, lr);
        out.r = out.r + rad_terms + rem * ipow(dr, n + 1);
        out
    }

    /// `1 / self`, requiring `range(self)` to exclude 0.
    pub fn recip(&self) -> Self {
        let x = self.lagrange_range();
        if !(x.lo > 0.0 || x.hi < 0.0) || !self.is_finite() {
            return Self::entire();
        }
        self.compose(recip_coef)
    }

    /// Where the Lagrange point `ζ` (between `x₀` and every value) lies:
    /// the hull of `range(self)` and `x₀`.
    fn lagrange_range(&self) -> Iv {
        self.range().hull(Iv::point(self.c[0]))
    }

    pub fn entire() -> Self {
        let mut t = Self::zero();
        t.r = Iv::ENTIRE;
        t
    }
}

// The operations take their right operand by reference (`Scalar`); by
// value they are the same.
macro_rules! by_value_rhs {
    ($tr:ident $f:ident) => {
        impl<const N: usize, const T: usize> $tr for TmN<N, T> {
            type Output = Self;
            #[inline]
            fn $f(self, o: Self) -> Self {
                $tr::$f(self, &o)
            }
        }
        impl<const N: usize> $tr for Guess<N> {
            type Output = Self;
            #[inline]
            fn $f(self, o: Self) -> Self {
                $tr::$f(self, &o)
            }
        }
    };
}
by_value_rhs!(Add add);
by_value_rhs!(Sub sub);
by_value_rhs!(Mul mul);
by_value_rhs!(Div div);

// Sums and negation work in place (`+=`, `-=`, `Scalar::neg_assign`): a
// model is 2–7 KB, and where the caller owns the left operand (a `Dual`'s
// partials, the product rules' accumulators) nothing is moved; `a + &b`
// by value is the in-place sum on `a`'s storage, returned.
impl<const N: usize, const T: usize> Add<&TmN<N, T>> for TmN<N, T> {
    type Output = Self;
    #[inline]
    fn add(mut self, o: &Self) -> Self {
        self.sum_assign(o, 1.0);
        self
    }
}

impl<const N: usize, const T: usize> AddAssign<&TmN<N, T>> for TmN<N, T> {
    #[inline]
    fn add_assign(&mut self, o: &Self) {
        self.sum_assign(o, 1.0);
    }
}

impl<const N: usize, const T: usize> SubAssign<&TmN<N, T>> for TmN<N, T> {
    #[inline]
    fn sub_assign(&mut self, o: &Self) {
        self.sum_assign(o, -1.0);
    }
}

impl<const N: usize, const T: usize> TmN<N, T> {
    /// `self ← self + sign · o` (`sign` = ±1), at the lower of the two
    /// orders.
    #[inline]
    fn sum_assign(&mut self, o: &Self, sign: f64) {
        if self.d != o.d {
            let d = self.d.min(o.d) as usize;
            *self = self.truncated(d);
            self.sum_equal(&o.truncated(d), sign);
        } else {
            self.sum_equal(o, sign);
        }
    }

    /// `self ← self + sign · o` (`sign` = ±1), of equal orders.
    #[inline]
    fn sum_equal(&mut self, o: &Self, sign: f64) {
        self.add_coefs(o, sign);
        // |fl(x±y) - (x±y)| ≤ u |fl(x±y)|.
        let a = abs_sum(self.live());
        let r = if sign < 0.0 { -o.r } else { o.r };
        self.r = self.r + r + Iv::sym(up(a * ERR) + TINY);
    }
}

impl<const N: usize, const T: usize> Sub<&TmN<N, T>> for TmN<N, T> {
    type Output = Self;
    #[inline]
    fn sub(mut self, o: &Self) -> Self {
        self.sum_assign(o, -1.0);
        self
    }
}

impl<const N: usize, const T: usize> Neg for TmN<N, T> {
    type Output = Self;
    #[inline]
    fn neg(mut self) -> Self {
        self.neg_assign();
        self
    }
}

/// A factor's [`TmN::scan`]: computed once for a factor shared by several
/// products (the value of a `Dual` against each partial derivative).
type Scan = ([f64; DEG + 1], [f64; KT + 1], [bool; NM], Iv);

/// Is the remainder exactly zero (then the other factor's range is not
/// needed)?
fn zero_r(r: Iv) -> bool {
    r.lo == 0.0 && r.hi == 0.0
}

impl<const N: usize, const T: usize> Mul<&TmN<N, T>> for TmN<N, T> {
    type Output = Self;
    fn mul(self, o: &Self) -> Self {
        if self.d != o.d {
            let d = self.d.min(o.d) as usize;
            return self.truncated(d) * o.truncated(d);
        }
        // Ranges are needed only against a non-zero remainder.
        let sa = self.scan(!zero_r(o.r));
        let sb = o.scan(!zero_r(self.r));
        self.mul_scanned(&sa, o, &sb)
    }
}

impl<const N: usize, const T: usize> TmN<N, T> {
    /// The product of two models of the same order, given their scans
    /// (each with its range if the other's remainder is not zero).
    fn mul_scanned(&self, sa: &Scan, o: &Self, sb: &Scan) -> Self {
        let dm = self.d as usize;
        let zero = zero_r;
        let (na, ta, nza, rng_a) = *sa;
        let (nb, tb_, nzb, rng_b) = *sb;
        // (The norms are rounded up, so a zero norm is the smallest
        // positive double, not 0.)
        let a_tau = ta[1..].iter().any(|&x| x > f64::from_bits(1));
        let b_tau = tb_[1..].iter().any(|&x| x > f64::from_bits(1));
        let mut out = self.product(&nza, a_tau, o, &nzb, b_tau);
        // Dropped: ξ-degree > d (|monomial| ≤ 1) ...
        let mut drop_x = 0.0;
        for da in 0..=dm {
            for db in (dm + 1 - da)..=dm {
                drop_x += na[da] * nb[db];
            }
        }
        // ... and τ-degree > KT.
        let mut drop_t = 0.0;
        for k in 0..=KT {
            for l in (KT + 1 - k)..=KT {
                drop_t += ta[k] * tb_[l];
            }
        }
        // Σ|c| = Σ_d na[d] (each already rounded up); round the sum up.
        let l1a = up(na.iter().sum::<f64>() * (1.0 + SUM));
        let l1b = up(nb.iter().sum::<f64>() * (1.0 + SUM));
        let round = l1a * l1b * ERR;
        let drop = up(up(up(drop_x + drop_t) * (1.0 + ERR)) + round) + TINY;
        // Remainders: (A + ra)(B + rb) - AB = A rb + ra B + ra rb.
        let mut r = self.r * o.r + Iv::sym(drop);
        if !zero(o.r) {
            r = r + rng_a * o.r;
        }
        if !zero(self.r) {
            r = r + self.r * rng_b;
        }
        out.r = r;
        if !out.r.is_finite() {
            return Self::entire();
        }
        out
    }
}

impl<const N: usize, const T: usize> TmN<N, T> {
    crate::simd::kernel! {
        /// The polynomial part of the product of two models of the same order
        /// (remainder zero), given which rows of each are not all zero and
        /// whether each has a power of `τ`.
        fn product(&self, nza: &[bool; NM], a_tau: bool, o: &Self, nzb: &[bool; NM], b_tau: bool)
            -> Self => product_avx2, product_body;
    }

    #[inline(always)]
    fn product_body(
        &self,
        nza: &[bool; NM],
        a_tau: bool,
        o: &Self,
        nzb: &[bool; NM],
        b_tau: bool,
    ) -> Self {
        let dm = self.d as usize;
        let tb = tables();
        let mut out = Self::zero();
        out.d = self.d;
        // Kept monomials: ξ-degree ≤ d (a prefix of each partner list)
        // and τ-degree ≤ KT. The τ-convolution of two rows,
        // written out (KT = 3) so that it compiles to straight-line vector
        // code: `b`'s τ-coefficients times `a`'s row shifted up by each
        // power (`sa[j]`, zeros below), summed from the highest power
        // down, which in every lane is the sum `Σ_{i+j=k} a_i b_j` in the
        // order of increasing `i` (the shifted-in zeros add only zeros,
        // and a sum that starts at +0 never turns −0: the same bits as
        // the sums written out term by term; a factor that is not finite
        // makes the product ENTIRE either way, by its norms). A factor
        // without τ (the state polynomials, constants) takes the short
        // form.
        const _: () = assert!(KT == 3);
        let case = (T > 1 && a_tau, T > 1 && b_tau);
        for a in 0..nm(dm as u8) {
            if !nza[a] {
                continue;
            }
            let ra: [f64; 4] = self.row(a);
            let sa: [[f64; 4]; 4] = core::array::from_fn(|j| {
                core::array::from_fn(|k| if k >= j { ra[k - j] } else { 0.0 })
            });
            // The partners with `deg a·b ≤ d` are the monomials of degree
            // ≤ `d − deg a`, a prefix (graded order).
            let ps = &tb.partners[a][..nm(dm as u8 - tb.deg[a])];
            for &(b, g) in ps {
                let (b, g) = (b as usize, g as usize);
                if !nzb[b] {
                    continue;
                }
                let rb: [f64; 4] = o.row(b);
                let dst = &mut out.c[at::<T>(g, 0)..at::<T>(g, 0) + T];
                match case {
                    (false, false) => dst[0] += ra[0] * rb[0],
                    (false, true) => {
                        for l in 0..4 {
                            dst[l] += ra[0] * rb[l];
                        }
                    }
                    (true, false) => {
                        for k in 0..4 {
                            dst[k] += ra[k] * rb[0];
                        }
                    }
                    (true, true) => {
                        for k in 0..4 {
                            dst[k] += ((rb[3] * sa[3][k] + rb[2] * sa[2][k]) + rb[1] * sa[1][k])
                                + rb[0] * sa[0][k];
                        }
                    }
                }
            }
        }
        out
    }

    /// Which rows are not all zero, and whether some coefficient has a
    /// power of `τ`: what [`Self::product`] needs of [`Self::scan`].
    fn rows(&self) -> ([bool; NM], bool) {
        let mut nz = [false; NM];
        let mut tau = false;
        for m in 0..nm(self.d) {
            let cs: [f64; KT + 1] = self.row(m);
            let row = cs[0].abs() + cs[1].abs() + cs[2].abs() + cs[3].abs();
            nz[m] = row != 0.0;
            tau |= cs[1] != 0.0 || cs[2] != 0.0 || cs[3] != 0.0;
        }
        (nz, tau)
    }
}

impl<const N: usize, const T: usize> Div<&TmN<N, T>> for TmN<N, T> {
    type Output = Self;
    fn div(self, o: &Self) -> Self {
        // A constant divisor: divide the coefficients (cheaper and tighter).
        if o.c[1..].iter().all(|&x| x == 0.0) && o.r.lo == 0.0 && o.r.hi == 0.0 {
            let d = o.c[0];
            if d == 0.0 || !d.is_finite() {
                return Self::entire();
            }
            let mut out = self;
            for x in out.c.iter_mut() {
                *x /= d;
            }
            let a = abs_sum(&out.c);
            out.r = self.r / Iv::point(d) + Iv::sym(up(a * ERR) + TINY);
            return out;
        }
        self * o.recip()
    }
}

impl<const N: usize, const T: usize> Scalar for TmN<N, T> {
    /// `a / b` is `a * b.recip()` for a non-constant `b`.
    const DIV_BY_RECIP: bool = true;
    /// The scan with the range: a product needs the range of a factor
    /// whose partner's remainder is not zero, and the rest of the scan
    /// does not depend on whether the range was asked for.
    type Prep = Scan;
    fn prep(&self) -> Scan {
        self.scan(true)
    }
    /// `self * o` (`Mul`) with the scans given: the same bits.
    fn mul_prepped(&self, pa: &Scan, o: &Self, po: &Scan) -> Self {
        if self.d != o.d {
            return *self * o;
        }
        self.mul_scanned(pa, o, po)
    }
    /// [`Scalar::mul_right_all_assign`], with `m` scanned once.
    fn mul_right_all_assign<const K: usize>(xs: &mut [Self; K], m: &Self, mask: u16) {
        let on = |j: usize| mask >> j & 1 == 1;
        if (0..K).all(|j| !on(j)) {
            return;
        }
        let sm = m.scan((0..K).any(|j| on(j) && !zero_r(xs[j].r)));
        for (j, x) in xs.iter_mut().enumerate() {
            if !on(j) {
                continue;
            }
            *x = if x.d != m.d {
                *x * *m
            } else {
                x.mul_scanned(&x.scan(!zero_r(m.r)), m, &sm)
            };
        }
    }
    /// [`Scalar::mul_left_all_add`], with `m` scanned once.
    fn mul_left_all_add<const K: usize>(
        acc: &mut [Self; K],
        acc_mask: u16,
        m: &Self,
        ys: &[Self; K],
        mask: u16,
        sub: bool,
    ) {
        let on = |j: usize| mask >> j & 1 == 1;
        if (0..K).all(|j| !on(j)) {
            return;
        }
        let sm = m.scan((0..K).any(|j| on(j) && !zero_r(ys[j].r)));
        for j in 0..K {
            if !on(j) {
                continue;
            }
            let y = &ys[j];
            let t = if y.d != m.d {
                *m * *y
            } else {
                m.mul_scanned(&sm, y, &y.scan(!zero_r(m.r)))
            };
            crate::scalar::accumulate(&mut acc[j], acc_mask >> j & 1 == 1, t, sub);
        }
    }

    fn cst(x: f64) -> Self {
        Self::constant(x)
    }
    fn recip(self) -> Self {
        Self::recip(&self)
    }
    fn sin(self) -> Self {
        self.compose(sin_coef)
    }
    fn cos(self) -> Self {
        self.compose(cos_coef)
    }
    fn sin_cos(&self) -> (Self, Self) {
        let mut pw = [*self; DEG];
        let (dr, lr) = self.powers_in(&mut pw);
        (
            self.compose_on(&pw, dr, lr, sin_coef),
            self.compose_on(&pw, dr, lr, cos_coef),
        )
    }
    fn sqrt(self) -> Self {
        let x = self.lagrange_range();
        if !(x.lo > 0.0) || !self.is_finite() {
            return Self::entire();
        }
        self.compose(sqrt_coef)
    }
    fn atan(self) -> Self {
        if !self.is_finite() {
            return Self::entire();
        }
        self.compose(atan_coef)
    }
    fn scale(self, c: f64) -> Self {
        self.scaled(c)
    }
    /// Exact.
    fn neg_assign(&mut self) {
        for x in self.c[..nm(self.d) * T].iter_mut() {
            *x = -*x;
        }
        self.r = -self.r;
    }
}

/// The polynomial part of a Taylor model alone, for the Picard iterates
/// that only guess the flow's polynomial (`tm::tm_step_guided` discards
/// their remainders and validates the guess afterwards, so nothing about
/// soundness rests on them): the same coefficients as [`TmN`]'s operations
/// (the model's code run on it, `Scalar`), without the bookkeeping of
/// remainders (ranges, dropped terms, rounding bounds, Lagrange
/// remainders), which is half the cost of a product. The remainder is
/// always zero.
#[derive(Clone, Copy, Debug)]
pub struct Guess<const N: usize>(pub TmN<N>);

impl<const N: usize> Guess<N> {
    /// The polynomial part of `t`.
    pub fn of(t: &TmN<N>) -> Self {
        let mut g = *t;
        g.r = Iv::point(0.0);
        Guess(g)
    }

    /// The polynomial part of `t` up to order `min(d, t's order, M's)`,
    /// in storage of `M` coefficients: the terms above dropped.
    pub fn low_of<const L: usize>(t: &TmN<L>, d: usize) -> Self {
        let d = d.min(TmN::<N>::DMAX as usize).min(t.d as usize);
        let mut g = TmN::<N>::zero();
        let n = nm(d as u8) * (KT + 1);
        g.c[..n].copy_from_slice(&t.c[..n]);
        g.d = d as u8;
        Guess(g)
    }

    /// At order `min(d, order)`: the terms above dropped.
    fn truncated(&self, d: usize) -> Self {
        let d = d.min(self.0.d as usize);
        let mut out = *self;
        if d < self.0.d as usize {
            out.0.c[nm(d as u8) * (KT + 1)..].fill(0.0);
        }
        out.0.d = d as u8;
        out
    }

    /// The coefficients of [`TmN::compose`].
    fn compose(&self, coef: impl Fn(usize, Iv) -> Iv) -> Self {
        self.compose_on(&self.powers(), coef)
    }

    /// As [`TmN::powers`] (without the range).
    fn powers(&self) -> [Self; DEG] {
        let mut d = *self;
        d.0.c[0] = 0.0;
        let mut pw = [d; DEG];
        for k in 1..self.0.compose_order() {
            pw[k] = pw[k - 1] * d;
        }
        pw
    }

    fn compose_on(&self, pw: &[Self; DEG], coef: impl Fn(usize, Iv) -> Iv) -> Self {
        let n = self.0.compose_order();
        let x0 = Iv::point(self.0.c[0]);
        let mut out = pw[0].scale(coef(1, x0).mid());
        for k in 2..=n {
            out = out + pw[k - 1].scale(coef(k, x0).mid());
        }
        out.0.c[0] = coef(0, x0).mid();
        out
    }
}

// Sums, negation and scaling cost little next to products: the model's
// own operations, remainder then dropped (the same coefficients).
impl<const N: usize> Add<&Guess<N>> for Guess<N> {
    type Output = Self;
    #[inline]
    fn add(mut self, o: &Self) -> Self {
        self.sum_assign(o, 1.0);
        self
    }
}

impl<const N: usize> AddAssign<&Guess<N>> for Guess<N> {
    #[inline]
    fn add_assign(&mut self, o: &Self) {
        self.sum_assign(o, 1.0);
    }
}

impl<const N: usize> SubAssign<&Guess<N>> for Guess<N> {
    #[inline]
    fn sub_assign(&mut self, o: &Self) {
        self.sum_assign(o, -1.0);
    }
}

impl<const N: usize> Guess<N> {
    /// `self ← self + sign · o` in place, at the lower of the two orders.
    #[inline]
    fn sum_assign(&mut self, o: &Self, sign: f64) {
        if self.0.d != o.0.d {
            let d = self.0.d.min(o.0.d) as usize;
            *self = self.truncated(d);
            self.0.add_coefs(&o.truncated(d).0, sign);
        } else {
            self.0.add_coefs(&o.0, sign);
        }
    }
}

impl<const N: usize> Sub<&Guess<N>> for Guess<N> {
    type Output = Self;
    #[inline]
    fn sub(mut self, o: &Self) -> Self {
        self.sum_assign(o, -1.0);
        self
    }
}

impl<const N: usize> Neg for Guess<N> {
    type Output = Self;
    #[inline]
    fn neg(mut self) -> Self {
        self.neg_assign();
        self
    }
}

impl<const N: usize> Mul<&Guess<N>> for Guess<N> {
    type Output = Self;
    fn mul(self, o: &Self) -> Self {
        if self.0.d != o.0.d {
            let d = self.0.d.min(o.0.d) as usize;
            return self.truncated(d) * o.truncated(d);
        }
        let (nza, a_tau) = self.0.rows();
        let (nzb, b_tau) = o.0.rows();
        Guess(self.0.product(&nza, a_tau, &o.0, &nzb, b_tau))
    }
}

impl<const N: usize> Div<&Guess<N>> for Guess<N> {
    type Output = Self;
    fn div(self, o: &Self) -> Self {
        if o.0.c[1..].iter().all(|&x| x == 0.0) {
            let d = o.0.c[0];
            let mut out = self;
            for x in out.0.c.iter_mut() {
                *x /= d;
            }
            return out;
        }
        self * o.recip()
    }
}

impl<const N: usize> Scalar for Guess<N> {
    const DIV_BY_RECIP: bool = true;
    /// Which rows are non-zero, and whether some coefficient has `τ`.
    type Prep = ([bool; NM], bool);
    fn prep(&self) -> Self::Prep {
        self.0.rows()
    }
    /// `self * o` (`Mul`) with the rows given: the same bits.
    fn mul_prepped(&self, pa: &Self::Prep, o: &Self, po: &Self::Prep) -> Self {
        if self.0.d != o.0.d {
            return *self * o;
        }
        Guess(self.0.product(&pa.0, pa.1, &o.0, &po.0, po.1))
    }
    fn cst(x: f64) -> Self {
        Guess(TmN::constant(x))
    }
    fn recip(self) -> Self {
        self.compose(recip_coef)
    }
    fn sin(self) -> Self {
        self.compose(sin_coef)
    }
    fn cos(self) -> Self {
        self.compose(cos_coef)
    }
    fn sin_cos(&self) -> (Self, Self) {
        let pw = self.powers();
        (
            self.compose_on(&pw, sin_coef),
            self.compose_on(&pw, cos_coef),
        )
    }
    fn sqrt(self) -> Self {
        self.compose(sqrt_coef)
    }
    fn atan(self) -> Self {
        self.compose(atan_coef)
    }
    fn scale(mut self, c: f64) -> Self {
        self.0.scale_coefs(c);
        self
    }
    fn neg_assign(&mut self) {
        self.0.scale_coefs(-1.0);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Products through `scalar::Shared` (scanned once, by reference) are
    /// the plain products bit for bit: Taylor models of every order, equal
    /// and mixed, with and without remainders and `τ`; their polynomial
    /// parts (`Guess`); and `Dual`s of them with random sparsity, the
    /// Jacobian's form. The tubes' bits rest on it.
    #[test]
    fn prepared_products_are_the_plain_products_bit_for_bit() {
        use crate::scalar::{Dual, Shared, NDUAL};
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(17);
        fn bits<const M: usize>(t: &TmN<M>) -> (Vec<u64>, u64, u64, u8) {
            let c = t.c.iter().map(|v| v.to_bits()).collect();
            (c, t.r.lo.to_bits(), t.r.hi.to_bits(), t.d)
        }
        fn model<const M: usize>(rng: &mut impl Rng, d: u8, rem: bool) -> TmN<M> {
            let mut t = TmN::<M>::zero();
            t.d = d.min(TmN::<M>::max_order());
            let tau = rng.random_bool(0.7);
            for m in 0..nm(t.d) {
                if rng.random_bool(0.3) {
                    continue;
                }
                for k in 0..=KT {
                    if k == 0 || tau {
                        t.c[at::<{ KT + 1 }>(m, k)] = rng.random_range(-2.0..2.0);
                    }
                }
            }
            if rem {
                t.r = Iv::new(-rng.random_range(0.0..1e-3), rng.random_range(0.0..1e-3));
            }
            t
        }
        for case in 0..120 {
            let (da, db) = ((case % 4) as u8, ((case / 4) % 4) as u8);
            let (ra, rb) = (case % 3 != 0, case % 5 != 0);
            let a: Tm = model(&mut rng, da, ra);
            let b: Tm = model(&mut rng, db, rb);
            let (sa, sb) = (Shared::new(a), Shared::new(b));
            let plain = a * &b;
            assert_eq!(bits(&sa.mul(&sb)), bits(&plain), "Tm, case {case}");
            assert_eq!(bits(&sa.mul_by(&b)), bits(&plain), "Tm by, case {case}");
            let (ga, gb) = (Guess::of(&a), Guess::of(&b));
            let g = Shared::new(ga).mul(&Shared::new(gb));
            assert_eq!(bits(&g.0), bits(&(ga * &gb).0), "Guess, case {case}");
            // Duals of order-2 models, partials present at random.
            let dual = |rng: &mut rand_chacha::ChaCha8Rng| {
                let rem = rng.random_bool(0.8);
                let mut x = Dual::konst(model::<NC2>(rng, 2, rem));
                for j in 0..NDUAL {
                    if rng.random_bool(0.5) {
                        let rem = rng.random_bool(0.8);
                        x.d[j] = model(rng, 1 + (j % 2) as u8, rem);
                        x.nz |= 1 << j;
                    }
                }
                x
            };
            let (x, y) = (dual(&mut rng), dual(&mut rng));
            let (p, q) = (Shared::new(x).mul(&Shared::new(y)), x * &y);
            assert_eq!(p.nz, q.nz, "Dual mask, case {case}");
            assert_eq!(bits(&p.v), bits(&q.v), "Dual value, case {case}");
            for j in 0..NDUAL {
                if q.nz >> j & 1 == 1 {
                    assert_eq!(bits(&p.d[j]), bits(&q.d[j]), "Dual ∂{j}, case {case}");
                    // The product rule term by term, in plain products.
                    let (hx, hy) = (x.nz >> j & 1 == 1, y.nz >> j & 1 == 1);
                    let want = match (hx, hy) {
                        (true, true) => x.d[j] * &y.v + &(x.v * &y.d[j]),
                        (true, false) => x.d[j] * &y.v,
                        _ => x.v * &y.d[j],
                    };
                    assert_eq!(bits(&q.d[j]), bits(&want), "Dual rule ∂{j}, case {case}");
                }
            }
            assert_eq!(
                bits(&q.v),
                bits(&(x.v * &y.v)),
                "Dual value rule, case {case}"
            );
            // The quotient rule likewise: (a' − (a/b) b') (1/b), for a
            // divisor whose range excludes 0 (else every term is entire).
            let yq = Dual {
                v: y.v.scale(0.002) + &TmN::constant(5.0),
                ..y
            };
            assert!(yq.v.range().lo > 0.0, "case {case}");
            let r = x / &yq;
            let qv = x.v / &yq.v;
            let rb = yq.v.recip();
            for j in 0..NDUAL {
                if r.nz >> j & 1 == 1 {
                    let (hx, hy) = (x.nz >> j & 1 == 1, yq.nz >> j & 1 == 1);
                    let num = match (hx, hy) {
                        (true, true) => x.d[j] - &(qv * &yq.d[j]),
                        (true, false) => x.d[j],
                        _ => -(qv * &yq.d[j]),
                    };
                    assert_eq!(
                        bits(&r.d[j]),
                        bits(&(num * &rb)),
                        "Dual quotient ∂{j}, case {case}"
                    );
                }
            }
        }
    }

    /// `combination_range` holds `Σ a_j P_j − b` at sampled points (with
    /// the remainders' and `b`'s extreme ends), and is no wider than the
    /// same combination by the models' own scalings and sums.
    #[test]
    fn a_combination_range_holds_the_combination_and_is_no_wider_than_model_sums() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(23);
        for case in 0..40 {
            let d = (case % 4) as u8;
            let tau = case % 2 == 0;
            let ps: [Tm; 9] = core::array::from_fn(|_| {
                let mut t = Tm::zero();
                t.d = d;
                for m in 0..nm(d) {
                    for k in 0..=KT {
                        if k == 0 || tau {
                            t.c[at::<{ KT + 1 }>(m, k)] = rng.random_range(-2.0..2.0);
                        }
                    }
                }
                t.r = Iv::new(rng.random_range(-1e-3..0.0), rng.random_range(0.0..1e-3));
                t
            });
            let a: [f64; 9] = core::array::from_fn(|j| {
                if j == case % 9 {
                    0.0
                } else {
                    rng.random_range(-3.0..3.0)
                }
            });
            let b = Iv::new(0.25, 0.5);
            let got = Tm::combination_range(&ps, &a, b);
            // The same by the models' own arithmetic.
            let mut t = Tm::zero();
            t.d = d;
            for j in 0..9 {
                if a[j] != 0.0 {
                    t = t + ps[j].scale(a[j]);
                }
            }
            let old = t.range() - b;
            assert!(
                got.hi - got.lo <= (old.hi - old.lo) * (1.0 + 1e-12),
                "case {case}"
            );
            for _ in 0..300 {
                let xi: [f64; NX] = core::array::from_fn(|_| rng.random_range(-1.0..=1.0));
                let ta = rng.random_range(0.0..=1.0);
                let v: f64 = (0..9).map(|j| a[j] * ps[j].eval(&xi, ta)).sum();
                // The remainders' and b's extreme ends.
                let r_lo: f64 = (0..9)
                    .map(|j| (a[j] * ps[j].r.lo).min(a[j] * ps[j].r.hi))
                    .sum();
                let r_hi: f64 = (0..9)
                    .map(|j| (a[j] * ps[j].r.lo).max(a[j] * ps[j].r.hi))
                    .sum();
                let slack = 1e-9 * (1.0 + v.abs());
                assert!(v + r_lo - b.hi >= got.lo - slack, "case {case}: below");
                assert!(v + r_hi - b.lo <= got.hi + slack, "case {case}: above");
            }
        }
    }

    /// A model with a coefficient that is not a number, or infinite, has
    /// no finite range, whichever row holds it: an even monomial's row
    /// (a square, whose bounds are clipped at zero with `min`/`max`,
    /// which drop a NaN) came out as if it were zero.
    #[test]
    fn a_coefficient_that_is_not_finite_leaves_no_range() {
        let sq = monomial_index(&[2, 0, 0, 0, 0, 0, 0, 0, 0]).unwrap();
        let lin = monomial_index(&[0, 1, 0, 0, 0, 0, 0, 0, 0]).unwrap();
        for m in [0, lin, sq] {
            for k in 0..=KT {
                for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
                    let mut t = Tm::constant(0.5);
                    t.set_coef(lin, 0, 0.25);
                    t.set_coef(m, k, bad);
                    let r = t.poly_range();
                    assert!(
                        !(r.lo.is_finite() && r.hi.is_finite()),
                        "row {m}, τ^{k}, {bad}: range {r:?}"
                    );
                    let r = t.folded::<NF3>(3).poly_range();
                    assert!(
                        !(r.lo.is_finite() && r.hi.is_finite()),
                        "folded, row {m}: {r:?}"
                    );
                }
            }
        }
    }

    /// The AVX2 copies of the kernels (`crate::simd`) compute the same
    /// bits as the plain ones: dense random models of every order, with
    /// and without `τ`, and sparse ones (zero rows), all in every kernel.
    /// (On a CPU without AVX2 there is nothing to compare.)
    #[test]
    fn kernels_are_the_same_bits_with_and_without_avx2() {
        #[cfg(target_arch = "x86_64")]
        {
            use rand::{Rng, SeedableRng};
            if !crate::simd::avx2() {
                return;
            }
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
            let bits = |x: &[f64]| x.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
            for case in 0..60 {
                let d = (case % 4) as u8;
                let mut model = || {
                    let mut t = TmN::<NC>::zero();
                    t.d = d;
                    let tau = case % 3 != 0;
                    for m in 0..nm(d) {
                        if rng.random_bool(0.3) {
                            continue;
                        }
                        for k in 0..=KT {
                            if k == 0 || tau {
                                t.c[at::<{ KT + 1 }>(m, k)] = rng.random_range(-2.0..2.0);
                            }
                        }
                    }
                    t.r = Iv::sym(rng.random_range(0.0..1e-3));
                    t
                };
                let (a, b) = (model(), model());
                let (nza, ta) = a.rows();
                let (nzb, tb) = b.rows();
                // SAFETY: AVX2 is present (checked above).
                let (p1, p2) = (a.product_body(&nza, ta, &b, &nzb, tb), unsafe {
                    a.product_avx2(&nza, ta, &b, &nzb, tb)
                });
                assert_eq!(bits(&p1.c), bits(&p2.c), "product, case {case}");
                for range in [false, true] {
                    let rows = 0..nm(d);
                    let s1 = a.scan_rows_body(rows.clone(), range);
                    // SAFETY: as above.
                    let s2 = unsafe { a.scan_rows_avx2(rows, range) };
                    assert_eq!(bits(&s1.0), bits(&s2.0), "scan degrees, case {case}");
                    assert_eq!(bits(&s1.1), bits(&s2.1), "scan τ, case {case}");
                    assert_eq!(s1.2, s2.2, "scan rows, case {case}");
                    assert_eq!(
                        (s1.3.lo.to_bits(), s1.3.hi.to_bits()),
                        (s2.3.lo.to_bits(), s2.3.hi.to_bits()),
                        "scan range, case {case}"
                    );
                }
                // SAFETY: as above.
                assert_eq!(
                    abs_sum_body(&a.c).to_bits(),
                    unsafe { abs_sum_avx2(&a.c) }.to_bits()
                );
                let s = rng.random_range(-3.0..3.0);
                let (mut x1, mut x2) = (a.c, a.c);
                scale_body(&mut x1, s);
                // SAFETY: as above.
                unsafe { scale_avx2(&mut x2, s) };
                assert_eq!(bits(&x1), bits(&x2), "scale, case {case}");
                for sign in [1.0, -1.0] {
                    let (mut y1, mut y2) = (a.c, a.c);
                    axpy_body(&mut y1, &b.c, sign);
                    // SAFETY: as above.
                    unsafe { axpy_avx2(&mut y2, &b.c, sign) };
                    assert_eq!(bits(&y1), bits(&y2), "axpy, case {case}");
                }
            }
        }
    }

    /// A model stored without `τ` (`folded`) is the folded model in
    /// `τ`'s storage, bit for bit, and so are their products, quotients
    /// and compositions: the Jacobian computed in the smaller storage is
    /// the one computed in the larger.
    #[test]
    fn models_stored_without_tau_compute_alike() {
        let a = (TmN::<NC>::xi(0, 0.1, 0.5) * TmN::tau(1.0, 0.3) + TmN::xi(3, -0.2, 0.25))
            .sin()
            .add_iv(Iv::sym(1e-9));
        let b = (TmN::<NC>::xi(3, 0.4, 0.125) * a + TmN::tau(0.7, -0.2)).cos() * a;
        // Cubic terms and powers of τ to fold.
        assert!(b.above_order(2).mag() > 0.0 && (0..NM).any(|m| b.coef(m, 2) != 0.0));
        for d in 1..=3 {
            let fold = |t: &Tm| (t.folded::<NF3>(d), t.truncated(d).tau_folded());
            let (fa, ta) = fold(&a);
            let (fb, tb) = fold(&b);
            let same = |f: &TmN<NF3, 1>, t: &Tm| {
                assert_eq!(f.d, t.d);
                for m in 0..NM {
                    assert_eq!(
                        f.coef(m, 0).to_bits(),
                        t.coef(m, 0).to_bits(),
                        "order {d}, row {m}"
                    );
                    for k in 1..=KT {
                        assert_eq!(t.coef(m, k), 0.0);
                    }
                }
                assert_eq!(
                    (f.r.lo.to_bits(), f.r.hi.to_bits()),
                    (t.r.lo.to_bits(), t.r.hi.to_bits())
                );
            };
            same(&fa, &ta);
            same(&fb, &tb);
            assert!(fa.r.hi > 1e-9 && fa.coef(1, 0) != 0.0);
            same(&(fa * fb), &(ta * tb));
            same(
                &(fa / fb.add_iv(Iv::point(3.0))),
                &(ta / tb.add_iv(Iv::point(3.0))),
            );
            same(&(fa - fb).sin(), &(ta - tb).sin());
            same(
                &(fb.scale(0.3) + fa).sqrt_of_shifted(),
                &(tb.scale(0.3) + ta).sqrt_of_shifted(),
            );
        }
    }

    impl<const N: usize, const T: usize> TmN<N, T> {
        fn sqrt_of_shifted(self) -> Self {
            (self + Self::constant(4.0)).sqrt()
        }
    }

    #[test]
    fn monomial_tables_are_consistent() {
        let t = tables();
        assert_eq!(t.exps[0], [0; NX]);
        for i in 0..NX {
            assert_eq!(degree_of(1 + i), 1);
            assert_eq!(t.exps[1 + i][i], 1);
        }
        for m in 1..NM {
            assert!(t.deg[m - 1] <= t.deg[m], "graded order");
            assert_eq!(monomial_index(&t.exps[m]), Some(m));
        }
        // Products of partners multiply exponents.
        for a in 0..NM {
            for &(b, g) in &t.partners[a] {
                for i in 0..NX {
                    assert_eq!(t.exps[a][i] + t.exps[b as usize][i], t.exps[g as usize][i]);
                }
            }
        }
    }
}
