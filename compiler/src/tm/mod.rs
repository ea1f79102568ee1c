//! A higher-order (Taylor-model) validated reach engine, with the contract
//! of [`crate::reach::tube`].
//!
//! # Method
//!
//! As in `reach`, we integrate the deviation `e = x - x_ref(t)`,
//! `e' = F(t, e)`, `F(t, 0) = 0`. The initial set is
//! `e₀ = diag(guard) ξ`, `ξ ∈ [-1, 1]^9`. At each step end `t_k` the set of
//! deviations is enclosed as
//!
//! ```text
//! E_k ⊆ { P_k(ξ) + z : ξ ∈ [-1,1]^9, z ∈ Z_k }
//! ```
//!
//! with `P_k` a polynomial of degree ≤ 3 (`poly::DEG`) in `ξ` with double coefficients and
//! `Z_k` a zero-centred zonotope holding every error committed so far
//! (truncation, Lagrange remainders, rounding). One step `[t_k, t_k + h]`:
//!
//! 1. **Taylor-model Picard iteration** for the flow from the polynomial
//!    part: with `t = t_k + h τ`, the Picard operator
//!    `Φ(x)(ξ, τ) = P_k(ξ) + h ∫_0^τ F(t_k + h σ, x(ξ, σ)) dσ` is evaluated in
//!    Taylor-model arithmetic ([`poly::Tm`], variables `ξ` and `τ`), the
//!    reference and feed-forward being themselves Taylor models in `τ`
//!    (`model::feed_forward` run on `Tm`, so `F` is the model's own code). A
//!    polynomial `p` is obtained by iterating `Φ` on polynomials, then a
//!    remainder interval vector `W` is sought with `Φ(p + W) ⊆ p + W`. By
//!    Schauder's fixed-point theorem (the Picard operator is compact on the
//!    convex set `p + W` of continuous functions) the solution from `P_k(ξ)`
//!    lies in `p + W` for all `ξ` and `τ ∈ [0, 1]` (K. Makino & M. Berz,
//!    *Verified integration of ODEs and flows using differential algebraic
//!    methods on high-order Taylor models*, Reliable Computing 4, 1998,
//!    Thm. 1; Makino & Berz, *Suppression of the wrapping effect by Taylor
//!    model-based verified integrators: long-term stabilization by
//!    preconditioning*, IJDEA 10(4), 2005, §2).
//! 2. **Errors, first order**: for `z ∈ Z_k`, by the mean-value theorem
//!    `φ_h(P_k(ξ) + z) = φ_h(P_k(ξ)) + M̃ z`, `M̃` the mean of `Dφ_h` on the
//!    segment `P_k(ξ) + s z`, `s ∈ [0,1]` (Lohner 1987). Every solution from
//!    that segment stays in `x(ξ, τ) + [Y]|z|` with `|Y - I| ≤ exp(hA) - I`
//!    entrywise, `A = |J|` over the a-priori box of `B ⊇ range(P_k) +
//!    box(Z_k)` (as in `reach`). `D_e F` is evaluated on that Taylor model
//!    (`Dual<Tm>`), kept affine in `ξ` with an interval rest (entrywise the
//!    tighter of that and the interval Jacobian over the a-priori box), and
//!    the Dyson series with the Grönwall tail is summed in the affine-matrix
//!    arithmetic of [`affine`], giving `M̃ ∈ M₀ + Σ ξ_i M_i ± R` for each
//!    `ξ`. The error zonotope has generators affine in `ξ` and is mapped
//!    exactly to first order in `ξ`; the rest is boxed, the fresh remainder
//!    `W(τ=1)` joins as a box, and Girard's order reduction bounds the
//!    generator count. This is the "remainder as linear noise symbols"
//!    variant of Taylor models (cf. the symbolic remainders of X. Chen &
//!    S. Sankaranarayanan, *Decomposed reachability analysis for nonlinear
//!    systems*, RTSS 2016), with the noise symbols' coefficients affine in
//!    the initial variables: the polynomial part carries the whole initial
//!    box through the nonlinear flow to second order, the zonotope only the
//!    errors, and only the non-affine part of the Jacobian's variation is
//!    wrapped.
//!
//! The tube over a step is `x_ref([t_k, t_k+h]) + (range(p + W) ⊕ [Y] Z_k)`,
//! intersected with the a-priori box.
//! The flight ends at the first step end `t* ≥ T(d)` at which
//! `range(P) + box(Z)` fits in the guard half-widths, as in `reach`.

// Indexed loops over parallel coefficient arrays read closest to the
// formulas; negated comparisons (`!(x < y)`) are deliberate: they fail
// closed on NaN.
#![allow(clippy::needless_range_loop, clippy::neg_cmp_op_on_partial_ord)]

pub mod affine;
pub mod frame;
pub mod lohner;
pub mod poly;

use crate::flight::TubeStep;
use crate::interval::Iv;
use crate::model::{self, FieldRef, Leg, Params, RefPoint};
use crate::reach::{self, reference_over, FlightProblem, StepFail, Tube};
use crate::scalar::Dual;
use affine::{AGen, AffM};
use lohner::{ERR, MR, TINY};
pub use poly::{Tm, TmN};
use std::sync::Arc;

/// Tuning of the Taylor-model engine. Soundness does not depend on it.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct TmConfig {
    /// Nominal integration step (s).
    pub step: f64,
    /// Maximum number of generators of the error zonotope.
    pub max_generators: usize,
    /// Terms of the Dyson series for the error propagation.
    pub dyson_terms: usize,
    /// Bound the Jacobian for the error propagation on the step's Taylor
    /// model (tighter, ~10 field evaluations) instead of only on the
    /// a-priori box.
    pub tm_jacobian: bool,
    /// Propagate the errors with generators affine in `ξ` through a flow
    /// Jacobian affine in `ξ` (`affine.rs`); needs `tm_jacobian`.
    pub affine_errors: bool,
    /// Order in `ξ` of the Taylor models on which the Jacobian is evaluated
    /// (≤ `poly::DEG`). Only its part affine in `ξ` is kept, so a lower
    /// order than the flow's costs little precision and saves most of the
    /// `Dual<Tm>` arithmetic.
    pub jacobian_order: usize,
    /// A step is refused (and halved) unless `h ‖|J|‖∞` over its a-priori
    /// box is below this: the step's accuracy control.
    pub max_step_norm: f64,
}

impl Default for TmConfig {
    fn default() -> Self {
        TmConfig {
            step: 0.01,
            max_generators: 270,
            dyson_terms: 4,
            tm_jacobian: true,
            affine_errors: true,
            jacobian_order: 2,
            max_step_norm: lohner::MAX_STEP_NORM,
        }
    }
}

/// The reference and feed-forward over `t = t0 + h τ`, `τ ∈ [0, 1]`, as
/// Taylor models in `τ`. Requires `t0 + h ≤ T` or `t0 ≥ T`.
pub fn reference_tm(p: &Params, leg: &Leg, t0: f64, h: f64) -> RefPoint<Tm> {
    reference_tau(p, leg, t0, h).map(|t| lift(&t, poly::DEG))
}

/// [`reference_tm`] in the storage of models in `τ` alone, which is what
/// its models are (its compositions expand to order 3 all the same,
/// `TmN::compose_order`): 1/220 of the space, and the arithmetic on
/// them nearly free (in order-3 storage every operation filled and copied
/// 7 KB: 0.28 ms per step of a set whose steps no other set takes).
fn reference_tau(p: &Params, leg: &Leg, t0: f64, h: f64) -> RefPoint<poly::Tm0> {
    reference_in(p, leg, t0, h)
}

/// The reference's models computed in storage of `N` coefficients.
fn reference_in<const N: usize>(p: &Params, leg: &Leg, t0: f64, h: f64) -> RefPoint<TmN<N>> {
    type T<const N: usize> = TmN<N>;
    let big_t = leg.duration;
    let u = if t0 >= big_t {
        T::<N>::constant(1.0)
    } else {
        let a = Iv::point(t0) / Iv::point(big_t);
        let b = Iv::point(h) / Iv::point(big_t);
        let mut u = T::<N>::tau(a.mid(), b.mid());
        // (a - mid a) + (b - mid b) τ, τ ∈ [0, 1].
        let rb = b - Iv::point(b.mid());
        u.r = (a - Iv::point(a.mid())) + Iv::new(rb.lo.min(0.0), rb.hi.max(0.0));
        u
    };
    let s = model::septic(u);
    let tt = T::<N>::constant(big_t);
    let mut pos = [T::<N>::zero(); 3];
    let mut vel = pos;
    let mut acc = pos;
    let mut jerk = pos;
    for i in 0..3 {
        let dl = T::<N>::from_iv(Iv::point(leg.r1[i]) - Iv::point(leg.r0[i]));
        pos[i] = T::<N>::from_iv(Iv::point(leg.r0[i])) + dl * s[0];
        vel[i] = dl * s[1] / tt;
        acc[i] = dl * s[2] / (tt * tt);
        jerk[i] = dl * s[3] / (tt * tt * tt);
    }
    model::feed_forward(p, pos, vel, acc, jerk)
}

