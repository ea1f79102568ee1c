//! Outward-rounded interval arithmetic on `f64`.
//!
//! Why hand-rolled: `inari` needs AVX/FMA target flags and GMP/MPFR; the reach
//! engine only needs the four operations, `sqrt`, `sin`, `cos` and `atan`.
//!
//! Soundness argument (IEEE 754, round-to-nearest, which Rust guarantees):
//! for `+ - * /` and `sqrt` the computed result is the exact result rounded
//! to nearest, so one step of `next_down`/`next_up` of the rounded endpoint
//! encloses the exact one. `sin`, `cos` and `atan` come from the platform
//! libm, which is not correctly rounded; glibc documents errors below 1 ulp
//! for them, and we widen their results by [`LIBM_ULPS`] ulps (plus an
//! absolute `f64::MIN_POSITIVE` for results near zero), then clamp to the
//! functions' true ranges. Any NaN makes the interval `[-inf, inf]`-like
//! ("entire"); callers detect non-finite enclosures and fail closed.

use core::ops::{Add, Div, Mul, Neg, Sub};

/// Ulps by which results of libm transcendental functions are widened.
pub const LIBM_ULPS: u32 = 4;

/// A closed interval `[lo, hi]` of reals, `lo <= hi`, possibly unbounded.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Iv {
    pub lo: f64,
    pub hi: f64,
}

#[inline]
fn dn(x: f64) -> f64 {
    x.next_down()
}
#[inline]
fn up(x: f64) -> f64 {
    x.next_up()
}

fn widen_dn(x: f64) -> f64 {
    let mut y = x;
    for _ in 0..LIBM_ULPS {
        y = y.next_down();
    }
    y - f64::MIN_POSITIVE
}
fn widen_up(x: f64) -> f64 {
    let mut y = x;
    for _ in 0..LIBM_ULPS {
        y = y.next_up();
    }
    y + f64::MIN_POSITIVE
}

/// Enclosure of pi/2 (the double nearest is below pi/2, next_up is above).
const HALF_PI_LO: f64 = core::f64::consts::FRAC_PI_2;
const HALF_PI_HI: f64 = 1.570_796_326_794_896_8; // FRAC_PI_2.next_up()
const TWO_PI_LO: f64 = core::f64::consts::TAU; // TAU double < 2 pi
const PI_LO: f64 = core::f64::consts::PI;

impl Iv {
    pub const ENTIRE: Iv = Iv {
        lo: f64::NEG_INFINITY,
        hi: f64::INFINITY,
    };

    /// The degenerate interval holding exactly the double `x`.
    #[inline]
    pub const fn point(x: f64) -> Iv {
        Iv { lo: x, hi: x }
    }

    /// `[lo, hi]`; an invalid pair (NaN, or lo > hi) gives `ENTIRE`.
    #[inline]
    pub fn new(lo: f64, hi: f64) -> Iv {
        if lo <= hi {
            Iv { lo, hi }
        } else {
            Iv::ENTIRE
        }
    }

    /// `[-r, r]` for `r >= 0`.
    #[inline]
    pub fn sym(r: f64) -> Iv {
        Iv::new(-r, r)
    }

    #[inline]
    fn norm(lo: f64, hi: f64) -> Iv {
        if lo.is_nan() || hi.is_nan() {
            Iv::ENTIRE
        } else {
            Iv { lo, hi }
        }
    }

    pub fn is_finite(self) -> bool {
        self.lo.is_finite() && self.hi.is_finite()
    }

    /// Midpoint (a double inside the interval, for finite intervals).
    pub fn mid(self) -> f64 {
        let m = 0.5 * self.lo + 0.5 * self.hi;
        m.clamp(self.lo, self.hi)
    }

    /// An upper bound of the radius about `mid()`.
    pub fn rad(self) -> f64 {
        let m = self.mid();
        up(up(self.hi - m).max(up(m - self.lo)))
    }

    /// Upper bound of the width.
    pub fn width(self) -> f64 {
        up(self.hi - self.lo)
    }

    /// Upper bound of `max |x|` over the interval.
    pub fn mag(self) -> f64 {
        self.lo.abs().max(self.hi.abs())
    }

