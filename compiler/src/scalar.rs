//! The scalar trait the model is written against, once.
//!
//! The closed loop of `MODEL.md` is written a single time, generic over
//! [`Scalar`], and instantiated three ways: `f64` (simulation, golden tests),
//! [`Iv`] (sound enclosures of the vector field over boxes) and
//! [`Dual<Iv>`] (sound enclosures of its Jacobian, by forward-mode automatic
//! differentiation with interval coefficients). This is the `nalgebra`/
//! `rapier` idea: numeric code written once, so that the thing simulated and
//! the thing verified cannot drift apart.

use crate::interval::Iv;
use core::ops::{Add, Div, Mul, Neg, Sub};

pub trait Scalar:
    Copy
    + core::fmt::Debug
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + Div<Output = Self>
    + Neg<Output = Self>
{
    /// Division by a non-constant `b` is multiplication by a reciprocal
    /// computed from `b` alone (Taylor models: `a / b = a · (1/b)`). The
    /// quotient rule of [`Dual`] then computes that reciprocal once, not
    /// once per partial derivative, with identical results.
    const DIV_BY_RECIP: bool = false;
    /// The exact double `x` as a constant.
    fn cst(x: f64) -> Self;
    /// `1 / self` (with `DIV_BY_RECIP`, what `a / self` multiplies by).
    #[inline]
    fn recip(self) -> Self {
        Self::cst(1.0) / self
    }
    fn sin(self) -> Self;
    fn cos(self) -> Self;
    fn sqrt(self) -> Self;
    fn atan(self) -> Self;
    #[inline]
    fn sqr(self) -> Self {
        self * self
    }
    /// `self * c` for a double constant.
    #[inline]
    fn scale(self, c: f64) -> Self {
        self * Self::cst(c)
    }
    /// `xs[j] * m` for every `j`: the same products one by one, but a
    /// Taylor model scans the common factor once (a `Dual`'s value
    /// against each partial derivative: a third of the flow's time).
    #[inline]
    fn mul_right_all<const K: usize>(xs: &[Self; K], m: &Self) -> [Self; K] {
        core::array::from_fn(|j| xs[j] * *m)
    }
    /// `m * ys[j]` for every `j` (as [`Scalar::mul_right_all`]).
    #[inline]
    fn mul_left_all<const K: usize>(m: &Self, ys: &[Self; K]) -> [Self; K] {
        core::array::from_fn(|j| *m * ys[j])
    }
}

impl Scalar for f64 {
    #[inline]
    fn cst(x: f64) -> f64 {
        x
    }
    #[inline]
    fn sin(self) -> f64 {
        f64::sin(self)
    }
    #[inline]
    fn cos(self) -> f64 {
        f64::cos(self)
    }
    #[inline]
    fn sqrt(self) -> f64 {
        f64::sqrt(self)
    }
    #[inline]
    fn atan(self) -> f64 {
        f64::atan(self)
    }
}

impl Scalar for Iv {
    #[inline]
    fn cst(x: f64) -> Iv {
        Iv::point(x)
    }
    #[inline]
    fn sin(self) -> Iv {
        Iv::sin(self)
    }
    #[inline]
    fn cos(self) -> Iv {
        Iv::cos(self)
    }
    #[inline]
    fn sqrt(self) -> Iv {
        Iv::sqrt(self)
    }
    #[inline]
    fn atan(self) -> Iv {
        Iv::atan(self)
    }
    #[inline]
    fn sqr(self) -> Iv {
        Iv::sqr(self)
    }
}

/// Number of independent variables of a [`Dual`]: the 9 state components.
pub const NDUAL: usize = 9;

/// A first-order dual number: value and gradient with respect to the 9
/// state variables. With `S = Iv` every operation encloses the set of
/// (value, gradient) pairs over the box, by the chain rule evaluated in
/// interval arithmetic, so the gradient of an expression is enclosed over
/// every point of the box (mean-value/Jacobian enclosure).
#[derive(Clone, Copy, Debug)]
pub struct Dual<S> {
    pub v: S,
    pub d: [S; NDUAL],
    /// The gradient is known to be exactly zero (a constant): lets products
    /// and quotients with constants skip half their work.
    pub konst: bool,
}

impl<S: Scalar> Dual<S> {
    /// The `i`-th independent variable with value `v`.
    pub fn var(v: S, i: usize) -> Self {
        let mut d = [S::cst(0.0); NDUAL];
        d[i] = S::cst(1.0);
        Dual { v, d, konst: false }
    }
    /// A constant (zero gradient).
    pub fn konst(v: S) -> Self {
        Dual {
            v,
            d: [S::cst(0.0); NDUAL],
            konst: true,
        }
    }
    #[inline]
    fn chain(self, v: S, dv: S) -> Self {
        if self.konst {
            return Dual::konst(v);
        }
        let d = S::mul_right_all(&self.d, &dv);
        Dual { v, d, konst: false }
    }
}

