//! A flight's difference from the hover along one of the hover's pieces,
//! kept affine in the piece's initial variables `ξ` (`opening`).
//!
//! # Why
//!
//! The shared opening's bound on `|δ|`, `δ = e_d − e_h` (the flight's and
//! the hover's deviations from the same initial state), is a box grown by
//! a Metzler majorant, which turns the loop's stable feedback into growth:
//! at the reframing the medium flights' bounds reach a quarter of the
//! guard while their true differences are a few percent of it, nearly all
//! of it affine in `ξ` (measured on `(1, 2)`: 1.5% of the guard affine,
//! 0.17% the rest; `(1, 1)` 2.6% and 0.45%; `(0, 1)` 5% and 1%). Carried
//! as `d0 + D ξ` plus an error zonotope, as the Taylor-model engine
//! carries its errors, the difference costs the flight's set at the
//! reframing little more than its own computation would, for a fraction
//! of the cost.
//!
//! # The bound, one step `[t0, t1]` of the hover's piece
//!
//! For every `ξ`: `δ(t0) ∈ d0 + D ξ + Z` with `Z = {Σ_j g_j η_j : η ∈
//! [−1, 1]^m}` (generators constant in `ξ`: see [`Delta::gens`]). Over
//! the step every hover deviation from the piece lies in the step's box
//! (`FlowRecord::dev`), and `δ' = J_d(t) δ + b(t)` with
//!
//! * `J_d = ∫₀¹ D_e G(e_h + σ δ, p_d) dσ`, once an a-priori bound `|δ| ≤
//!   Ū` over the step holds (`opening::delta_step`, from the bound at
//!   `t0`; within the caps from the hover's Jacobian over its box grown by
//!   [`U_CAP`], shared by every flight, `Curvature::jac`);
//! * `b = G(e_h, p_d) − G(e_h, 0) = B p_d`, `B = ∫₀¹ D_p G(e_h, σ p_d) dσ`
//!   (`p = (acc, jerk)`; the hover has `p = 0`).
//!
//! What every flight shares is computed once per hover step
//! ([`HoverStep`]): the hover's own `Φ_h ∈ M_h(ξ) = M0 + Σ ξ_i M_i ± R`
//! (`affine::flow`, kept from its step) with `|Φ_h(s) − I| ≤ E_h`;
//! `𝔅(ξ) ∋ D_p G(e, 0)` on the hover's Taylor model (forward
//! differentiation in `p`); and bounds on `G`'s second derivatives over
//! the step's box grown by [`U_CAP`] and `|p| ≤` [`P_CAP`] (`Curvature`).
//! A flight's own work per step is interval arithmetic and 9×9 matrices:
//!
//! * `|J_d − J_h| ≤ ΔJ`, `|D_p G(e_h, σ p_d) − D_p G(e_h, 0)| ≤ ΔB` by
//!   the mean-value theorem (contractions of the curvature bounds with
//!   `(Ū, |P|)`; outside the caps, the same by second-order forward
//!   differentiation over this flight's boxes);
//! * `Φ_d − Φ_h = ∫ Φ_d(t1, s)(J_d − J_h)(s) Φ_h(s, t0) ds`, so `Φ_d ∈
//!   M_h(ξ) ± h (I + E_d / 2) ΔJ (I + E_h / 2)`
//!   ([`flow_shift`]: `E_d = exp(hA) − I`, `A ≥ |J_d|` over the step's
//!   box grown by `Ū`, as in `tm`, and `exp(uA) − I` is convex in `u`);
//! * with `p(s) = p̄ + q(s)`, `p̄ = mid(P)`, `|q| ≤ rad(P)`: `b(s) ∈
//!   𝔅(ξ) p̄ ± ε̄` for every `s`, `ε̄ = (R_𝔅 + ΔB)|p̄| + |D_p G| rad(P)`;
//! * `Φ_d(t1, s) ∈ I + (t1 − s)(J_c ± W)` ([`first_order`]; `J_c ± ρ`
//!   the interval Jacobian over the step, `W = ρ + E_d A`), and `∫ (t1 −
//!   s) ds = h²/2`, so with `K = I + (h/2) J_c`:
//!
//! ```text
//! ∫ Φ_d b ds ∈ h K (𝔅0 + Σ ξ_i 𝔅_i) p̄ ± h (I + (h/2)|J_c|) ε̄ ± (h²/2) W |D_p G| |P|
//! Φ_d (d0 + D ξ) ∈ M0 d0 + (M0 D + [M_i d0]) ξ + Σ_i ξ_i M_i D ξ ± R_d (|d0| + |D| 1)
//! ```
//!
//! (Bounding all of `Φ_d − I` by `E_d` instead leaves `E_d h |D_p G|
//! |P| ≈ h² A |D_p G| |P|` in the box: with `𝔅`'s rest the largest part
//! of the medium flights' zonotopes, which come out 20–25% smaller with
//! the first order carried.) So `d0 ← M0 d0 + h K 𝔅0 p̄`, `D ← M0 D +
//! [M_i d0] + h [K 𝔅_i p̄]`, the
//! zonotope mapped by [`propagate`], and the rest — the quadratic
//! term (`≤ Σ|M_i| |D| 1`), `R_d`'s part, the forcing's rest and the
//! roundings of the new coefficients (sums of ≤ 27 products: `γ_27 ≤
//! ERR`) — added as one axis generator per component.
//!
//! Mirrored pieces: the hover's pieces of the other quadrants are mirror
//! images (`symmetry`: `G(S e, S_p p) = S G(e, p)` with `S_p` negating
//! the mirrored axis' `acc` and `jerk`), so their `Φ_h` is `S Φ_h S`,
//! their `𝔅` is `S 𝔅 S_p`, and the magnitudes of the second derivatives
//! over the mirrored box (with the symmetric `p` box) are the same.
//! Soundness needs none of the estimates to be tight; the caps only decide
//! which flights share the curvature bounds.

// Negated comparisons (`!(x < y)`) are deliberate: they fail closed on
// NaN.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

use crate::interval::Iv;
use crate::model::{self, FieldRef, Params, RefPoint};
use crate::opening;
use crate::reach::{self, FlightProblem};
use crate::scalar::Dual;
use crate::tm::affine::AffM;
use crate::tm::lohner::{ERR, M9, MAX_STEP_NORM, MR, TINY};
use crate::tm::poly::{TmN, NF1};
use crate::tm::{self, FlowRecord};

