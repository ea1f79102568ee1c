//! Sound goal-to-goal reachtubes of the closed loop.
//!
//! # Method
//!
//! The centre of `Grd(origin)` lies on the reference and the feed-forward
//! tracks it exactly (see `model`), so the nominal solution is known in
//! closed form and we integrate the deviation `e = x - x_ref(t)`, with
//! `e' = F(t, e)` and `F(t, 0) = 0`. Let `phi_h` be the flow of `F` over one
//! step `[t_k, t_k + h]`; then `phi_h(0) = 0` and, by the mean-value theorem
//! in integral form,
//!
//! ```text
//! phi_h(e) = M(e) e,   M(e) = ∫_0^1 Dphi_h(s e) ds  ∈  [M]
//! ```
//!
//! for any convex interval matrix `[M]` enclosing `Dphi_h` over the box hull
//! `B` of the current set (which contains 0). This is the first-order
//! ("C¹") Lohner method (R. Lohner, *Enclosing the solutions of ordinary
//! initial and boundary value problems*, 1987; as in CAPD and VNODE-LP), with
//! the wrapping effect controlled by carrying the set as a zonotope
//! (A. Girard, *Reachability of uncertain linear systems using zonotopes*,
//! HSCC 2005) instead of Lohner's QR frame:
//!
//! ```text
//! e_{k+1} ∈ [M] Z_k ⊆ mid(M) Z_k ⊕ box(rad(M) |Z_k|)
//! ```
//!
//! Each step:
//!
//! 1. **A-priori enclosure** (Picard–Lindelöf): a box `S` with
//!    `B + [0, h] F([t_k, t_k+h], S) ⊆ S` contains every solution from `B`
//!    over the whole step (e.g. Nedialkov, Jackson & Corliss, *Validated
//!    solutions of initial value problems for ODEs*, Appl. Math. Comput.
//!    1999, §3).
//! 2. **Jacobian enclosure**: `[J] ⊇ D_e F([t_k, t_k+h], S)` by forward-mode
//!    automatic differentiation in interval arithmetic (`scalar::Dual<Iv>`).
//! 3. **Variational equation**: `Y' = J(s) Y`, `Y(0) = I` with every
//!    `J(s) ∈ [J]`. Iterating the integral equation four times (the Dyson /
//!    Picard series) gives, exactly,
//!    `Y(h) ∈ I + h[J] + h²/2 [J]² + h³/6 [J]³ + h⁴/24 [J]⁴ [Y]`,
//!    where `[Y] = I ± (exp(h|J|) - I)` bounds `Y` on the step
//!    (Grönwall / comparison with the positive system `|J|`). The sum is
//!    evaluated term by term (not in Horner form, which interval
//!    sub-distributivity would make unsound).
//! 4. **Update**: `Z_{k+1} = mid(M) Z_k` plus one new axis-aligned generator
//!    block `rad(M) |Z_k|`, and Girard's order reduction keeps the generator
//!    count bounded (the smallest generators are boxed — an enclosure).
//!
//! All matrix arithmetic is midpoint–radius with rigorous floating-point
//! error terms (S. M. Rump, *Fast and parallel interval arithmetic*, BIT
//! 39(3), 1999): for a floating-point product, `|fl(AB) - AB| ≤ γ_n |A||B|`
//! with `γ_n = n u / (1 - n u)` (Higham, *Accuracy and Stability of
//! Numerical Algorithms*, Thm 3.5); we use the generous `ERR = 1e-14 ≥ γ_11`
//! and add `TINY` for underflow. Radii are computed in round-to-nearest and
//! then inflated by `1 + ERR`, which covers their own rounding.
//!
//! The tube over a step is `x_ref([t_k, t_k+h]) + S`; at the step's end it is
//! `x_ref(t_{k+1}) + box(Z_{k+1})`. The flight ends at the first step end
//! `t* ≥ T(d)` at which `box(Z)` fits in the guard half-widths (`x_ref` is
//! exactly the goal's centre state from `T(d)` on). The step grid is chosen
//! so that `T(d)` is a step end.

use crate::flight::{Status, TubeStep, Unverified};
use crate::interval::Iv;
use crate::model::{self, Leg, Params, RefPoint};
use crate::scalar::Dual;
use nalgebra::SMatrix;

pub(crate) type M9 = SMatrix<f64, 9, 9>;

/// Largest `h ‖|J|‖∞` accepted for a step (the series then converges fast).
pub(crate) const MAX_STEP_NORM: f64 = 0.9;
/// The largest step norm `h ‖|J|‖∞` the bounds of `tm::exp_minus_identity`
/// hold for (its tail); `tm::TmConfig::max_step_norm` is capped by it.
pub(crate) const MAX_STEP_NORM_SOUND: f64 = 4.0;

/// Relative bound on floating-point error of dot products of length ≤ 11.
pub(crate) const ERR: f64 = 1e-14;
/// Absolute term covering underflow.
pub(crate) const TINY: f64 = 1e-300;

/// Tuning of the reach engine. Soundness does not depend on these values.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ReachConfig {
    /// Nominal integration step (s).
    pub step: f64,
    /// Maximum number of zonotope generators (multiple of 9 recommended).
    pub max_generators: usize,
    /// Terms of the Picard/Dyson series for the flow Jacobian (≥ 1).
    pub dyson_terms: usize,
}

