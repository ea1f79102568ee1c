//! The scalar trait the model is written against, once.
//!
//! The closed loop of `MODEL.md` is written a single time, generic over
//! [`Scalar`], and instantiated three ways: `f64` (simulation, golden tests),
//! [`Iv`] (sound enclosures of the vector field over boxes) and
//! [`Dual<Iv>`] (sound enclosures of its Jacobian, by forward-mode automatic
//! differentiation with interval coefficients). This is the `nalgebra`/
//! `rapier` idea: numeric code written once, so that the thing simulated and
//! the thing verified cannot drift apart.

// A dual's partials and the operands' masks are parallel arrays indexed by
// the variable.
#![allow(clippy::needless_range_loop)]

use crate::interval::Iv;
use core::ops::{Add, AddAssign, Div, Mul, Neg, Sub, SubAssign};

/// The right operand may also be given by reference (`a * &b`): a Taylor
/// model is 2–7 KB and a `Dual` of them ten times that, so the model's hot
/// code passes the operands it reuses by reference, and an operation on a
/// temporary left operand can work in its storage, instead of copying both
/// operands into every call.
pub trait Scalar:
    Copy
    + core::fmt::Debug
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + Div<Output = Self>
    + Neg<Output = Self>
    + for<'a> Add<&'a Self, Output = Self>
    + for<'a> Sub<&'a Self, Output = Self>
    + for<'a> Mul<&'a Self, Output = Self>
    + for<'a> Div<&'a Self, Output = Self>
    + for<'a> AddAssign<&'a Self>
    + for<'a> SubAssign<&'a Self>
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
    /// `(self.sin(), self.cos())`, with identical results: a Taylor model
    /// composes both from the same powers of its non-constant part, a
    /// `Dual` evaluates its value's pair once for both.
    #[inline]
    fn sin_cos(&self) -> (Self, Self) {
        (self.sin(), self.cos())
    }
    fn sqrt(self) -> Self;
    fn atan(self) -> Self;
    /// `*self = -*self`, in place (for a Taylor model, without moving it).
    #[inline]
    fn neg_assign(&mut self) {
        *self = -*self;
    }
    #[inline]
    fn sqr(self) -> Self {
        self * self
    }
    /// `self * c` for a double constant.
    #[inline]
    fn scale(self, c: f64) -> Self {
        self * Self::cst(c)
    }
    /// `xs[j] = xs[j] * m` for every `j` in `mask`, in place: the same
    /// products one by one, but a Taylor model scans the common factor
    /// once (a `Dual`'s value against each of its partials), and a `Dual`'s
    /// partials are not moved through a returned array.
    #[inline]
    fn mul_right_all_assign<const K: usize>(xs: &mut [Self; K], m: &Self, mask: u16) {
        for j in 0..K {
            if mask >> j & 1 == 1 {
                xs[j] = xs[j] * *m;
            }
        }
    }
    /// `acc[j] = acc[j] ± m * ys[j]` (or `±m * ys[j]` where `acc_mask`
    /// lacks `j`; `−` if `sub`) for every `j` in `mask`, in place: the
    /// terms of `Dual`'s product and quotient rules, `m` scanned once (as
    /// [`Scalar::mul_right_all_assign`]).
    #[inline]
    fn mul_left_all_add<const K: usize>(
        acc: &mut [Self; K],
        acc_mask: u16,
        m: &Self,
        ys: &[Self; K],
        mask: u16,
        sub: bool,
    ) {
        for j in 0..K {
            if mask >> j & 1 == 1 {
                let t = *m * ys[j];
                accumulate(&mut acc[j], acc_mask >> j & 1 == 1, t, sub);
            }
        }
    }
    /// What a product needs to know of an operand besides its value (a
    /// Taylor model's scan: which rows are non-zero, norms per degree,
    /// range), for a factor of several products: computed once by
    /// [`Scalar::prep`] and handed to [`Scalar::mul_prepped`] (see
    /// [`Shared`]). Nothing for `f64` and intervals.
    type Prep;
    /// `self`'s [`Scalar::Prep`].
    fn prep(&self) -> Self::Prep;
    /// `self * o`, bit for bit, given `pa = self.prep()` and `po =
    /// o.prep()`; both operands by reference, so neither is copied.
    fn mul_prepped(&self, pa: &Self::Prep, o: &Self, po: &Self::Prep) -> Self;
}

/// `a ← a ± t`, or `a ← ±t` if `a` is absent (`has_a` false), in place:
/// one term of [`Scalar::mul_left_all_add`].
#[inline]
pub(crate) fn accumulate<S: Scalar>(a: &mut S, has_a: bool, t: S, sub: bool) {
    match (has_a, sub) {
        (true, false) => *a += &t,
        (true, true) => *a -= &t,
        (false, false) => *a = t,
        (false, true) => {
            *a = t;
            a.neg_assign();
        }
    }
}

