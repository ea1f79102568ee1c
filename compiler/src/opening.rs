//! The opening shared by every flight: the first half second of a
//! subdivided flight (`split`: 64 pieces of `Grd(origin)` up to the
//! reframing) costs most of its time, and in it the references of
//! different flights barely differ. So the pieces are run once, for the
//! hover, and each flight takes them over, with a bound on how far its own
//! solutions can be from the hover's, at the last of a few marks (every
//! [`MARK_EVERY`] steps, and the reframing) where that bound is still small
//! (`split::ShareOpening`); from there it runs its own pieces.
//!
//! Why the bound is small. In deviation coordinates every flight obeys
//! `e' = G(e, p(t))`, where `p = (acc, jerk)` of its reference determines
//! the feed-forward (`model::feed_forward`; `deviation_field` reads nothing
//! else of the reference) and `G(0, p) = 0` for every `p` (the reference is
//! a solution). The hover has `p = 0`. For a flight with reference
//! `p_d(t)` and the hover, started at the same deviation (both references
//! start at rest, `p_d(0) = 0`), the difference `δ = e_d − e_h` obeys
//!
//! `δ' = J(t) δ + b(t)`, `J = ∫₀¹ D_e G(e_h + s δ, p_d) ds`,
//! `b = G(e_h, p_d) − G(e_h, 0) = ∫₀¹ D_p G(e_h, s p_d) ds · p_d`,
//!
//! and since `G(0, ·) ≡ 0`, `D_p G` vanishes at `e = 0`: `b` is of the size
//! of the deviation times the reference's acceleration and jerk, which
//! grow like `t²` and `t` from the start.
//!
//! The bound, per piece and over each step of the hover's grid: `b ∈
//! [D_p G](E, hull(0, P)) · P` (mean-value theorem; `E` the box of the
//! piece's hover deviations over the step, `P` the flight's `p` over it),
//! and with `Ā` the Metzler majorant of `D_e G` over `E + [−Ū, Ū]`
//! (diagonal: upper bounds, elsewhere: magnitudes), `|δ|` is bounded
//! componentwise by the solution `u` of `u' = Ā u + β` (`β = |b|`), by
//! Müller's comparison theorem for quasimonotone systems (W. Walter,
//! *Differential and Integral Inequalities*, 1970, §12; `D⁺|δ_i| ≤ J_ii
//! |δ_i| + Σ_{j≠i} |J_ij| |δ_j| + |b_i|`). With `c ≥ −min Ā_ii` and
//! `N = Ā + c I ≥ 0`, `e^{Ās} = e^{−cs} e^{Ns} ≤ e^{Nh}` for `s ∈ [0, h]`, so over
//! the step `u ≤ e^{Nh} (u₀ + h β)` and at its end `u ≤ e^{−ch} e^{Nh} u₀ +
//! h e^{Nh} β`. `Ū` is validated a priori: if the bound over the step is
//! strictly inside `[−Ū, Ū]`, `δ` cannot leave it (the first exit would
//! contradict the bound that holds up to it).
//!
//! The flight's set at the mark is then each hover piece's set grown by
//! its bound there, and its tube up to the mark its own reference plus the
//! piece's hover deviations plus the bound, over the pieces. For a flight
//! with mirrors of its own (`symmetry`), only the pieces of the part of the
//! box it computes are taken (if the tiling allows: every piece is one of
//! them or their mirror image), and `split` closes the tube under the
//! mirrors as for its own pieces. Sound whatever the bound's size; the
//! thresholds only decide whether it is small enough to be worth it.
//!
//! The bound is not the tightest: the majorant turns the loop's negative
//! feedback positive, so it grows about fivefold over the opening where
//! the sampled differences stay small (measured in the tests: the largest
//! sampled difference is within 2 times the bound in some component, and
//! the bound of `(1, 2)` reaches a quarter of the guard at 0.5 s). In the
//! coordinates of the real Schur form of the hover's linearisation the
//! majorant is worse (the interval Jacobian's widths, several units over a
//! piece, spread over every entry; tried and not kept).