type V9 = nalgebra::SVector<f64, 9>;

/// Most generators of the difference's zonotope. With generators affine
/// in `ξ` their propagation was most of a flight's cost of taking the
/// opening over, and 32 of them, not 64, took the 4×4 build at MODEL.md's
/// guard from 88.2e9 to 84.1e9 instructions (callgrind, `tm_split …
/// all`) for tubes 0.1–0.3% wider (`(1, 1)`, which takes the largest
/// difference, 1.3%). Constant generators ([`Delta::gens`], session 23)
/// cost a twentieth as much: 48 of them cost 0.5% of the build over 32
/// (`tm_split … 2 2`: 7.135e9 → 7.170e9; `1 1`: 8.703e9 → 8.754e9) and
/// bring the widest half-widths back to those of the affine 32 or below
/// (`(1, 1)` 1.327 → 1.316 m, against 1.324 m; nine others 1–2 mm
/// narrower; `(0, 1)`, `(1, 0)` 1 mm wider).
const MAX_GENERATORS: usize = 48;

/// `δ(ξ) ∈ d0 + D ξ + Z` for every `ξ` of the piece.
#[derive(Clone, Debug)]
pub(crate) struct Delta {
    pub(crate) d0: [f64; 9],
    pub(crate) dm: M9,
    /// `Z`'s generators, constant in `ξ`: the step's map `M(ξ) = M0 +
    /// Σ ξ_i M_i ± R` keeps `M0 g` and boxes `Σ_i |M_i g| + R |g|`
    /// ([`propagate`]). Generators affine in `ξ` as the Taylor-model
    /// engine keeps them (`affine::propagate`) cost nineteen times the
    /// products per generator and ten times the storage, and here bought
    /// little: on the 4×4 build at MODEL.md's guard, with 32 of either,
    /// the zonotopes at the marks came out 1–3% larger, every widest
    /// half-width the same to 1 mm but `(1, 1)`'s (1.324 → 1.327 m); with
    /// [`MAX_GENERATORS`] 48 constant ones, narrower than that.
    pub(crate) gens: Vec<[f64; 9]>,
    hull: [f64; 9],
}

/// One step of [`Delta::step`]: the bound on `|δ|` over the step and the
/// hover's deviations over it (`x_h ± z_h`).
pub(crate) struct DeltaStep {
    pub(crate) over: [f64; 9],
    pub(crate) hover: [Iv; 9],
    /// The flight's reference over the step.
    pub(crate) rf: RefPoint<Iv>,
    /// `(J_c, W)` of [`first_order`] for the step (kept for the test
    /// that checks it against sampled flows).
    #[cfg_attr(not(test), allow(dead_code))]
    pub(crate) first: (M9, M9),
}

/// `x` rounded up past the rounding of the few operations that made it.
fn up(x: f64) -> f64 {
    (x * (1.0 + ERR) + TINY).next_up()
}

/// `M v` for non-negative `M`, `v`, rounded up.
fn mul_up(m: &M9, v: &[f64; 9]) -> [f64; 9] {
    core::array::from_fn(|i| up((0..9).map(|k| m[(i, k)] * v[k]).sum::<f64>() * (1.0 + 1e-12)))
}

impl Delta {
    /// No difference (both flights start from the same state).
    pub(crate) fn zero() -> Delta {
        Delta {
            d0: [0.0; 9],
            dm: M9::zeros(),
            gens: Vec::new(),
            hull: [0.0; 9],
        }
    }

    /// `|δ|` over every `ξ`: `|d0| + |D| 1 + hull(Z)`.
    pub(crate) fn mag(&self) -> [f64; 9] {
        core::array::from_fn(|i| {
            let row: f64 = self.dm.row(i).iter().map(|x| x.abs()).sum();
            up(up(self.d0[i].abs() + row * (1.0 + 1e-12)) + self.hull[i])
        })
    }

    /// The half-widths of the zonotope `Z` (the part of `δ` not carried
    /// exactly).
    pub(crate) fn hull(&self) -> &[f64; 9] {
        &self.hull
    }

