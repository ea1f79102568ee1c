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
//! The a-priori bound, per piece and over each step of the hover's
//! (sub-)steps: `b ∈ [D_p G](E, hull(0, P)) · P` (mean-value theorem; `E`
//! the box of the piece's hover deviations over the step, `P` the
//! flight's `p` over it), and with `Ā` the Metzler majorant of `D_e G`
//! over `E + [−Ū, Ū]` (diagonal: upper bounds, elsewhere: magnitudes),
//! `|δ|` is bounded componentwise by the solution `u` of `u' = Ā u + β`
//! (`β = |b|`), by Müller's comparison theorem for quasimonotone systems
//! (W. Walter, *Differential and Integral Inequalities*, 1970, §12;
//! `D⁺|δ_i| ≤ J_ii |δ_i| + Σ_{j≠i} |J_ij| |δ_j| + |b_i|`). With `c ≥
//! −min Ā_ii` and `N = Ā + c I ≥ 0`, `e^{Ās} = e^{−cs} e^{Ns} ≤ e^{Nh}`
//! for `s ∈ [0, h]`, so over the step `u ≤ e^{Nh} (u₀ + h β)`. `Ū` is
//! validated a priori: if the bound over the step is strictly inside
//! `[−Ū, Ū]`, `δ` cannot leave it (the first exit would contradict the
//! bound that holds up to it). That bound grown over the whole opening
//! is loose (the majorant turns the loop's negative feedback positive:
//! `(1, 2)`'s reaches a quarter of the guard at 0.5 s, where its true
//! difference is a few percent), so it is used only over one step, from
//! the bound at the step's start that `delta` carries: the difference
//! itself, affine in the piece's `ξ` plus an error zonotope, step by step
//! along the hover's flow (`delta`'s module doc).
//!
//! The flight's set at the mark is then each hover piece's set moved by
//! the difference's affine part and grown by its zonotope
//! (`TmState::shifted`), and its tube up to the mark its own reference
//! plus the piece's hover deviations plus the a-priori bound, over the
//! pieces. For a flight with mirrors of its own (`symmetry`), only the
//! pieces of the part of the box it computes are taken (if the tiling
//! allows: every piece is one of them or their mirror image), and `split`
//! closes the tube under the mirrors as for its own pieces. Sound whatever
//! the difference's size; the thresholds (on its zonotope, relative to the
//! guard) only decide whether it is small enough to be worth it.

use crate::delta::{Delta, HoverFeedForward, HoverStep};
use crate::flight::TubeStep;
use crate::interval::Iv;
use crate::model::{self, Params, RefPoint};
use crate::reach::{self, Driven, FlightProblem, Span};
use crate::scalar::Dual;
use crate::split::{self, ShareOpening, SplitConfig};
use crate::symmetry::SelfMirrors;
use crate::tm::lohner::{ERR, M9, TINY};
use crate::tm::{self, FlowRecord, InitBox, TmConfig, TmState};
use rayon::prelude::*;

/// The box bound on a flight's difference from the hover at a mark, in
/// guard units, up to which a flight takes it instead of carrying the
/// difference (`delta`): the pieces' own error zonotopes are a fifth of
/// the guard there, and the box then widens nothing measurably, at a
/// tenth of the cost.
const BOX_ENOUGH: f64 = 0.0025;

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
    /// The main grid's step ends up to the last mark.
    ends: Vec<f64>,
    pieces: Vec<HoverPiece>,
    states: Vec<Vec<TmState>>,
    /// Every step's flow of each piece run, up to the last mark
    /// (`delta`).
    flows: Vec<Vec<HoverStep>>,
    /// The distinct `(t0, t1)` of those steps, ascending ([`FlightRefs`]).
    step_times: Vec<(f64, f64)>,
}

/// A flight's reference over each of the hover's step times
/// (`Opening::step_times`): every piece's difference needs it at the
/// same few dozen steps, and it cost 4% of each of them.
struct FlightRefs<'a> {
    times: &'a [(f64, f64)],
    refs: Vec<RefPoint<Iv>>,
}

impl FlightRefs<'_> {
    fn over(&self, t0: f64, t1: f64) -> Option<&RefPoint<Iv>> {
        let i = self
            .times
            .binary_search_by(|&(a, b)| a.total_cmp(&t0).then(b.total_cmp(&t1)))
            .ok()?;
        self.refs.get(i)
    }
}