use crate::flight::TubeStep;
use crate::interval::Iv;
use crate::model::{self, Params, RefPoint};
use crate::reach::{self, Driven, FlightProblem, Span};
use crate::scalar::Dual;
use crate::split::{self, ShareOpening, SplitConfig};
use crate::symmetry::SelfMirrors;
use crate::tm::lohner::{ERR, M9, TINY};
use crate::tm::{self, InitBox, TmConfig, TmState};
use rayon::prelude::*;

/// Hover grid steps between the times at which a flight may take over
/// the opening (and at the reframing): a flight whose bound grows past
/// `SplitConfig::share_opening` takes it over at the last such time
/// before, and runs its own pieces from there.
const MARK_EVERY: u64 = 5;

/// The hover's pieces at the marks (every [`MARK_EVERY`] steps and the
/// reframing), and the hover's deviations over every step before.
pub struct Opening {
    hover: FlightProblem,
    tm_cfg: TmConfig,
    wanted: usize,
    /// Times of the marks (the last is the reframing's).
    marks: Vec<f64>,
    pieces: Vec<HoverPiece>,
    states: Vec<Vec<TmState>>,
}

/// One piece of the tiling (`split::tiling`) of `Grd(origin)`.
struct HoverPiece {
    b: InitBox,
    path: Vec<bool>,
    /// Its set at each mark is `Opening::states[source][mark]` mirrored
    /// by `sign` (kept once per piece run: a set is ~260 KB).
    source: usize,
    sign: [f64; 9],
    /// `(t0, t1, E)`: every hover deviation from the piece over `[t0, t1]`
    /// lies in `E` (main grid steps, from 0 to the last mark).
    steps: Vec<(f64, f64, [Iv; 9])>,
}

/// The opening as one flight takes it over.
pub(crate) struct FlightOpening {
    /// Path and set (the hover's, grown by its bound) of each piece at `t`.
    pub(crate) pieces: Vec<(Vec<bool>, TmState)>,
    /// Images of the pieces under the flight's own mirrors that tile the
    /// initial box (1: the pieces tile it alone).
    pub(crate) images: usize,
    /// The flight's tube up to `t`, and its largest x/y half-width.
    pub(crate) steps: Vec<TubeStep>,
    pub(crate) max_hw: f64,
    /// The flight's grid point at or before `t` (its next step is from `t`
    /// to the grid point after `k`).
    pub(crate) k: u64,
    pub(crate) t: f64,
    /// Whether `t` is the reframing's time (the opening taken whole).
    pub(crate) whole: bool,
    /// The largest bound on `|e_d − e_h|` at `t`, relative to the guard.
    pub(crate) delta_rel: f64,
}