impl Default for ReachConfig {
    fn default() -> Self {
        ReachConfig {
            step: 0.02,
            max_generators: 45,
            dyson_terms: 4,
        }
    }
}

/// What a flight's tube computation needs: the model and the two boxes.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FlightProblem {
    pub params: Params,
    /// Reference leg, in coordinates relative to the start cell's centre
    /// (x, y) and absolute altitude (z).
    pub leg: Leg,
    /// Half-widths of `Grd` in state order
    /// `[xy, xy, z, v, v, v, att, att, psi]`.
    pub guard: [f64; 9],
    /// Allowed altitude band.
    pub z_band: (f64, f64),
    /// Seconds allowed after `T(d)` to settle into `Grd(d)`.
    pub settle_max: f64,
}

/// The raw tube of one flight.
#[derive(Clone, Debug, PartialEq)]
pub struct Tube {
    pub status: Status,
    /// `t*` if verified; otherwise where the computation stopped.
    pub t_end: f64,
    /// Enclosure of the state over each step (absolute, see `flight`).
    pub steps: Vec<TubeStep>,
    /// Largest x and y half-widths of the deviation box at step ends.
    pub max_half_width_xy: f64,
}

impl Tube {
    /// A tube that proves nothing (`status` is not `Verified`): what every
    /// engine returns when it stops at `t_end`.
    pub(crate) fn failed(status: Status, t_end: f64, steps: Vec<TubeStep>) -> Tube {
        Tube {
            status,
            t_end,
            steps,
            max_half_width_xy: f64::INFINITY,
        }
    }
}

/// Midpoint–radius interval matrix.
#[derive(Clone, Copy, Debug)]
pub(crate) struct MR {
    pub(crate) mid: M9,
    pub(crate) rad: M9,
}

impl MR {
    fn identity() -> MR {
        MR {
            mid: M9::identity(),
            rad: M9::zeros(),
        }
    }
    pub(crate) fn from_iv(a: &[[Iv; 9]; 9]) -> MR {
        let mut mid = M9::zeros();
        let mut rad = M9::zeros();
        for i in 0..9 {
            for j in 0..9 {
                mid[(i, j)] = a[i][j].mid();
                rad[(i, j)] = a[i][j].rad();
            }
        }
        MR { mid, rad }
    }
    pub(crate) fn is_finite(&self) -> bool {
        self.mid
            .iter()
            .chain(self.rad.iter())
            .all(|x| x.is_finite())
    }
    /// Enclosure of `{J P : J ∈ self, P ∈ o}` for a left factor `[J]` whose
    /// rows 0..3 are exactly
    /// `[0 I 0]` with zero radius (`x' = v`, as `deviation_field` returns):
    /// those rows of the product are rows 3..6 of `o`, copied exactly. The
    /// rounding error of `fl(mid J · mid P)` is bounded by
    /// `γ |mid J| |mid P| ≤ ERR · rowsum(|mid J|)_i · max|mid P|`, O(n²).
    fn jmul(&self, o: &MR) -> MR {
        debug_assert!((0..3)
            .all(|i| (0..9).all(|k| self.rad[(i, k)] == 0.0
                && self.mid[(i, k)] == if k == i + 3 { 1.0 } else { 0.0 })));
        let mut mid = mm_lower(&self.mid, &o.mid);
        let am = self.mid.abs();
        let bm = o.mid.abs();
        let bmax = bm.max();
        let mut rad = mm_lower(&self.rad, &(bm + o.rad));
        if o.rad.iter().any(|&x| x != 0.0) {
            rad += mm_lower(&am, &o.rad);
        }
        for i in 3..9 {
            let rs: f64 = am.row(i).sum();
            let e = ERR * rs * bmax;
            for j in 0..9 {
                rad[(i, j)] += e;
            }
        }
        let mut rad = inflate(rad);
        for i in 0..3 {
            for j in 0..9 {
                mid[(i, j)] = o.mid[(i + 3, j)];
                rad[(i, j)] = o.rad[(i + 3, j)];
            }
        }
        MR { mid, rad }
    }

    /// Enclosure of `{P (I + E) : P ∈ self, |E_ij| ≤ c}`: `P E` is bounded
    /// entrywise by `c · rowsum_i(|mid| + rad)`, an O(n²) bound.
    fn mul_y(&self, c: f64) -> MR {
        let mut rad = self.rad;
        for i in 0..9 {
            let rs: f64 = (0..9)
                .map(|k| self.mid[(i, k)].abs() + self.rad[(i, k)])
                .sum();
            let e = c * rs;
            for j in 0..9 {
                rad[(i, j)] += e;
            }
        }
        MR {
            mid: self.mid,
            rad: inflate(rad),
        }
    }

    /// Enclosure of `{A + c B}` for a double `c >= 0`.
    fn add_scaled(&self, c: f64, o: &MR) -> MR {
        let scaled = o.mid * c;
        let mid = self.mid + scaled;
        let rad = self.rad + o.rad * c + (self.mid.abs() + scaled.abs()) * ERR;
        MR {
            mid,
            rad: inflate(rad),
        }
    }
}