/// One piece of the tiling (`split::tiling`) of `Grd(origin)`.
struct HoverPiece {
    b: InitBox,
    path: Vec<bool>,
    /// Its set at each mark is `Opening::states[source][mark]` mirrored
    /// by `sign` (kept once per piece run: a set is ~260 KB).
    source: usize,
    sign: [f64; 9],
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

/// One piece of the opening as a flight takes it over: its path and
/// set at the mark, its tube up to there and that tube's largest x/y
/// half-width, and the size of what its difference left in a box or
/// zonotope, relative to the guard.
struct Taken {
    path: Vec<bool>,
    st: TmState,
    steps: Vec<TubeStep>,
    max_hw: f64,
    rel: f64,
}

/// A flight's difference from the hover along one piece (`Opening::delta_run`).
struct DeltaRun {
    /// At each mark reached, the largest half-width of the difference's
    /// zonotope relative to the guard.
    rel: Vec<f64>,
    /// The mark the run was asked to reach, if it did, and the difference
    /// there.
    at: Option<(usize, Delta)>,
    /// The flight's tube over the steps run, and its largest x/y
    /// half-width.
    steps: Vec<TubeStep>,
    max_hw: f64,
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
        let n_before = reach::grid_n_before(big_t, cfg.step);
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
        let run = |b: &InitBox| -> Option<(Vec<TmState>, Vec<TubeStep>, Vec<FlowRecord>)> {
            let mut st = TmState::from_box(b);
            let (mut k, mut t) = (0, 0.0);
            let mut states = Vec::with_capacity(mark_ks.len());
            let mut steps = Vec::new();
            let mut flows = Vec::new();
            for &km in &mark_ks {
                let span = Span {
                    start_k: k,
                    start_t: t,
                    pause_k: Some(km),
                    min_end: 0.0,
                    stride: 1,
                };
                let (out, at, rec) = tm::run_span_recorded(hover, &tm_cfg, st, &span);
                flows.extend(rec);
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
            Some((states, steps, flows))
        };
        let mut sources: Vec<usize> = map.iter().map(|m| m.0).collect();
        sources.sort_unstable();
        sources.dedup();
        // One big-stack thread per piece for all its marks (`run_span`
        // then runs on it).
        let hover_ff = HoverFeedForward::new(p);
        let runs: Vec<_> = sources
            .par_iter()
            .map(|&i| {
                tm::on_big_stack(|| {
                    let (st, steps, flows) = run(&boxes[i])?;
                    // Each step's `𝔅` for the flights' differences (`delta`).
                    let flows: Option<Vec<HoverStep>> = flows
                        .into_iter()
                        .map(|r| HoverStep::of(p, &hover.guard, &hover_ff, r))
                        .collect();
                    Some((st, steps, flows?))
                })
            })
            .collect();
        let marks: Vec<f64> = mark_ks
            .iter()
            .map(|&k| reach::grid_time(big_t, cfg.step, k))
            .collect();
        let ends: Vec<f64> = (1..=k_r)
            .map(|k| reach::grid_time(big_t, cfg.step, k))
            .collect();
        let mut states = Vec::with_capacity(runs.len());
        let mut flows = Vec::with_capacity(runs.len());
        for r in runs {
            let (st, steps, fl) = r?;
            // Halved sub-steps, but every grid point a step's end (the
            // flights' tubes are hulled onto the grid).
            on_grid(&steps, &ends)?;
            flows.push(fl);
            states.push(st);
        }
        let mut step_times: Vec<(f64, f64)> = flows
            .iter()
            .flatten()
            .map(|hs| (hs.rec.t0, hs.rec.t1))
            .collect();
        step_times.sort_by(|x, y| x.0.total_cmp(&y.0).then(x.1.total_cmp(&y.1)));
        step_times.dedup();
        let mut pieces = Vec::with_capacity(tiles.len());
        for ((b, path), (i, sg)) in tiles.into_iter().zip(map) {
            let source = sources.binary_search(&i).ok()?;
            pieces.push(HoverPiece {
                b,
                path,
                source,
                sign: sg,
            });
        }
        Some(Opening {
            hover: *hover,
            tm_cfg,
            wanted,
            marks,
            ends,
            pieces,
            states,
            flows,
            step_times,
        })
    }