/// A model in `τ` alone in storage of `N` coefficients, at order `d` or
/// the highest the storage holds (exact: it is constant in `ξ`).
fn lift<const N: usize>(t: &poly::Tm0, d: usize) -> TmN<N> {
    let mut out = TmN::<N>::zero();
    out.c[..poly::NC0].copy_from_slice(&t.c);
    out.r = t.r;
    out.d = TmN::<N>::max_order().min(d.min(poly::DEG) as u8);
    out
}

type RefKey = [u64; 9];
type RefCache = std::collections::HashMap<RefKey, (Params, FieldRef<poly::Tm0>)>;

/// Most steps remembered by [`reference_tm_remembered`] (~1 KB each).
const REF_CACHE_MAX: usize = 1 << 16;

/// [`reference_tm`], remembered across calls: every piece of a flight
/// takes the same steps, and the reference's models, the same for every
/// state, cost a tenth of a piece's step (measured with `perf`). The
/// models [`reference_tm`] returns (a pure function of its arguments,
/// which are the key), so remembering them changes nothing
/// but time (its zero coefficients are +0 where the computed ones may be
/// −0; every operation treats them alike).
fn reference_tm_remembered<const N: usize>(
    p: &Params,
    leg: &Leg,
    t0: f64,
    h: f64,
    order: usize,
) -> FieldRef<TmN<N>> {
    use std::sync::Mutex;
    static CACHE: Mutex<Option<RefCache>> = Mutex::new(None);
    let key: RefKey = [
        leg.r0[0],
        leg.r0[1],
        leg.r0[2],
        leg.r1[0],
        leg.r1[1],
        leg.r1[2],
        leg.duration,
        t0,
        h,
    ]
    .map(f64::to_bits);
    if let Ok(cache) = CACHE.lock() {
        if let Some((q, rf)) = cache.as_ref().and_then(|c| c.get(&key)) {
            if q == p {
                return rf.map(|t| lift(&t, order));
            }
        }
    }
    let rf = reference_tau(p, leg, t0, h).ff;
    if let Ok(mut cache) = CACHE.lock() {
        let c = cache.get_or_insert_with(RefCache::new);
        if c.len() >= REF_CACHE_MAX {
            c.clear();
        }
        c.insert(key, (*p, rf));
    }
    rf.map(|t| lift(&t, order))
}

fn picard<const N: usize>(
    p: &Params,
    rf: &FieldRef<TmN<N>>,
    p0: &[TmN<N>; 9],
    x: &[TmN<N>; 9],
    h: f64,
) -> Models<N> {
    // Into a box allocated first, so that the field's nine models are
    // written where they stay (the flow that validates is kept boxed).
    let mut f = Box::write(Box::new_uninit(), model::deviation_field(p, rf, x));
    for (fi, q) in f.iter_mut().zip(p0) {
        fi.integrate_tau_assign();
        fi.scale_assign(h);
        *fi += q;
    }
    f
}

/// [`picard`] on the polynomial parts (`poly::Guess`): the same
/// polynomials, remainders zero.
fn guess_picard<const N: usize>(
    p: &Params,
    rf: &FieldRef<poly::Guess<N>>,
    p0: &[TmN<N>; 9],
    x: &[TmN<N>; 9],
    h: f64,
) -> [TmN<N>; 9] {
    let xg: [poly::Guess<N>; 9] = core::array::from_fn(|i| poly::Guess::of(&x[i]));
    let mut f = model::deviation_field(p, rf, &xg).map(|g| g.0);
    for (fi, q) in f.iter_mut().zip(p0) {
        fi.integrate_tau_assign();
        fi.scale_assign(h);
        *fi += q;
        fi.r = Iv::point(0.0);
    }
    f
}

/// Validated Taylor-model flow over one step from the polynomials `p0`
/// (in `ξ`): returns `x` with the solution in `x` for all `(ξ, τ)`.
pub fn tm_step(p: &Params, rf: &RefPoint<Tm>, p0: &[Tm; 9], h: f64) -> Option<[Tm; 9]> {
    tm_step_guided(p, &rf.ff, p0, h, None, None, None).map(|v| *v.flow)
}

/// A step's validated flow, and the candidate remainder `w` that
/// validated it (`Φ(x + w) ⊆ x + w` for the step's guess `x`): the first
/// candidate of the next step of the same length. (The flow's own
/// remainder is smaller: it is `Φ`'s, around `Φ`'s polynomial.)
pub struct Validated<const N: usize> {
    pub flow: Models<N>,
    pub w: [Iv; 9],
}

/// A set's nine models, on the heap: 63 KB at order 3, which every move
/// of the step's flow (validation, step, the next step's guess) would
/// otherwise copy.
pub type Models<const N: usize> = Box<[TmN<N>; 9]>;

/// [`tm_step`], with `hj ≥ h |∂F/∂e|` entrywise (an estimate suffices:
/// it only picks the first remainder tried) to aim the first candidate
/// remainder at the fixed point of `W = w₀ + hj W` instead of growing it
/// from `w₀` (the remainders of the components feed each other through
/// the field: position's through velocity's, and so on). `prev` is the
/// last flow with the ratio `r` of this step's length to its own: the
/// guess is that flow continued as `P(ξ, 1 + r τ)`
/// (`TmN::continued_by`); only the guess depends on it.
#[allow(clippy::too_many_arguments)]
pub fn tm_step_guided<const N: usize>(
    p: &Params,
    rf: &FieldRef<TmN<N>>,
    p0: &[TmN<N>; 9],
    h: f64,
    hj: Option<&lohner::M9>,
    hint: Option<&[Iv; 9]>,
    prev: Option<(&[TmN<N>; 9], f64)>,
) -> Option<Validated<N>> {
    // Each application fixes one more power of τ (x₀ = P_k is right to
    // τ⁰), so after KT the kept polynomial is the fixed point up to
    // rounding; more iterations only cost (measured: identical tubes).
    // From the last step's flow continued (`prev`, a step as long; since
    // session 15 the validation's `Φ(x + w)`, one application past the
    // guess) its higher powers are nearly right already, and one
    // application leaves errors in the τ² and τ³ coefficients of order
    // `h |∂F/∂e|` times the continuation's, which the validation sweeps
    // into the remainder. That application is made on the rows of
    // ξ-degree ≤ 2 alone, in order-2 storage: the product of monomials
    // never lowers the degree, so those rows come out exactly as from the
    // whole models, at a seventh of the products; the cubic rows stay the
    // continuation's. Measured on `(1, 0)` at MODEL.md's guard (callgrind,
    // with the validation's hint below): 32.3e9 → 28.9e9 instructions
    // (−11%) against the whole application, the widest half-width 1.240
    // → 1.238 m; with no application at all 27.3e9 but 1.253 m (with the
    // guess as the flow, before session 15, every flight diverged).
    // Soundness rests on the validation alone.
    // (On the polynomial parts alone: these remainders are discarded.)
    let prev = prev.filter(|(q, _)| q.iter().zip(p0).all(|(a, b)| a.d == b.d));
    let mut x: [TmN<N>; 9] = *p0;
    if let Some((q, r)) = prev {
        for (xi, qi) in x.iter_mut().zip(q) {
            xi.continue_from(qi, r);
        }
    }
    if prev.is_some() && order_of(p0) > 2 {
        type G2 = poly::Guess<{ poly::NC2 }>;
        let rf_l = rf.map_ref(|t| G2::low_of(t, 2));
        let p0l: [TmN<{ poly::NC2 }>; 9] = core::array::from_fn(|i| G2::low_of(&p0[i], 2).0);
        let xl: [TmN<{ poly::NC2 }>; 9] = core::array::from_fn(|i| G2::low_of(&x[i], 2).0);
        let xl = guess_picard(p, &rf_l, &p0l, &xl, h);
        for i in 0..9 {
            x[i].c[..poly::NC2].copy_from_slice(&xl[i].c);
        }
    } else {
        let iters = if prev.is_some() { 1 } else { poly::KT };
        let rf_g = rf.map_ref(poly::Guess::of);
        for _ in 0..iters {
            x = guess_picard(p, &rf_g, p0, &x, h);
        }
    }
    // The remainder that validated the step before (of the same length)
    // as the first candidate: it varies little from step to step, and
    // validates at once where it is not too small (saves the candidate's
    // application); where it is, the failed validation gives the next.
    let mut w = match hint.filter(|w| w.iter().all(|v| v.is_finite())) {
        Some(w) => *w,
        None => first_candidate(p, rf, p0, &x, h, hj)?,
    };
    for _ in 0..12 {
        if !w.iter().all(|v| v.is_finite()) {
            return None;
        }
        if let Some(out) = validate(p, rf, p0, &mut x, h, &mut w) {
            return Some(out);
        }
    }
    None
}