    /// The difference at the end of the hover's step `hs`, from this one
    /// at its start, for the piece that is `hs`'s mirrored by the signs
    /// `s` (module doc); `rf_iv` is the flight's reference over the step
    /// (`reach::reference_over`: the same for every piece, so computed
    /// once per flight and step). `None` if some bound fails (the flight
    /// cannot take the opening past the step's start).
    #[inline]
    pub(crate) fn step(
        &self,
        prob: &FlightProblem,
        hs: &HoverStep,
        s: &[f64; 9],
        rf_iv: &RefPoint<Iv>,
    ) -> Option<(Delta, DeltaStep)> {
        let p = &prob.params;
        let r = &hs.rec;
        let (t0, t1) = (r.t0, r.t1);
        // Sterbenz: t1 − t0 is exact when t0 = 0 or t1 ≤ 2 t0.
        if !(t0 == 0.0 || t1 <= 2.0 * t0) || t1 <= t0 {
            return None;
        }
        let h = t1 - t0;
        let hover = hs.deviations(s);
        if !hover.iter().all(|v| v.is_finite()) {
            return None;
        }
        let pv: [Iv; 6] = core::array::from_fn(|j| {
            if j < 3 {
                rf_iv.ff.acc[j]
            } else {
                rf_iv.jerk[j - 3]
            }
        });
        // Within the p cap, `|b| ≤ |D_p G| |P|` from the hover's bounds.
        let p_capped = (0..6).all(|j| pv[j].mag() <= P_CAP[j]);
        let pmag: [f64; 9] = core::array::from_fn(|j| if j < 6 { pv[j].mag() } else { 0.0 });
        let beta = p_capped.then(|| mul_up(&hs.curv.dp, &pmag));
        // Within the p cap, the hover's Jacobian over its box grown by
        // `U_CAP` holds the flight's (mirrored: `S J S`).
        let limit: [f64; 9] = core::array::from_fn(|k| U_CAP * prob.guard[k]);
        let shared = p_capped.then_some(&hs.shared);
        // The piece's mirror `S · S` on a matrix's entries (exact).
        let ss = signs(s, s);
        let (over, _, own) = opening::delta_step(
            p,
            rf_iv,
            &hover,
            &self.mag(),
            t0,
            t1,
            beta,
            shared
                .and_then(|sh| sh.growth.as_ref())
                .map(|g| (g, &limit)),
        )?;
        // Every segment e_h + σ δ over the step lies in `around` (and in
        // the box of the Jacobian that served, which holds it).
        let around: [Iv; 9] = core::array::from_fn(|i| hover[i] + Iv::sym(over[i]));
        let (e_d, jc, wm) = match (own, shared) {
            (Some(jac_iv), _) => first_order_of(&MR::from_iv(&jac_iv), h)?,
            // The hover's (mirrored: `S J S`, whose midpoints are `S mid
            // S` exactly and whose radii and magnitudes are the same).
            (None, Some(sh)) => {
                let (e_d, jc, wm) = sh.first.as_ref()?;
                (*e_d, jc.component_mul(&ss), *wm)
            }
            (None, None) => return None,
        };
        // Within the caps, from the hover's curvature bounds (shared by
        // every flight); otherwise for this flight alone.
        let capped = p_capped && (0..9).all(|k| over[k] <= U_CAP * prob.guard[k]);
        let (dj, db, dp) = if capped {
            hs.curv.shifts(&over, &pv)
        } else {
            let dj = jacobian_shift(p, &around, &over, &pv)?;
            let (db, dp) = forcing_shift(p, &hover, &pv)?;
            (dj, db, dp)
        };
        // The flight's fundamental matrix: the hover's, mirrored, and
        // |Φ_d − Φ_h| ≤ h C (`flow_shift`).
        let sp = [s[0], s[1], 1.0, s[0], s[1], 1.0, 1.0, 1.0, 1.0];
        let mh = mirrored_affm(&r.m, &ss);
        let corr = flow_shift(&e_d, &dj, &r.e);
        let m = AffM {
            a0: mh.a0,
            ai: mh.ai,
            r: (mh.r + corr * h).map(up),
        };
        // The forcing along p̄, `𝔅(ξ) p̄ ∈ c0 + Σ ξ_v cv ± cr` (each
        // coefficient a 6-term sum: its rounding in `cr`).
        let bh = mirrored_affm(&hs.b, &signs(s, &sp));
        let pbar: [f64; 9] = core::array::from_fn(|j| if j < 6 { pv[j].mid() } else { 0.0 });
        let pabs = pbar.map(f64::abs);
        let pb = V9::from_column_slice(&pbar);
        let fround = mul_up(&(bh.a0.abs() + hs.b_sai), &pabs);
        let fr = mul_up(&(bh.r + db), &pabs);
        let cr: [f64; 9] = core::array::from_fn(|i| up(fr[i] + 2.0 * ERR * fround[i]));
        // Its integral along the flight's flow (module doc): with `Φ_d(t1,
        // s) = I + (t1 − s)(J_c + Ξ(s))`, `|Ξ| ≤ ρ + E_d A`, the part of
        // first order in `h` is `K = I + (h/2) J_c` applied to `h 𝔅 p̄`
        // (rounding of `K` and of the products in `kr`).
        let kmat = M9::identity() + jc * (0.5 * h);
        let kbar = (M9::identity() + jc.abs() * (0.5 * h)).map(up);
        let b0 = bh.a0 * pb;
        let bv: [V9; 9] = core::array::from_fn(|v| bh.ai[v] * pb);
        let c0 = kmat * b0;
        let cv: [V9; 9] = core::array::from_fn(|v| kmat * bv[v]);
        let kr = mul_up(&kbar, &coef_sum(&b0, &bv)).map(|x| up(3.0 * ERR * x));
        let prad: [f64; 9] = core::array::from_fn(|j| {
            if j < 6 {
                up((pv[j].hi - pbar[j]).max(pbar[j] - pv[j].lo))
            } else {
                0.0
            }
        });
        let prad_f = mul_up(&dp, &prad);
        let pmag_f = mul_up(&dp, &pmag);
        // Deterministic part.
        let a0 = &m.a0;
        let d0 = V9::from_column_slice(&self.d0);
        let nd0 = a0 * d0 + c0 * h;
        let mut ndm = a0 * self.dm;
        for i in 0..9 {
            let c = m.ai[i] * d0 + cv[i] * h;
            for r in 0..9 {
                ndm[(r, i)] += c[r];
            }
        }
        // The rest, per component.
        let dabs: [f64; 9] = core::array::from_fn(|i| {
            let row: f64 = self.dm.row(i).iter().map(|x| x.abs()).sum();
            up(row * (1.0 + 1e-12))
        });
        let dmag: [f64; 9] = core::array::from_fn(|i| up(self.d0[i].abs() + dabs[i]));
        // (`m`'s `ai` are the hover's, mirrored: the same magnitudes.)
        let sai = hs.m_sai;
        let quad = mul_up(&sai, &dabs);
        let wrap = mul_up(&m.r, &dmag);
        let hv = |v: &[f64; 9]| v.map(|x| up(x * h));
        // `𝔅`'s rest and `p`'s variation, through `I + (h/2)|J_c|`; the
        // flow's rest `(h²/2)(ρ + E_d A) |D_p G| |P|`.
        let f_mid = hv(&mul_up(&kbar, &cr));
        let f_var = hv(&mul_up(&kbar, &prad_f));
        let f_phi = mul_up(&wm, &pmag_f).map(|x| up(up(x * h) * (0.5 * h)));
        let am = a0.abs() + sai;
        let rnd_d = mul_up(&am, &dmag);
        let rnd_b = hv(&coef_sum(&c0, &cv));
        let f_mid: [f64; 9] = core::array::from_fn(|i| up(f_mid[i] + up(kr[i] * h)));
        let (mut gens, res) = propagate(&self.gens, &m, &sai);
        for i in 0..9 {
            let rest = quad[i] + wrap[i] + f_mid[i] + f_var[i] + f_phi[i];
            let round = (rnd_d[i] + rnd_b[i]) * 2.0 * ERR;
            let b = up(up(up(rest) + round) + res[i]);
            if !b.is_finite() {
                return None;
            }
            if b > 0.0 {
                let mut g = [0.0; 9];
                g[i] = b;
                gens.push(g);
            }
        }
        reach::reduce(&mut gens, MAX_GENERATORS);
        let hull = reach::zono_hull(&gens);
        let next = Delta {
            d0: core::array::from_fn(|i| nd0[i]),
            dm: ndm,
            gens,
            hull,
        };
        let finite = next.d0.iter().chain(next.dm.iter()).chain(next.hull.iter());
        if !finite.into_iter().all(|x| x.is_finite()) {
            return None;
        }
        Some((
            next,
            DeltaStep {
                over,
                hover,
                rf: *rf_iv,
                first: (jc, wm),
            },
        ))
    }
}