/// A value and its [`Scalar::Prep`], for a factor the model multiplies
/// by several times (the attitude's sines and cosines, `b3`, the rates'
/// inputs): a Taylor model is scanned once for all its products instead
/// of once per product, and a product of equal orders copies neither
/// operand. The fields are private
/// and set once, so the preparation always belongs to the value.
pub struct Shared<S: Scalar> {
    v: S,
    p: S::Prep,
}

impl<S: Scalar> Shared<S> {
    #[inline]
    pub fn new(v: S) -> Self {
        let p = v.prep();
        Shared { v, p }
    }
    /// The value.
    #[inline]
    pub fn v(&self) -> &S {
        &self.v
    }
    /// `self * o`, bit for bit.
    #[inline]
    pub fn mul(&self, o: &Shared<S>) -> S {
        self.v.mul_prepped(&self.p, &o.v, &o.p)
    }
    /// `self * o` for an `o` used once, bit for bit.
    #[inline]
    pub fn mul_by(&self, o: &S) -> S {
        self.v.mul_prepped(&self.p, o, &o.prep())
    }
}

impl Scalar for f64 {
    type Prep = ();
    #[inline]
    fn prep(&self) {}
    #[inline]
    fn mul_prepped(&self, _: &(), o: &f64, _: &()) -> f64 {
        *self * *o
    }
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
    type Prep = ();
    #[inline]
    fn prep(&self) {}
    #[inline]
    fn mul_prepped(&self, _: &(), o: &Iv, _: &()) -> Iv {
        *self * *o
    }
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
    /// The partial derivatives; those outside `nz` are exactly zero.
    pub d: [S; NDUAL],
    /// Which partials may be non-zero (bit `j`: `∂/∂x_j`). Most
    /// intermediate values of the model depend on a few state components
    /// (the rotation on the attitude alone), so products and sums skip the
    /// partials that are structurally zero: with Taylor models, half of
    /// the Jacobian's work.
    pub nz: u16,
}

/// Bit `j` of `mask`.
#[inline]
fn has(mask: u16, j: usize) -> bool {
    mask >> j & 1 == 1
}

impl<S: Scalar> Dual<S> {
    /// The `i`-th independent variable with value `v`.
    pub fn var(v: S, i: usize) -> Self {
        let mut d = [S::cst(0.0); NDUAL];
        d[i] = S::cst(1.0);
        Dual { v, d, nz: 1 << i }
    }
    /// A constant (zero gradient).
    pub fn konst(v: S) -> Self {
        Dual {
            v,
            d: [S::cst(0.0); NDUAL],
            nz: 0,
        }
    }
    #[inline]
    fn chain(mut self, v: S, dv: S) -> Self {
        S::mul_right_all_assign(&mut self.d, &dv, self.nz);
        self.v = v;
        self
    }
}

