//! Taylor models in the 9 normalised initial variables `ξ ∈ [-1, 1]^9` and
//! the normalised time of a step `τ ∈ [0, 1]`: a polynomial of degree ≤ 2
//! in `ξ` and ≤ [`KT`] in `τ` with double coefficients, plus an interval
//! remainder (Makino & Berz, *Taylor models and other validated functional
//! inclusion methods*, Int. J. Pure Appl. Math. 4(4), 2003).
//!
//! Invariant (the *enclosure property*): a `Tm` `(p, I)` stands for a set of
//! functions `f` on the domain with `f(ξ, τ) - p(ξ, τ) ∈ I` for every
//! `(ξ, τ)`. Every operation returns a `Tm` enclosing the exact real result
//! of the operation applied to any functions enclosed by the operands:
//!
//! * products drop the monomials of `ξ`-degree > 2 or `τ`-degree > [`KT`]
//!   and bound them with `|monomial| ≤ 1` on the domain;
//! * every coefficient is computed in round-to-nearest and its rounding
//!   error, at most `γ_n Σ |terms|` (Higham, *Accuracy and Stability of
//!   Numerical Algorithms*, Thm 3.5/§3.1) with `n ≤ 32` terms, is swept into
//!   the remainder: the total is at most `ERR · |a|₁ |b|₁`;
//! * intrinsic functions (`sin`, `cos`, `sqrt`, `atan`, `1/x`) are composed
//!   by Taylor's theorem with the Lagrange remainder about the constant
//!   coefficient `x₀`: `f(x₀ + δ) = f(x₀) + f'(x₀) δ + f''(x₀)/2 δ² +
//!   f'''(ζ)/6 δ³` with `ζ` between `x₀` and `x₀ + δ`, hence
//!   `ζ ∈ range(x)`; the coefficients `f^{(k)}(x₀)/k!` are enclosed in
//!   interval arithmetic, their midpoints used and their radii swept into
//!   the remainder (Makino & Berz 2003, §4).

// Indexed loops over parallel coefficient arrays read closest to the
// formulas; negated comparisons (`!(x < y)`) are deliberate: they fail
// closed on NaN.
#![allow(clippy::needless_range_loop, clippy::neg_cmp_op_on_partial_ord)]

use crate::interval::Iv;
use crate::scalar::Scalar;
use core::ops::{Add, Div, Mul, Neg, Sub};

/// Number of `ξ` variables.
pub const NX: usize = 9;
/// Number of `ξ`-monomials of degree ≤ 2: 1 + 9 + 45.
pub const NM: usize = 55;
/// Highest power of `τ` kept.
pub const KT: usize = 3;
/// Coefficients per model.
pub const NC: usize = NM * (KT + 1);

/// Rounding-error factor of a coefficient (≥ γ_32 = 32u/(1-32u)).
const ERR: f64 = 1e-14;
/// Relative rounding error of a sum of ≤ 1000 non-negative doubles
/// (≥ γ_1000 ≈ 1.1e-13).
const SUM: f64 = 1e-12;
/// Absolute underflow allowance per operation.
const TINY: f64 = 1e-290;

/// Index of the monomial `ξ_i ξ_j` (`i ≤ j`).
const fn qidx(i: usize, j: usize) -> usize {
    // Row-major upper triangle after 1 + 9 entries.
    let (i, j) = if i <= j { (i, j) } else { (j, i) };
    10 + i * NX - i * (i + 1) / 2 + j
}

/// `ξ`-degree of each monomial index.
const fn degree(m: usize) -> usize {
    if m == 0 {
        0
    } else if m <= NX {
        1
    } else {
        2
    }
}

/// Pairs `(α, β, α+β)` of monomial indices with total degree ≤ 2.
struct Pairs {
    v: Vec<(u8, u8, u8)>,
    /// Is the quadratic monomial a square `ξ_i²` (range `[0, 1]`)?
    square: [bool; NM],
}