crate::simd::kernel! {
    /// `M(ξ) Z` for the map of a step `M(ξ) ∈ M0 + Σ ξ_i M_i ± R` (`sai =
    /// Σ|M_i|`) and the zonotope `Z` with the (constant) generators `gens`:
    /// the generators `M0 g` and the box of the rest, `Σ_j |(Σ ξ_i M_i ± R)
    /// g_j| ≤ Σ_j Σ_i |M_i g_j| + R s` with `s = Σ_j |g_j|`
    /// ([`reach::zono_hull`], rounded up), plus the roundings of every
    /// product (dot products of nine terms: `≤ ERR (|M0| + Σ|M_i|) s`).
    /// For a generator along an axis `k`, `Σ_i |M_i g| = Σ|M_i| e_k |g_k|`
    /// (a column of `sai`). (`Σ|M_i| s` for every generator, a ninth of
    /// the products, left the zonotopes at the marks 5% larger, `(1, 1)`
    /// 1.324 → 1.334 m.)
    fn propagate(gens: &[[f64; 9]], m: &AffM, sai: &M9) -> (Vec<[f64; 9]>, [f64; 9])
        => propagate_avx2, propagate_body;
}

#[inline(always)]
fn propagate_body(gens: &[[f64; 9]], m: &AffM, sai: &M9) -> (Vec<[f64; 9]>, [f64; 9]) {
    let mut out = Vec::with_capacity(gens.len() + 9);
    out.extend(gens.iter().map(|g| reach::mv(&m.a0, g)));
    // `[M_0; …; M_8]` as one 81×9 matrix (column-major): `M_i g` for
    // every `i` in 81 contiguous rows.
    let mut st = [0.0f64; 729];
    for (v, mi) in m.ai.iter().enumerate() {
        for k in 0..9 {
            st[81 * k + 9 * v..81 * k + 9 * v + 9]
                .copy_from_slice(&mi.as_slice()[9 * k..9 * k + 9]);
        }
    }
    let mut acc = [0.0f64; 81];
    let mut axes = [0.0f64; 9];
    for g in gens {
        let mut nz = g.iter().enumerate().filter(|(_, x)| **x != 0.0);
        if let (Some((k, x)), None) = (nz.next(), nz.next()) {
            for r in 0..9 {
                axes[r] += sai[(r, k)] * x.abs();
            }
            continue;
        }
        let mut y = [0.0f64; 81];
        for (k, col) in st.chunks_exact(81).enumerate() {
            for q in 0..81 {
                y[q] += col[q] * g[k];
            }
        }
        for q in 0..81 {
            acc[q] += y[q].abs();
        }
    }
    let s = reach::zono_hull(gens);
    let wrap = mul_up(&m.r, &s);
    let round = mul_up(&(m.a0.abs() + sai), &s);
    // (Sums of at most 9 (n + 2) non-negative terms: within 1e-12 for
    // the n ≤ MAX_GENERATORS + 9 generators a step carries.)
    let res = core::array::from_fn(|r| {
        let xi: f64 = (0..9).map(|v| acc[9 * v + r]).sum::<f64>() + axes[r];
        up(up(up(xi * (1.0 + 1e-12)) + wrap[r]) + up(round[r] * ERR))
    });
    (out, res)
}

/// `(E_d, J_c, W)` of a step of length `h` over which every Jacobian
/// along the flight lies in `jac0`: `E_d ≥ exp(h A) − I`, `A = |J_c| +
/// ρ`, and [`first_order`]'s `J_c`, `W`. `None` if `jac0` is not finite
/// or `h ‖A‖∞` is not below [`MAX_STEP_NORM`].
fn first_order_of(jac0: &MR, h: f64) -> Option<(M9, M9, M9)> {
    if !jac0.is_finite() {
        return None;
    }
    let n_abs = (jac0.mid.abs() + jac0.rad) * h;
    let norm = reach::row_sum_norm(&n_abs);
    if !(norm < MAX_STEP_NORM) {
        return None;
    }
    let e_d = tm::exp_minus_identity(&n_abs, norm);
    let (jc, wm) = first_order(jac0, &e_d);
    Some((e_d, jc, wm))
}

/// What a flight within the caps takes of a hover step from the hover's
/// Jacobian over its box grown by [`U_CAP`] (`Curvature::jac`), computed
/// once per hover step: the comparison system's growth
/// (`opening::Growth`) and [`first_order_of`] it. A mirror `S J S`
/// changes neither (they depend on the diagonal's upper bounds and on
/// magnitudes), but for `J_c`'s signs, which each flight's piece flips.
/// (Each flight's step computed them again: two bounds of `exp` and the
/// comparison bounds per piece and step.)
struct SharedStep {
    growth: Option<opening::Growth>,
    first: Option<(M9, M9, M9)>,
}

/// A step of the hover's piece and, for each `ξ`, `𝔅(ξ) ∋ D_p G(e, 0)`
/// for every `e` of the step's `x ± zstep` (columns 0..6: `p = (acc,
/// jerk)`; the others zero).
pub(crate) struct HoverStep {
    pub(crate) rec: FlowRecord,
    pub(crate) b: AffM,
    curv: Curvature,
    /// `Σ|ai|` of `rec.m` and of `b`: a mirror flips signs only, so every
    /// flight and mirrored piece shares them (each flight's step summed
    /// them again, 8% of `Delta::step`).
    m_sai: M9,
    b_sai: M9,
    shared: SharedStep,
}

/// How far a flight's difference may be from the hover (relative to the
/// guard, per component) and how large its `p = (acc, jerk)` may be, for
/// the hover's [`Curvature`] to serve it: wider caps serve more flights
/// with looser bounds. A flight outside them has its bounds computed on
/// its own (sound either way). The medium flights of a 4×4 grid reach
/// about 3% of the guard and 0.15 m/s², 0.6 m/s³ in the opening.
const U_CAP: f64 = 0.05;
const P_CAP: [f64; 6] = [0.2, 0.2, 0.02, 0.8, 0.8, 0.08];