    /// The flight's reference over every step time of the hover's pieces.
    fn refs_for(&self, prob: &FlightProblem) -> FlightRefs<'_> {
        let refs = self
            .step_times
            .iter()
            .map(|&(t0, t1)| reach::reference_over(&prob.params, &prob.leg, Iv::new(t0, t1)))
            .collect();
        FlightRefs {
            times: &self.step_times,
            refs,
        }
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
        let rel = |u: &[f64; 9]| (0..9).map(|i| u[i] / prob.guard[i]).fold(0.0, f64::max);
        // The marks a flight may take the opening over at (before T,
        // from `share.from`), latest first, and how much of the
        // difference may be left in its zonotope there.
        let allowed: Vec<(usize, f64)> = (0..self.marks.len())
            .rev()
            .filter(|&m| self.marks[m] < prob.leg.duration && self.marks[m] >= share.from)
            .map(|m| {
                let max = if m + 1 == self.marks.len() {
                    share.whole
                } else {
                    share.part
                };
                (m, max)
            })
            .collect();
        let latest = allowed.first()?.0;
        // A flight that barely differs from the hover (the long flights
        // of a large grid): the box bound alone, cheap, if it stays
        // negligible to the latest mark.
        let n = self.ends.iter().position(|&e| e == self.marks[latest])? + 1;
        // (Piece by piece: most flights exceed it on their first.)
        let mut boxed = Vec::with_capacity(chosen.len());
        for &i in &chosen {
            let r = flight_steps(prob, &self.grid_boxes(i), n);
            if !(r.len() == n && rel(&r[n - 1].1) <= BOX_ENOUGH) {
                break;
            }
            let u = r[n - 1].1;
            let pc = &self.pieces[i];
            let st = self.states[pc.source][latest].mirrored(&pc.sign);
            boxed.push(Taken {
                path: pc.path.clone(),
                st: st.widened(&u)?,
                max_hw: r.iter().map(|s| s.2).fold(0.0, f64::max),
                steps: r.into_iter().map(|s| s.0).collect(),
                rel: rel(&u),
            });
        }
        if boxed.len() == chosen.len() {
            return self.taken_at(prob, latest, images, boxed);
        }
        // Per piece: its difference run to the latest such mark (or as far
        // as it holds), the zonotope's size at each mark.
        // (Piece by piece, stopping once no mark can serve every piece:
        // a flight whose difference grows too large finds out from its
        // first piece.)
        let mut feasible = allowed.clone();
        let mut runs: Vec<DeltaRun> = Vec::with_capacity(chosen.len());
        let refs = self.refs_for(prob);
        for &i in &chosen {
            // Only as far as the latest mark still open to every piece
            // (`allowed` is latest first): past it, no mark can serve.
            let r = self.delta_run(prob, &refs, i, feasible[0].0);
            feasible.retain(|&(m, max)| r.rel.get(m).is_some_and(|&x| x <= max));
            if feasible.is_empty() {
                return None;
            }
            runs.push(r);
        }
        let (m, _) = feasible[0];
        let n = self.ends.iter().position(|&e| e == self.marks[m])? + 1;
        let mut taken = Vec::with_capacity(chosen.len());
        for (&i, r) in chosen.iter().zip(runs) {
            // (An earlier mark than the run's: run again to there.)
            let r = match r.at {
                Some((at, _)) if at == m => r,
                _ => self.delta_run(prob, &refs, i, m),
            };
            let (_, dl) = r.at.as_ref()?;
            let pc = &self.pieces[i];
            let st = self.states[pc.source][m].mirrored(&pc.sign);
            taken.push(Taken {
                path: pc.path.clone(),
                st: st.shifted(&dl.d0, &dl.dm, &dl.gens)?,
                steps: on_grid(&r.steps, &self.ends[..n])?,
                max_hw: r.max_hw,
                rel: rel(dl.hull()),
            });
        }
        self.taken_at(prob, m, images, taken)
    }

    /// The opening as the flight takes it over at mark `m`, from its
    /// pieces there.
    fn taken_at(
        &self,
        prob: &FlightProblem,
        m: usize,
        images: usize,
        taken: Vec<Taken>,
    ) -> Option<FlightOpening> {
        let t = self.marks[m];
        let big_t = prob.leg.duration;
        let mut k = reach::grid_k_at_or_after(big_t, self.tm_cfg.step, t)?;
        if reach::grid_time(big_t, self.tm_cfg.step, k) > t {
            k -= 1;
        }
        let max_hw = taken
            .iter()
            .map(|p| p.max_hw)
            .fold(prob.guard[0].max(prob.guard[1]), f64::max);
        let delta_rel = taken.iter().map(|p| p.rel).fold(0.0, f64::max);
        let refs: Vec<&[TubeStep]> = taken.iter().map(|p| &p.steps[..]).collect();
        let steps = split::union(&refs);
        Some(FlightOpening {
            pieces: taken.into_iter().map(|p| (p.path, p.st)).collect(),
            images,
            steps,
            max_hw,
            k,
            t,
            whole: m + 1 == self.marks.len(),
            delta_rel,
        })
    }