impl Opening {
    /// Runs the pieces of `Grd(origin)` for the hover `hover` (a flight
    /// with `r1 = r0`) up to its grid point at `cfg.reframe_at`, in
    /// parallel. `None` if there is no reframing or some piece fails first.
    pub fn compute(hover: &FlightProblem, tm_cfg: &TmConfig, cfg: &SplitConfig) -> Option<Opening> {
        if hover.leg.r0 != hover.leg.r1 || !(cfg.step.is_finite() && cfg.step > 0.0) {
            return None;
        }
        let tm_cfg = TmConfig {
            step: cfg.step,
            ..*tm_cfg
        };
        let big_t = hover.leg.duration;
        let n_before = (big_t / cfg.step).ceil().max(1.0) as u64;
        let t_r = cfg.reframe_at?;
        let k_r = (1..n_before).find(|&k| reach::grid_time(big_t, cfg.step, k) >= t_r)?;
        let mut mark_ks: Vec<u64> = (1..=k_r / MARK_EVERY).map(|m| m * MARK_EVERY).collect();
        if mark_ks.last() != Some(&k_r) {
            mark_ks.push(k_r);
        }
        let wanted = cfg.initial_pieces.min(cfg.max_pieces).max(1);
        let whole = InitBox {
            lo: hover.guard.map(|g| -g),
            hi: hover.guard,
        };
        let tiles = split::tiling(whole, wanted, &hover.guard);
        let boxes: Vec<InitBox> = tiles.iter().map(|t| t.0).collect();
        // The hover is its own x and y mirror: only the pieces of a
        // quarter of the box are run, the others are their mirror images
        // (exact: `TmState::mirrored`), if the tiling allows.
        let map = mirror_map(&boxes, SelfMirrors::of(&hover.leg))
            .unwrap_or_else(|| (0..boxes.len()).map(|i| (i, [1.0; 9])).collect());
        let p = &hover.params;
        let run = |b: &InitBox| -> Option<(Vec<TmState>, Vec<TubeStep>)> {
            let mut st = TmState::from_box(b);
            let (mut k, mut t) = (0, 0.0);
            let mut states = Vec::with_capacity(mark_ks.len());
            let mut steps = Vec::new();
            for &km in &mark_ks {
                let span = Span {
                    start_k: k,
                    start_t: t,
                    pause_k: Some(km),
                    min_end: 0.0,
                };
                let (out, at) = tm::run_span(hover, &tm_cfg, st, &span);
                let Driven::Paused {
                    k: k1,
                    t: t1,
                    steps: more,
                    ..
                } = out
                else {
                    return None;
                };
                steps.extend(more);
                states.push(at.clone());
                (st, k, t) = (at, k1, t1);
            }
            Some((states, steps))
        };
        let mut sources: Vec<usize> = map.iter().map(|m| m.0).collect();
        sources.sort_unstable();
        sources.dedup();
        // One big-stack thread per piece for all its marks (`run_span`
        // then runs on it).
        let runs: Vec<_> = sources
            .par_iter()
            .map(|&i| tm::on_big_stack(|| run(&boxes[i])))
            .collect();
        let marks: Vec<f64> = mark_ks
            .iter()
            .map(|&k| reach::grid_time(big_t, cfg.step, k))
            .collect();
        let ends: Vec<f64> = (1..=k_r)
            .map(|k| reach::grid_time(big_t, cfg.step, k))
            .collect();
        let mut states = Vec::with_capacity(runs.len());
        let mut ran_steps = Vec::with_capacity(runs.len());
        for r in runs {
            let (st, steps) = r?;
            // On the main grid (halved sub-steps hulled into their step).
            let steps: Vec<(f64, f64, [Iv; 9])> = on_grid(&steps, &ends)?
                .into_iter()
                .map(|s| {
                    // Deviation = state − reference, both enclosed.
                    let rf = reach::reference_over(p, &hover.leg, Iv::new(s.t0, s.t1));
                    let xr = model::reference_state(&rf);
                    let e = core::array::from_fn(|i| Iv::new(s.lo[i], s.hi[i]) - xr[i]);
                    (s.t0, s.t1, e)
                })
                .collect();
            states.push(st);
            ran_steps.push(steps);
        }
        let mut pieces = Vec::with_capacity(tiles.len());
        for ((b, path), (i, sg)) in tiles.into_iter().zip(map) {
            let source = sources.binary_search(&i).ok()?;
            pieces.push(HoverPiece {
                b,
                path,
                source,
                sign: sg,
                steps: ran_steps[source]
                    .iter()
                    .map(|(t0, t1, e)| (*t0, *t1, mirrored(e, &sg)))
                    .collect(),
            });
        }
        Some(Opening {
            hover: *hover,
            tm_cfg,
            wanted,
            marks,
            pieces,
            states,
        })
    }