/// Bounds on the second derivatives of `G` over a hover step's
/// deviations grown by [`U_CAP`] and `p ∈ [−P_CAP, P_CAP]` (entrywise
/// magnitudes; `ee[k][9 i + j] ≥ |∂²G_i/∂e_j∂e_k|`, `pe[m][9 i + j] ≥
/// |∂²G_i/∂e_j∂p_m|`, `pp[m][6 i + j] ≥ |∂²G_i/∂p_j∂p_m|`), and `dp ≥
/// |D_p G|` there: with them a flight's `ΔJ` and `ΔB` are contractions
/// ([`Curvature::shifts`]; stored by the contracted index, so that every
/// entry's sum runs in its own lane).
struct Curvature {
    ee: [[f64; 81]; 9],
    pe: [[f64; 81]; 6],
    pp: [[f64; 54]; 6],
    dp: M9,
    /// `D_e G` over the same boxes (the first evaluation's inner
    /// partials): every Jacobian of a flight within the caps, for its
    /// a-priori bound (`opening::delta_step`).
    jac: [[Iv; 9]; 9],
}

/// What [`HoverStep::of`] evaluates of the feed-forward, which depends on
/// `p = (acc, jerk)` and the caps alone (the hover's reference is at rest):
/// the same for every step of every piece, so computed once per opening
/// ([`HoverStep::of`] evaluated it four times per step, a third of its
/// cost).
pub(crate) struct HoverFeedForward {
    /// `p` a variable at 0 (the forcing `𝔅`, on Taylor models).
    b: FieldRef<Dual<Tm1>>,
    /// `p` constant over the caps (the state's second derivatives).
    ee: FieldRef<D2>,
    /// `p`'s outer partials over the caps (the mixed second derivatives).
    pe: FieldRef<D2>,
    /// `p` inner and outer over the caps (its second derivatives).
    pp: FieldRef<D2>,
}

impl HoverFeedForward {
    pub(crate) fn new(p: &Params) -> HoverFeedForward {
        let zero = Tm1::constant(0.0);
        let acc: [Dual<Tm1>; 3] = core::array::from_fn(|j| Dual::var(zero, j));
        let jerk: [Dual<Tm1>; 3] = core::array::from_fn(|j| Dual::var(zero, 3 + j));
        let rest = [Dual::konst(zero); 3];
        let b = model::feed_forward(p, rest, rest, acc, jerk).ff;
        let pb: [Iv; 6] = core::array::from_fn(|j| Iv::sym(P_CAP[j]));
        // Unit seeds of the outer partials on top of the inner ones.
        let one = Iv::point(1.0);
        let ee = feed_forward_d2(p, &core::array::from_fn(|j| D2::konst(Dual::konst(pb[j]))));
        let pe = feed_forward_d2(p, &core::array::from_fn(|m| d2(Dual::konst(pb[m]), m, one)));
        let pp = feed_forward_d2(
            p,
            &core::array::from_fn(|m| d2(Dual::var(pb[m], m), m, one)),
        );
        HoverFeedForward { b, ee, pe, pp }
    }
}

impl Curvature {
    fn over(
        p: &Params,
        hover: &[Iv; 9],
        guard: &[f64; 9],
        ff: &HoverFeedForward,
    ) -> Option<Curvature> {
        let eb: [Iv; 9] = core::array::from_fn(|k| hover[k] + Iv::sym(U_CAP * guard[k]));
        let one = Iv::point(1.0);
        let g = model::deviation_field(
            p,
            &ff.ee,
            &core::array::from_fn(|k| d2(Dual::var(eb[k], k), k, one)),
        );
        let ee = core::array::from_fn(|k| core::array::from_fn(|q| g[q / 9].d[k].d[q % 9].mag()));
        let jac = core::array::from_fn(|i| g[i].v.d);
        let e_inner: [D2; 9] = core::array::from_fn(|k| D2::konst(Dual::var(eb[k], k)));
        let g = model::deviation_field(p, &ff.pe, &e_inner);
        let pe = core::array::from_fn(|m| core::array::from_fn(|q| g[q / 9].d[m].d[q % 9].mag()));
        let e_konst: [D2; 9] = core::array::from_fn(|k| D2::konst(Dual::konst(eb[k])));
        let g = model::deviation_field(p, &ff.pp, &e_konst);
        let pp = core::array::from_fn(|m| core::array::from_fn(|q| g[q / 6].d[m].d[q % 6].mag()));
        let dp = M9::from_fn(|i, j| if j < 6 { g[i].v.d[j].mag() } else { 0.0 });
        let c = Curvature {
            ee,
            pe,
            pp,
            dp,
            jac,
        };
        let finite =
            c.ee.iter()
                .flatten()
                .chain(c.pe.iter().flatten())
                .chain(c.pp.iter().flatten())
                .chain(c.dp.iter())
                .all(|x| x.is_finite())
                && c.jac.iter().flatten().all(|x| x.is_finite());
        finite.then_some(c)
    }

    /// `(ΔJ, ΔB, |D_p G|)` of [`jacobian_shift`] and [`forcing_shift`]
    /// for a flight within the caps: by the mean-value theorem on the
    /// same segments, `ΔJ_ij ≤ Σ_k ee_ijk ū_k + Σ_m pe_ijm |p_m|` and
    /// `ΔB_ij ≤ Σ_m pp_ijm |p_m|`.
    fn shifts(&self, ubar: &[f64; 9], pv: &[Iv; 6]) -> (M9, M9, M9) {
        let pm: [f64; 6] = core::array::from_fn(|m| pv[m].mag());
        // Each entry's sum in the order of its index, from −0.0 as
        // `Iterator::sum` (the bits of the sums written per entry).
        fn contract<const Q: usize, const K: usize>(t: &[[f64; Q]; K], v: &[f64]) -> [f64; Q] {
            let mut a = [-0.0f64; Q];
            for (row, &x) in t.iter().zip(v) {
                for q in 0..Q {
                    a[q] += row[q] * x;
                }
            }
            a
        }
        let a = contract(&self.ee, ubar);
        let b = contract(&self.pe, &pm);
        let c = contract(&self.pp, &pm);
        let dj = M9::from_fn(|i, j| {
            let q = 9 * i + j;
            up(up(a[q] * (1.0 + 1e-12)) + up(b[q] * (1.0 + 1e-12)))
        });
        let db = M9::from_fn(|i, j| {
            if j < 6 {
                up(c[6 * i + j] * (1.0 + 1e-12))
            } else {
                0.0
            }
        });
        (dj, db, self.dp)
    }
}