    /// The hover's deviations from piece `i` over each step of the main
    /// grid (its sub-steps hulled).
    fn grid_boxes(&self, i: usize) -> Vec<(f64, f64, [Iv; 9])> {
        let pc = &self.pieces[i];
        let mut out = Vec::with_capacity(self.ends.len());
        let mut t0 = 0.0;
        let mut acc: Option<[Iv; 9]> = None;
        for hs in &self.flows[pc.source] {
            let d = hs.deviations(&pc.sign);
            let e = match acc {
                None => d,
                Some(a) => core::array::from_fn(|c| a[c].hull(d[c])),
            };
            if self.ends.get(out.len()) == Some(&hs.rec.t1) {
                out.push((t0, hs.rec.t1, e));
                t0 = hs.rec.t1;
                acc = None;
            } else {
                acc = Some(e);
            }
        }
        out
    }

    crate::simd::kernel! {
        /// The flight's difference from the hover along piece `i`, up to
        /// mark `upto` or as far as its bounds hold, and the flight's tube
        /// there. (Its steps are 9×9 products and sums: `crate::simd`.)
        fn delta_run(&self, prob: &FlightProblem, refs: &FlightRefs, i: usize, upto: usize) -> DeltaRun
            => delta_run_avx2, delta_run_body;
    }