    /// The opening for the flight `prob` (same model, guard and
    /// configuration as the hover's; `tm_cfg` with the split's step), taken
    /// over at the last mark where every piece's bound is at most `max`
    /// of the guard. Only the pieces in the part of the box that the
    /// flight's own mirrors `own` do not map from elsewhere, if the tiling
    /// allows. `None` if it does not apply or no mark qualifies.
    pub(crate) fn for_flight(
        &self,
        prob: &FlightProblem,
        tm_cfg: &TmConfig,
        cfg: &SplitConfig,
        own: SelfMirrors,
        share: &ShareOpening,
    ) -> Option<FlightOpening> {
        let same = prob.params == self.hover.params
            && prob.guard == self.hover.guard
            && *tm_cfg == self.tm_cfg
            && cfg.step == self.tm_cfg.step
            && cfg.initial_pieces.min(cfg.max_pieces).max(1) == self.wanted
            && cfg.reframe_at.is_some();
        if !same {
            return None;
        }
        let (chosen, images) = self.part(own);
        // Per piece: the flight's steps and the bound at each step's end.
        let mut runs = Vec::with_capacity(chosen.len());
        let mut n_ok = usize::MAX;
        for &i in &chosen {
            let r = flight_steps(prob, &self.pieces[i].steps);
            n_ok = n_ok.min(r.len());
            runs.push(r);
        }
        // The last mark (before T) that every piece reached with a small
        // enough bound.
        let rel = |u: &[f64; 9]| (0..9).map(|i| u[i] / prob.guard[i]).fold(0.0, f64::max);
        let (m, n) = (0..self.marks.len())
            .rev()
            .filter(|&m| self.marks[m] < prob.leg.duration && self.marks[m] >= share.from)
            .find_map(|m| {
                let n = runs[0][..n_ok]
                    .iter()
                    .position(|s| s.0.t1 == self.marks[m])?
                    + 1;
                let max = if m + 1 == self.marks.len() {
                    share.whole
                } else {
                    share.part
                };
                runs.iter()
                    .all(|r| rel(&r[n - 1].1) <= max)
                    .then_some((m, n))
            })?;
        let t = self.marks[m];
        let mut max_hw = prob.guard[0].max(prob.guard[1]);
        let mut delta_rel = 0.0f64;
        let mut pieces = Vec::with_capacity(chosen.len());
        let mut parts = Vec::with_capacity(chosen.len());
        for (&i, r) in chosen.iter().zip(&runs) {
            let u = r[n - 1].1;
            delta_rel = delta_rel.max(rel(&u));
            let pc = &self.pieces[i];
            let st = self.states[pc.source][m].mirrored(&pc.sign);
            pieces.push((pc.path.clone(), st.widened(&u)?));
            let steps: Vec<TubeStep> = r[..n].iter().map(|s| s.0.clone()).collect();
            max_hw = r[..n].iter().map(|s| s.2).fold(max_hw, f64::max);
            parts.push(steps);
        }
        let refs: Vec<&[TubeStep]> = parts.iter().map(|s| &s[..]).collect();
        let big_t = prob.leg.duration;
        let mut k = reach::grid_k_at_or_after(big_t, self.tm_cfg.step, t)?;
        if reach::grid_time(big_t, self.tm_cfg.step, k) > t {
            k -= 1;
        }
        Some(FlightOpening {
            pieces,
            images,
            steps: split::union(&refs),
            max_hw,
            k,
            t,
            whole: m + 1 == self.marks.len(),
            delta_rel,
        })
    }

    /// The pieces in the part of the box `own` leaves to compute (lower
    /// bound 0 in its cut components), and `own`'s order, if every piece
    /// is one of them or maps onto one under a mirror of `own` (then they
    /// and their images cover the box); otherwise every piece, and 1.
    fn part(&self, own: SelfMirrors) -> (Vec<usize>, usize) {
        let boxes: Vec<InitBox> = self.pieces.iter().map(|p| p.b).collect();
        match mirror_map(&boxes, own) {
            Some(map) => {
                let mut chosen: Vec<usize> = map.iter().map(|m| m.0).collect();
                chosen.sort_unstable();
                chosen.dedup();
                (chosen, own.order())
            }
            None => ((0..boxes.len()).collect(), 1),
        }
    }
}

/// For each of `boxes`, one of them in the part of the box `own` leaves
/// to compute (lower bound 0 in its cut components) and the mirror of
/// `own` (a sign vector; the identity first) that maps it exactly onto
/// this one; `None` if some box is no such image.
fn mirror_map(boxes: &[InitBox], own: SelfMirrors) -> Option<Vec<(usize, [f64; 9])>> {
    let cut: Vec<usize> = own.cut_components().collect();
    let inside = |b: &InitBox| cut.iter().all(|&i| b.lo[i] >= 0.0);
    let images = own.images();
    boxes
        .iter()
        .map(|b| {
            images.iter().find_map(|s| {
                let ivs = core::array::from_fn(|i| Iv::new(b.lo[i], b.hi[i]));
                let m = InitBox::of(&mirrored(&ivs, s));
                let i = boxes.iter().position(|c| inside(c) && *c == m)?;
                Some((i, *s))
            })
        })
        .collect()
}