impl HoverStep {
    /// Every hover deviation over the step from the piece mirrored by `s`.
    pub(crate) fn deviations(&self, s: &[f64; 9]) -> [Iv; 9] {
        opening::mirrored(&self.rec.dev, s)
    }

    /// The step `rec` of a hover's piece with its `𝔅` (forward
    /// differentiation in `p` at `p = 0`, over Taylor models).
    pub(crate) fn of(
        p: &Params,
        guard: &[f64; 9],
        ff: &HoverFeedForward,
        rec: FlowRecord,
    ) -> Option<HoverStep> {
        // At order 1 (as the flows are kept): its part affine in `ξ` is
        // what is kept, and order 2 bought 0.3% narrower medium flights
        // for builds no faster (4×4 at MODEL.md's guard: 5.3–6.3 s against
        // 5.5–5.7 s).
        let b = forcing_of(p, &ff.b, &rec)?;
        let curv = Curvature::over(p, &rec.dev, guard, ff)?;
        let (m_sai, b_sai) = (rec.m.sum_abs_ai(), b.sum_abs_ai());
        let shared = SharedStep {
            growth: opening::Growth::of(&curv.jac, rec.t0, rec.t1),
            first: first_order_of(&MR::from_iv(&curv.jac), rec.t1 - rec.t0),
        };
        Some(HoverStep {
            rec,
            b,
            curv,
            m_sai,
            b_sai,
            shared,
        })
    }
}

/// The order-1 models of [`FlowRecord::x`] folded in `τ` and stored
/// without it (`TmN::folded`): the forcing holds over a whole step.
type Tm1 = TmN<NF1, 1>;

/// `𝔅(ξ) ∋ D_p G(e, 0)` for every `e` of `rec`'s `x ± zstep` (columns
/// 0..6), on its order-1 models.
fn forcing_of(p: &Params, rd: &FieldRef<Dual<Tm1>>, rec: &FlowRecord) -> Option<AffM> {
    let zero = Tm1::constant(0.0);
    let ed: [Dual<Tm1>; 9] = core::array::from_fn(|i| {
        Dual::konst(rec.x[i].folded::<NF1>(1).add_iv(Iv::sym(rec.zstep[i])))
    });
    let g = model::deviation_field(p, rd, &ed);
    let cols: [[Tm1; 9]; 9] =
        core::array::from_fn(|i| core::array::from_fn(|j| if j < 6 { g[i].d[j] } else { zero }));
    let b = AffM::from_tms(core::array::from_fn(|i| &cols[i]))?;
    b.is_finite().then_some(b)
}

/// The entries' signs of `S_l A S_r` for the diagonal sign matrices
/// `S_l = diag(sl)`, `S_r = diag(sr)`: `sl_i sr_j`.
fn signs(sl: &[f64; 9], sr: &[f64; 9]) -> M9 {
    M9::from_fn(|i, j| sl[i] * sr[j])
}

/// `S_l A S_r`, with `sign` its [`signs`] (exact: signs flipped; the radii
/// stay).
#[inline]
fn mirrored_affm(a: &AffM, sign: &M9) -> AffM {
    let flip = |m: &M9| m.component_mul(sign);
    AffM {
        a0: flip(&a.a0),
        ai: core::array::from_fn(|v| flip(&a.ai[v])),
        r: a.r,
    }
}

/// `(J_c, W)` with `Φ_d(t1, s) ∈ I + (t1 − s)(J_c ± W)` entrywise for
/// every `s` of a step over which every Jacobian along the flight lies in
/// `jac` (`J_c ± ρ`) and `|Φ_d(t1, r) − I| ≤ e_d` for every `r`: from
/// `Φ_d(t1, s) − I = ∫_s^{t1} Φ_d(t1, r) J_d(r) dr` (the adjoint equation
/// `∂_s Φ(t1, s) = −Φ(t1, s) J(s)`) with `∫_s^{t1} J_d ∈ (t1 − s)(J_c ±
/// ρ)` (convex) and `|(Φ_d − I) J_d| ≤ E_d A`, `A = |J_c| + ρ`. So the
/// flow's part of first order in `t1 − s` is carried exactly, and only
/// `J_d`'s spread over the step and the second order are bounded.
pub(crate) fn first_order(jac: &MR, e_d: &M9) -> (M9, M9) {
    let a = (jac.mid.abs() + jac.rad).map(up);
    let w = (jac.rad + nonneg_up(e_d, &a)).map(up);
    (jac.mid, w)
}

/// `|c0| + Σ_v |cv|`, rounded up (the magnitude of `c0 + Σ ξ_v cv`).
fn coef_sum(c0: &V9, cv: &[V9; 9]) -> [f64; 9] {
    core::array::from_fn(|i| {
        let a = c0[i].abs() + cv.iter().map(|c| c[i].abs()).sum::<f64>();
        up(a * (1.0 + 1e-12))
    })
}

/// `A B` for non-negative `A`, `B`, rounded up.
fn nonneg_up(a: &M9, b: &M9) -> M9 {
    (a * b).map(|x| up(x * (1.0 + 1e-12)))
}