/// Rows 3..9 of `A B` (rows 0..3 left zero), for a left factor whose top
/// rows are the exact `[0 I 0]` of the position equations.
#[inline]
fn mm_lower(a: &M9, b: &M9) -> M9 {
    let (a, bs) = (a.as_slice(), b.as_slice());
    let mut c = [0.0f64; 81];
    for j in 0..9 {
        let cj = &mut c[j * 9 + 3..j * 9 + 9];
        for k in 0..9 {
            let bkj = bs[j * 9 + k];
            let ak = &a[k * 9 + 3..k * 9 + 9];
            for i in 0..6 {
                cj[i] += ak[i] * bkj;
            }
        }
    }
    M9::from_column_slice(&c)
}

/// `A x` for a 9×9 column-major matrix.
#[inline]
pub(crate) fn mv(a: &M9, x: &[f64; 9]) -> [f64; 9] {
    let a = a.as_slice();
    let mut y = [0.0f64; 9];
    for k in 0..9 {
        let xk = x[k];
        for i in 0..9 {
            y[i] += a[k * 9 + i] * xk;
        }
    }
    y
}

fn inflate(m: M9) -> M9 {
    m.map(|x| x * (1.0 + ERR) + TINY)
}

/// Enclosure of the reference and feed-forward over a time interval.
pub fn reference_over(p: &Params, leg: &Leg, t: Iv) -> RefPoint<Iv> {
    let big_t = leg.duration;
    let ulo = (t.lo / big_t).next_down().clamp(0.0, 1.0);
    let uhi = (t.hi / big_t).next_up().clamp(0.0, 1.0);
    let u = Iv::new(ulo, uhi);
    let s = septic_over(u);
    let tt = Iv::point(big_t);
    let mut pos = [Iv::point(0.0); 3];
    let mut vel = pos;
    let mut acc = pos;
    let mut jerk = pos;
    for i in 0..3 {
        let dl = Iv::point(leg.r1[i]) - Iv::point(leg.r0[i]);
        pos[i] = Iv::point(leg.r0[i]) + dl * s[0];
        vel[i] = dl * s[1] / tt;
        acc[i] = dl * s[2] / (tt * tt);
        jerk[i] = dl * s[3] / (tt * tt * tt);
    }
    model::feed_forward(p, pos, vel, acc, jerk)
}

/// `sigma^(k)(u)` for k = 0..3 over an interval `u ⊆ [0, 1]`, as the
/// intersection of the natural (Horner) extension and the mean-value form.
fn septic_over(u: Iv) -> [Iv; 4] {
    let natural = model::septic(u);
    if u.lo == u.hi {
        return natural;
    }
    let m = Iv::point(u.mid());
    let at_m = model::septic(m);
    let d_over = {
        let n = model::septic(u);
        // Derivatives of sigma^(k) are sigma^(k+1); the 4th derivative:
        let c = Iv::point;
        let s4 = c(840.0) + u * (c(-10080.0) + u * (c(25200.0) + u * c(-16800.0)));
        [n[1], n[2], n[3], s4]
    };
    let du = u - m;
    let mut out = natural;
    for k in 0..4 {
        let mv = at_m[k] + d_over[k] * du;
        let lo = natural[k].lo.max(mv.lo);
        let hi = natural[k].hi.min(mv.hi);
        out[k] = if lo <= hi {
            Iv::new(lo, hi)
        } else {
            natural[k]
        };
    }
    out
}

/// Interval evaluation of `F` over a deviation box.
fn field_iv(p: &Params, rf: &RefPoint<Iv>, e: &[Iv; 9]) -> [Iv; 9] {
    model::deviation_field(p, &rf.ff, e)
}

/// Jacobian enclosure `D_e F` over the deviation box `e`.
pub(crate) fn jacobian_iv(p: &Params, rf: &RefPoint<Iv>, e: &[Iv; 9]) -> [[Iv; 9]; 9] {
    let rd = rf.ff.map(Dual::konst);
    let ed: [Dual<Iv>; 9] = core::array::from_fn(|i| Dual::var(e[i], i));
    let out = model::deviation_field(p, &rd, &ed);
    core::array::from_fn(|i| out[i].d)
}

/// Box `[-b, b]` with `b = Σ_j |g_j|` (rounded up): the hull of a
/// zero-centred zonotope.
pub(crate) fn zono_hull(gens: &[[f64; 9]]) -> [f64; 9] {
    let mut b = [0.0f64; 9];
    for g in gens {
        for i in 0..9 {
            b[i] += g[i].abs();
        }
    }
    let n = gens.len() as f64;
    b.map(|x| x * (1.0 + ERR * (1.0 + n)) + TINY)
}

/// Girard's reduction: box the generators with the smallest
/// `‖g‖₁ - ‖g‖∞` until at most `max` remain.
pub(crate) fn reduce(gens: &mut Vec<[f64; 9]>, max: usize) {
    girard(
        gens,
        max,
        |g| g.map(f64::abs),
        zono_hull,
        |i, r| {
            let mut g = [0.0; 9];
            g[i] = r;
            g
        },
    );
}