/// A first candidate remainder for the guess `x`: from one more
/// application, aimed at the fixed point with `hj` (see [`tm_step_guided`]).
fn first_candidate<const N: usize>(
    p: &Params,
    rf: &FieldRef<TmN<N>>,
    p0: &[TmN<N>; 9],
    x: &[TmN<N>; 9],
    h: f64,
    hj: Option<&lohner::M9>,
) -> Option<[Iv; 9]> {
    let y = picard(p, rf, p0, x, h);
    let mut w: [Iv; 9] = core::array::from_fn(|i| (y[i] - x[i]).range());
    // Only a contracting guide has a fixed point to aim at (the engine's
    // has row sums < MAX_STEP_NORM).
    let hj = hj.map(|m| m.abs());
    if let Some(hj) = hj.filter(|m| reach::row_sum_norm(m) < 1.0) {
        let m0 = nalgebra::SVector::<f64, 9>::from_fn(|i, _| w[i].mag());
        let mut wf = m0;
        for _ in 0..8 {
            wf = m0 + hj * wf;
        }
        if wf.iter().all(|v| v.is_finite()) {
            w = core::array::from_fn(|i| w[i] + Iv::sym(wf[i] - m0[i]));
        }
    }
    Some(w)
}

/// One validation of the (finite) candidate remainder `w`, grown by a
/// tenth to `winf`, for the polynomial `x`: if `d = range(Φ(x + winf) −
/// x) ⊆ winf`, the model `Φ(x + winf)` (with `d` as the next step's first
/// candidate); otherwise `None`, and `w` is the next candidate `hull(d,
/// winf)`.
fn validate<const N: usize>(
    p: &Params,
    rf: &FieldRef<TmN<N>>,
    p0: &[TmN<N>; 9],
    x: &mut [TmN<N>; 9],
    h: f64,
    w: &mut [Iv; 9],
) -> Option<Validated<N>> {
    let winf: [Iv; 9] = core::array::from_fn(|i| {
        let m = w[i].mag();
        // (A tenth since the flow is `Φ(x + winf)`, whose remainder grows
        // with `winf`: on `(1, 0)` at MODEL.md's guard a quarter gave
        // 1.242 m and 28.7e9 instructions, a tenth 1.238 m and 28.9e9.)
        w[i] + Iv::sym(0.1 * m + 1e-13)
    });
    // `x + winf` in `x`'s own storage (its remainders put back after:
    // copying the nine models was 2% of the engine's copies).
    let r0: [Iv; 9] = core::array::from_fn(|i| x[i].r);
    for i in 0..9 {
        x[i].r = winf[i];
    }
    let y = picard(p, rf, p0, x, h);
    for i in 0..9 {
        x[i].r = r0[i];
    }
    let d: [Iv; 9] = core::array::from_fn(|i| (y[i] - x[i]).range());
    if d.iter()
        .zip(winf.iter())
        .all(|(a, b)| a.is_finite() && a.subset_of(*b))
    {
        // Φ maps the functions in x + winf into x + d ⊆ x + winf, so the
        // solution, its fixed point, lies in x + winf (Schauder; unique by
        // the field's Lipschitz bound), hence in Φ(x + winf) ⊆ y: a
        // narrower model than x + d, around a polynomial one application
        // closer to the fixed point (a better start for the next guess).
        return Some(Validated { flow: y, w: d });
    }
    *w = core::array::from_fn(|i| d[i].hull(winf[i]));
    None
}

/// The flow Jacobian's bound for the error propagation: `D_e F` along
/// every solution from the step's Taylor model `x` grown by the error box
/// `zstep` (forward-mode AD over Taylor models in storage of `N`
/// coefficients without `τ`, at `cfg.jacobian_order`), kept affine in `ξ` or as ranges
/// (`cfg.affine_errors`), and entrywise never looser than the interval
/// Jacobian `jac_iv` over the a-priori box (`jac0` its midpoint–radius form).
fn tm_jacobian<const N: usize, const S: usize>(
    p: &Params,
    cfg: &TmConfig,
    rf_tm: &FieldRef<TmN<S>>,
    x: &[TmN<S>; 9],
    zstep: &[f64; 9],
    jac_iv: &[[Iv; 9]; 9],
    jac0: &MR,
) -> Result<AffM, StepFail> {
    let order = cfg.jacobian_order;
    // Only the Jacobian's part constant in τ is kept (`AffM::from_tms`),
    // so its inputs are folded in τ first and stored without it
    // (`TmN::folded`; a quarter of the storage: about 7.7e6 → 2.4e6
    // instructions per step of the hover's opening, callgrind): products
    // without a τ-convolution, and the same widest half-widths on the 16
    // flights of a 4×4 build at MODEL.md's guard.
    let rd = rf_tm.map_ref(|t| Dual::konst(t.folded::<N>(order)));
    let xd: [Dual<poly::TmN<N, 1>>; 9] =
        core::array::from_fn(|i| Dual::var(x[i].folded::<N>(order).add_iv(Iv::sym(zstep[i])), i));
    let out = model::deviation_field(p, &rd, &xd);
    let jt: [&[poly::TmN<N, 1>; 9]; 9] = core::array::from_fn(|i| &out[i].d);
    if cfg.affine_errors {
        let mut a = AffM::from_tms(jt).ok_or(StepFail::Retry)?;
        // Entrywise, keep whichever enclosure wraps less: the affine one
        // (wrapped part `r`) or the interval over the a-priori box (mid
        // ± rad). Each encloses J_ij along every solution, for each ξ.
        for i in 0..9 {
            for j in 0..9 {
                if !(a.r[(i, j)] <= jac0.rad[(i, j)]) {
                    a.a0[(i, j)] = jac0.mid[(i, j)];
                    for v in 0..9 {
                        a.ai[v][(i, j)] = 0.0;
                    }
                    a.r[(i, j)] = jac0.rad[(i, j)];
                }
            }
        }
        Ok(a)
    } else {
        // Ranges, intersected with the interval Jacobian over the
        // a-priori box (both enclose D_e F along every solution).
        let jr: [[Iv; 9]; 9] = core::array::from_fn(|i| {
            core::array::from_fn(|j| {
                let a = jt[i][j].range();
                let b = jac_iv[i][j];
                let (lo, hi) = (a.lo.max(b.lo), a.hi.min(b.hi));
                if a.is_finite() && lo <= hi {
                    Iv::new(lo, hi)
                } else {
                    b
                }
            })
        });
        Ok(aff_of_mr(&MR::from_iv(&jr)))
    }
}

struct StepOut<const N: usize> {
    step: TubeStep,
    poly: Models<N>,
    gens: Vec<AGen>,
    /// The flow's validated model over the step.
    flow: Models<N>,
    /// The remainder that validated it (`Validated::w`).
    w: [Iv; 9],
    /// Every solution from the set lies in `flow ± zstep` over the step.
    zstep: [f64; 9],
    /// The flow Jacobian's enclosure over the step (`affine::flow`) and
    /// `E ≥ |Y(s) − I|` for every `s` in it.
    m: AffM,
    e: lohner::M9,
    /// Every solution's deviation over the step (the tube's).
    dev: [Iv; 9],
}

/// One step of a set's flow, kept for what is computed along it later
/// (`opening`: a flight's difference from the hover): every solution
/// from the set at `t0` lies, at `t0 + (t1 − t0) τ`, in `x(ξ, τ) ±
/// zstep` (the validated flow at order 1, all that `delta`'s forcing
/// keeps of it: its higher terms in the remainders, a sixth of the
/// storage of order 2).
#[derive(Clone, Debug)]
pub(crate) struct FlowRecord {
    pub(crate) t0: f64,
    pub(crate) t1: f64,
    pub(crate) x: [poly::TmN<{ poly::NC1 }>; 9],
    pub(crate) zstep: [f64; 9],
    /// For each `ξ`, the fundamental matrix of the variational equation
    /// along every such solution over the step lies in `m(ξ)`, and `|Y(s)
    /// − I| ≤ e` for the one over any part `[t0, t0 + s]` of it.
    pub(crate) m: AffM,
    pub(crate) e: lohner::M9,
    /// Every such solution's deviation over the step (the tube's box).
    pub(crate) dev: [Iv; 9],
}