/// `C` with `|Φ_d(t1, t0) − Φ_h(t1, t0)| ≤ h C` over a step of length
/// `h`, from `|J_d − J_h| ≤ ΔJ` along it, `|Φ_d(t1, s) − I| ≤ E_d` and
/// `|Φ_h(s, t0) − I| ≤ E_h`: `Φ_d − Φ_h = ∫ Φ_d(t1, s)(J_d − J_h)(s)
/// Φ_h(s, t0) ds`, and each entry of `exp(u A) − I` (`A ≥ 0`) is a
/// power series in `u` with non-negative coefficients, zero at 0, hence
/// convex: `≤ (u / h)(exp(h A) − I)` on `[0, h]`. So `|Φ_d(t1, s) − I| ≤
/// ((t1 − s) / h) E_d`, `|Φ_h(s, t0) − I| ≤ ((s − t0) / h) E_h`, and with
/// `∫ (t1 − s) / h = ∫ (s − t0) / h = h / 2`, `∫ (t1 − s)(s − t0) / h² =
/// h / 6`: `|Φ_d − Φ_h| ≤ h (ΔJ + E_d ΔJ / 2 + ΔJ E_h / 2 + E_d ΔJ E_h /
/// 6)`, which `C = (I + E_d / 2) ΔJ (I + E_h / 2)` holds (its last term is
/// a quarter: two products, not three, and the same to second order).
/// (Bounding each factor by `I + E` over the whole step, as before
/// session 24, doubled the cross terms: on `(0, 1)` at MODEL.md's guard
/// they made `C` about twice `ΔJ` late in the opening, where `C` times the
/// zonotope is most of its growth.)
fn flow_shift(e_d: &M9, dj: &M9, e_h: &M9) -> M9 {
    // (Halving is exact; each `1 + e / 2` on the diagonal rounded up.)
    let half = |e: &M9| M9::identity().zip_map(e, |i, x| up(i + 0.5 * x));
    nonneg_up(&nonneg_up(&half(e_d), dj), &half(e_h))
}

/// Second-order forward differentiation over intervals: the model's
/// values with one directional partial (the outer `Dual`), each itself a
/// value with the partials in the state or in `p` (the inner).
type D2 = Dual<Dual<Iv>>;

/// A variable of [`D2`]: value `v` (with its inner partials) and `seed`
/// as its outer partial `o`.
fn d2(v: Dual<Iv>, o: usize, seed: Iv) -> D2 {
    let mut x = D2::konst(v);
    x.d[o] = Dual::konst(seed);
    x.nz = 1 << o;
    x
}

/// The feed-forward in [`D2`] of `p = (acc, jerk)`, the reference at rest.
fn feed_forward_d2(p: &Params, pv: &[D2; 6]) -> FieldRef<D2> {
    let rest = [D2::konst(Dual::konst(Iv::point(0.0))); 3];
    model::feed_forward(p, rest, rest, [pv[0], pv[1], pv[2]], [pv[3], pv[4], pv[5]]).ff
}

/// `G(e, p)` in [`D2`], `p = (acc, jerk)`.
fn field_d2(p: &Params, e: &[D2; 9], pv: &[D2; 6]) -> [D2; 9] {
    model::deviation_field(p, &feed_forward_d2(p, pv), e)
}

/// `ΔJ ≥ |D_e G(e', p') − D_e G(e, 0)|` entrywise for every `e'` of
/// `around` within `ubar` of `e` and `p'` of `pv`: the mean-value theorem
/// on the segment from `(e, 0)` to `(e', p')`, `[D(D_e G)](around,
/// hull(0, pv)) · (±ubar, pv)`.
fn jacobian_shift(p: &Params, around: &[Iv; 9], ubar: &[f64; 9], pv: &[Iv; 6]) -> Option<M9> {
    let zero = Iv::point(0.0);
    let e: [D2; 9] = core::array::from_fn(|k| d2(Dual::var(around[k], k), 0, Iv::sym(ubar[k])));
    let ps: [D2; 6] = core::array::from_fn(|j| d2(Dual::konst(pv[j].hull(zero)), 0, pv[j]));
    let g = field_d2(p, &e, &ps);
    let m = M9::from_fn(|i, k| g[i].d[0].d[k].mag());
    m.iter().all(|x| x.is_finite()).then_some(m)
}