/// Girard's order reduction (A. Girard, HSCC 2005) for any generator type:
/// keeps the `max - 9` generators with the largest `‖m‖₁ - ‖m‖∞` (`m` the
/// generator's magnitude vector over all its parameters) and replaces the
/// others by the axis-aligned box `hull` of them (an enclosure). Scores are
/// computed once; the order is total and deterministic (score descending,
/// then original index).
pub(crate) fn girard<G: Copy>(
    gens: &mut Vec<G>,
    max: usize,
    mag: impl Fn(&G) -> [f64; 9],
    hull: impl Fn(&[G]) -> [f64; 9],
    axis: impl Fn(usize, f64) -> G,
) {
    if gens.len() <= max {
        return;
    }
    let keep = max.saturating_sub(9);
    let score = |g: &G| {
        let m = mag(g);
        let l1: f64 = m.iter().sum();
        let li = m.iter().fold(0.0f64, |a, x| a.max(*x));
        l1 - li
    };
    let mut scored: Vec<(f64, usize)> = gens
        .iter()
        .enumerate()
        .map(|(i, g)| (score(g), i))
        .collect();
    scored.sort_by(|a, b| {
        b.0.partial_cmp(&a.0)
            .unwrap_or(core::cmp::Ordering::Equal)
            .then(a.1.cmp(&b.1))
    });
    // Into that order in place, cycle by cycle (`gens[k]` becomes the old
    // `gens[scored[k].1]`): the Taylor-model engine's sets carry hundreds
    // of generators of 720 bytes, and copying them into two new vectors
    // every step, then growing the kept one for the axis generators, was
    // a fifth of the build's copying (callgrind on the 4×4 build at
    // MODEL.md's guard: the reallocations' copies 0.80e9 → 0.13e9
    // instructions, all copies 15.6e9 → 14.9e9).
    let mut placed = vec![false; gens.len()];
    for k in 0..gens.len() {
        if placed[k] {
            continue;
        }
        let first = gens[k];
        let mut j = k;
        loop {
            placed[j] = true;
            let from = scored[j].1;
            if from == k {
                gens[j] = first;
                break;
            }
            gens[j] = gens[from];
            j = from;
        }
    }
    let b = hull(&gens[keep..]);
    gens.truncate(keep);
    for (i, &r) in b.iter().enumerate() {
        if r > 0.0 {
            gens.push(axis(i, r));
        }
    }
}

/// `‖m‖∞`, the largest row sum, of a non-negative matrix.
pub(crate) fn row_sum_norm(m: &M9) -> f64 {
    m.row_iter().map(|r| r.sum()).fold(0.0f64, f64::max)
}

/// `[M] ⊇ Dphi_h` over the box, given `[J]`.
fn flow_jacobian(j: &MR, h: f64, terms: usize) -> Option<MR> {
    // [Y] = I ± (exp(h|J|) - I), entrywise, from the comparison system.
    let n_abs = (j.mid.abs() + j.rad) * h;
    let norm = row_sum_norm(&n_abs);
    // NaN compares false, so a NaN norm also refuses the step.
    if norm.is_nan() || norm >= MAX_STEP_NORM {
        return None;
    }
    // Every entry of exp(h|J|) - I is at most its row sum, which is at most
    // exp(‖h|J|‖∞) - 1.
    let c = (norm.exp() - 1.0) * (1.0 + 1e-12) + TINY;
    // Σ_{k<K} h^k/k! [J]^k + h^K/K! [J]^K [Y], term by term. The rounding of
    // the coefficients h^k/k! (relative ≤ K·2⁻⁵²) is covered by `ERR`.
    let terms = terms.max(1);
    let mut m = MR::identity();
    let mut p = *j;
    let mut coef = h;
    for k in 1..=terms {
        if k == terms {
            p = p.mul_y(c);
        }
        m = m.add_scaled(coef, &p);
        if k < terms {
            p = j.jmul(&p);
            coef *= h / (k + 1) as f64;
        }
    }
    m.is_finite().then_some(m)
}

/// A-priori enclosure `S ⊇ B + [0,h] F(S)`; `None` if not found.
pub(crate) fn a_priori(p: &Params, rf: &RefPoint<Iv>, b: &[f64; 9], h: f64) -> Option<[Iv; 9]> {
    let bx: [Iv; 9] = b.map(Iv::sym);
    let hh = Iv::new(0.0, h);
    let step = |s: &[Iv; 9]| -> [Iv; 9] {
        let f = field_iv(p, rf, s);
        core::array::from_fn(|i| bx[i] + hh * f[i])
    };
    let mut guess = step(&bx);
    for _ in 0..8 {
        // Inflate the guess, then verify the Picard inclusion.
        let infl: [Iv; 9] = core::array::from_fn(|i| {
            let w = guess[i].width() * 0.1 + 1e-12 + b[i] * 1e-6;
            Iv::new((guess[i].lo - w).next_down(), (guess[i].hi + w).next_up())
        });
        let next = step(&infl);
        if next
            .iter()
            .zip(infl.iter())
            .all(|(n, g)| n.is_finite() && n.subset_of(*g))
        {
            return Some(next);
        }
        guess = next;
    }
    None
}

pub(crate) enum StepFail {
    /// No a-priori enclosure or no convergent flow Jacobian: retry smaller.
    Retry,
    /// Non-finite enclosure: give up.
    Diverged,
}