    pub fn contains(self, x: f64) -> bool {
        self.lo <= x && x <= self.hi
    }

    pub fn subset_of(self, other: Iv) -> bool {
        other.lo <= self.lo && self.hi <= other.hi
    }

    /// Is `self` strictly inside `other` (both endpoints)?
    pub fn interior_of(self, other: Iv) -> bool {
        other.lo < self.lo && self.hi < other.hi
    }

    pub fn hull(self, other: Iv) -> Iv {
        Iv::norm(self.lo.min(other.lo), self.hi.max(other.hi))
    }

    pub fn sqr(self) -> Iv {
        let (a, b) = (self.lo, self.hi);
        if a >= 0.0 {
            Iv::norm(dn(a * a), up(b * b))
        } else if b <= 0.0 {
            Iv::norm(dn(b * b), up(a * a))
        } else {
            let m = a.abs().max(b.abs());
            Iv::norm(0.0, up(m * m))
        }
    }

    pub fn sqrt(self) -> Iv {
        if self.hi < 0.0 || self.lo.is_nan() {
            return Iv::ENTIRE;
        }
        let lo = if self.lo <= 0.0 {
            0.0
        } else {
            dn(self.lo.sqrt()).max(0.0)
        };
        Iv::norm(lo, up(self.hi.sqrt()))
    }

    pub fn recip(self) -> Iv {
        if self.lo <= 0.0 && self.hi >= 0.0 {
            return Iv::ENTIRE;
        }
        Iv::norm(dn(1.0 / self.hi), up(1.0 / self.lo))
    }

    pub fn sin(self) -> Iv {
        if !self.is_finite() || self.hi - self.lo >= TWO_PI_LO {
            return Iv::new(-1.0, 1.0);
        }
        let (sa, sb) = (self.lo.sin(), self.hi.sin());
        let mut lo = widen_dn(sa.min(sb));
        let mut hi = widen_up(sa.max(sb));
        // Inside [-1.5, 1.5] ⊂ (-pi/2, pi/2) sin is increasing: no extremum.
        if self.lo >= -1.5 && self.hi <= 1.5 {
            return Iv::norm(lo.max(-1.0), hi.min(1.0));
        }
        // Maxima at pi/2 + 2k pi, minima at -pi/2 + 2k pi. The tests use a
        // widened argument so rounding can only add extrema, never miss one.
        if contains_phase(self, HALF_PI_LO, HALF_PI_HI) {
            hi = 1.0;
        }
        if contains_phase(self, -HALF_PI_HI, -HALF_PI_LO) {
            lo = -1.0;
        }
        Iv::norm(lo.max(-1.0), hi.min(1.0))
    }

    pub fn cos(self) -> Iv {
        if !self.is_finite() || self.hi - self.lo >= TWO_PI_LO {
            return Iv::new(-1.0, 1.0);
        }
        let (ca, cb) = (self.lo.cos(), self.hi.cos());
        let mut lo = widen_dn(ca.min(cb));
        let mut hi = widen_up(ca.max(cb));
        // Inside [-3, 3] ⊂ (-pi, pi) the only extremum is the maximum at 0.
        if self.lo >= -3.0 && self.hi <= 3.0 {
            if self.lo <= 0.0 && 0.0 <= self.hi {
                hi = 1.0;
            }
            return Iv::norm(lo.max(-1.0), hi.min(1.0));
        }
        // Maxima at 2k pi, minima at pi + 2k pi.
        if contains_phase(self, 0.0, 0.0) {
            hi = 1.0;
        }
        if contains_phase(self, PI_LO, up(PI_LO)) {
            lo = -1.0;
        }
        Iv::norm(lo.max(-1.0), hi.min(1.0))
    }

    pub fn atan(self) -> Iv {
        // atan is increasing with range (-pi/2, pi/2).
        let lo = if self.lo == f64::NEG_INFINITY {
            -HALF_PI_HI
        } else {
            widen_dn(self.lo.atan()).max(-HALF_PI_HI)
        };
        let hi = if self.hi == f64::INFINITY {
            HALF_PI_HI
        } else {
            widen_up(self.hi.atan()).min(HALF_PI_HI)
        };
        Iv::norm(lo, hi)
    }
}