#[allow(clippy::too_many_arguments)]
fn try_step<const N: usize>(
    prob: &FlightProblem,
    cfg: &TmConfig,
    poly: &[TmN<N>; 9],
    prange: &[Iv; 9],
    gens: &[AGen],
    hull: &[f64; 9],
    t0: f64,
    t1: f64,
    hint: Option<&[Iv; 9]>,
    prev: Option<(&[TmN<N>; 9], f64)>,
) -> Result<StepOut<N>, StepFail> {
    let p = &prob.params;
    // Sterbenz: t1 - t0 is exact when t0 = 0 or t1 ≤ 2 t0.
    if !(t0 == 0.0 || t1 <= 2.0 * t0) || t1 <= t0 {
        return Err(StepFail::Diverged);
    }
    let h = t1 - t0;
    // A set of a lower order (`TmState::lowered`): the reference at that
    // order too, once, not in every operation (constant in ξ: exact).
    let order = order_of(poly) as usize;
    let rf_tm = reference_tm_remembered::<N>(p, &prob.leg, t0, h, order);
    // Box containing the whole set at t0, for the error propagation
    // (`prange`: `poly`'s ranges).
    let b: [f64; 9] = core::array::from_fn(|i| (prange[i].mag() + hull[i]).next_up());
    let rf = reference_over(p, &prob.leg, Iv::new(t0, t1));
    let s = lohner::a_priori(p, &rf, &b, h.next_up()).ok_or(StepFail::Retry)?;
    let jac_iv = lohner::jacobian_iv(p, &rf, &s);
    let jac0 = MR::from_iv(&jac_iv);
    if !jac0.is_finite() {
        return Err(StepFail::Diverged);
    }
    // [Y] over the step: |Y - I| ≤ c entrywise (see reach::flow_jacobian).
    let n_abs = (jac0.mid.abs() + jac0.rad) * h;
    let norm = reach::row_sum_norm(&n_abs);
    // The accuracy control (the bounds below hold up to
    // `MAX_STEP_NORM_SOUND`, whatever the configuration asks).
    if !(norm < cfg.max_step_norm.min(lohner::MAX_STEP_NORM_SOUND)) {
        return Err(StepFail::Retry);
    }
    let Validated { flow: x, w } =
        tm_step_guided(p, &rf_tm, poly, h, Some(&n_abs), hint, prev).ok_or(StepFail::Retry)?;
    let c = (norm.exp() - 1.0) * (1.0 + 1e-12) + TINY;
    // |Y(s) - I| ≤ exp(s A) - I ≤ exp(h A) - I entrywise, A = |J| over the
    // a-priori box (comparison with the positive system: the Picard
    // iterates of Y' = J Y are dominated by those of Y' = A Y).
    let e = exp_minus_identity(&n_abs, norm);
    let hv = nalgebra::SVector::<f64, 9>::from_column_slice(hull);
    let ez = e * hv;
    let zstep: [f64; 9] =
        core::array::from_fn(|i| (hull[i] + ez[i] * (1.0 + 1e-12)) * (1.0 + ERR) + TINY);
    let jac: AffM = if cfg.tm_jacobian {
        // Every solution from P(ξ) + s z (s ∈ [0,1], z ∈ Z) lies, at time
        // t0 + hτ, in x(ξ, τ) + [Y]|z| ⊆ x(ξ, τ) + zstep: evaluate D_e F on
        // that Taylor model (forward-mode AD over Tm): an enclosure of the
        // Jacobian along every such solution, pointwise in ξ.
        // (In the smallest storage that holds the Jacobian's order.)
        match cfg.jacobian_order {
            3.. => tm_jacobian::<{ poly::NF3 }, N>(p, cfg, &rf_tm, &x, &zstep, &jac_iv, &jac0)?,
            2 => tm_jacobian::<{ poly::NF2 }, N>(p, cfg, &rf_tm, &x, &zstep, &jac_iv, &jac0)?,
            _ => tm_jacobian::<{ poly::NF1 }, N>(p, cfg, &rf_tm, &x, &zstep, &jac_iv, &jac0)?,
        }
    } else {
        aff_of_mr(&jac0)
    };
    let m = affine::flow(&jac, h, cfg.dyson_terms, c).ok_or(StepFail::Retry)?;
    // Tube over the step.
    let xr = model::reference_state(&rf);
    let mut lo = [0.0; 9];
    let mut hi = [0.0; 9];
    let mut devs = [Iv::point(0.0); 9];
    for i in 0..9 {
        let dev = x[i].range() + Iv::sym(zstep[i]);
        // Both `dev` and the a-priori box `s` enclose the deviation.
        let dev = Iv::new(dev.lo.max(s[i].lo), dev.hi.min(s[i].hi));
        devs[i] = dev;
        let v = xr[i] + dev;
        lo[i] = v.lo;
        hi[i] = v.hi;
    }
    if !lo.iter().chain(hi.iter()).all(|v| v.is_finite()) {
        return Err(StepFail::Diverged);
    }
    // Step end: polynomial part and fresh remainder (in a box: the step's
    // result moves twice before the engine keeps it).
    let mut new_poly: Models<N> = Box::write(Box::new_uninit(), [TmN::<N>::zero(); 9]);
    let mut fresh = [0.0f64; 9];
    for (i, q) in new_poly.iter_mut().enumerate() {
        *q = x[i].at_tau_one();
        let r = q.r;
        q.r = Iv::point(0.0);
        let mid = r.mid();
        let c0 = q.coef(0, 0);
        let nc0 = c0 + mid;
        q.set_coef(0, 0, nc0);
        // Exact c0 + r - nc0 ⊆ (c0 - nc0) + r.
        let rest = (Iv::point(c0) - Iv::point(nc0)) + r;
        if !rest.is_finite() || !q.is_finite() {
            return Err(StepFail::Diverged);
        }
        fresh[i] = rest.mag().next_up();
    }
    // Error zonotope: M(ξ) Z (affine part kept, rest boxed) plus the fresh box.
    let (mut new_gens, res) = affine::propagate(gens, &m);
    for i in 0..9 {
        let r = (res[i] + fresh[i]) * (1.0 + ERR) + TINY;
        if r > 0.0 {
            new_gens.push(AGen::axis(i, r));
        }
    }
    Ok(StepOut {
        step: TubeStep { t0, t1, lo, hi },
        poly: new_poly,
        gens: new_gens,
        flow: x,
        w,
        zstep,
        m,
        e,
        dev: devs,
    })
}

/// Entrywise upper bound of `exp(A) - I` for a non-negative matrix `A` with
/// `‖A‖∞ ≤ norm < 4` ([`lohner::MAX_STEP_NORM_SOUND`]): `Σ_{k=1}^{6}
/// A^k/k!` (non-negative terms, computed with relative error ≤ γ_60 <
/// 1e-12) plus, in every entry, the tail `Σ_{k≥7} norm^k/k! ≤ norm^7/7! ·
/// Σ_j (norm/8)^j ≤ 2 norm^7/7!` (entries of `A^k` are at most
/// `‖A‖∞^k`). For a larger or NaN `norm`, every entry is `+∞` (no
/// bound: whatever uses it fails closed).
pub(crate) fn exp_minus_identity(a: &lohner::M9, norm: f64) -> lohner::M9 {
    if !(norm < lohner::MAX_STEP_NORM_SOUND) {
        return lohner::M9::repeat(f64::INFINITY);
    }
    let mut term = *a;
    let mut sum = *a;
    for k in 2..=6 {
        term = term * a / k as f64;
        sum += term;
    }
    let tail = 2.0 * norm.powi(7) / 5040.0;
    sum.map(|x| (x * (1.0 + 1e-12) + tail) * (1.0 + 1e-12) + TINY)
}

fn aff_of_mr(m: &MR) -> AffM {
    AffM {
        a0: m.mid,
        ai: [lohner::M9::zeros(); 9],
        r: m.rad,
    }
}

/// Deviation box at a step end: `range(P) + box(Z)`.
pub fn deviation_box<const N: usize>(poly: &[TmN<N>; 9], hull: &[f64; 9]) -> [Iv; 9] {
    deviation_box_of(&core::array::from_fn(|i| poly[i].range()), hull)
}

/// [`deviation_box`] from the models' ranges.
fn deviation_box_of(prange: &[Iv; 9], hull: &[f64; 9]) -> [Iv; 9] {
    core::array::from_fn(|i| prange[i] + Iv::sym(hull[i]))
}

/// Optional per-step-end observer (for diagnostics): time, polynomial
/// range box, zonotope hull.
pub type Observer<'a> = &'a mut (dyn FnMut(f64, &[Iv; 9], &[f64; 9]) + Send);

/// Computes the sound tube of one flight (same contract as `reach::tube`).
pub fn tube(prob: &FlightProblem, cfg: &TmConfig) -> Tube {
    tube_observed(prob, cfg, &mut |_, _, _| {})
}

/// The Taylor-model set at a step end: the polynomial part and its error
/// zonotope. Plain data, so a flight can be paused at a grid point and
/// resumed (`split`).
#[derive(Clone, Debug)]
pub struct TmState<const N: usize = { poly::NC }> {
    /// (Boxed: a step's new models replace them by a move of the box,
    /// not a copy of 63 KB.)
    poly: Models<N>,
    gens: Vec<AGen>,
    /// Box hull of the error zonotope, kept in step with `gens`.
    hull: [f64; 9],
    /// The last step of the run that ended here, for the run that
    /// resumes it: a pause point then costs nothing.
    last: Option<Arc<Carry>>,
}