/// One validated step from `t0` to `t1`: the step's tube box and the new
/// generators.
fn try_step(
    prob: &FlightProblem,
    cfg: &ReachConfig,
    gens: &[[f64; 9]],
    b: &[f64; 9],
    t0: f64,
    t1: f64,
) -> Result<(TubeStep, Vec<[f64; 9]>), StepFail> {
    let p = &prob.params;
    // The real step length t1 - t0 is within one rounding of `h`; the
    // a-priori box uses an upper bound, the series' coefficients absorb the
    // relative error in `ERR`.
    let h = t1 - t0;
    let rf = reference_over(p, &prob.leg, Iv::new(t0, t1));
    let s = a_priori(p, &rf, b, h.next_up()).ok_or(StepFail::Retry)?;
    let jac = MR::from_iv(&jacobian_iv(p, &rf, &s));
    if !jac.is_finite() {
        return Err(StepFail::Diverged);
    }
    let m = flow_jacobian(&jac, h, cfg.dyson_terms).ok_or(StepFail::Retry)?;
    // Tube over the step: reference over the step plus S.
    let xr = model::reference_state(&rf);
    let mut lo = [0.0; 9];
    let mut hi = [0.0; 9];
    for i in 0..9 {
        let x = xr[i] + s[i];
        lo[i] = x.lo;
        hi[i] = x.hi;
    }
    if !lo.iter().chain(hi.iter()).all(|v| v.is_finite()) {
        return Err(StepFail::Diverged);
    }
    // Zonotope update: mid(M) Z plus the box rad(M)|Z| (+ rounding).
    let mut new_gens = Vec::with_capacity(gens.len() + 9);
    for g in gens {
        new_gens.push(mv(&m.mid, g));
    }
    let rb = mv(&m.rad, b);
    let ab = mv(&m.mid.abs(), b);
    let err: [f64; 9] = core::array::from_fn(|i| rb[i] + ab[i] * ERR);
    for i in 0..9 {
        let r = err[i] * (1.0 + ERR) + TINY;
        let mut g = [0.0; 9];
        g[i] = r;
        new_gens.push(g);
    }
    Ok((TubeStep { t0, t1, lo, hi }, new_gens))
}

/// What an engine contributes to [`drive`]: validated steps, and the
/// deviation set's box at a step end.
pub(crate) trait Integrator {
    /// One validated step from `t0` to `t1` (`t1 - t0` at most the step
    /// asked for): the tube box over the step; on success the engine's set
    /// now encloses the deviation at `t1`.
    fn step(&mut self, t0: f64, t1: f64) -> Result<TubeStep, StepFail>;
    /// A box around the deviation set at the current step end `t`.
    fn deviation(&mut self, t: f64) -> [Iv; 9];
}

/// The step grid and end rule shared by the engines: `n` equal steps of at
/// most `step` up to `T(d)` exactly, then steps of `step`; each halved (up
/// to `max_halvings` times in a row) when the engine refuses it and doubled
/// again after a success. The flight ends verified at the first step end
/// `t* ≥ T(d)` at which the deviation box fits the guard half-widths
/// (`x_ref` is exactly the goal's centre state from `T(d)` on);
/// unverified if the altitude band is left, the set stops being finite or
/// a step cannot be taken, or `T(d) + settle_max` passes first.
pub(crate) fn drive(
    prob: &FlightProblem,
    step: f64,
    max_halvings: u32,
    min_end: f64,
    eng: &mut impl Integrator,
) -> Tube {
    match drive_span(prob, step, max_halvings, &Span::whole(min_end), eng) {
        Driven::Done(t) => t,
        // No pause was asked for.
        Driven::Paused { .. } => unreachable!("drive: paused without a pause point"),
    }
}

/// Which part of a flight [`drive_span`] integrates: from grid point
/// `start_k` (time `start_t`), until the flight ends or, if `pause_k` is
/// given, until grid point `pause_k` is reached.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Span {
    pub(crate) start_k: u64,
    pub(crate) start_t: f64,
    pub(crate) pause_k: Option<u64>,
    /// `t*` is not looked for before this time.
    pub(crate) min_end: f64,
    /// Each step (before halving) spans this many grid intervals (≥ 1):
    /// it ends at the next multiple of `stride`, or earlier at `T(d)`, at
    /// the pause point or at the first grid point at or after `min_end`.
    /// The points visited are a function of `k` alone, whatever the
    /// start, so spans with the same stride meet at the same step ends
    /// (`split::union`, common `t*`).
    pub(crate) stride: u64,
}

impl Span {
    pub(crate) fn whole(min_end: f64) -> Span {
        Span {
            start_k: 0,
            start_t: 0.0,
            pause_k: None,
            min_end,
            stride: 1,
        }
    }
}

/// How a [`drive_span`] ended.
#[derive(Clone, Debug)]
pub(crate) enum Driven {
    /// The flight's verdict (and tube, from `start_t`).
    Done(Tube),
    /// Grid point `k` (time `t`) reached without a verdict; the engine holds
    /// the set there.
    Paused {
        k: u64,
        t: f64,
        steps: Vec<TubeStep>,
        max_hw: f64,
    },
}