fn pairs() -> &'static Pairs {
    use std::sync::OnceLock;
    static P: OnceLock<Pairs> = OnceLock::new();
    P.get_or_init(|| {
        let mut v = Vec::new();
        for a in 0..NM {
            v.push((0u8, a as u8, a as u8));
            if a != 0 {
                v.push((a as u8, 0u8, a as u8));
            }
        }
        for i in 0..NX {
            for j in 0..NX {
                v.push(((1 + i) as u8, (1 + j) as u8, qidx(i, j) as u8));
            }
        }
        let mut square = [false; NM];
        for i in 0..NX {
            square[qidx(i, i)] = true;
        }
        Pairs { v, square }
    })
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

#[inline]
fn up(x: f64) -> f64 {
    x.next_up()
}

/// A Taylor model: coefficients `c[m * (KT+1) + k]` of `ξ^m τ^k` and an
/// interval remainder.
#[derive(Clone, Copy, Debug)]
pub struct Tm {
    pub c: [f64; NC],
    pub r: Iv,
}

#[inline]
const fn at(m: usize, k: usize) -> usize {
    m * (KT + 1) + k
}

impl Tm {
    pub fn zero() -> Tm {
        Tm {
            c: [0.0; NC],
            r: Iv::point(0.0),
        }
    }
    /// The exact constant `x`.
    pub fn constant(x: f64) -> Tm {
        let mut t = Tm::zero();
        t.c[0] = x;
        t
    }
    /// A model enclosing every value of the interval.
    pub fn from_iv(x: Iv) -> Tm {
        let m = x.mid();
        let mut t = Tm::constant(m);
        t.r = x - Iv::point(m);
        t
    }
    /// `c0 + c1 ξ_i` exactly.
    pub fn xi(i: usize, c0: f64, c1: f64) -> Tm {
        let mut t = Tm::constant(c0);
        t.c[at(1 + i, 0)] = c1;
        t
    }
    /// `c0 + c1 τ` exactly.
    pub fn tau(c0: f64, c1: f64) -> Tm {
        let mut t = Tm::constant(c0);
        t.c[at(0, 1)] = c1;
        t
    }
    pub fn coef(&self, m: usize, k: usize) -> f64 {
        self.c[at(m, k)]
    }
    pub fn set_coef(&mut self, m: usize, k: usize, v: f64) {
        self.c[at(m, k)] = v;
    }
    /// Index of `ξ_i ξ_j` for [`Tm::coef`].
    pub fn quad_index(i: usize, j: usize) -> usize {
        qidx(i, j)
    }