/// A step's length, validated flow and validating remainder, kept by the
/// engine (`TmEngine::last`) and, in order-3 storage, by the set a run
/// ends with (`TmState::last`): the continued flow is the next step's
/// first Picard guess and the remainder its first candidate. Guesses only: nothing of it is
/// trusted, the validation decides (`tm_step_guided`). Without it every
/// resumed run started with full guesses (the opening pauses every five
/// grid steps, a flight that runs to its end at every offer of a handoff
/// or a lowering).
#[derive(Debug)]
struct Carry<const N: usize = { poly::NC }> {
    h: f64,
    flow: Models<N>,
    w: [Iv; 9],
}

impl<const N: usize> Carry<N> {
    /// The same in storage of `M` coefficients (exact, to and from the
    /// order-3 storage, for a flow of an order `M` holds).
    fn stored<const M: usize>(&self) -> Carry<M> {
        Carry {
            h: self.h,
            flow: Box::new(core::array::from_fn(|i| self.flow[i].narrow(poly::DEG))),
            w: self.w,
        }
    }
}

impl TmState {
    /// The set `init`, exactly (its models carry the rounding gaps).
    pub fn from_box(init: &InitBox) -> TmState {
        TmState {
            poly: Box::new(core::array::from_fn(|i| init.model(i))),
            gens: Vec::new(),
            hull: [0.0; 9],
            last: None,
        }
    }
    /// A set with unbounded models: a flight from it diverges at once
    /// (what a set that cannot be bounded must do: fail closed).
    pub fn unbounded() -> TmState {
        TmState {
            poly: Box::new(core::array::from_fn(|_| Tm::entire())),
            gens: Vec::new(),
            hull: [0.0; 9],
            last: None,
        }
    }
    /// The set's image under the mirror `x ↦ s ⊙ x` (`s` a vector of
    /// signs): exact, the signs of its rows flipped.
    pub fn mirrored(&self, s: &[f64; 9]) -> TmState {
        let mut st = self.clone();
        st.last = None;
        for (i, _) in s.iter().enumerate().filter(|(_, &si)| si < 0.0) {
            crate::scalar::Scalar::neg_assign(&mut st.poly[i]);
            for g in st.gens.iter_mut() {
                g.g[i] = -g.g[i];
                for k in 0..9 {
                    g.gx[(i, k)] = -g.gx[(i, k)];
                }
            }
        }
        st
    }
    /// The same set with its models at order `d` (if lower): the dropped
    /// terms' bound (`Tm::truncated`) becomes one error generator per
    /// component, after re-centring the constant as a step's end does.
    pub fn lowered(&self, d: usize) -> Option<TmState> {
        let mut half = [0.0f64; 9];
        let mut st = self.clone();
        st.last = None;
        for i in 0..9 {
            let t = self.poly[i].truncated(d);
            let mut q = t;
            q.r = Iv::point(0.0);
            let c0 = q.coef(0, 0);
            let nc0 = c0 + t.r.mid();
            q.set_coef(0, 0, nc0);
            // t(ξ) ∈ q(ξ) + (c0 − nc0) + r, exactly.
            let rest = (Iv::point(c0) - Iv::point(nc0)) + t.r;
            if !rest.is_finite() || !q.is_finite() {
                return None;
            }
            half[i] = rest.mag().next_up();
            st.poly[i] = q;
        }
        st.widened(&half)
    }
    /// Zero-centred zonotope generators enclosing the set, for the
    /// first-order engine: the models' linear parts exactly (one generator
    /// per `ξ_j`), the constant part and the middle of the rest's range as
    /// one generator (its factor 1 is in `[-1, 1]`), the rest's radius
    /// (higher terms, remainders) as one axis generator per component, and
    /// the error zonotope's `g` parts as they are, their `G ξ` parts
    /// bounded by `|G| 1` into the axis generators. Keeping the set's shear
    /// is what the box hull loses. `None` if something is not finite.
    pub fn zonotope(&self) -> Option<Vec<[f64; 9]>> {
        let mut lin = [[0.0f64; 9]; 9];
        let mut centre = [0.0f64; 9];
        let mut axis = [0.0f64; 9];
        for i in 0..9 {
            let mut rest = self.poly[i];
            for j in 0..9 {
                lin[j][i] = rest.coef(1 + j, 0);
                rest.set_coef(1 + j, 0, 0.0);
            }
            let c0 = rest.coef(0, 0);
            rest.set_coef(0, 0, 0.0);
            let tot = Iv::point(c0) + rest.range();
            let m = tot.mid();
            centre[i] = m;
            axis[i] = (tot.hi - m).max(m - tot.lo).next_up();
        }
        let mut gens: Vec<[f64; 9]> = lin.to_vec();
        gens.push(centre);
        for g in &self.gens {
            for i in 0..9 {
                let gx: f64 = g.gx.row(i).iter().map(|x| x.abs()).sum();
                axis[i] = (axis[i] + gx * (1.0 + ERR) + TINY).next_up();
            }
            gens.push(g.g);
        }
        for (i, &a) in axis.iter().enumerate() {
            let mut g = [0.0; 9];
            g[i] = a;
            gens.push(g);
        }
        gens.retain(|g| g.iter().any(|&x| x != 0.0));
        gens.iter()
            .all(|g| g.iter().all(|x| x.is_finite()))
            .then_some(gens)
    }
    /// Bound of each component's terms above order 2.
    pub fn cubic_bound(&self) -> [f64; 9] {
        core::array::from_fn(|i| self.poly[i].above_order(2).mag())
    }
    /// The set moved by `d0 + D ξ` and grown by the zonotope `gens` (in
    /// the same `ξ`): it holds `x + δ` for every `x` of this set and `δ`
    /// of `d0 + D ξ + Z`, at each `ξ` (the sum of the polynomial's
    /// constant and linear coefficients with `d0`, `D` is rounded; each
    /// component's rounding joins as one axis generator). `None` unless
    /// everything is finite.
    pub fn shifted(&self, d0: &[f64; 9], dm: &lohner::M9, gens: &[[f64; 9]]) -> Option<TmState> {
        // (The generators gathered in one vector of the final length: the
        // clone's, of exact capacity, was reallocated by the first push,
        // copying hundreds of 720-byte generators.)
        let mut all = Vec::with_capacity(self.gens.len() + 9 + gens.len());
        all.extend_from_slice(&self.gens);
        let mut st = TmState {
            poly: self.poly.clone(),
            gens: all,
            hull: self.hull,
            last: self.last.clone(),
        };
        for i in 0..9 {
            let t = &mut st.poly[i];
            let c = t.coef(0, 0);
            let mut round = (c.abs() + d0[i].abs()) * ERR;
            t.set_coef(0, 0, c + d0[i]);
            for j in 0..9 {
                let c = t.coef(1 + j, 0);
                round += (c.abs() + dm[(i, j)].abs()) * ERR;
                t.set_coef(1 + j, 0, c + dm[(i, j)]);
            }
            if !t.is_finite() || !round.is_finite() {
                return None;
            }
            st.gens
                .push(AGen::axis(i, (round * (1.0 + ERR) + TINY).next_up()));
        }
        if !gens.iter().flatten().all(|x| x.is_finite()) {
            return None;
        }
        st.gens.extend(gens.iter().map(|&g| AGen::constant(g)));
        st.hull = affine::hull(&st.gens);
        Some(st)
    }
    /// The set grown by the box `[-half, half]` (one error generator per
    /// component): it holds every state within `half` of one of this set
    /// (`None` unless `half` is finite and non-negative).
    pub fn widened(&self, half: &[f64; 9]) -> Option<TmState> {
        if !half.iter().all(|h| h.is_finite() && *h >= 0.0) {
            return None;
        }
        let mut st = self.clone();
        for (i, &h) in half.iter().enumerate() {
            if h > 0.0 {
                st.gens.push(AGen::axis(i, h));
            }
        }
        st.hull = affine::hull(&st.gens);
        Some(st)
    }
}

impl<const N: usize> TmState<N> {
    /// A box enclosing the set: `range(P) + box(Z)`.
    pub fn deviation_box(&self) -> [Iv; 9] {
        deviation_box(&self.poly, &self.hull)
    }
    /// The models' order.
    pub fn order(&self) -> u8 {
        order_of(&self.poly)
    }
    /// The same set with its models in storage of `M` coefficients (exact
    /// if `M` holds the set's order, as [`run_span`] picks it).
    fn stored<const M: usize>(&self) -> TmState<M> {
        TmState {
            poly: Box::new(core::array::from_fn(|i| {
                self.poly[i].narrow::<M>(poly::DEG)
            })),
            gens: self.gens.clone(),
            hull: self.hull,
            last: self.last.clone(),
        }
    }
}

/// The highest order of a set's models.
fn order_of<const N: usize>(poly: &[TmN<N>; 9]) -> u8 {
    poly.iter().map(|t| t.d).max().unwrap_or(0)
}