/// Does `x` contain some `c + 2 k pi` with `c` in `[c_lo, c_hi]`?
/// Conservative: may answer yes when the true answer is no, never the reverse.
fn contains_phase(x: Iv, c_lo: f64, c_hi: f64) -> bool {
    // k ranges over integers with c + 2k pi in x, i.e.
    // (x.lo - c)/2pi <= k <= (x.hi - c)/2pi. Widen generously (1e-9 relative).
    let two_pi = TWO_PI_LO;
    let kmin = ((x.lo - c_hi) / two_pi).floor() - 1.0;
    let kmax = ((x.hi - c_lo) / two_pi).ceil() + 1.0;
    let mut k = kmin;
    while k <= kmax {
        // Enclose c + 2 k pi: 2 pi lies in [TAU, next_up(TAU)].
        let t1 = k * two_pi;
        let t2 = k * up(two_pi);
        let p_lo = dn(dn(c_lo + t1.min(t2)) - 1e-12 * (1.0 + k.abs()));
        let p_hi = up(up(c_hi + t1.max(t2)) + 1e-12 * (1.0 + k.abs()));
        if p_hi >= x.lo && p_lo <= x.hi {
            return true;
        }
        k += 1.0;
    }
    false
}

impl Add for Iv {
    type Output = Iv;
    #[inline]
    fn add(self, o: Iv) -> Iv {
        Iv::norm(dn(self.lo + o.lo), up(self.hi + o.hi))
    }
}

impl Sub for Iv {
    type Output = Iv;
    #[inline]
    fn sub(self, o: Iv) -> Iv {
        Iv::norm(dn(self.lo - o.hi), up(self.hi - o.lo))
    }
}

impl Neg for Iv {
    type Output = Iv;
    #[inline]
    fn neg(self) -> Iv {
        Iv {
            lo: -self.hi,
            hi: -self.lo,
        }
    }
}

impl Mul for Iv {
    type Output = Iv;
    #[inline]
    fn mul(self, o: Iv) -> Iv {
        let (a, b, c, d) = (self.lo, self.hi, o.lo, o.hi);
        // Exact zero times anything finite is exact: avoid widening 0 * x.
        if (a == 0.0 && b == 0.0 || c == 0.0 && d == 0.0) && self.is_finite() && o.is_finite() {
            return Iv::point(0.0);
        }
        // Sign cases (both non-negative / both non-positive / one of each)
        // need two products; the mixed case needs four.
        let (lo, hi) = if a >= 0.0 && c >= 0.0 {
            (a * c, b * d)
        } else if b <= 0.0 && d <= 0.0 {
            (b * d, a * c)
        } else if a >= 0.0 && d <= 0.0 {
            (b * c, a * d)
        } else if b <= 0.0 && c >= 0.0 {
            (a * d, b * c)
        } else {
            let p1 = a * c;
            let p2 = a * d;
            let p3 = b * c;
            let p4 = b * d;
            if p1.is_nan() || p2.is_nan() || p3.is_nan() || p4.is_nan() {
                return Iv::ENTIRE;
            }
            (p1.min(p2).min(p3.min(p4)), p1.max(p2).max(p3.max(p4)))
        };
        if lo.is_nan() || hi.is_nan() {
            return Iv::ENTIRE;
        }
        Iv {
            lo: dn(lo),
            hi: up(hi),
        }
    }
}

// The by-reference right operand `Scalar` asks for (an `Iv` is two doubles:
// it is simply copied).
macro_rules! by_ref_rhs {
    ($($tr:ident $f:ident),*) => {$(
        impl core::ops::$tr<&Iv> for Iv {
            type Output = Iv;
            #[inline]
            fn $f(self, o: &Iv) -> Iv {
                core::ops::$tr::$f(self, *o)
            }
        }
    )*};
}
by_ref_rhs!(Add add, Sub sub, Mul mul, Div div);