/// The number of grid steps up to `T` (grid point `T` itself).
pub(crate) fn grid_n_before(big_t: f64, step: f64) -> u64 {
    (big_t / step).ceil().max(1.0) as u64
}

/// The step grid of [`drive`]: `n_before` equal steps up to `T` exactly,
/// then `step`. Returns the time of grid point `k`.
pub(crate) fn grid_time(big_t: f64, step: f64, k: u64) -> f64 {
    let n_before = grid_n_before(big_t, step);
    let h_before = big_t / n_before as f64;
    if k < n_before {
        k as f64 * h_before
    } else if k == n_before {
        big_t
    } else {
        big_t + (k - n_before) as f64 * step
    }
}

/// The first grid point `k ≥ 1` of [`grid_time`] at or after `t` (`None`
/// for a `t` that is not finite).
pub(crate) fn grid_k_at_or_after(big_t: f64, step: f64, t: f64) -> Option<u64> {
    if !t.is_finite() {
        return None;
    }
    let n_before = grid_n_before(big_t, step);
    let mut k = if t <= big_t {
        (t / big_t * n_before as f64).floor().max(1.0) as u64
    } else {
        n_before + ((t - big_t) / step).floor() as u64
    };
    while grid_time(big_t, step, k) < t {
        k += 1;
    }
    while k > 1 && grid_time(big_t, step, k - 1) >= t {
        k -= 1;
    }
    Some(k)
}

/// [`drive`] over a [`Span`].
pub(crate) fn drive_span(
    prob: &FlightProblem,
    step: f64,
    max_halvings: u32,
    span: &Span,
    eng: &mut impl Integrator,
) -> Driven {
    let big_t = prob.leg.duration;
    let t_limit = big_t + prob.settle_max;
    let mut steps = Vec::new();
    let mut max_hw = prob.guard[0].max(prob.guard[1]);
    let done = |status, t_end, steps, max_hw| {
        Driven::Done(Tube {
            status,
            t_end,
            steps,
            max_half_width_xy: max_hw,
        })
    };
    let mut t = span.start_t;
    let mut k: u64 = span.start_k;
    let stride = span.stride.max(1);
    let n_before = grid_n_before(big_t, step);
    let k_min_end = (span.min_end > big_t)
        .then(|| grid_k_at_or_after(big_t, step, span.min_end))
        .flatten();
    loop {
        // The next point visited: a multiple of the stride, unless one of
        // the points every span must stop at comes first.
        let mut k_next = (k / stride + 1) * stride;
        for must in [Some(n_before), span.pause_k, k_min_end]
            .into_iter()
            .flatten()
        {
            if must > k {
                k_next = k_next.min(must);
            }
        }
        let t1 = grid_time(big_t, step, k_next);
        // Sub-steps from t to t1, halving on failure.
        let mut h = t1 - t;
        let mut fails = 0;
        while t < t1 {
            let t_next = if t + h >= t1 { t1 } else { t + h };
            match eng.step(t, t_next) {
                Ok(st) => {
                    let z_ok = st.lo[2] >= prob.z_band.0 && st.hi[2] <= prob.z_band.1;
                    steps.push(st);
                    if !z_ok {
                        return done(
                            Status::Unverified(Unverified::Altitude),
                            t_next,
                            steps,
                            max_hw,
                        );
                    }
                    t = t_next;
                    h *= 2.0;
                }
                Err(StepFail::Retry) if fails < max_halvings => {
                    fails += 1;
                    h *= 0.5;
                }
                Err(_) => return done(Status::Unverified(Unverified::Diverged), t, steps, max_hw),
            }
        }
        k = k_next;
        let dbox = eng.deviation(t);
        if !dbox.iter().all(|x| x.is_finite()) {
            return done(Status::Unverified(Unverified::Diverged), t, steps, max_hw);
        }
        max_hw = max_hw.max(dbox[0].mag()).max(dbox[1].mag());
        if t >= big_t && t >= span.min_end {
            if dbox
                .iter()
                .zip(prob.guard.iter())
                .all(|(b, g)| -*g <= b.lo && b.hi <= *g)
            {
                return done(Status::Verified, t, steps, max_hw);
            }
            if t >= t_limit {
                return done(Status::Unverified(Unverified::NotSettled), t, steps, max_hw);
            }
        }
        if span.pause_k == Some(k) {
            return Driven::Paused {
                k,
                t,
                steps,
                max_hw,
            };
        }
    }
}

/// The first-order engine's state: a zero-centred zonotope and its hull.
struct Lohner<'a> {
    prob: &'a FlightProblem,
    cfg: &'a ReachConfig,
    gens: Vec<[f64; 9]>,
    /// Box hull of the zonotope, kept in step with `gens`.
    hull: [f64; 9],
}

impl Integrator for Lohner<'_> {
    fn step(&mut self, t0: f64, t1: f64) -> Result<TubeStep, StepFail> {
        let (st, g) = try_step(self.prob, self.cfg, &self.gens, &self.hull, t0, t1)?;
        self.gens = g;
        reduce(&mut self.gens, self.cfg.max_generators);
        self.hull = zono_hull(&self.gens);
        Ok(st)
    }
    fn deviation(&mut self, _t: f64) -> [Iv; 9] {
        self.hull.map(Iv::sym)
    }
}