    /// The polynomial part at a point (f64, not rigorous: for tests and
    /// diagnostics).
    pub fn eval(&self, xi: &[f64; NX], tau: f64) -> f64 {
        let mut mono = [0.0f64; NM];
        mono[0] = 1.0;
        for i in 0..NX {
            mono[1 + i] = xi[i];
            for j in i..NX {
                mono[qidx(i, j)] = xi[i] * xi[j];
            }
        }
        let mut s = 0.0;
        for m in 0..NM {
            let mut ct = 0.0;
            for k in (0..=KT).rev() {
                ct = ct * tau + self.c[at(m, k)];
            }
            s += ct * mono[m];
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
        // In f64 with explicit error margins (cheaper than `Iv` ops): each
        // Bernstein coefficient below is a sum of ≤ 4 terms with one
        // rounded division, error ≤ 4u Σ_k |c_k|; the final sums have ≤ 55
        // terms, error ≤ γ_55 Σ |terms|; both are below `ERR` times the
        // stated sums.
        let sq = &pairs().square;
        let (mut lo, mut hi, mut mag) = (0.0f64, 0.0f64, 0.0f64);
        for m in 0..NM {
            let cs = &self.c[at(m, 0)..at(m, 0) + KT + 1];
            let (blo, bhi) = if cs[1..].iter().all(|&x| x == 0.0) {
                if cs[0] == 0.0 {
                    continue;
                }
                (cs[0], cs[0])
            } else {
                let (blo, bhi) = bernstein_f64(cs);
                let e = ERR * (cs[0].abs() + cs[1].abs() + cs[2].abs() + cs[3].abs());
                (blo - e, bhi + e)
            };
            let (l, h) = if m == 0 {
                (blo, bhi)
            } else if sq[m] {
                (blo.min(0.0), bhi.max(0.0))
            } else {
                let a = blo.abs().max(bhi.abs());
                (-a, a)
            };
            lo += l;
            hi += h;
            mag += l.abs() + h.abs();
        }
        let e = ERR * mag + TINY;
        Iv::new((lo - e).next_down(), (hi + e).next_up())
    }

    /// Enclosure of the model over the domain.
    pub fn range(&self) -> Iv {
        self.poly_range() + self.r
    }

    pub fn is_finite(&self) -> bool {
        self.r.is_finite() && self.c.iter().all(|x| x.is_finite())
    }

    /// `Σ_{deg_ξ = d} |c|` for d = 0, 1, 2, `Σ_m |c_{m,k}|` per τ power
    /// (both rounded up), and which `ξ`-monomial rows are not all zero.
    fn norms_nz(&self) -> ([f64; 3], [f64; KT + 1], [bool; NM]) {
        let mut nd = [0.0f64; 3];
        let mut nt = [0.0f64; KT + 1];
        let mut nz = [false; NM];
        for m in 0..NM {
            let d = degree(m);
            let mut row = 0.0;
            for k in 0..=KT {
                let a = self.c[at(m, k)].abs();
                row += a;
                nt[k] += a;
            }
            nd[d] += row;
            nz[m] = row != 0.0;
        }
        // Sums of ≤ 220 non-negative terms: relative error ≤ γ_220 < SUM.
        (
            nd.map(|x| up(x * (1.0 + SUM))),
            nt.map(|x| up(x * (1.0 + SUM))),
            nz,
        )
    }

    /// Value at `τ = 1` (a model in `ξ` only, stored with `k = 0`).
    pub fn at_tau_one(&self) -> Tm {
        let mut out = Tm::zero();
        let mut err = 0.0f64;
        for m in 0..NM {
            let mut s = 0.0;
            let mut a = 0.0;
            for k in 0..=KT {
                s += self.c[at(m, k)];
                a += self.c[at(m, k)].abs();
            }
            out.c[at(m, 0)] = s;
            err += a;
        }
        out.r = self.r + Iv::sym(up(err * ERR) + TINY);
        out
    }

    /// `∫_0^τ self(ξ, σ) dσ` over `τ ∈ [0, 1]`.
    pub fn integrate_tau(&self) -> Tm {
        let mut out = Tm::zero();
        let mut drop = 0.0f64;
        let mut err = 0.0f64;
        for m in 0..NM {
            for k in 0..=KT {
                let c = self.c[at(m, k)];
                if k == KT {
                    // ξ^m τ^{KT+1}/(KT+1): |.| ≤ |c|/(KT+1).
                    drop += c.abs() / (KT + 1) as f64;
                } else {
                    let v = c / (k + 1) as f64;
                    err += v.abs();
                    out.c[at(m, k + 1)] = v;
                }
            }
        }
        // ∫_0^τ ρ(σ) dσ with ρ(σ) ∈ r and τ ∈ [0, 1] lies in hull(0, r).
        let ri = Iv::new(self.r.lo.min(0.0), self.r.hi.max(0.0));
        out.r = ri + Iv::sym(up(up(drop * (1.0 + SUM)) + err * ERR) + TINY);
        out
    }

    /// `self * s` for a double `s`.
    fn scale_exact_err(&self, s: f64) -> Tm {
        let mut out = *self;
        let mut a = 0.0;
        for x in out.c.iter_mut() {
            *x *= s;
            a += x.abs();
        }
        out.r = self.r * Iv::point(s) + Iv::sym(up(a * ERR) + TINY);
        out
    }

    /// Adds an interval to the remainder.
    pub fn add_iv(&self, x: Iv) -> Tm {
        let mut out = *self;
        out.r = out.r + x;
        out
    }

    /// Polynomial part without its constant coefficient, remainder kept.
    fn split_const(&self) -> (f64, Tm) {
        let mut d = *self;
        let c0 = d.c[0];
        d.c[0] = 0.0;
        (c0, d)
    }

    /// Composition with a function `f` given `f(x₀)`, `f'(x₀)`,
    /// `f''(x₀)/2` (enclosures) and an enclosure of `f'''(ζ)/6` over
    /// `range(self)`.
    fn compose(&self, f0: Iv, f1: Iv, f2: Iv, f3: Iv) -> Tm {
        let (_, d) = self.split_const();
        let dr = d.range();
        let d2 = d * d;
        let mut out = d.scale_exact_err(f1.mid()) + d2.scale_exact_err(f2.mid());
        out.c[0] = f0.mid();
        // f0 + ... : c[0] of the sum was 0, so setting it is exact.
        let rad_terms = Iv::sym(f0.rad()) + Iv::sym(f1.rad()) * dr + Iv::sym(f2.rad()) * dr.sqr();
        let cube = dr * dr.sqr();
        out.r = out.r + rad_terms + f3 * cube;
        out
    }

    /// `1 / self`, requiring `range(self)` to exclude 0.
    pub fn recip(&self) -> Tm {
        let x0 = Iv::point(self.c[0]);
        let x = self.lagrange_range();
        if !(x.lo > 0.0 || x.hi < 0.0) || !self.is_finite() {
            return Tm::entire();
        }
        let one = Iv::point(1.0);
        let f0 = one / x0;
        let f1 = -(f0 * f0);
        let f2 = f0 * f0 * f0;
        // f'''/6 = -1/x⁴
        let x2 = x.sqr();
        let f3 = -(one / (x2 * x2));
        self.compose(f0, f1, f2, f3)
    }

    /// Where the Lagrange point `ζ` (between `x₀` and every value) lies:
    /// the hull of `range(self)` and `x₀`.
    fn lagrange_range(&self) -> Iv {
        self.range().hull(Iv::point(self.c[0]))
    }

    pub fn entire() -> Tm {
        let mut t = Tm::zero();
        t.r = Iv::ENTIRE;
        t
    }
}

impl Add for Tm {
    type Output = Tm;
    #[inline]
    fn add(self, o: Tm) -> Tm {
        let mut out = self;
        let mut a = 0.0f64;
        for i in 0..NC {
            out.c[i] += o.c[i];
            a += out.c[i].abs();
        }
        // |fl(x+y) - (x+y)| ≤ u |fl(x+y)|.
        out.r = self.r + o.r + Iv::sym(up(a * ERR) + TINY);
        out
    }
}

impl Sub for Tm {
    type Output = Tm;
    #[inline]
    fn sub(self, o: Tm) -> Tm {
        self + (-o)
    }
}

impl Neg for Tm {
    type Output = Tm;
    #[inline]
    fn neg(self) -> Tm {
        let mut out = self;
        for x in out.c.iter_mut() {
            *x = -*x;
        }
        out.r = -self.r;
        out
    }
}

impl Mul for Tm {
    type Output = Tm;
    fn mul(self, o: Tm) -> Tm {
        let pr = pairs();
        let mut out = Tm::zero();
        let (na, ta, nza) = self.norms_nz();
        let (nb, tb, nzb) = o.norms_nz();
        // Kept monomials: ξ-degree ≤ 2 and τ-degree ≤ KT.
        for &(a, b, g) in pr.v.iter() {
            let (a, b, g) = (a as usize, b as usize, g as usize);
            if !nza[a] || !nzb[b] {
                continue;
            }
            let ra = &self.c[at(a, 0)..at(a, 0) + KT + 1];
            let rb = &o.c[at(b, 0)..at(b, 0) + KT + 1];
            let dst = &mut out.c[at(g, 0)..at(g, 0) + KT + 1];
            for k in 0..=KT {
                let x = ra[k];
                if x == 0.0 {
                    continue;
                }
                for l in 0..=(KT - k) {
                    dst[k + l] += x * rb[l];
                }
            }
        }
        // Dropped: ξ-degree 3 or 4 (|monomial| ≤ 1) ...
        let drop_x = na[1] * nb[2] + na[2] * nb[1] + na[2] * nb[2];
        // ... and τ-degree > KT.
        let mut drop_t = 0.0;
        for k in 0..=KT {
            for l in (KT + 1 - k)..=KT {
                drop_t += ta[k] * tb[l];
            }
        }
        // Σ|c| = Σ_d na[d] (each already rounded up); round the sum up.
        let l1a = up((na[0] + na[1] + na[2]) * (1.0 + SUM));
        let l1b = up((nb[0] + nb[1] + nb[2]) * (1.0 + SUM));
        let round = l1a * l1b * ERR;
        let drop = up(up(up(drop_x + drop_t) * (1.0 + ERR)) + round) + TINY;
        // Remainders: (A + ra)(B + rb) - AB = A rb + ra B + ra rb.
        let zero = |r: Iv| r.lo == 0.0 && r.hi == 0.0;
        let mut r = self.r * o.r + Iv::sym(drop);
        if !zero(o.r) {
            r = r + self.poly_range() * o.r;
        }
        if !zero(self.r) {
            r = r + self.r * o.poly_range();
        }
        out.r = r;
        if !out.r.is_finite() {
            return Tm::entire();
        }
        out
    }
}

impl Div for Tm {
    type Output = Tm;
    fn div(self, o: Tm) -> Tm {
        // A constant divisor: divide the coefficients (cheaper and tighter).
        if o.c[1..].iter().all(|&x| x == 0.0) && o.r.lo == 0.0 && o.r.hi == 0.0 {
            let d = o.c[0];
            if d == 0.0 || !d.is_finite() {
                return Tm::entire();
            }
            let mut out = self;
            let mut a = 0.0;
            for x in out.c.iter_mut() {
                *x /= d;
                a += x.abs();
            }
            out.r = self.r / Iv::point(d) + Iv::sym(up(a * ERR) + TINY);
            return out;
        }
        self * o.recip()
    }
}

impl Scalar for Tm {
    fn cst(x: f64) -> Tm {
        Tm::constant(x)
    }
    fn sin(self) -> Tm {
        let x0 = Iv::point(self.c[0]);
        let s = x0.sin();
        let c = x0.cos();
        let f3 = -(self.lagrange_range().cos()) / Iv::point(6.0);
        self.compose(s, c, -(s / Iv::point(2.0)), f3)
    }
    fn cos(self) -> Tm {
        let x0 = Iv::point(self.c[0]);
        let s = x0.sin();
        let c = x0.cos();
        let f3 = self.lagrange_range().sin() / Iv::point(6.0);
        self.compose(c, -s, -(c / Iv::point(2.0)), f3)
    }
    fn sqrt(self) -> Tm {
        let x = self.lagrange_range();
        if !(x.lo > 0.0) || !self.is_finite() {
            return Tm::entire();
        }
        let x0 = Iv::point(self.c[0]);
        let s = x0.sqrt();
        let f1 = Iv::point(0.5) / s;
        let f2 = -(Iv::point(1.0) / (Iv::point(8.0) * x0 * s));
        // f''' = (3/8) x^{-5/2}; /6 → x^{-5/2}/16.
        let sx = x.sqrt();
        let f3 = Iv::point(1.0) / (Iv::point(16.0) * x.sqr() * sx);
        self.compose(s, f1, f2, f3)
    }
    fn atan(self) -> Tm {
        if !self.is_finite() {
            return Tm::entire();
        }
        let x0 = Iv::point(self.c[0]);
        let one = Iv::point(1.0);
        let q = one + x0.sqr();
        let f1 = one / q;
        let f2 = -(x0 / q.sqr());
        // f''' = (6x² - 2)/(1+x²)³; /6 → (3x² - 1)/(3 (1+x²)³).
        let x = self.lagrange_range();
        let qx = one + x.sqr();
        let f3 = (Iv::point(3.0) * x.sqr() - one) / (Iv::point(3.0) * qx * qx.sqr());
        self.compose(x0.atan(), f1, f2, f3)
    }
    fn scale(self, c: f64) -> Tm {
        self.scale_exact_err(c)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quad_index_is_a_bijection() {
        let mut seen = [false; NM];
        for i in 0..NX {
            for j in i..NX {
                let q = qidx(i, j);
                assert!((10..NM).contains(&q));
                assert!(!seen[q]);
                seen[q] = true;
            }
        }
    }
}