// The in-place sums `Scalar` asks for: the same operations.
impl core::ops::AddAssign<&Iv> for Iv {
    #[inline]
    fn add_assign(&mut self, o: &Iv) {
        *self = *self + *o;
    }
}
impl core::ops::SubAssign<&Iv> for Iv {
    #[inline]
    fn sub_assign(&mut self, o: &Iv) {
        *self = *self - *o;
    }
}

impl Div for Iv {
    type Output = Iv;
    #[inline]
    fn div(self, o: Iv) -> Iv {
        if o.lo <= 0.0 && o.hi >= 0.0 {
            return Iv::ENTIRE;
        }
        let (a, b, c, d) = (self.lo, self.hi, o.lo, o.hi);
        let q = [a / c, a / d, b / c, b / d];
        if q.iter().any(|v| v.is_nan()) {
            return Iv::ENTIRE;
        }
        let lo = q[0].min(q[1]).min(q[2].min(q[3]));
        let hi = q[0].max(q[1]).max(q[2].max(q[3]));
        Iv::norm(dn(lo), up(hi))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn basic_ops_enclose() {
        let a = Iv::new(0.1, 0.2);
        let b = Iv::new(-0.3, 0.7);
        for &x in &[0.1, 0.15, 0.2] {
            for &y in &[-0.3, 0.0, 0.7] {
                assert!((a + b).contains(x + y));
                assert!((a - b).contains(x - y));
                assert!((a * b).contains(x * y));
            }
        }
        assert!(!(a / b).is_finite());
        assert!((b / a).contains(-3.0));
        assert!(Iv::point(2.0).sqrt().contains(2f64.sqrt()));
    }

    #[test]
    fn mul_sign_cases_enclose() {
        let vals = [-3.5, -1.0, -0.25, 0.0, 0.5, 2.0, 7.0];
        for &a in &vals {
            for &b in &vals {
                if a > b {
                    continue;
                }
                for &c in &vals {
                    for &d in &vals {
                        if c > d {
                            continue;
                        }
                        let p = Iv::new(a, b) * Iv::new(c, d);
                        for x in [a, b, 0.5 * (a + b)] {
                            for y in [c, d, 0.5 * (c + d)] {
                                assert!(p.contains(x * y), "[{a},{b}]*[{c},{d}] ∌ {x}*{y}");
                            }
                        }
                        // Tight: the true endpoints are products of endpoints.
                        let ps = [a * c, a * d, b * c, b * d];
                        let lo = ps.iter().cloned().fold(f64::INFINITY, f64::min);
                        let hi = ps.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
                        assert!(
                            p.lo <= lo
                                && p.hi >= hi
                                && p.lo >= lo.next_down()
                                && p.hi <= hi.next_up()
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn trig_extrema() {
        let s = Iv::new(1.0, 2.0).sin();
        assert_eq!(s.hi, 1.0);
        assert!(s.lo <= 1f64.sin());
        let c = Iv::new(-0.1, 0.2).cos();
        assert_eq!(c.hi, 1.0);
        assert!(c.lo <= 0.2f64.cos());
        let c = Iv::new(3.0, 3.5).cos();
        assert_eq!(c.lo, -1.0);
        let s = Iv::new(-2.0, -1.0).sin();
        assert_eq!(s.lo, -1.0);
        // Monotone piece: no extremum claimed.
        let s = Iv::new(0.1, 0.2).sin();
        assert!(s.hi < 0.21 && s.lo > 0.09);
        // Sampled enclosure over many intervals.
        let mut x = -7.0;
        while x < 7.0 {
            let iv = Iv::new(x, x + 0.37);
            let (si, ci) = (iv.sin(), iv.cos());
            for k in 0..=20 {
                let t = x + 0.37 * k as f64 / 20.0;
                assert!(si.contains(t.sin()) && ci.contains(t.cos()), "{t}");
            }
            x += 0.173;
        }
    }

    #[test]
    fn atan_encloses() {
        let a = Iv::new(-3.0, 0.5).atan();
        assert!(a.contains((-3f64).atan()) && a.contains(0.5f64.atan()));
        assert!(Iv::ENTIRE.atan().hi >= core::f64::consts::FRAC_PI_2);
    }
}