/// The first-order engine over `span`, from the deviation box `±half` at
/// the span's start: every flight from that box, at that time, stays in
/// the tube (the engine is the same from any start time; only the box
/// and the grid point differ from [`tube`]). `cfg.step` must be the grid
/// step of the caller's span.
pub(crate) fn run_span_from_box(
    prob: &FlightProblem,
    cfg: &ReachConfig,
    half: &[f64; 9],
    span: &Span,
) -> Driven {
    if !half.iter().all(|h| h.is_finite() && *h >= 0.0) {
        let status = Status::Unverified(Unverified::Diverged);
        return Driven::Done(Tube::failed(status, span.start_t, Vec::new()));
    }
    let gens: Vec<[f64; 9]> = (0..9)
        .map(|i| {
            let mut g = [0.0; 9];
            g[i] = half[i];
            g
        })
        .collect();
    run_span_from_zonotope(prob, cfg, gens, span)
}

/// [`run_span_from_box`] from the zero-centred zonotope `gens` (finite
/// generators): every flight from a deviation in it at the span's start
/// stays in the tube.
pub(crate) fn run_span_from_zonotope(
    prob: &FlightProblem,
    cfg: &ReachConfig,
    mut gens: Vec<[f64; 9]>,
    span: &Span,
) -> Driven {
    reduce(&mut gens, cfg.max_generators);
    let hull = zono_hull(&gens);
    drive_span(
        prob,
        cfg.step,
        12,
        span,
        &mut Lohner {
            prob,
            cfg,
            gens,
            hull,
        },
    )
}