/// The Taylor-model engine for [`reach::drive`].
struct TmEngine<'a, 'o, const N: usize> {
    prob: &'a FlightProblem,
    cfg: &'a TmConfig,
    st: TmState<N>,
    obs: Observer<'o>,
    /// The last step: its remainder is the first candidate for the next
    /// step of the same length, and its flow continued the first guess
    /// (`tm_step_guided`).
    last: Option<Carry<N>>,
    /// Where to keep the steps' flows, if anywhere.
    rec: Option<Vec<FlowRecord>>,
    /// `st.poly`'s ranges, once computed for it (by `deviation` at a grid
    /// point, then again by the next step's error box): cleared whenever
    /// `st.poly` changes, so they are always its own.
    prange: Option<[Iv; 9]>,
}

impl<const N: usize> TmEngine<'_, '_, N> {
    /// The ranges of `st.poly`, computed once per set.
    fn prange(&mut self) -> [Iv; 9] {
        let poly = &self.st.poly;
        *self
            .prange
            .get_or_insert_with(|| core::array::from_fn(|i| poly[i].range()))
    }
}

impl<const N: usize> reach::Integrator for TmEngine<'_, '_, N> {
    fn step(&mut self, t0: f64, t1: f64) -> Result<TubeStep, StepFail> {
        let cfg = self.cfg;
        let prange = self.prange();
        let st = &mut self.st;
        let last = self
            .last
            .as_ref()
            .filter(|l| (l.h - (t1 - t0)).abs() <= 1e-9 * l.h);
        let hint = last.map(|l| l.w);
        // The last flow continued is the next step's first guess if the
        // steps are as long (`τ` shifts by one). Within rounding, not
        // exactly: the grid's step ends `k T / n` give lengths that differ
        // in the last bits, and exact equality left 43% of `(1, 1)`'s
        // steps without it (the guess needs no rigour: the validation has
        // it all).
        // Across a change of length (around a halving) the last flow
        // rescaled in τ: the guess without its three cold iterations at
        // full order. The remainder hint is left out (it is not this
        // length's). Measured on the 16 flights of a 4×4 build at
        // MODEL.md's guard (callgrind, `tm_split … all 1000`): 44.26e9 →
        // 43.67e9 instructions, the same steps, `t*` and footprints.
        let prev = match (last, self.last.as_ref()) {
            (Some(l), _) => Some((&*l.flow, 1.0)),
            (None, Some(l)) => Some((&*l.flow, (t1 - t0) / l.h)),
            _ => None,
        };
        let out = try_step(
            self.prob,
            cfg,
            &st.poly,
            &prange,
            &st.gens,
            &st.hull,
            t0,
            t1,
            hint.as_ref(),
            prev,
        )?;
        if let Some(rec) = self.rec.as_mut() {
            rec.push(FlowRecord {
                t0,
                t1,
                x: core::array::from_fn(|i| out.flow[i].narrow::<{ poly::NC1 }>(1)),
                zstep: out.zstep,
                m: out.m.clone(),
                e: out.e,
                dev: out.dev,
            });
        }
        self.last = Some(Carry {
            h: t1 - t0,
            flow: out.flow,
            w: out.w,
        });
        st.poly = out.poly;
        self.prange = None;
        st.gens = out.gens;
        affine::reduce(&mut st.gens, cfg.max_generators);
        st.hull = affine::hull(&st.gens);
        Ok(out.step)
    }
    fn deviation(&mut self, t: f64) -> [Iv; 9] {
        // From the ranges kept for the next step.
        let dbox = deviation_box_of(&self.prange(), &self.st.hull);
        (self.obs)(t, &dbox, &self.st.hull);
        dbox
    }
}

/// Stack for the engine, whose dense models (a `Dual<Tm>` Jacobian is
/// 10 × 880 coefficients per entry) overflow the 2 MiB default of spawned
/// threads (rayon workers, test threads); only the pages touched are
/// committed.
const STACK: usize = 256 << 20;

std::thread_local! {
    /// Whether this thread is one of [`on_big_stack`]'s.
    static BIG_STACK: core::cell::Cell<bool> = const { core::cell::Cell::new(false) };
}

/// Runs `f` on a thread of its own with [`STACK`] bytes of stack, so that
/// any caller's thread can use the engine; a tube takes seconds, the spawn
/// microseconds. (If no thread can be had it runs on the caller's.) A panic
/// in `f` is passed on. On such a thread already (a subdivided flight runs
/// its pieces' spans from one), `f` runs there: a new thread's stack is
/// fresh memory, and faulting its pages in took 6% of a flight.
pub(crate) fn on_big_stack<R: Send>(f: impl FnOnce() -> R + Send) -> R {
    if BIG_STACK.with(|b| b.get()) {
        return f();
    }
    let mut f = Some(f);
    let spawned = std::thread::scope(|s| {
        let f = &mut f;
        std::thread::Builder::new()
            .name("tm-tube".into())
            .stack_size(STACK)
            .spawn_scoped(s, move || {
                BIG_STACK.with(|b| b.set(true));
                f.take().map(|f| f())
            })
            .ok()
            .map(|h| h.join())
    });
    match spawned {
        Some(Ok(Some(r))) => r,
        Some(Err(panic)) => std::panic::resume_unwind(panic),
        _ => (f.take().expect("the closure did not run"))(),
    }
}

/// Runs `f` in a rayon pool of as many workers as the current pool, each
/// with [`STACK`] bytes of stack and counted as [`on_big_stack`]'s, so that
/// the engine's calls inside `f` run on the worker they land on. A thread
/// per piece and per flight faulted in a fresh stack each time: the 4×4
/// build at MODEL.md's guard took 64k minor page faults and 0.2 s of
/// system time, now 43k (its peak RSS, each page once) and 0.1 s. (If the
/// pool cannot be built, `f` runs here and each call spawns as before.)
pub fn in_big_stack_pool<R: Send>(f: impl FnOnce() -> R + Send) -> R {
    if BIG_STACK.with(|b| b.get()) {
        return f();
    }
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(rayon::current_num_threads())
        .stack_size(STACK)
        .thread_name(|i| format!("tm-pool-{i}"))
        .start_handler(|_| BIG_STACK.with(|b| b.set(true)))
        .build();
    match pool {
        Ok(pool) => pool.install(f),
        Err(_) => f(),
    }
}

/// [`tube`] with an observer called at every step end.
pub fn tube_observed(prob: &FlightProblem, cfg: &TmConfig, obs: Observer) -> Tube {
    let whole = InitBox {
        lo: prob.guard.map(|g| -g),
        hi: prob.guard,
    };
    tube_from(prob, cfg, &whole, 0.0, obs)
}

/// A sub-box `[lo, hi]` of `Grd(origin)`, in deviation coordinates (state
/// order): a piece of a subdivided initial set. Pieces cut at the same
/// double tile the box exactly, whatever the rounding of the cut.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct InitBox {
    pub lo: [f64; 9],
    pub hi: [f64; 9],
}

impl InitBox {
    /// The model `c + h ξ + r` of component `i`, enclosing `[lo, hi]` for
    /// `ξ ∈ [-1, 1]`: `c`, `h` the rounded midpoint and radius, `r` (computed
    /// in outward-rounded intervals) the gaps rounding may leave at the ends.
    fn model(&self, i: usize) -> Tm {
        let (lo, hi) = (self.lo[i], self.hi[i]);
        let c = 0.5 * lo + 0.5 * hi;
        let h = 0.5 * hi - 0.5 * lo;
        let mut t = Tm::xi(i, c, h);
        let (ci, hi_) = (Iv::point(c), Iv::point(h));
        let gap_lo = Iv::point(lo) - (ci - hi_);
        let gap_hi = Iv::point(hi) - (ci + hi_);
        t.r = Iv::new(gap_lo.lo.min(0.0), gap_hi.hi.max(0.0));
        t
    }
    /// The box `[lo, hi]` of an interval vector.
    pub fn of(b: &[Iv; 9]) -> InitBox {
        InitBox {
            lo: b.map(|x| x.lo),
            hi: b.map(|x| x.hi),
        }
    }
}

/// The tube from the piece `init` of the initial set, ending at the first
/// checked time `t* ≥ max(T(d), min_end)` at which the enclosure lies in
/// `Grd(d)` (same grid and rules as [`tube`], which is the whole box with
/// `min_end = 0`).
pub fn tube_from(
    prob: &FlightProblem,
    cfg: &TmConfig,
    init: &InitBox,
    min_end: f64,
    obs: Observer,
) -> Tube {
    on_big_stack(move || {
        let mut eng = TmEngine {
            prob,
            cfg,
            st: TmState::from_box(init),
            obs,
            last: None,
            rec: None,
            prange: None,
        };
        reach::drive(prob, cfg.step, 8, min_end, &mut eng)
    })
}