impl<S: Scalar> Add for Dual<S> {
    type Output = Self;
    #[inline]
    fn add(self, o: Self) -> Self {
        let mut d = self.d;
        if o.konst {
            return Dual {
                v: self.v + o.v,
                ..self
            };
        }
        if self.konst {
            return Dual {
                v: self.v + o.v,
                ..o
            };
        }
        for (x, y) in d.iter_mut().zip(o.d) {
            *x = *x + y;
        }
        Dual {
            v: self.v + o.v,
            d,
            konst: false,
        }
    }
}
impl<S: Scalar> Sub for Dual<S> {
    type Output = Self;
    #[inline]
    fn sub(self, o: Self) -> Self {
        let mut d = self.d;
        if o.konst {
            return Dual {
                v: self.v - o.v,
                ..self
            };
        }
        if self.konst {
            return Dual {
                v: self.v - o.v,
                ..-o
            };
        }
        for (x, y) in d.iter_mut().zip(o.d) {
            *x = *x - y;
        }
        Dual {
            v: self.v - o.v,
            d,
            konst: false,
        }
    }
}
impl<S: Scalar> Neg for Dual<S> {
    type Output = Self;
    #[inline]
    fn neg(self) -> Self {
        let mut d = self.d;
        if !self.konst {
            for x in d.iter_mut() {
                *x = -*x;
            }
        }
        Dual {
            v: -self.v,
            d,
            konst: self.konst,
        }
    }
}
impl<S: Scalar> Mul for Dual<S> {
    type Output = Self;
    #[inline]
    fn mul(self, o: Self) -> Self {
        let v = self.v * o.v;
        match (self.konst, o.konst) {
            (true, true) => Dual::konst(v),
            (false, true) => Dual {
                v,
                d: S::mul_right_all(&self.d, &o.v),
                konst: false,
            },
            (true, false) => Dual {
                v,
                d: S::mul_left_all(&self.v, &o.d),
                konst: false,
            },
            (false, false) => {
                let mut d = S::mul_right_all(&self.d, &o.v);
                let vy = S::mul_left_all(&self.v, &o.d);
                for (x, y) in d.iter_mut().zip(vy) {
                    *x = *x + y;
                }
                Dual { v, d, konst: false }
            }
        }
    }
}
impl<S: Scalar> Div for Dual<S> {
    type Output = Self;
    #[inline]
    fn div(self, o: Self) -> Self {
        // (a/b)' = (a' - (a/b) b') / b
        let q = self.v / o.v;
        match (self.konst, o.konst) {
            (true, true) => Dual::konst(q),
            (false, true) => Dual {
                v: q,
                d: self.d.map(|x| x / o.v),
                konst: false,
            },
            _ if S::DIV_BY_RECIP => {
                // Here `q` was `self.v * r`: the same `r` for every part.
                let r = o.v.recip();
                let mut d = self.d;
                for (x, y) in d.iter_mut().zip(S::mul_left_all(&q, &o.d)) {
                    *x = *x - y;
                }
                let d = S::mul_right_all(&d, &r);
                Dual {
                    v: q,
                    d,
                    konst: false,
                }
            }
            _ => {
                let mut d = self.d;
                for (x, y) in d.iter_mut().zip(o.d) {
                    *x = (*x - q * y) / o.v;
                }
                Dual {
                    v: q,
                    d,
                    konst: false,
                }
            }
        }
    }
}

impl<S: Scalar> Scalar for Dual<S> {
    #[inline]
    fn cst(x: f64) -> Self {
        Dual::konst(S::cst(x))
    }
    #[inline]
    fn sin(self) -> Self {
        self.chain(self.v.sin(), self.v.cos())
    }
    #[inline]
    fn cos(self) -> Self {
        self.chain(self.v.cos(), -self.v.sin())
    }
    #[inline]
    fn sqrt(self) -> Self {
        let r = self.v.sqrt();
        self.chain(r, S::cst(0.5) / r)
    }
    #[inline]
    fn atan(self) -> Self {
        self.chain(self.v.atan(), S::cst(1.0) / (S::cst(1.0) + self.v.sqr()))
    }
    #[inline]
    fn sqr(self) -> Self {
        self.chain(self.v.sqr(), self.v.scale(2.0))
    }
    #[inline]
    fn scale(self, c: f64) -> Self {
        let k = S::cst(c);
        if self.konst {
            return Dual::konst(self.v * k);
        }
        let d = S::mul_right_all(&self.d, &k);
        Dual {
            v: self.v * k,
            d,
            konst: false,
        }
    }
}