/// The image of a box under the mirror `x ↦ s ⊙ x` (exact).
fn mirrored(e: &[Iv; 9], s: &[f64; 9]) -> [Iv; 9] {
    core::array::from_fn(|i| {
        if s[i] < 0.0 {
            Iv::new(-e[i].hi, -e[i].lo)
        } else {
            e[i]
        }
    })
}

/// `steps` (contiguous from 0) hulled onto the grid of step ends `ends`:
/// every step ends at a grid point or inside the next grid interval.
/// `None` if the steps do not end exactly at every grid point.
fn on_grid(steps: &[TubeStep], ends: &[f64]) -> Option<Vec<TubeStep>> {
    let mut out = Vec::with_capacity(ends.len());
    let mut it = steps.iter().peekable();
    let mut t0 = 0.0;
    for &t1 in ends {
        let mut lo = [f64::INFINITY; 9];
        let mut hi = [f64::NEG_INFINITY; 9];
        let mut last = t0;
        while let Some(s) = it.next_if(|s| s.t1 <= t1) {
            if s.t0 != last {
                return None;
            }
            for i in 0..9 {
                lo[i] = lo[i].min(s.lo[i]);
                hi[i] = hi[i].max(s.hi[i]);
            }
            last = s.t1;
        }
        if last != t1 {
            return None;
        }
        out.push(TubeStep { t0, t1, lo, hi });
        t0 = t1;
    }
    it.next().is_none().then_some(out)
}

/// Over a hover piece's steps, for as long as every bound holds: the
/// flight's tube step, the bound on `|δ|` at the step's end, and the
/// largest x/y half-width there.
fn flight_steps(
    prob: &FlightProblem,
    hover: &[(f64, f64, [Iv; 9])],
) -> Vec<(TubeStep, [f64; 9], f64)> {
    let p = &prob.params;
    let mut u = [0.0f64; 9];
    let mut out = Vec::with_capacity(hover.len());
    for &(t0, t1, e) in hover {
        let rf = reach::reference_over(p, &prob.leg, Iv::new(t0, t1));
        let Some((over, end)) = delta_step(p, &rf, &e, &u, t0, t1) else {
            break;
        };
        let xr = model::reference_state(&rf);
        let x: [Iv; 9] = core::array::from_fn(|i| xr[i] + e[i] + Iv::sym(over[i]));
        if !x.iter().all(|v| v.is_finite()) || x[2].lo < prob.z_band.0 || x[2].hi > prob.z_band.1 {
            break;
        }
        u = end;
        let hw = (0..2)
            .map(|i| (e[i] + Iv::sym(u[i])).mag())
            .fold(0.0, f64::max);
        let step = TubeStep {
            t0,
            t1,
            lo: x.map(|v| v.lo),
            hi: x.map(|v| v.hi),
        };
        out.push((step, u, hw));
    }
    out
}

/// `x` rounded up past the rounding of the few operations that made it.
fn up(x: f64) -> f64 {
    x * (1.0 + ERR) + TINY
}

/// `β ≥ |b|` over a step: `b ∈ [D_p G](E, hull(0, P)) · P`, the derivative
/// in `p = (acc, jerk)` by forward differentiation over intervals.
fn forcing(p: &Params, rf: &RefPoint<Iv>, e: &[Iv; 9]) -> Option<[Iv; 9]> {
    let zero = Iv::point(0.0);
    let pv: [Iv; 6] = core::array::from_fn(|j| if j < 3 { rf.acc[j] } else { rf.jerk[j - 3] });
    let acc: [Dual<Iv>; 3] = core::array::from_fn(|j| Dual::var(pv[j].hull(zero), j));
    let jerk: [Dual<Iv>; 3] = core::array::from_fn(|j| Dual::var(pv[3 + j].hull(zero), 3 + j));
    let rest = [Dual::konst(zero); 3];
    let rd = model::feed_forward(p, rest, rest, acc, jerk);
    let ed = e.map(Dual::konst);
    let g = model::deviation_field(p, &rd, &ed);
    let b: [Iv; 9] = core::array::from_fn(|i| (0..6).fold(zero, |b, j| b + g[i].d[j] * pv[j]));
    b.iter().all(|b| b.is_finite()).then_some(b)
}