// Sums and negation in place, partial by partial (a `Dual` of Taylor
// models is ten of them: by value each partial was moved twice).
impl<S: Scalar> AddAssign<&Dual<S>> for Dual<S> {
    #[inline]
    fn add_assign(&mut self, o: &Self) {
        for j in 0..NDUAL {
            match (has(self.nz, j), has(o.nz, j)) {
                (true, true) => self.d[j] += &o.d[j],
                (false, true) => self.d[j] = o.d[j],
                _ => {}
            }
        }
        self.v += &o.v;
        self.nz |= o.nz;
    }
}
impl<S: Scalar> SubAssign<&Dual<S>> for Dual<S> {
    #[inline]
    fn sub_assign(&mut self, o: &Self) {
        for j in 0..NDUAL {
            match (has(self.nz, j), has(o.nz, j)) {
                (true, true) => self.d[j] -= &o.d[j],
                (false, true) => {
                    self.d[j] = o.d[j];
                    self.d[j].neg_assign();
                }
                _ => {}
            }
        }
        self.v -= &o.v;
        self.nz |= o.nz;
    }
}
impl<S: Scalar> Add<&Dual<S>> for Dual<S> {
    type Output = Self;
    #[inline]
    fn add(mut self, o: &Self) -> Self {
        self += o;
        self
    }
}
impl<S: Scalar> Sub<&Dual<S>> for Dual<S> {
    type Output = Self;
    #[inline]
    fn sub(mut self, o: &Self) -> Self {
        self -= o;
        self
    }
}
impl<S: Scalar> Neg for Dual<S> {
    type Output = Self;
    #[inline]
    fn neg(mut self) -> Self {
        self.neg_assign();
        self
    }
}
impl<S: Scalar> Mul<&Dual<S>> for Dual<S> {
    type Output = Self;
    #[inline]
    fn mul(mut self, o: &Self) -> Self {
        // (ab)' = a' b + a b', each term only where its factor's partial
        // may be non-zero (in place: the partials are not moved).
        S::mul_right_all_assign(&mut self.d, &o.v, self.nz);
        if o.nz != 0 {
            S::mul_left_all_add(&mut self.d, self.nz, &self.v, &o.d, o.nz, false);
        }
        self.v = self.v * &o.v;
        self.nz |= o.nz;
        self
    }
}
impl<S: Scalar> Div<&Dual<S>> for Dual<S> {
    type Output = Self;
    #[inline]
    fn div(mut self, o: &Self) -> Self {
        // (a/b)' = (a' - (a/b) b') / b
        let q = self.v / &o.v;
        let nz = self.nz | o.nz;
        if o.nz == 0 {
            for (j, x) in self.d.iter_mut().enumerate() {
                if has(self.nz, j) {
                    *x = *x / &o.v;
                }
            }
            self.v = q;
            return self;
        }
        S::mul_left_all_add(&mut self.d, self.nz, &q, &o.d, o.nz, true);
        if S::DIV_BY_RECIP {
            // Here `q` was `self.v * r`: the same `r` for every part.
            let r = o.v.recip();
            S::mul_right_all_assign(&mut self.d, &r, nz);
        } else {
            for (j, x) in self.d.iter_mut().enumerate() {
                if has(nz, j) {
                    *x = *x / &o.v;
                }
            }
        }
        self.v = q;
        self.nz = nz;
        self
    }
}

// By value: the same operations.
macro_rules! dual_by_value {
    ($($tr:ident $f:ident),*) => {$(
        impl<S: Scalar> $tr for Dual<S> {
            type Output = Self;
            #[inline]
            fn $f(self, o: Self) -> Self {
                $tr::$f(self, &o)
            }
        }
    )*};
}
dual_by_value!(Add add, Sub sub, Mul mul, Div div);

/// A [`Dual`]'s [`Scalar::Prep`]: its value's and each partial's that
/// may be non-zero.
pub struct DualPrep<S: Scalar> {
    v: S::Prep,
    d: [Option<S::Prep>; NDUAL],
}

impl<S: Scalar> Scalar for Dual<S> {
    type Prep = DualPrep<S>;
    /// Partial by partial.
    #[inline]
    fn neg_assign(&mut self) {
        for (j, x) in self.d.iter_mut().enumerate() {
            if has(self.nz, j) {
                x.neg_assign();
            }
        }
        self.v.neg_assign();
    }
    #[inline]
    fn prep(&self) -> DualPrep<S> {
        DualPrep {
            v: self.v.prep(),
            d: core::array::from_fn(|j| has(self.nz, j).then(|| self.d[j].prep())),
        }
    }
    /// [`Dual`]'s product, term for term in the same order, each term by
    /// `S::mul_prepped` (which is `S`'s product bit for bit, as are
    /// `mul_right_all_assign` and `mul_left_all_add`).
    #[inline]
    fn mul_prepped(&self, pa: &DualPrep<S>, o: &Self, po: &DualPrep<S>) -> Self {
        // A partial not prepared (never, for preps of these values) is
        // multiplied plainly: the same product.
        let term = |x: &S, px: Option<&S::Prep>, y: &S, py: Option<&S::Prep>| match (px, py) {
            (Some(px), Some(py)) => x.mul_prepped(px, y, py),
            _ => *x * *y,
        };
        // (Written into a copy of `self`: the partials are not moved again.)
        let mut out = *self;
        for j in 0..NDUAL {
            if has(self.nz, j) {
                out.d[j] = term(&self.d[j], pa.d[j].as_ref(), &o.v, Some(&po.v));
            }
        }
        if o.nz != 0 {
            for j in 0..NDUAL {
                if !has(o.nz, j) {
                    continue;
                }
                let vy = term(&self.v, Some(&pa.v), &o.d[j], po.d[j].as_ref());
                out.d[j] = if has(self.nz, j) { out.d[j] + &vy } else { vy };
            }
        }
        out.v = self.v.mul_prepped(&pa.v, &o.v, &po.v);
        out.nz = self.nz | o.nz;
        out
    }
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
    fn sin_cos(&self) -> (Self, Self) {
        let (s, c) = self.v.sin_cos();
        (self.chain(s, c), self.chain(c, -s))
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
        let mut out = self;
        out.v = out.v * k;
        S::mul_right_all_assign(&mut out.d, &k, out.nz);
        out
    }
}