/// Computes the sound tube of one flight.
pub fn tube(prob: &FlightProblem, cfg: &ReachConfig) -> Tube {
    match run_span_from_box(prob, cfg, &prob.guard, &Span::whole(0.0)) {
        Driven::Done(t) => t,
        Driven::Paused { .. } => unreachable!("tube: paused without a pause point"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The in-place reduction keeps and boxes exactly what copying into
    /// new vectors in score order did (ties included: equal scores keep
    /// their original order), for many sizes and permutations.
    #[test]
    fn girard_in_place_equals_the_copying_reduction() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        for case in 0..200 {
            let n = 1 + case % 60;
            let max = 10 + case % 25;
            let gens: Vec<[f64; 9]> = (0..n)
                .map(|_| {
                    // Few distinct values, so that scores tie often.
                    core::array::from_fn(|_| f64::from(rng.random_range(-3i32..=3)) * 0.5)
                })
                .collect();
            let mag = |g: &[f64; 9]| g.map(f64::abs);
            let axis = |i: usize, r: f64| {
                let mut g = [0.0; 9];
                g[i] = r;
                g
            };
            let mut got = gens.clone();
            girard(&mut got, max, mag, zono_hull, axis);
            let want = if n <= max {
                gens.clone()
            } else {
                let keep = max - 9;
                let score = |g: &[f64; 9]| {
                    let m = mag(g);
                    m.iter().sum::<f64>() - m.iter().fold(0.0f64, |a, x| a.max(*x))
                };
                let mut idx: Vec<usize> = (0..n).collect();
                idx.sort_by(|&a, &b| {
                    score(&gens[b])
                        .partial_cmp(&score(&gens[a]))
                        .unwrap()
                        .then(a.cmp(&b))
                });
                let mut w: Vec<[f64; 9]> = idx[..keep].iter().map(|&i| gens[i]).collect();
                let boxed: Vec<[f64; 9]> = idx[keep..].iter().map(|&i| gens[i]).collect();
                for (i, &r) in zono_hull(&boxed).iter().enumerate() {
                    if r > 0.0 {
                        w.push(axis(i, r));
                    }
                }
                w
            };
            assert_eq!(got, want, "case {case}: n {n}, max {max}");
        }
    }

    /// An engine that records the steps asked of it and refuses those
    /// longer than `max_h`; its deviation box fits no guard before
    /// `fit_from` and every guard from then on.
    struct Recorder {
        asked: Vec<(f64, f64)>,
        max_h: f64,
        fit_from: f64,
    }

    impl Integrator for Recorder {
        fn step(&mut self, t0: f64, t1: f64) -> Result<TubeStep, StepFail> {
            self.asked.push((t0, t1));
            if t1 - t0 > self.max_h {
                return Err(StepFail::Retry);
            }
            Ok(TubeStep {
                t0,
                t1,
                lo: [-1.0, -1.0, 10.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
                hi: [1.0, 1.0, 10.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            })
        }
        fn deviation(&mut self, t: f64) -> [Iv; 9] {
            let w = if t >= self.fit_from { 0.0 } else { 1e9 };
            [Iv::sym(w); 9]
        }
    }

    /// With a stride, a span stops at the multiples of the stride, and at
    /// `T`, its pause point and the first point at or after `min_end`
    /// wherever they fall; refused steps are halved within one stride; a
    /// stride of 1 visits every grid point.
    #[test]
    fn a_span_with_a_stride_visits_its_multiples_and_the_points_it_must() {
        let prob = crate::compile::default_spec_flight([1, 0]);
        let big_t = prob.leg.duration;
        let step = 0.015;
        let n_before = grid_n_before(big_t, step);
        let ends = |rec: &Recorder| -> Vec<f64> {
            let mut v: Vec<f64> = Vec::new();
            for &(_, t1) in &rec.asked {
                if v.last() != Some(&t1) {
                    v.push(t1);
                }
            }
            v
        };
        for (stride, start_k, pause) in [
            (1u64, 3u64, None),
            (3, 5, None),
            (4, 10, Some(n_before + 7)),
        ] {
            let mut rec = Recorder {
                asked: Vec::new(),
                max_h: 1.0,
                fit_from: f64::INFINITY,
            };
            let span = Span {
                start_k,
                start_t: grid_time(big_t, step, start_k),
                pause_k: pause,
                min_end: big_t + 0.1,
                stride,
            };
            let out = drive_span(&prob, step, 8, &span, &mut rec);
            // Visited: multiples of the stride, T, the pause point and the
            // point at or after min_end (until the pause, if any).
            let k_min_end = grid_k_at_or_after(big_t, step, span.min_end).unwrap();
            let last = pause.unwrap_or(n_before + 10_000);
            let want: Vec<f64> = (start_k + 1..=last)
                .filter(|&k| k % stride == 0 || k == n_before || Some(k) == pause || k == k_min_end)
                .map(|k| grid_time(big_t, step, k))
                .collect();
            let got = ends(&rec);
            assert!(got.len() > 20 && got.len() <= want.len(), "stride {stride}");
            assert_eq!(got[..], want[..got.len()], "stride {stride}");
            match (pause, out) {
                (Some(k), Driven::Paused { k: at, .. }) => assert_eq!(at, k),
                (None, Driven::Done(t)) => {
                    assert_eq!(t.status, Status::Unverified(Unverified::NotSettled))
                }
                (_, other) => panic!("stride {stride}: {other:?}"),
            }
        }
        // Refused steps are halved inside the stride, and the span ends at
        // the first point at or after min_end where the set fits (here
        // not a multiple of the stride).
        let mut rec = Recorder {
            asked: Vec::new(),
            max_h: 0.02,
            fit_from: big_t,
        };
        let min_end = grid_time(big_t, step, n_before + 5);
        let span = Span {
            start_k: 8,
            start_t: grid_time(big_t, step, 8),
            pause_k: None,
            min_end,
            stride: 4,
        };
        let Driven::Done(t) = drive_span(&prob, step, 8, &span, &mut rec) else {
            panic!("paused without a pause point")
        };
        assert_eq!(t.status, Status::Verified);
        assert_eq!(t.t_end, min_end);
        assert!(
            rec.asked.iter().any(|&(a, b)| b - a > 0.02),
            "no step was refused"
        );
        for s in &t.steps {
            assert!(s.t1 - s.t0 <= 0.02);
        }
        for w in t.steps.windows(2) {
            assert_eq!(w[0].t1, w[1].t0);
        }
    }

    #[test]
    fn grid_k_at_or_after_is_the_first_grid_point_not_before() {
        for (big_t, step) in [
            (5.482f64, 0.015f64),
            (7.734, 0.01),
            (2.0, 0.015),
            (0.3, 0.02),
        ] {
            for i in 0..700 {
                let t = i as f64 * 0.0137;
                let k = grid_k_at_or_after(big_t, step, t).unwrap();
                assert!(
                    k >= 1 && grid_time(big_t, step, k) >= t,
                    "{big_t} {step} {t}"
                );
                if k > 1 {
                    assert!(
                        grid_time(big_t, step, k - 1) < t,
                        "{big_t} {step} {t}: not the first"
                    );
                }
            }
        }
        assert_eq!(grid_k_at_or_after(5.0, 0.01, f64::NAN), None);
        assert_eq!(grid_k_at_or_after(5.0, 0.01, f64::INFINITY), None);
    }

    #[test]
    fn a_start_box_that_is_not_finite_fails_closed() {
        let prob = crate::compile::default_spec_flight([1, 1]);
        let cfg = ReachConfig::default();
        let span = Span {
            start_k: 100,
            start_t: grid_time(prob.leg.duration, cfg.step, 100),
            pause_k: None,
            min_end: 0.0,
            stride: 1,
        };
        for bad in [f64::NAN, f64::INFINITY, -1.0] {
            let mut half = prob.guard;
            half[4] = bad;
            let Driven::Done(t) = run_span_from_box(&prob, &cfg, &half, &span) else {
                panic!("paused without a pause point")
            };
            assert_eq!(t.status, Status::Unverified(Unverified::Diverged));
        }
        // A finite box at the same point runs, and half the guard (the
        // 5% guard of this spec) verifies from there. (The whole guard
        // diverges at 9.1 s from 2 s into this flight: mid-acceleration is
        // harder for the first-order engine than the start.)
        let half = prob.guard.map(|g| 0.5 * g);
        let Driven::Done(t) = run_span_from_box(&prob, &cfg, &half, &span) else {
            panic!("paused without a pause point")
        };
        assert_eq!(
            t.status,
            Status::Verified,
            "{} steps, to {}",
            t.steps.len(),
            t.t_end
        );
        assert!(t.steps[0].t0 == span.start_t);
    }
}