/// `M v` for non-negative `M`, `v`, rounded up.
fn mul_up(m: &M9, v: &[f64; 9]) -> [f64; 9] {
    core::array::from_fn(|i| {
        let s: f64 = (0..9).map(|k| m[(i, k)] * v[k]).sum();
        s * (1.0 + 1e-12) + TINY
    })
}

/// One step of the bound on `|δ|` (module doc): from `u0` at `t0`, the
/// bound over `[t0, t1]` and the one at `t1`; `rf` is the flight's
/// reference over the step and `e` the hover's deviations.
fn delta_step(
    p: &Params,
    rf: &RefPoint<Iv>,
    e: &[Iv; 9],
    u0: &[f64; 9],
    t0: f64,
    t1: f64,
) -> Option<([f64; 9], [f64; 9])> {
    let beta = forcing(p, rf, e)?.map(|b| b.mag());
    let (h_lo, h_hi) = ((t1 - t0).next_down().max(0.0), (t1 - t0).next_up());
    let base: [f64; 9] = core::array::from_fn(|i| up(u0[i] + up(h_hi * beta[i])));
    let mut ubar: [f64; 9] = core::array::from_fn(|i| 2.0 * base[i] + 1e-300);
    for _ in 0..12 {
        let s: [Iv; 9] = core::array::from_fn(|i| e[i] + Iv::sym(ubar[i]));
        let j = reach::jacobian_iv(p, rf, &s);
        let a = M9::from_fn(|i, k| if i == k { j[i][i].hi } else { j[i][k].mag() });
        if !a.iter().all(|x| x.is_finite()) {
            return None;
        }
        let c = (0..9).map(|i| -a[(i, i)]).fold(0.0, f64::max);
        // N h ≥ 0, rounded up.
        let nh = M9::from_fn(|i, k| {
            let n = if i == k {
                (a[(i, i)] + c).next_up().max(0.0)
            } else {
                a[(i, k)]
            };
            up(n * h_hi)
        });
        let norm = reach::row_sum_norm(&nh);
        if norm.partial_cmp(&1.0) != Some(core::cmp::Ordering::Less) {
            return None;
        }
        // e^{N h} ≤ I + (exp(N h) − I)'s upper bound.
        let ex = M9::identity() + tm::exp_minus_identity(&nh, norm);
        let mul = |v: &[f64; 9]| mul_up(&ex, v);
        let over = mul(&base);
        if (0..9).all(|i| over[i] < ubar[i]) {
            // e^{−c h} ≤ exp(−c h_lo), libm's exp within an ulp or two.
            let decay = ((-(c * h_lo).next_down()).exp() * (1.0 + 1e-13)).min(1.0);
            let grown = mul(u0);
            let forced = mul(&beta);
            let end = core::array::from_fn(|i| up(decay * grown[i] + up(h_hi * forced[i])));
            return Some((over, end));
        }
        ubar = core::array::from_fn(|i| 2.0 * over[i].max(ubar[i]));
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::{reference, reference_state, simulate};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn thesis(d: [i32; 2]) -> FlightProblem {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../scenarios/grid4x4-thesis-guard.toml");
        crate::compile::flight_problem(&crate::spec::load_spec(&path).unwrap(), d)
    }

    fn split_cfg() -> SplitConfig {
        SplitConfig {
            max_pieces: 1000,
            ..SplitConfig::default()
        }
    }

    /// An opening with the tiling's pieces and no runs (for `part`).
    fn tiles_only(hover: &FlightProblem) -> Opening {
        let whole = InitBox {
            lo: hover.guard.map(|g| -g),
            hi: hover.guard,
        };
        let pieces = split::tiling(whole, 32, &hover.guard)
            .into_iter()
            .map(|(b, path)| HoverPiece {
                b,
                path,
                source: 0,
                sign: [1.0; 9],
                steps: Vec::new(),
            })
            .collect();
        Opening {
            hover: *hover,
            tm_cfg: TmConfig::default(),
            wanted: 32,
            marks: vec![0.5],
            pieces,
            states: Vec::new(),
        }
    }

    #[test]
    fn a_flight_takes_the_pieces_of_its_own_part() {
        let o = tiles_only(&thesis([0, 0]));
        // Hover: a quarter (x, y ≥ 0) and four images; along an axis, a
        // half; diagonal: every piece.
        for (d, n, images) in [
            ([0, 0], 8, 4),
            ([0, 2], 16, 2),
            ([2, 0], 16, 2),
            ([1, 2], 32, 1),
        ] {
            let own = SelfMirrors::of(&thesis(d).leg);
            let (chosen, im) = o.part(own);
            assert_eq!((chosen.len(), im), (n, images), "{d:?}");
            for &i in &chosen {
                assert!(own.cut_components().all(|c| o.pieces[i].b.lo[c] >= 0.0));
            }
        }
    }

    #[test]
    fn a_mirrored_set_is_the_mirror_image() {
        let b = InitBox {
            lo: [-1.0, 0.0, -0.5, 0.1, -0.2, -0.3, -0.1, 0.0, -0.05],
            hi: [0.5, 1.0, 0.5, 0.4, 0.3, 0.2, 0.1, 0.1, 0.05],
        };
        let st = TmState::from_box(&b).widened(&[0.01; 9]).unwrap();
        let s = [-1.0, 1.0, 1.0, -1.0, 1.0, 1.0, 1.0, -1.0, -1.0];
        let (d, m) = (st.deviation_box(), st.mirrored(&s).deviation_box());
        for i in 0..9 {
            let want = if s[i] < 0.0 {
                Iv::new(-d[i].hi, -d[i].lo)
            } else {
                d[i]
            };
            assert_eq!((m[i].lo, m[i].hi), (want.lo, want.hi), "component {i}");
        }
        assert!(TmState::from_box(&b).widened(&[f64::NAN; 9]).is_none());
    }

    #[test]
    fn on_grid_hulls_sub_steps_and_refuses_gaps() {
        let st = |t0: f64, t1: f64, v: f64| TubeStep {
            t0,
            t1,
            lo: [-v; 9],
            hi: [v; 9],
        };
        let steps = [st(0.0, 0.5, 1.0), st(0.5, 0.75, 3.0), st(0.75, 1.0, 2.0)];
        let g = on_grid(&steps, &[0.5, 1.0]).unwrap();
        assert_eq!(g.len(), 2);
        assert_eq!(
            (g[1].t0, g[1].t1, g[1].lo[0], g[1].hi[8]),
            (0.5, 1.0, -3.0, 3.0)
        );
        // A step across a grid point, a gap, steps past the grid.
        assert!(on_grid(&steps, &[0.6, 1.0]).is_none());
        assert!(on_grid(&[st(0.0, 0.5, 1.0), st(0.6, 1.0, 1.0)], &[0.5, 1.0]).is_none());
        assert!(on_grid(&steps, &[0.5]).is_none());
    }

    #[test]
    fn a_different_model_or_guard_gets_no_opening() {
        let hover = thesis([0, 0]);
        let o = tiles_only(&hover);
        let cfg = SplitConfig {
            initial_pieces: 32,
            ..split_cfg()
        };
        let share = cfg.share_opening.unwrap();
        let own = SelfMirrors::of(&hover.leg);
        let tm_cfg = TmConfig {
            step: cfg.step,
            ..TmConfig::default()
        };
        let mut other = thesis([3, 3]);
        other.guard[4] *= 0.5;
        assert!(o.for_flight(&other, &tm_cfg, &cfg, own, &share).is_none());
        let mut other = thesis([3, 3]);
        other.params.kd_xy = 2.5;
        assert!(o.for_flight(&other, &tm_cfg, &cfg, own, &share).is_none());
    }

    /// The bound against the truth: for two pieces of the opening (one run,
    /// one the mirror image of another) and the
    /// flight to (1, 2) (whose bound grows to a quarter of the guard),
    /// sampled initial states flown with the hover's and the flight's
    /// reference (RK4, h ≤ 1 ms): at every step end the difference of
    /// their deviations is within the bound, and the flight's state is in
    /// its tube step. The bound is at most 4 times the largest sampled
    /// difference in some component (measured: 1.8 times), so a bound
    /// that much too small would fail here. (The hover's boxes alone,
    /// about the flight's reference, happen to hold these states: their
    /// wrapping is wider than the difference.)
    #[test]
    fn the_bound_holds_every_sampled_difference_from_the_hover() {
        let hover = thesis([0, 0]);
        let prob = thesis([1, 2]);
        let o = Opening::compute(&hover, &TmConfig::default(), &split_cfg()).unwrap();
        let n = o.pieces.len();
        assert_eq!(n, split_cfg().initial_pieces);
        assert_eq!(o.marks.len(), 7);
        let p = prob.params;
        let dev = |leg: &crate::model::Leg, t: f64, x: &[f64; 9]| -> [f64; 9] {
            let r = reference_state(&reference(&p, leg, t));
            core::array::from_fn(|i| x[i] - r[i])
        };
        let mut worst = 0.0f64;
        let mut missed = 0usize;
        // A piece that was run and one that is a mirror image.
        let boxes: Vec<InitBox> = o.pieces.iter().map(|p| p.b).collect();
        let map = mirror_map(&boxes, SelfMirrors::of(&hover.leg)).unwrap();
        let run = (0..n).find(|&i| map[i].0 == i).unwrap();
        let image = (0..n).find(|&i| map[i].0 != i).unwrap();
        assert_eq!((0..n).filter(|&i| map[i].0 == i).count(), n / 4);
        for (i, seed) in [(run, 11u64), (image, 12)] {
            let pc = &o.pieces[i];
            let fs = flight_steps(&prob, &pc.steps);
            assert_eq!(fs.len(), pc.steps.len(), "every step bounded");
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            let mut xs: Vec<[f64; 9]> = (0..512u32)
                .map(|m| {
                    core::array::from_fn(|c| {
                        if m >> c & 1 == 1 {
                            pc.b.hi[c]
                        } else {
                            pc.b.lo[c]
                        }
                    })
                })
                .collect();
            xs.extend((0..100).map(|_| -> [f64; 9] {
                core::array::from_fn(|c| rng.random_range(pc.b.lo[c]..=pc.b.hi[c]))
            }));
            let out: Vec<(f64, usize)> = xs
                .par_iter()
                .map(|e0| {
                    let r0 = reference_state(&reference(&p, &prob.leg, 0.0));
                    let x0: [f64; 9] = core::array::from_fn(|c| r0[c] + e0[c]);
                    let (mut xh, mut xd) = (x0, x0);
                    let (mut worst, mut missed) = (0.0f64, 0usize);
                    for (k, &(t0, t1, e)) in pc.steps.iter().enumerate() {
                        let n = ((t1 - t0) / 1e-3).ceil() as usize;
                        xh = simulate(&p, &hover.leg, xh, t0, t1, n, |_, _| {});
                        xd = simulate(&p, &prob.leg, xd, t0, t1, n, |_, _| {});
                        let (eh, ed) = (dev(&hover.leg, t1, &xh), dev(&prob.leg, t1, &xd));
                        let (step, u, _) = &fs[k];
                        for c in 0..9 {
                            assert!(e[c].contains(eh[c]), "hover outside its step");
                            let d = (ed[c] - eh[c]).abs();
                            assert!(d <= u[c], "t {t1}: |δ_{c}| = {d:e} > {:e}", u[c]);
                            worst = worst.max(d / u[c]);
                            assert!(xd[c] >= step.lo[c] && xd[c] <= step.hi[c], "flight outside");
                        }
                        missed += (0..9).any(|c| !e[c].contains(ed[c])) as usize;
                    }
                    (worst, missed)
                })
                .collect();
            for (w, m) in out {
                worst = worst.max(w);
                missed += m;
            }
        }
        eprintln!(
            "largest sampled |δ| / bound {worst:.3}; {missed} states outside the hover's boxes"
        );
        assert!(worst > 0.25, "bound more than 4x loose: {worst}");
    }
}