/// Integrates the set `st` over `span` (grid of `cfg.step`); returns how it
/// ended and the set at its end.
pub(crate) fn run_span(
    prob: &FlightProblem,
    cfg: &TmConfig,
    st: TmState,
    span: &reach::Span,
) -> (reach::Driven, TmState) {
    // In the smallest storage that holds the set's order: a model of
    // order 2 in order-3 storage cost nearly as much as one of order 3
    // (every copy and fill is of the whole storage): 1.54 against 1.80 ms
    // per step, and 0.95 ms in its own (same bits).
    on_big_stack(move || match st.order() {
        3.. => run_span_in(prob, cfg, st, span),
        2 => run_span_in::<{ poly::NC2 }>(prob, cfg, st.stored(), span),
        _ => run_span_in::<{ poly::NC1 }>(prob, cfg, st.stored(), span),
    })
}

/// [`run_span`] with the set in storage of `N` coefficients (on the
/// caller's stack).
fn run_span_in<const N: usize>(
    prob: &FlightProblem,
    cfg: &TmConfig,
    st: TmState<N>,
    span: &reach::Span,
) -> (reach::Driven, TmState) {
    let (out, st, _) = run_span_kept(prob, cfg, st, span, false);
    (out, st)
}

/// [`run_span_in`], keeping every step's flow if `keep`.
fn run_span_kept<const N: usize>(
    prob: &FlightProblem,
    cfg: &TmConfig,
    st: TmState<N>,
    span: &reach::Span,
    keep: bool,
) -> (reach::Driven, TmState, Vec<FlowRecord>) {
    let mut st = st;
    let last = st.last.take().map(|c| c.stored());
    let mut eng = TmEngine {
        prob,
        cfg,
        st,
        obs: &mut |_, _, _| {},
        last,
        rec: keep.then(Vec::new),
        prange: None,
    };
    let out = reach::drive_span(prob, cfg.step, 8, span, &mut eng);
    eng.st.last = eng.last.map(|c| Arc::new(c.stored()));
    (out, eng.st.stored(), eng.rec.unwrap_or_default())
}