    #[inline(always)]
    fn delta_run_body(
        &self,
        prob: &FlightProblem,
        refs: &FlightRefs,
        i: usize,
        upto: usize,
    ) -> DeltaRun {
        let pc = &self.pieces[i];
        let mut out = DeltaRun {
            rel: Vec::new(),
            at: None,
            steps: Vec::new(),
            max_hw: 0.0,
        };
        let mut dl = Delta::zero();
        let mut next_mark = 0;
        for hs in &self.flows[pc.source] {
            let r = &hs.rec;
            let Some(rf) = refs.over(r.t0, r.t1) else {
                break;
            };
            let Some((nd, ds)) = dl.step(prob, hs, &pc.sign, rf) else {
                break;
            };
            let xr = model::reference_state(&ds.rf);
            let dev: [Iv; 9] = core::array::from_fn(|k| ds.hover[k] + Iv::sym(ds.over[k]));
            let x: [Iv; 9] = core::array::from_fn(|k| xr[k] + dev[k]);
            if !x.iter().all(|v| v.is_finite())
                || x[2].lo < prob.z_band.0
                || x[2].hi > prob.z_band.1
            {
                break;
            }
            out.max_hw = out.max_hw.max(dev[0].mag()).max(dev[1].mag());
            out.steps.push(TubeStep {
                t0: r.t0,
                t1: r.t1,
                lo: x.map(|v| v.lo),
                hi: x.map(|v| v.hi),
            });
            dl = nd;
            if self.marks.get(next_mark) == Some(&r.t1) {
                let rel = (0..9)
                    .map(|k| dl.hull()[k] / prob.guard[k])
                    .fold(0.0, f64::max);
                out.rel.push(rel);
                if next_mark == upto {
                    out.at = Some((upto, dl));
                    break;
                }
                next_mark += 1;
            }
        }
        out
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
pub(crate) fn mirrored(e: &[Iv; 9], s: &[f64; 9]) -> [Iv; 9] {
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

/// Over the first `n` of a hover piece's steps (main grid), for as long
/// as every bound holds: the flight's tube step, the box bound on `|δ|`
/// at the step's end (`delta_step`, grown step by step) and the largest
/// x/y half-width there.
fn flight_steps(
    prob: &FlightProblem,
    hover: &[(f64, f64, [Iv; 9])],
    n: usize,
) -> Vec<(TubeStep, [f64; 9], f64)> {
    let p = &prob.params;
    let mut u = [0.0f64; 9];
    let mut out = Vec::with_capacity(n);
    for &(t0, t1, e) in hover.iter().take(n) {
        let rf = reach::reference_over(p, &prob.leg, Iv::new(t0, t1));
        let Some((over, end, _)) = delta_step(p, &rf, &e, &u, t0, t1, None, None) else {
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
    let pv: [Iv; 6] = core::array::from_fn(|j| if j < 3 { rf.ff.acc[j] } else { rf.jerk[j - 3] });
    let acc: [Dual<Iv>; 3] = core::array::from_fn(|j| Dual::var(pv[j].hull(zero), j));
    let jerk: [Dual<Iv>; 3] = core::array::from_fn(|j| Dual::var(pv[3 + j].hull(zero), 3 + j));
    let rest = [Dual::konst(zero); 3];
    let rd = model::feed_forward(p, rest, rest, acc, jerk);
    let ed = e.map(Dual::konst);
    let g = model::deviation_field(p, &rd.ff, &ed);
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

/// [`delta_step`]'s bounds: over the step, at its end, and the interval
/// Jacobian that validated the first (`None`: the shared one).
pub(crate) type StepBound = ([f64; 9], [f64; 9], Option<[[Iv; 9]; 9]>);

/// The comparison system's growth over a step from an interval Jacobian
/// `j` (module doc): `ex ≥ e^{N h}` entrywise and `decay ≥ e^{−c h}`.
/// It depends on `j` through `Ā` alone (upper bounds on the diagonal,
/// magnitudes elsewhere), which a mirror `S J S` leaves as it is.
pub(crate) struct Growth {
    ex: M9,
    decay: f64,
}

impl Growth {
    /// `None` if `Ā` is not finite or `‖N h‖∞ ≥ 1`.
    pub(crate) fn of(j: &[[Iv; 9]; 9], t0: f64, t1: f64) -> Option<Growth> {
        let (h_lo, h_hi) = ((t1 - t0).next_down().max(0.0), (t1 - t0).next_up());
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
        // e^{−c h} ≤ exp(−c h_lo), libm's exp within an ulp or two.
        let decay = ((-(c * h_lo).next_down()).exp() * (1.0 + 1e-13)).min(1.0);
        Some(Growth { ex, decay })
    }

    /// The bounds over the step and at its end, from `u0` at its start
    /// and `|b| ≤ beta` over it, `h_hi ≥ h` and `base = u0 + h_hi beta`
    /// (they hold if the first is strictly inside a box over which the
    /// Jacobian holds).
    fn bounds(
        &self,
        base: &[f64; 9],
        u0: &[f64; 9],
        beta: &[f64; 9],
        h_hi: f64,
    ) -> ([f64; 9], [f64; 9]) {
        let mul = |v: &[f64; 9]| mul_up(&self.ex, v);
        let over = mul(base);
        let grown = mul(u0);
        let forced = mul(beta);
        let end = core::array::from_fn(|i| up(self.decay * grown[i] + up(h_hi * forced[i])));
        (over, end)
    }
}

/// One step of the bound on `|δ|` (module doc): from `u0` at `t0`, the
/// bound over `[t0, t1]`, the one at `t1` and the interval Jacobian over
/// a box holding `e` grown by the first (it validated it); `rf` is the
/// flight's reference over the step, `e` the hover's deviations, and
/// `beta`, if given, a bound on `|b|` there (otherwise computed). With
/// `shared = (G, Ū)`, `G` the [`Growth`] of a `J` that holds every
/// Jacobian of the flight over `e + [−Ū, Ū]` (`delta`: the hover's,
/// within the caps, its growth computed once per hover step), one bound
/// from `J` serves if it lies strictly inside `Ū`; only otherwise is the
/// Jacobian evaluated over boxes of its own.
#[allow(clippy::too_many_arguments)]
pub(crate) fn delta_step(
    p: &Params,
    rf: &RefPoint<Iv>,
    e: &[Iv; 9],
    u0: &[f64; 9],
    t0: f64,
    t1: f64,
    beta: Option<[f64; 9]>,
    shared: Option<(&Growth, &[f64; 9])>,
) -> Option<StepBound> {
    let beta = match beta {
        Some(b) => b,
        None => forcing(p, rf, e)?.map(|b| b.mag()),
    };
    let h_hi = (t1 - t0).next_up();
    let base: [f64; 9] = core::array::from_fn(|i| up(u0[i] + up(h_hi * beta[i])));
    let inside = |over: &[f64; 9], ubar: &[f64; 9]| (0..9).all(|i| over[i] < ubar[i]);
    if let Some((g, ubar)) = shared {
        let (over, end) = g.bounds(&base, u0, &beta, h_hi);
        if inside(&over, ubar) {
            return Some((over, end, None));
        }
    }
    let mut ubar: [f64; 9] = core::array::from_fn(|i| 2.0 * base[i] + 1e-300);
    for _ in 0..12 {
        let s: [Iv; 9] = core::array::from_fn(|i| e[i] + Iv::sym(ubar[i]));
        let j = reach::jacobian_iv(p, rf, &s);
        let (over, end) = Growth::of(&j, t0, t1)?.bounds(&base, u0, &beta, h_hi);
        if inside(&over, &ubar) {
            return Some((over, end, Some(j)));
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
            })
            .collect();
        Opening {
            hover: *hover,
            tm_cfg: TmConfig::default(),
            wanted: 32,
            marks: vec![0.5],
            ends: vec![0.5],
            pieces,
            states: Vec::new(),
            flows: Vec::new(),
            step_times: Vec::new(),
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

    /// The opening, the flight to (1, 2) (whose box bound grows to a
    /// quarter of the guard), and two of its pieces, one that was run and
    /// one a mirror image of another, each with the piece it is the image
    /// of and a seed: what the tests against sampled pairs of flights
    /// share.
    struct Pairs {
        hover: FlightProblem,
        prob: FlightProblem,
        o: Opening,
        pieces: [(usize, usize, u64); 2],
    }

    fn pairs() -> Pairs {
        let hover = thesis([0, 0]);
        let prob = thesis([1, 2]);
        let o = Opening::compute(&hover, &TmConfig::default(), &split_cfg()).unwrap();
        let n = o.pieces.len();
        assert_eq!(n, split_cfg().initial_pieces);
        assert_eq!(o.marks.len(), 7);
        let boxes: Vec<InitBox> = o.pieces.iter().map(|p| p.b).collect();
        let map = mirror_map(&boxes, SelfMirrors::of(&hover.leg)).unwrap();
        let run = (0..n).find(|&i| map[i].0 == i).unwrap();
        let image = (0..n).find(|&i| map[i].0 != i).unwrap();
        assert_eq!((0..n).filter(|&i| map[i].0 == i).count(), n / 4);
        Pairs {
            hover,
            prob,
            o,
            pieces: [(run, run, 11), (image, map[image].0, 12)],
        }
    }

    /// The state `x`'s deviation from `leg`'s reference at `t`.
    fn deviation(p: &Params, leg: &crate::model::Leg, t: f64, x: &[f64; 9]) -> [f64; 9] {
        let r = reference_state(&reference(p, leg, t));
        core::array::from_fn(|i| x[i] - r[i])
    }

    /// The 512 corners of the box `b` and 100 uniform states in it.
    fn piece_samples(b: &InitBox, seed: u64) -> Vec<[f64; 9]> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut xs: Vec<[f64; 9]> = (0..512u32)
            .map(|m| core::array::from_fn(|c| if m >> c & 1 == 1 { b.hi[c] } else { b.lo[c] }))
            .collect();
        xs.extend((0..100).map(|_| -> [f64; 9] {
            core::array::from_fn(|c| rng.random_range(b.lo[c]..=b.hi[c]))
        }));
        xs
    }

    /// The difference against the truth: for two pieces of the opening
    /// (one run, one the mirror image of another) and the flight to (1, 2),
    /// sampled initial states flown with the hover's and the flight's
    /// reference (RK4, h ≤ 1 ms): at every step end the difference of
    /// their deviations is within `d0 + D ξ ± hull(Z)` at the state's own
    /// `ξ`, and the flight's state is in its tube step. The affine part
    /// carries the difference (without the forcing's part of it the
    /// samples leave at 0.07 s), and the zonotope is at most 10 times the
    /// largest sampled departure from it in some component (measured:
    /// 5.5 times).
    #[test]
    fn the_difference_holds_every_sampled_difference_from_the_hover() {
        let Pairs {
            hover,
            prob,
            o,
            pieces,
        } = pairs();
        let p = prob.params;
        let dev = |leg: &crate::model::Leg, t: f64, x: &[f64; 9]| deviation(&p, leg, t, x);
        let (mut worst, mut affine_share) = (0.0f64, 0.0f64);
        for (i, of, seed) in pieces {
            let pc = &o.pieces[i];
            let hs = &o.flows[pc.source];
            let last = o.marks.len() - 1;
            let r = o.delta_run(&prob, &o.refs_for(&prob), i, last);
            assert_eq!(
                r.at.as_ref().map(|a| a.0),
                Some(last),
                "the difference is bounded throughout"
            );
            // The difference after each step, along the same steps, and its
            // a-priori bound over each (`DeltaStep::over`).
            let mut deltas = Vec::with_capacity(hs.len());
            let mut overs = Vec::with_capacity(hs.len());
            let mut dl = Delta::zero();
            for h in hs {
                let rf = reach::reference_over(&p, &prob.leg, Iv::new(h.rec.t0, h.rec.t1));
                let (next, ds) = dl.step(&prob, h, &pc.sign, &rf).unwrap();
                dl = next;
                deltas.push(dl.clone());
                overs.push(ds.over);
            }
            assert_eq!(deltas.len(), r.steps.len());
            // The source piece's box: ξ of a state of this piece.
            let src = &o.pieces[of].b;
            let xi_of = |e0: &[f64; 9]| -> [f64; 9] {
                core::array::from_fn(|c| {
                    let x = pc.sign[c] * e0[c];
                    (x - 0.5 * (src.lo[c] + src.hi[c])) / (0.5 * (src.hi[c] - src.lo[c]))
                })
            };
            let xs = piece_samples(&pc.b, seed);
            let out: Vec<(f64, f64)> = xs
                .par_iter()
                .map(|e0| {
                    let xi = xi_of(e0);
                    let r0 = reference_state(&reference(&p, &prob.leg, 0.0));
                    let x0: [f64; 9] = core::array::from_fn(|c| r0[c] + e0[c]);
                    let (mut xh, mut xd) = (x0, x0);
                    let (mut worst, mut share) = (0.0f64, 0.0f64);
                    for (k, h) in hs.iter().enumerate() {
                        let (t0, t1) = (h.rec.t0, h.rec.t1);
                        // Four parts, the difference within the step's
                        // a-priori bound at the end of each.
                        let mut ta = t0;
                        for q in 1..=4 {
                            let tb = if q == 4 {
                                t1
                            } else {
                                t0 + (t1 - t0) * q as f64 / 4.0
                            };
                            let n = ((tb - ta) / 1e-3).ceil().max(1.0) as usize;
                            xh = simulate(&p, &hover.leg, xh, ta, tb, n, |_, _| {});
                            xd = simulate(&p, &prob.leg, xd, ta, tb, n, |_, _| {});
                            let (eh, ed) = (dev(&hover.leg, tb, &xh), dev(&prob.leg, tb, &xd));
                            for c in 0..9 {
                                let d = (ed[c] - eh[c]).abs();
                                assert!(
                                    d <= overs[k][c] * (1.0 + 1e-9) + 1e-12,
                                    "t {tb}: |δ_{c}| = {d:e} > the step's bound {:e}",
                                    overs[k][c]
                                );
                            }
                            ta = tb;
                        }
                        let (eh, ed) = (dev(&hover.leg, t1, &xh), dev(&prob.leg, t1, &xd));
                        let dl = &deltas[k];
                        let step = &r.steps[k];
                        for c in 0..9 {
                            let d = ed[c] - eh[c];
                            let aff: f64 =
                                dl.d0[c] + (0..9).map(|j| dl.dm[(c, j)] * xi[j]).sum::<f64>();
                            let rest = (d - aff).abs();
                            // (The test's own rounding: RK4 against RK4.)
                            let slack = 1e-10 * (1.0 + d.abs());
                            assert!(
                                rest <= dl.hull()[c] + slack,
                                "t {t1}: δ_{c} = {d:e}, affine part {aff:e}, rest {rest:e} > {:e}",
                                dl.hull()[c]
                            );
                            if dl.hull()[c] > 0.0 {
                                worst = worst.max(rest / dl.hull()[c]);
                            }
                            if d.abs() > 1e-3 * prob.guard[c] {
                                share = share.max(1.0 - rest / d.abs());
                            }
                            assert!(xd[c] >= step.lo[c] && xd[c] <= step.hi[c], "flight outside");
                        }
                    }
                    (worst, share)
                })
                .collect();
            for (w, a) in out {
                worst = worst.max(w);
                affine_share = affine_share.max(a);
            }
        }
        eprintln!("largest sampled departure from the affine part / zonotope {worst:.3}; affine part up to {affine_share:.3} of a difference");
        assert!(worst > 0.1, "zonotope more than 10x loose: {worst}");
        assert!(
            affine_share > 0.8,
            "the affine part carries little: {affine_share}"
        );
    }

    /// The flight's fundamental matrix over a step against the truth
    /// (`delta::first_order`, on which the forcing's integral rests): for
    /// the two pieces of [`pairs`] and a sixth of their sampled flights to
    /// (1, 2), at every fourth step `[t0, t1]` and at `s = t0`, `t0 + h/3`,
    /// `t0 + 2h/3`, `Φ_d(t1, s)` by central differences of RK4 flows (ε =
    /// 1e-5, h ≤ 1 ms) lies in `I + (t1 − s)(J_c ± W)` entrywise. The bound
    /// is at most 20 times the largest sampled departure from `I + (t1 −
    /// s) J_c` in some entry (measured: 1.25 times; with `W`'s `ρ` part
    /// scaled by 0.7 it fails).
    #[test]
    fn the_flow_over_a_step_is_first_order_within_its_bound() {
        let Pairs {
            prob, o, pieces, ..
        } = pairs();
        let p = prob.params;
        let steps = |a: f64, b: f64| (((b - a) / 1e-3).ceil() as usize).max(1);
        let fly =
            |x: [f64; 9], a: f64, b: f64| simulate(&p, &prob.leg, x, a, b, steps(a, b), |_, _| {});
        let mut worst = 0.0f64;
        for (i, _, seed) in pieces {
            let pc = &o.pieces[i];
            let mut dl = Delta::zero();
            let mut firsts = Vec::new();
            for hs in &o.flows[pc.source] {
                let rf =
                    reach::reference_over(&prob.params, &prob.leg, Iv::new(hs.rec.t0, hs.rec.t1));
                let (next, ds) = dl.step(&prob, hs, &pc.sign, &rf).unwrap();
                firsts.push((hs.rec.t0, hs.rec.t1, ds.first));
                dl = next;
            }
            let xs: Vec<[f64; 9]> = piece_samples(&pc.b, seed).into_iter().step_by(6).collect();
            let out: Vec<f64> = xs
                .par_iter()
                .map(|e0| {
                    let r0 = reference_state(&reference(&p, &prob.leg, 0.0));
                    let mut x: [f64; 9] = core::array::from_fn(|c| r0[c] + e0[c]);
                    let mut worst = 0.0f64;
                    for (k, &(t0, t1, (jc, w))) in firsts.iter().enumerate() {
                        let fracs: &[f64] = if k % 4 == 0 { &[0.0, 1.0 / 3.0, 2.0 / 3.0] } else { &[] };
                        for frac in fracs {
                            let s = t0 + frac * (t1 - t0);
                            let xs = if s > t0 { fly(x, t0, s) } else { x };
                            let eps = 1e-5;
                            let len = t1 - s;
                            for j in 0..9 {
                                let (mut a, mut b) = (xs, xs);
                                a[j] += eps;
                                b[j] -= eps;
                                let (fa, fb) = (fly(a, s, t1), fly(b, s, t1));
                                for r in 0..9 {
                                    let phi = (fa[r] - fb[r]) / (2.0 * eps);
                                    let id = if r == j { 1.0 } else { 0.0 };
                                    let dep = (phi - id - len * jc[(r, j)]).abs();
                                    let bound = len * w[(r, j)];
                                    // (The differences' own error.)
                                    assert!(
                                        dep <= bound + 1e-7,
                                        "t {s}..{t1}: Φ_{r}{j} − δ − (t1 − s) J_c = {dep:e} > {bound:e}"
                                    );
                                    if bound > 1e-6 {
                                        worst = worst.max(dep / bound);
                                    }
                                }
                            }
                        }
                        x = fly(x, t0, t1);
                    }
                    worst
                })
                .collect();
            worst = out.into_iter().fold(worst, f64::max);
        }
        eprintln!("largest sampled departure of Φ_d from its first order / bound {worst:.3}");
        assert!(worst > 0.05, "W more than 20x loose: {worst}");
    }

    /// The box bound (`flight_steps`, what a flight that barely differs
    /// from the hover takes) against the truth: for two pieces of the
    /// opening (one run, one the mirror image of another) and the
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
        let Pairs {
            hover,
            prob,
            o,
            pieces,
        } = pairs();
        let p = prob.params;
        let dev = |leg: &crate::model::Leg, t: f64, x: &[f64; 9]| deviation(&p, leg, t, x);
        let mut worst = 0.0f64;
        let mut missed = 0usize;
        for (i, _, seed) in pieces {
            let pc = &o.pieces[i];
            let steps = o.grid_boxes(i);
            assert_eq!(steps.len(), o.ends.len());
            let fs = flight_steps(&prob, &steps, steps.len());
            assert_eq!(fs.len(), steps.len(), "every step bounded");
            let xs = piece_samples(&pc.b, seed);
            let out: Vec<(f64, usize)> = xs
                .par_iter()
                .map(|e0| {
                    let r0 = reference_state(&reference(&p, &prob.leg, 0.0));
                    let x0: [f64; 9] = core::array::from_fn(|c| r0[c] + e0[c]);
                    let (mut xh, mut xd) = (x0, x0);
                    let (mut worst, mut missed) = (0.0f64, 0usize);
                    for (k, &(t0, t1, e)) in steps.iter().enumerate() {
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