/// `(ΔB, |D_p G|)`: `ΔB ≥ |D_p G(e, p') − D_p G(e, 0)|` for every `e` of
/// `hover` and `p'` of `hull(0, pv)` (the mean-value theorem in `p`), and
/// `|D_p G|` over the same (columns 0..6; the others zero).
fn forcing_shift(p: &Params, hover: &[Iv; 9], pv: &[Iv; 6]) -> Option<(M9, M9)> {
    let zero = Iv::point(0.0);
    let e: [D2; 9] = core::array::from_fn(|k| D2::konst(Dual::konst(hover[k])));
    let ps: [D2; 6] = core::array::from_fn(|j| {
        let hl = pv[j].hull(zero);
        d2(Dual::var(hl, j), 0, hl)
    });
    let g = field_d2(p, &e, &ps);
    let db = M9::from_fn(|i, j| if j < 6 { g[i].d[0].d[j].mag() } else { 0.0 });
    let dp = M9::from_fn(|i, j| if j < 6 { g[i].v.d[j].mag() } else { 0.0 });
    (db.iter().chain(dp.iter()).all(|x| x.is_finite())).then_some((db, dp))
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    type Rng8 = rand_chacha::ChaCha8Rng;

    fn mat(rng: &mut Rng8, scale: f64) -> M9 {
        M9::from_fn(|_, _| rng.random_range(-scale..scale))
    }

    /// `exp(a)` by its Taylor series (for the small `a` of a step).
    fn expm(a: &M9) -> M9 {
        let mut term = M9::identity();
        let mut sum = M9::identity();
        for k in 1..40 {
            term = term * a / k as f64;
            sum += term;
        }
        sum
    }

    /// `|Φ_d − Φ_h| ≤ h C` ([`flow_shift`]) for the fundamental matrices
    /// of sampled Jacobians over a step with `|J_h| ≤ A_h`, `|J_d − J_h|
    /// ≤ ΔJ` (piecewise constant over 30 sub-steps); where `J_h = A_h`
    /// and `J_d = A_h + ΔJ` throughout, the bound is attained to second
    /// order in `h` (so halving either cross term, or dropping them,
    /// would fail here).
    #[test]
    fn flow_shift_bounds_sampled_fundamental_matrices() {
        let mut rng = Rng8::seed_from_u64(24);
        let id = M9::identity();
        let (h, n) = (0.015, 30);
        let ds = h / n as f64;
        let mut worst = 0.0f64;
        for case in 0..40 {
            let a_h = mat(&mut rng, 5.0).abs();
            let dj = mat(&mut rng, 1.0).abs();
            let e_h = expm(&(a_h * h)) - id;
            let e_d = expm(&((a_h + dj) * h)) - id;
            let c = flow_shift(&e_d, &dj, &e_h);
            let extremal = case % 2 == 0;
            let (mut ph, mut pd) = (id, id);
            for _ in 0..n {
                let (jh, dl) = if extremal {
                    (a_h, dj)
                } else {
                    let mut pick =
                        |m: &M9| M9::from_fn(|i, j| m[(i, j)] * rng.random_range(-1.0..=1.0));
                    (pick(&a_h), pick(&dj))
                };
                ph = expm(&(jh * ds)) * ph;
                pd = expm(&((jh + dl) * ds)) * pd;
            }
            for i in 0..9 {
                for j in 0..9 {
                    let diff = (pd[(i, j)] - ph[(i, j)]).abs();
                    let bound = h * c[(i, j)];
                    assert!(
                        diff <= bound,
                        "case {case} ({i}, {j}): {diff:e} > {bound:e}"
                    );
                    worst = worst.max(diff / bound);
                }
            }
        }
        assert!(worst > 0.9, "the bound is not approached: {worst}");
    }

    /// A step's map and zonotope of the shapes `Delta::step` sees: `M0`
    /// near the identity, small `M_i` and `R`, dense generators and some
    /// along the axes (the fresh ones and Girard's boxes).
    fn sample_case(rng: &mut Rng8) -> (AffM, M9, Vec<[f64; 9]>) {
        let m = AffM {
            a0: M9::identity() + mat(rng, 0.2),
            ai: core::array::from_fn(|_| mat(rng, 0.05)),
            r: mat(rng, 0.01).abs(),
        };
        let sai = m.sum_abs_ai();
        let mut gens: Vec<[f64; 9]> = (0..23)
            .map(|_| core::array::from_fn(|_| rng.random_range(-1.0..1.0)))
            .collect();
        for k in 0..9 {
            let mut g = [0.0; 9];
            g[k] = rng.random_range(-1.0..1.0);
            gens.push(g);
        }
        (m, sai, gens)
    }

    /// Every image `M(ξ) z` of every sampled `z` of the zonotope, for
    /// sampled `ξ` (corners among them) and `M(ξ) = M0 + Σ ξ_i M_i + E`,
    /// `|E| ≤ R`, lies in the propagated zonotope grown by the boxed rest;
    /// and the rest is needed (the samples reach far into it).
    #[test]
    fn propagate_encloses_every_sampled_image() {
        let mut rng = Rng8::seed_from_u64(26);
        let mut reached = 0.0f64;
        for _ in 0..20 {
            let (m, sai, gens) = sample_case(&mut rng);
            let (out, res) = propagate(&gens, &m, &sai);
            assert_eq!(out.len(), gens.len());
            for _ in 0..200 {
                let xi: [f64; 9] = core::array::from_fn(|_| {
                    if rng.random_bool(0.5) {
                        if rng.random_bool(0.5) {
                            1.0
                        } else {
                            -1.0
                        }
                    } else {
                        rng.random_range(-1.0..1.0)
                    }
                });
                let e = M9::from_fn(|i, j| m.r[(i, j)] * rng.random_range(-1.0..=1.0));
                let mut mx = m.a0 + e;
                for (v, mi) in m.ai.iter().enumerate() {
                    mx += mi * xi[v];
                }
                let eta: Vec<f64> = gens
                    .iter()
                    .map(|_| if rng.random_bool(0.5) { 1.0 } else { -1.0 })
                    .collect();
                let mut img = V9::zeros();
                let mut kept = V9::zeros();
                for ((g, o), &t) in gens.iter().zip(&out).zip(&eta) {
                    img += mx * V9::from_column_slice(g) * t;
                    kept += V9::from_column_slice(o) * t;
                }
                for i in 0..9 {
                    let off = (img[i] - kept[i]).abs();
                    assert!(
                        off <= res[i] * (1.0 + 1e-9),
                        "component {i}: {off} > {}",
                        res[i]
                    );
                    reached = reached.max(off / res[i]);
                }
            }
        }
        assert!(reached > 0.2, "the samples reach {reached} of the rest");
    }

    /// For one generator the rest is exact: with `ξ_v = sign((M_v g)_i)`
    /// and `E_ik = R_ik sign(g_k)` the image's `i`-th component is off the
    /// kept generator by the whole bound (to rounding), for dense
    /// generators and those along an axis.
    #[test]
    fn propagate_of_one_generator_is_sharp() {
        let mut rng = Rng8::seed_from_u64(28);
        let sign = |x: f64| if x < 0.0 { -1.0 } else { 1.0 };
        for _ in 0..20 {
            let (m, sai, gens) = sample_case(&mut rng);
            for g in &gens {
                let (out, res) = propagate(core::slice::from_ref(g), &m, &sai);
                let gv = V9::from_column_slice(g);
                for i in 0..9 {
                    let mut mx = m.a0;
                    for mi in &m.ai {
                        mx += mi * sign((mi * gv)[i]);
                    }
                    for k in 0..9 {
                        mx[(i, k)] += m.r[(i, k)] * sign(g[k]);
                    }
                    let off = ((mx * gv)[i] - out[0][i]).abs();
                    assert!(
                        off <= res[i] * (1.0 + 1e-9),
                        "component {i}: {off} > {}",
                        res[i]
                    );
                    assert!(off >= res[i] * 0.999, "component {i}: {off} ≪ {}", res[i]);
                }
            }
        }
    }

    /// [`propagate`]'s AVX2 copy (`crate::simd`) gives the same bits.
    #[test]
    fn propagate_is_the_same_bits_with_and_without_avx2() {
        let mut rng = Rng8::seed_from_u64(27);
        let (m, sai, gens) = sample_case(&mut rng);
        let (g1, r1) = propagate_body(&gens, &m, &sai);
        #[cfg(target_arch = "x86_64")]
        if crate::simd::avx2() {
            let bits = |x: &[f64]| x.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
            // SAFETY: AVX2 is present (checked).
            let (g2, r2) = unsafe { propagate_avx2(&gens, &m, &sai) };
            assert_eq!(bits(&r1), bits(&r2));
            assert_eq!(bits(g1.as_flattened()), bits(g2.as_flattened()));
        }
        assert!(r1.iter().all(|x| x.is_finite() && *x > 0.0));
    }
}