/// [`run_span`] for a set of order 3 (a piece of the initial box), also
/// returning every step's flow (`FlowRecord`), in order.
pub(crate) fn run_span_recorded(
    prob: &FlightProblem,
    cfg: &TmConfig,
    st: TmState,
    span: &reach::Span,
) -> (reach::Driven, TmState, Vec<FlowRecord>) {
    on_big_stack(move || run_span_kept(prob, cfg, st, span, true))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `exp_minus_identity` bounds `exp(A) − I` entrywise up to its cap
    /// (the longer steps of `split::SplitConfig::late_step_norm` use it
    /// above the first-order engine's 0.9), and gives no bound past it.
    #[test]
    fn exp_minus_identity_bounds_up_to_its_cap() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        for &target in &[0.3, 0.9, 1.5, 2.5, 3.9] {
            for _ in 0..50 {
                // Sparse and dense non-negative matrices, scaled to the norm.
                let a = lohner::M9::from_fn(|_, _| {
                    if rng.random_range(0.0..1.0) < 0.4 {
                        0.0
                    } else {
                        rng.random_range(0.0..1.0)
                    }
                });
                let n0 = reach::row_sum_norm(&a);
                if n0 == 0.0 {
                    continue;
                }
                let a = a * (target / n0);
                let norm = reach::row_sum_norm(&a).next_up();
                // The series to 80 terms (the rest is below 4^80/80!).
                let mut term = lohner::M9::identity();
                let mut sum = lohner::M9::zeros();
                for k in 1..=80 {
                    term = term * a / k as f64;
                    sum += term;
                }
                let e = exp_minus_identity(&a, norm);
                for (b, x) in e.iter().zip(sum.iter()) {
                    assert!(*b >= *x * (1.0 + 1e-13), "norm {target}: {b} < {x}");
                }
            }
        }
        // Where an entry of `A^k` is `‖A‖∞^k` (the tail's bound is tight).
        for &target in &[0.9f64, 2.0, 3.9] {
            let a = lohner::M9::identity() * target;
            let e = exp_minus_identity(&a, target);
            let exact = target.exp() - 1.0;
            assert!(
                e[(0, 0)] >= exact * (1.0 + 1e-13),
                "{target}: {} < {exact}",
                e[(0, 0)]
            );
        }
        let a = lohner::M9::from_element(4.0 / 9.0);
        for norm in [4.0, f64::NAN, f64::INFINITY] {
            assert!(exp_minus_identity(&a, norm)
                .iter()
                .all(|x| *x == f64::INFINITY));
        }
    }

    /// The remembered reference is bit for bit the computed one (up to the
    /// sign of zero coefficients), on a miss and on a hit, and different
    /// parameters are not served another's.
    #[test]
    fn the_remembered_reference_is_the_reference() {
        let same = |a: &FieldRef<Tm>, b: &FieldRef<Tm>| {
            let bits = |r: &FieldRef<Tm>| {
                let v = std::cell::RefCell::new(Vec::new());
                r.map(|t| {
                    let mut v = v.borrow_mut();
                    // (0 for −0: the models' zero coefficients may be −0.)
                    v.extend(t.c.iter().map(|x| (x + 0.0).to_bits()));
                    v.extend([t.r.lo.to_bits(), t.r.hi.to_bits(), t.d as u64]);
                });
                v.into_inner()
            };
            assert_eq!(bits(a), bits(b));
        };
        let p = Params::default();
        let leg = Leg::new(&p, [0.0, 0.0, 10.0], [7.0, -3.0, 10.0]);
        for &(t0, h) in &[(0.0, 0.015), (0.3, 0.015), (leg.duration + 0.5, 0.0075)] {
            let fresh = reference_tm(&p, &leg, t0, h);
            same(
                &reference_tm_remembered(&p, &leg, t0, h, poly::DEG),
                &fresh.ff,
            );
            same(
                &reference_tm_remembered(&p, &leg, t0, h, poly::DEG),
                &fresh.ff,
            );
            let mut q = p;
            q.mass *= 1.5;
            same(
                &reference_tm_remembered(&q, &leg, t0, h, poly::DEG),
                &reference_tm(&q, &leg, t0, h).ff,
            );
        }
    }

    /// The reference computed in `τ` alone (`reference_tau`) encloses the
    /// reference at sampled times of a step, before, across and after `T`,
    /// and is the one computed in order-3 storage (coefficients and
    /// remainders within 1e-12 relative): its compositions expand to order
    /// 3 although its storage is of order 0.
    #[test]
    fn the_reference_in_tau_alone_encloses_it_tightly() {
        fn flat<S: Copy>(r: &RefPoint<S>) -> Vec<S> {
            let v = std::cell::RefCell::new(Vec::new());
            r.map(|t| v.borrow_mut().push(t));
            v.into_inner()
        }
        let p = Params::default();
        let mut widest = 0.0f64;
        for (r1, t0, h) in [
            ([7.0, -3.0, 10.0], 0.0, 0.015),
            ([7.0, -3.0, 10.0], 2.1, 0.015),
            ([30.0, 20.0, 10.0], 5.0, 0.0075),
            ([7.0, -3.0, 10.0], 20.0, 0.015),
        ] {
            let leg = Leg::new(&p, [0.0, 0.0, 10.0], r1);
            let models = flat(&reference_tm(&p, &leg, t0, h));
            let full = flat(&reference_in::<{ poly::NC }>(&p, &leg, t0, h));
            for (a, b) in models.iter().zip(&full) {
                let near = |x: f64, y: f64| (x - y).abs() <= 1e-12 * (x.abs() + y.abs()) + 1e-300;
                assert!(a.c.iter().zip(&b.c).all(|(x, y)| near(*x, *y)));
                assert!(
                    near(a.r.lo, b.r.lo) && near(a.r.hi, b.r.hi),
                    "{:?} {:?}",
                    a.r,
                    b.r
                );
            }
            for k in 0..=20 {
                let tau = k as f64 / 20.0;
                let vals = flat(&model::reference(&p, &leg, t0 + h * tau));
                assert_eq!(models.len(), vals.len());
                for (m, &v) in models.iter().zip(&vals) {
                    let at = m.eval(&[0.0; 9], tau);
                    let slack = 1e-12 * (1.0 + v.abs());
                    assert!(
                        v >= at + m.r.lo - slack && v <= at + m.r.hi + slack,
                        "{v} outside {at} + {:?} (t0 {t0}, tau {tau})",
                        m.r
                    );
                }
            }
            widest = models.iter().map(|m| m.r.width()).fold(widest, f64::max);
        }
        assert!(widest < 1e-6, "remainders up to {widest:e}");
    }

    /// A set lowered to order 2 holds the set: at sampled `ξ` each
    /// component's cubic polynomial is within the new generator of the
    /// quadratic one, and nothing of order 3 is left.
    #[test]
    fn a_lowered_set_holds_the_set() {
        use rand::{Rng, SeedableRng};
        // A quarter of the box, 0.3 s into the flight: the cubic terms
        // have grown.
        let (_, _, st, _) = set_at_0_3s();
        let cubic = st.cubic_bound();
        assert!(cubic.iter().all(|&c| c > 0.0), "{cubic:?}");
        let low = st.lowered(2).unwrap();
        assert_eq!(low.order(), 2);
        assert!(low.cubic_bound().iter().all(|&c| c == 0.0));
        // The new generators (one per component) are the hull's growth.
        let grown: [f64; 9] = core::array::from_fn(|i| low.hull[i] - st.hull[i]);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        let mut worst = 0.0f64;
        for n in 0..4000 {
            let xi: [f64; 9] = core::array::from_fn(|_| {
                // Corners and faces too, where cubic terms peak.
                match n % 4 {
                    0 => rng.random_range(-1.0..=1.0),
                    _ => [-1.0, 1.0][rng.random_range(0..2)],
                }
            });
            for i in 0..9 {
                let gap = (st.poly[i].eval(&xi, 0.0) - low.poly[i].eval(&xi, 0.0)).abs();
                assert!(
                    gap <= grown[i] * (1.0 + 1e-9) + 1e-15,
                    "component {i}: {gap} outside {}",
                    grown[i]
                );
                worst = worst.max(gap / grown[i]);
            }
        }
        // The bound is not vacuous: the sampled gaps come near it.
        assert!(worst > 0.1, "{worst}");
    }

    /// A quarter box of `(0, 1)` at MODEL.md's guard, 0.3 s in (the cubic
    /// terms and the error zonotope have grown).
    fn set_at_0_3s() -> (FlightProblem, TmConfig, TmState, u64) {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../scenarios/grid4x4-thesis-guard.toml");
        let spec = crate::spec::load_spec(&path).unwrap();
        let mut prob = crate::compile::flight_problem(&spec, [0, 1]);
        prob.guard = prob.guard.map(|g| 0.25 * g);
        let cfg = TmConfig {
            step: 0.015,
            ..TmConfig::default()
        };
        let init = InitBox {
            lo: prob.guard.map(|g| -g),
            hi: prob.guard,
        };
        let k = reach::grid_k_at_or_after(prob.leg.duration, cfg.step, 0.3).unwrap();
        let span = reach::Span {
            start_k: 0,
            start_t: 0.0,
            pause_k: Some(k),
            min_end: 0.0,
            stride: 1,
        };
        let (out, st) = run_span(&prob, &cfg, TmState::from_box(&init), &span);
        assert!(matches!(out, reach::Driven::Paused { .. }));
        assert!(st.gens.len() > 20 && st.order() == 3);
        (prob, cfg, st, k)
    }

    /// Sampled states of a set (its models at `ξ`, each error generator
    /// at ±1) lie in its zonotope (`TmState::zonotope`): in no direction
    /// does one reach past the zonotope's support `Σ |v · g|`. With the
    /// linear part's generators 2% shorter, some do: the shear is carried
    /// exactly, not boxed.
    #[test]
    fn a_set_is_inside_its_zonotope() {
        use rand::{Rng, SeedableRng};
        let (_, _, st, _) = set_at_0_3s();
        let z = st.zonotope().unwrap();
        let support = |v: &[f64; 9], shrink: f64| -> f64 {
            z.iter()
                .enumerate()
                .map(|(n, g)| {
                    let s = if n < 9 { shrink } else { 1.0 };
                    (0..9).map(|i| v[i] * g[i] * s).sum::<f64>().abs()
                })
                .sum()
        };
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let mut dirs: Vec<[f64; 9]> = (0..9)
            .map(|i| core::array::from_fn(|j| if i == j { 1.0 } else { 0.0 }))
            .collect();
        dirs.extend((0..200).map(|_| core::array::from_fn(|_| rng.random_range(-1.0..=1.0))));
        let (mut outside_shrunk, mut worst) = (0usize, 0.0f64);
        for n in 0..3000 {
            let xi: [f64; 9] = core::array::from_fn(|_| match n % 3 {
                0 => rng.random_range(-1.0..=1.0),
                _ => [-1.0, 1.0][rng.random_range(0..2)],
            });
            let mut x: [f64; 9] = core::array::from_fn(|i| st.poly[i].eval(&xi, 0.0));
            for g in &st.gens {
                let e = [-1.0, 1.0][rng.random_range(0..2)];
                for i in 0..9 {
                    let gx: f64 = (0..9).map(|k| g.gx[(i, k)] * xi[k]).sum();
                    x[i] += e * (g.g[i] + gx);
                }
            }
            let v = &dirs[n % dirs.len()];
            let vx: f64 = (0..9).map(|i| v[i] * x[i]).sum();
            let sup = support(v, 1.0);
            assert!(
                vx.abs() <= sup * (1.0 + 1e-12),
                "sample {n}: {vx} past {sup}"
            );
            worst = worst.max(vx.abs() / sup);
            outside_shrunk += (vx.abs() > support(v, 0.98)) as usize;
        }
        assert!(
            outside_shrunk > 0,
            "the linear part is not what holds the samples"
        );
        assert!(worst > 0.9, "the zonotope is loose: {worst}");
    }

    /// A run resumed from a pause carries on with the paused run's last
    /// step (`Carry`): pausing changes no bit of the tube or the set.
    /// Resumed without it, the first step starts from full guesses and
    /// the tube differs in its last digits (so this would catch a carry
    /// that is lost).
    #[test]
    fn a_pause_changes_nothing() {
        let (prob, cfg, st, k) = set_at_0_3s();
        assert!(st.last.is_some(), "the run to 0.3 s kept its last step");
        let span = |from: u64, to: u64| reach::Span {
            start_k: from,
            start_t: reach::grid_time(prob.leg.duration, cfg.step, from),
            pause_k: Some(to),
            min_end: 0.0,
            stride: 1,
        };
        let steps = |d: reach::Driven| match d {
            reach::Driven::Paused { steps, .. } => steps,
            reach::Driven::Done(t) => panic!("ended: {:?}", t.status),
        };
        let bits = |v: &[TubeStep]| -> Vec<_> {
            v.iter()
                .map(|s| (s.lo.map(f64::to_bits), s.hi.map(f64::to_bits)))
                .collect()
        };
        let bx = |s: &TmState| s.deviation_box().map(|v| (v.lo.to_bits(), v.hi.to_bits()));
        let (whole, w_end) = run_span(&prob, &cfg, st.clone(), &span(k, k + 12));
        let whole = steps(whole);
        let (first, mid) = run_span(&prob, &cfg, st.clone(), &span(k, k + 5));
        let mut parts = steps(first);
        let (second, p_end) = run_span(&prob, &cfg, mid.clone(), &span(k + 5, k + 12));
        parts.extend(steps(second));
        assert_eq!(bits(&whole), bits(&parts));
        assert_eq!(bx(&w_end), bx(&p_end));
        let mut fresh = mid;
        fresh.last = None;
        let (second, f_end) = run_span(&prob, &cfg, fresh, &span(k + 5, k + 12));
        let mut cold = steps(run_span(&prob, &cfg, st, &span(k, k + 5)).0);
        cold.extend(steps(second));
        assert_ne!(bits(&whole), bits(&cold));
        assert_ne!(bx(&w_end), bx(&f_end));
    }

    /// A set of order 2 or 1 runs in the smaller storage `run_span` picks
    /// for it exactly as in the order-3 storage: the same tube steps and
    /// the same set at the end, bit for bit.
    #[test]
    fn a_set_runs_alike_in_any_storage_that_holds_it() {
        let (prob, cfg, st, k) = set_at_0_3s();
        for (d, jac) in [(2, 2), (1, 1)] {
            let low = st.lowered(d).unwrap();
            let cfg = TmConfig {
                jacobian_order: jac,
                ..cfg
            };
            let span = reach::Span {
                start_k: k,
                start_t: reach::grid_time(prob.leg.duration, cfg.step, k),
                pause_k: Some(k + 20),
                min_end: 0.0,
                stride: 1,
            };
            let (small, s_end) = run_span(&prob, &cfg, low.clone(), &span);
            let (big, b_end) =
                on_big_stack(|| run_span_in::<{ poly::NC }>(&prob, &cfg, low, &span));
            let steps = |d: &reach::Driven| match d {
                reach::Driven::Paused { steps, .. } => steps.clone(),
                reach::Driven::Done(t) => panic!("order {d:?} ended: {:?}", t.status),
            };
            let (a, b) = (steps(&small), steps(&big));
            assert_eq!(a.len(), 20);
            for (x, y) in a.iter().zip(&b) {
                let bits = |s: &TubeStep| (s.lo.map(f64::to_bits), s.hi.map(f64::to_bits));
                assert_eq!(bits(x), bits(y), "order {d}");
            }
            let bx = |s: &TmState| s.deviation_box().map(|v| (v.lo.to_bits(), v.hi.to_bits()));
            assert_eq!(bx(&s_end), bx(&b_end), "order {d}");
            assert_eq!(
                (s_end.order(), s_end.gens.len()),
                (b_end.order(), b_end.gens.len())
            );
        }
    }
}
