//! Subdivision of the initial set: when one Taylor-model tube from the
//! whole of `Grd(origin)` cannot be verified, the box is bisected and each
//! piece gets its own tube; the flight's tube is their union.
//!
//! Soundness: the pieces tile `Grd(origin)` exactly (a cut is one double,
//! shared by both halves, so rounding cannot open a gap), and every solution
//! starts in some piece, so it stays in that piece's tube, which the union
//! contains step by step. All pieces integrate on the same step grid
//! (`reach::drive`) and end at one common `t*`: each piece's tube must fit
//! `Grd(d)` at that same checked instant, so a piece that fits earlier is
//! re-run with `min_end = t*` (the grid is the same, so the common step ends
//! are exactly equal doubles). Why it works where one tube fails: the
//! Taylor models' truncation errors grow like the fourth power of the box's
//! width and the errors' self-amplification like its square, so halving the
//! widest dimension of a failing piece cuts both sharply, while the set's
//! own motion (which one tube handled at 60% of the guard) is unchanged.
//!
//! Merging: the pieces are paused at a few grid points (`merge_at`, before
//! `T(d)`); at each, one tube is tried from the box hull of every piece's
//! enclosure there. The hull contains every solution at that instant, so
//! this is a flight started from a box, and if it verifies, the tube is the
//! pieces' union up to that instant followed by it. Once the set has
//! contracted (2–3 s into a flight at MODEL.md's guard) this replaces
//! ~100 pieces by one and makes long flights cost little more than short.
//! Where the whole cannot merge yet, subtrees of pieces may ([`Merger`],
//! [`GroupMerge`]): a merged group is a piece whose box is given at the
//! merge time instead of at 0, and is cut and restarted there if it fails.
//!
//! Reframing (`SplitConfig::reframe_at`, 0.5 s): box hulls cannot merge
//! before ~2 s, because the box around the sheared set holds states far
//! off it. So the box starts in `initial_pieces` pieces (32 of the whole
//! box: their error zonotopes must be small), which at 0.5 s are restarted
//! as one set in the frame of the linearised flow (`tm::frame`, a box of
//! frame coordinates `η`). If that set fails, it is cut in `η` and its
//! pieces restart at 0.5 s, like a merged group; later merges are box
//! hulls again. On MODEL.md's guard most flights then verify from the
//! framed set at once (measured in docs/BENCHMARKS.md).
//!
//! Symmetry: a flight along an axis (or a hover) is its own mirror image
//! (`symmetry`, "A flight's own mirrors"), so only half (a quarter) of the
//! box is computed and the tube is closed under the mirrors.

use crate::flight::{Status, TubeStep, Unverified};
use crate::opening::{FlightOpening, Opening};
use crate::reach::{self, Driven, FlightProblem, Span, Tube};
use crate::symmetry::SelfMirrors;
use crate::tm::frame::Frame;
use crate::tm::lohner::M9;
use crate::tm::{self, InitBox, TmConfig, TmState};
use std::sync::Arc;

/// Which component to bisect, in order of preference among the widest
/// (relative to the guard): lateral velocity and position first, since
/// lateral errors drive the commanded tilt, whose excursions make the loop
/// nonlinear (docs/SOUNDNESS.md); yaw last.
const PRIORITY: [usize; 9] = [3, 4, 0, 1, 7, 6, 5, 2, 8];

/// Weights of the guard in [`cut_axis`] for pieces in deviation
/// coordinates: positions count as twice as wide, so 64 initial pieces
/// of the whole box halve x and y twice and vx, vy once, and leave the
/// attitudes whole. Measured on the 16 flights a 4×4 build computes at
/// MODEL.md's guard (`tm_split`, two at a time): 263.5 s → 250.9 s in all,
/// largest x/y half-width 1.360 → 1.273 m; on (0, 1) the framed set then
/// verifies at once (it was cut into 4), 14.2 s → 8.9 s. Cutting the
/// attitudes twice instead, the framed set diverges at once.
const CUT_SCALE: [f64; 9] = [0.5, 0.5, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0];

/// The component to bisect: the largest width relative to the guard, ties
/// broken by [`PRIORITY`].
fn cut_axis(b: &InitBox, guard: &[f64; 9]) -> usize {
    let mut best = PRIORITY[0];
    let mut best_w = -1.0;
    for &i in &PRIORITY {
        let w = (b.hi[i] - b.lo[i]) / guard[i];
        // Strictly larger (by more than rounding) wins; otherwise priority.
        if w > best_w * (1.0 + 1e-9) {
            best = i;
            best_w = w;
        }
    }
    best
}

fn halves(b: &InitBox, axis: usize) -> (InitBox, InitBox) {
    let m = 0.5 * b.lo[axis] + 0.5 * b.hi[axis];
    let mut l = *b;
    let mut r = *b;
    l.hi[axis] = m;
    r.lo[axis] = m;
    (l, r)
}

/// What a subdivided computation did.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct SplitStats {
    /// Pieces in the final tiling of the part computed (1 = no
    /// subdivision).
    pub pieces: usize,
    /// Images of that part under the flight's own mirrors that tile the
    /// initial box (1, 2 or 4): the whole box has `pieces · images` pieces.
    pub images: usize,
    /// Integrations run (failed attempts, spans and re-runs included).
    pub runs: usize,
    /// Time at which the pieces were merged into one set, if they were,
    /// and whether that set was restarted in a frame (`frame_merges`, or
    /// the reframing's) rather than from the box hull.
    pub merged_at: Option<f64>,
    pub merged_in_frame: bool,
    /// Groups of pieces merged into one before that (`GroupMerge`).
    pub groups_merged: usize,
    /// Time at which the pieces were restarted as one set in a frame, if
    /// they were (`SplitConfig::reframe_at`).
    pub reframed_at: Option<f64>,
    /// Sets whose flight the first-order engine finished
    /// (`SplitConfig::handoff`), and the latest time of such a handoff.
    pub handoffs: usize,
    pub handed_off_at: Option<f64>,
    /// If the flight took over the shared opening (`opening`): when, and
    /// the largest bound on its difference from the hover then, relative
    /// to the guard.
    pub opening: Option<(f64, f64)>,
    /// The latest time at which a set went on at order 2 (`Lower`).
    pub lowered_at: Option<f64>,
    /// Where the reframing's whole failed further on, the merge time from
    /// which it was cut from its own set there (`run_to_end`).
    pub resumed_at: Option<f64>,
}

/// Tuning of the subdivision; soundness does not depend on it.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SplitConfig {
    /// Most pieces the initial box may be cut into (1: no subdivision).
    pub max_pieces: usize,
    /// Times (s) at which to try merging the pieces into one set (the box
    /// hull of their enclosures), earliest first; only those before `T(d)`
    /// are tried. Once the set has contracted, one model carries it on
    /// much more cheaply than the pieces.
    ///
    /// Since the reframing, they matter where the framed whole fails on
    /// its way to the end (at 4×4 and MODEL.md's guard: `(0, 1)`, `(1, 0)`
    /// and `(1, 1)`, diverging at 1.7–2.0 s): it is then run again, at
    /// order 3 and the grid's own step, to the next of these times, and
    /// restarted there in a new frame. At 1.25 s that run is half as long
    /// as to 2.0 s, for the same tubes to 1 mm (session 21, callgrind,
    /// flight and opening: `(0, 1)` 17.52e9 → 17.20e9 instructions,
    /// `(1, 0)` 17.50e9 → 17.15e9, `(1, 1)` 10.70e9 → 10.22e9; the other
    /// 13 flights bit-identical). At 1.0 s the restarted box wraps more:
    /// `(1, 1)` 1.324 → 1.387 m wide for no fewer order-3 steps.
    pub merge_at: [f64; 4],
    /// When to merge subtrees of pieces where the whole cannot be merged.
    pub group_merge: GroupMerge,
    /// Pieces of the whole box to start from (rounded down to a power of
    /// two, at most `max_pieces`): a reframing needs pieces whose error
    /// zonotopes are small, not pieces that just survive (measured on
    /// (0, 1): from 32 pieces of the half box the η box at 0.5 s is within
    /// 10% of the sampled set's in x, from 6 it is 45% larger). 32 since
    /// the cuts of [`CUT_SCALE`], the 0.015 s step and the handoff: over
    /// the 16 flights of a 4×4 build at MODEL.md's guard (`tm_split`, two
    /// at a time) 119.7 s against 174.0 s from 64, every flight verified,
    /// the widest 1.405 m against 1.257 m; 11 of the 16 framed sets verify
    /// at once (from 64: all but `(0, 1)`, `(1, 0)`), and the short flights
    /// `(0, 1)`, `(1, 0)`, `(1, 1)` take about as long as from 64. From 16
    /// it is slower and wider (the hover 10.4 s and 1.459 m). 64 again
    /// since the shared opening (`opening`) and `frame_merges`: the long
    /// flights no longer pay for the pieces' first half second, and from
    /// 64 smaller pieces their framed sets verify at once with larger
    /// bounds (`ShareOpening::whole`); over the 16 flights (`tm_split`, one
    /// at a time) 70.8 s against 86.3 s from 32, the short flights faster
    /// too (`(0, 1)` 10.5 s → 7.4 s).
    pub initial_pieces: usize,
    /// Time (s) at which the pieces are restarted as one set in the frame
    /// of the linearised flow (`tm::frame`), which is then cut where it
    /// fails. `None`: never.
    pub reframe_at: Option<f64>,
    /// Taylor-model step (s) of subdivided flights, in place of
    /// `TmConfig::step`. Small pieces and the framed set take longer steps
    /// than a whole box: over the 16 flights of a 4×4 build at MODEL.md's
    /// guard, 0.015 s took 202.7 s against 250.9 s at 0.01 s (and 211.9 s
    /// at 0.02 s, 213.2 s at 0.0125 s), every flight at least as tight.
    pub step: f64,
    /// Longer steps, once the loop has contracted the set (`Late`).
    /// `None`: the grid's step throughout.
    pub late: Option<Late>,
    /// `(first, every)`: from time `first` (s) on, every `every` seconds, a
    /// set that runs to the flight's end is offered to the first-order
    /// engine (`reach`, from the symmetric hull of its box): once the loop
    /// has contracted it to a few percent of the guard, that engine proves
    /// the rest in milliseconds where Taylor models take seconds. Kept only
    /// if it verifies the flight; otherwise the Taylor model goes on (a
    /// failed offer costs 2–11 ms, against ~5 ms per Taylor-model step).
    /// `None`: never.
    pub handoff: Option<(f64, f64)>,
    /// When a set that runs to the flight's end goes on at a lower order
    /// (`Lower`). `None`: never.
    pub lower: Option<Lower>,
    /// Whether the merges after the reframing restart the whole in the
    /// frame of the linearised flow too (as the reframing does) instead
    /// of from the box hull. Measured alone on the short flights at
    /// MODEL.md's guard (`tm_split`, own openings): `(1, 0)` 16.3 s → 12.1
    /// s, `(1, 1)` 14.3 s → 11.5 s, `(0, 1)` 12.7 s → 12.4 s; all three
    /// then merge at 2.0 s (at 3.0–4.0 s from box hulls). Merging earlier
    /// (at 1.0 or 1.5 s) still fails and only adds attempts.
    pub frame_merges: bool,
    /// When to take over the shared opening (`opening`: the hover's pieces
    /// up to the reframing, computed once for all flights). `None`: never.
    pub share_opening: Option<ShareOpening>,
}

/// Which of the shared opening's marks a flight takes it over at: the
/// last at or after `from` (s) where the part of the flight's difference
/// from the hover that is not carried exactly (the zonotope of
/// `delta::Delta`) is at most `part` of the guard in every component (at
/// most `whole` at the last mark, the reframing); from there the flight
/// runs its own pieces. If none qualifies, the flight computes its own
/// opening. Soundness does not depend on it.
///
/// Since the difference is carried affinely (`delta`), at the defaults
/// the medium flights of a 4×4 build at MODEL.md's guard take the whole
/// opening with zonotopes of 4–4.5% of the guard (their tubes 1.7–2.1%
/// wider than from their own pieces, in a fifth of the time), the long
/// ones with 0.6–1.5% (4–9% narrower than with the box bound before);
/// `(0, 1)` and `(1, 0)` reach 73% at the reframing and compute their
/// own. `whole` is 0.25 since session 14: `(1, 1)` takes the whole opening
/// with 19.6% (`tm_split`, one thread: 1.56–1.61 s → 0.51–0.53 s, its
/// widest half-width 1.205 → 1.311 m, +8.8%, the tightness ratio still
/// far below 1.5; the other 15 flights bit-identical); at 0.15 it took
/// the mark at 0.22 s with 1.25% and ran 64 pieces from there, and with a
/// `part` of 0.04 the mark at 0.30 s (1.218 m). Taking the whole with
/// 73%, `(1, 0)` cuts 528 pieces (1.898 m). `part` is 0.03 since session
/// 20: `(0, 1)` and `(1, 0)` take the mark at 0.22 s (zonotopes of 2.9% and
/// 2.2% of the guard) and run their own 32 pieces from there, which are
/// most of their cost (callgrind, `tm_split … all 1000`: 59.84e9 → 56.58e9
/// instructions for the 16 flights, −5.4%; their widest half-widths 1.194
/// → 1.228 m and 1.238 → 1.273 m, +2.8%; the other 14 flights
/// bit-identical). At 0.07 they take the mark at 0.30 s, which costs more
/// (`(0, 1)` with the opening: 16.54e9 → 16.98e9) and is wider (1.272 m).
/// Measured before that, with a box bound on the difference:
///
/// Measured on the 16 flights of a 4×4 build at MODEL.md's guard
/// (`tm_split`, two at a time): taking over at marks before 0.2 s saves
/// little and makes the short flights cut more (`(1, 0)` 15.1 s → 22.5 s
/// from 0.075 s with a bound of 0.4% of the guard); long flights at the
/// reframing with bounds up to 4–7% verify at once (`(3, 3)` 8.6 s → 1.4 s),
/// at later marks bounds of 1–1.5% are tolerated (3.2% at 0.30 s made
/// `(1, 2)` 7.0 s → 8.8 s). From 64 initial pieces, bounds up to 12% at
/// the reframing verify at once (`(2, 2)` 7.9 s → 1.6 s with 11.7%).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ShareOpening {
    pub from: f64,
    pub part: f64,
    pub whole: f64,
}

/// From `from` (s), every half second until it happens, a set that runs
/// to the flight's end is offered to go on with models of order 2 (the
/// bound of its cubic terms moved into its error zonotope,
/// `TmState::lowered`) and the Jacobian at `jacobian_order`; it does if
/// that bound is at most `cubic` of the guard in every component. Once the
/// loop has contracted the set its cubic terms are small, and a step at
/// order 2 costs a fraction of one at order 3. Soundness does not depend
/// on it (the lowered set holds the set). `cubic` is 0.05 since session
/// 20 (0.02 before): the framed wholes then go on at order 2 from 1.0 s
/// (their cubic terms are at most 3.5% of the guard there) instead of
/// 1.5 s, for the same tubes to 1 mm (4×4 at MODEL.md's guard, callgrind,
/// `tm_split … all 1000`: 56.58e9 → 54.94e9 instructions, −2.9%; before
/// the axis flights took the opening at 0.22 s it gained nothing, 61.03e9
/// → 61.06e9, their framed sets cut more).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Lower {
    pub from: f64,
    pub cubic: f64,
    pub jacobian_order: usize,
}

/// From `from` (s) on, a set that runs to the flight's end (the framed
/// whole, a merged set: `run_to_end`) steps over `stride` grid intervals
/// at a time (halved where a step is refused), with the accuracy control
/// `TmConfig::max_step_norm` raised to `step_norm`. The widest part of a
/// tube comes before 1 s; raising the control for every step there widens
/// every tube (3–4% at 1.2, 11–30% at 1.5). For the sets run to the end
/// alone, from the reframing at 0.5 s on, it once made `(1, 0)`'s framed
/// set fail and be cut; it no longer does (session 20: every flight takes
/// the shared opening, the framed wholes go on at order 2 from 1.0 s), so
/// `from` is the reframing's 0.5 s: the framed wholes step 0.03 s from
/// there, every flight's widest half-width the same to 1 mm (the hover's
/// 1.160 → 1.153 m), and the 16 flights of a 4×4 build at MODEL.md's guard take
/// 54.94e9 → 53.27e9 instructions (−3.0%; from 0.75 s 54.63e9). Once the
/// loop has contracted the set, longer steps cost no measurable
/// tightness. Soundness does not depend on it (`tm::try_step` caps the
/// norm at what its bounds hold for; the tube's steps are as sound at any
/// length).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Late {
    pub from: f64,
    pub stride: u64,
    pub step_norm: f64,
    /// `TmConfig::dyson_terms` for those steps: the series' last term is
    /// wrapped by `exp(h ‖|J|‖∞) − 1`, which the longer steps make large.
    pub dyson_terms: usize,
}

/// When, at a merge time where the whole set cannot be merged, subtrees of
/// pieces are merged instead (each into one set, run on to the next merge
/// time). Soundness does not depend on it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum GroupMerge {
    Never,
    /// Only if the whole set failed within one grid step (its box is far
    /// too big yet): see `tube_of_part`.
    WhenWholeFailsAtOnce,
    /// Whenever the whole set fails (the default).
    Always,
}

impl Default for SplitConfig {
    /// No subdivision (a subdivided build of MODEL.md's guard takes many
    /// minutes: opt in with `shieldc build --max-pieces`).
    fn default() -> Self {
        SplitConfig {
            max_pieces: 1,
            merge_at: [1.25, 1.5, 2.0, 3.0],
            group_merge: GroupMerge::Always,
            initial_pieces: 64,
            reframe_at: Some(0.5),
            step: 0.015,
            late: Some(Late {
                from: 0.5,
                stride: 2,
                step_norm: 1.5,
                dyson_terms: 6,
            }),
            handoff: Some((2.0, 0.5)),
            lower: Some(Lower {
                from: 1.0,
                cubic: 0.05,
                jacobian_order: 1,
            }),
            frame_merges: true,
            share_opening: Some(ShareOpening {
                from: 0.2,
                part: 0.03,
                whole: 0.25,
            }),
        }
    }
}

/// A piece of the set: the box `b` of deviations (or of frame coordinates)
/// at grid point `k0` (time `t0`: 0 for a piece of the initial box, a merge
/// time for a merged group of pieces or the framed whole), its set now at
/// grid point `k` (time `t`), and its tube.
struct Piece {
    b: InitBox,
    /// The frame `b` is given in (`tm::frame`), if the piece comes from a
    /// merge restarted in one; otherwise `b` is in deviation coordinates.
    frame: Option<Arc<Frame>>,
    k0: u64,
    t0: f64,
    /// Steps of the tube before `t0`, and their largest x/y half-width.
    prefix: usize,
    max_hw0: f64,
    /// The halves taken from the part computed down to this piece (lower
    /// = false): pieces of one subtree are contiguous in depth-first order.
    path: Vec<bool>,
    st: TmState,
    k: u64,
    t: f64,
    steps: Vec<TubeStep>,
    max_hw: f64,
    /// A lower half not yet run, whose upper half is next on the stack.
    first_half: bool,
}

impl Piece {
    fn root(b: InitBox, guard: &[f64; 9]) -> Piece {
        let max_hw = guard[0].max(guard[1]);
        Piece {
            st: TmState::from_box(&b),
            b,
            frame: None,
            k0: 0,
            t0: 0.0,
            prefix: 0,
            max_hw0: max_hw,
            path: Vec::new(),
            k: 0,
            t: 0.0,
            steps: Vec::new(),
            max_hw,
            first_half: false,
        }
    }

    /// A piece of the shared opening, given at the flight's grid point
    /// `o.k` (time `o.t`, the opening's end) by its set there; if it must
    /// be cut, its box there is (every solution from it is in that box).
    fn opened(o: &FlightOpening, path: &[bool], st: &TmState) -> Piece {
        Piece {
            b: InitBox::of(&st.deviation_box()),
            frame: None,
            k0: o.k,
            t0: o.t,
            prefix: o.steps.len(),
            max_hw0: o.max_hw,
            path: path.to_vec(),
            st: st.clone(),
            k: o.k,
            t: o.t,
            steps: o.steps.clone(),
            max_hw: o.max_hw,
            first_half: false,
        }
    }

    /// Its two halves, restarted from where it started.
    fn halves(&self, guard: &[f64; 9]) -> [Piece; 2] {
        // Frame coordinates are already scaled to the guard.
        let scale = if self.frame.is_some() {
            [1.0; 9]
        } else {
            core::array::from_fn(|i| guard[i] * CUT_SCALE[i])
        };
        let (l, r) = halves(&self.b, cut_axis(&self.b, &scale));
        [(l, false), (r, true)].map(|(b, upper)| {
            let mut path = self.path.clone();
            path.push(upper);
            Piece {
                st: start_state(&self.frame, &b),
                b,
                frame: self.frame.clone(),
                path,
                k: self.k0,
                t: self.t0,
                steps: self.steps[..self.prefix].to_vec(),
                max_hw: self.max_hw0,
                first_half: !upper,
                ..*self
            }
        })
    }
}

/// The tube of a flight from the whole initial box, bisecting pieces that
/// fail (at most `cfg.max_pieces` pieces) and merging them once contracted.
/// Fails closed: if some piece cannot be verified within the budget, the
/// flight is unverified.
pub fn tube(prob: &FlightProblem, tm_cfg: &TmConfig, cfg: &SplitConfig) -> (Tube, SplitStats) {
    tube_opened(prob, tm_cfg, cfg, None)
}

/// [`tube`], starting from the shared `opening` where it serves the flight
/// (`SplitConfig::share_opening`); the flight computes its own otherwise.
pub fn tube_opened(
    prob: &FlightProblem,
    tm_cfg: &TmConfig,
    cfg: &SplitConfig,
    opening: Option<&Opening>,
) -> (Tube, SplitStats) {
    if !(cfg.step.is_finite() && cfg.step > 0.0) {
        // Fail closed on a step the grid cannot use.
        let tube = Tube::failed(Status::Unverified(Unverified::Diverged), 0.0, Vec::new());
        return (tube, SplitStats::default());
    }
    let tm_cfg = TmConfig {
        step: cfg.step,
        ..*tm_cfg
    };
    // Pieces hold their Taylor-model sets inline (~64 KB each), and the
    // restarts do Taylor-model arithmetic here: not on a caller's stack (a
    // rayon worker's 2 MiB overflowed once the frames grew a little).
    tm::on_big_stack(|| tube_on_this_stack(prob, &tm_cfg, cfg, opening))
}

fn tube_on_this_stack(
    prob: &FlightProblem,
    tm_cfg: &TmConfig,
    cfg: &SplitConfig,
    opening: Option<&Opening>,
) -> (Tube, SplitStats) {
    // Only the part of the box that the flight's own mirrors do not map
    // from elsewhere (`symmetry`, "A flight's own mirrors"): the tube is
    // closed under them at the end (`close`).
    let own = SelfMirrors::of(&prob.leg);
    let opened = match (opening, cfg.share_opening) {
        (Some(o), Some(share)) => o.for_flight(prob, tm_cfg, cfg, own, &share),
        _ => None,
    };
    let mut whole = InitBox {
        lo: prob.guard.map(|g| -g),
        hi: prob.guard,
    };
    for i in own.cut_components() {
        whole.lo[i] = 0.0;
    }
    let (tube, mut stats) = tube_of_part(prob, tm_cfg, cfg, whole, own, opened.as_ref());
    stats.images = opened.as_ref().map_or(own.order(), |o| o.images);
    stats.opening = opened.map(|o| (o.t, o.delta_rel));
    // After a merge (or the reframing) the set was restarted from a closed
    // set and holds the images already.
    let until = stats
        .merged_at
        .or(stats.reframed_at)
        .unwrap_or(f64::INFINITY);
    let steps = tube
        .steps
        .iter()
        .map(|s| {
            if s.t1 <= until {
                own.close(s)
            } else {
                s.clone()
            }
        })
        .collect();
    (Tube { steps, ..tube }, stats)
}

/// [`tube`] from the part `whole` of the initial box, whose images under
/// `own` cover the rest: every set restarted from a box for the whole
/// flight (the final merge) is closed under `own` first, so that from then
/// on it holds the images too.
fn tube_of_part(
    prob: &FlightProblem,
    tm_cfg: &TmConfig,
    cfg: &SplitConfig,
    whole: InitBox,
    own: SelfMirrors,
    opening: Option<&FlightOpening>,
) -> (Tube, SplitStats) {
    let big_t = prob.leg.duration;
    let step = tm_cfg.step;
    let trace = std::env::var("SPLIT_TRACE").is_ok();
    let mut stats = SplitStats::default();
    // Pause points: the reframing's and the merge times' grid points (before
    // `T(d)`), then the flight's end.
    let n_before = reach::grid_n_before(big_t, step);
    let grid_k = |tm: f64| (1..n_before).find(|&k| reach::grid_time(big_t, step, k) >= tm);
    // From the whole shared opening, the reframing is at its end.
    let reframe_k = match opening {
        Some(o) if o.whole => cfg.reframe_at.map(|_| o.k),
        _ => cfg.reframe_at.and_then(grid_k),
    };
    let after_opening = |k: &u64| opening.is_none_or(|o| *k > o.k);
    let mut ks: Vec<u64> = cfg
        .merge_at
        .iter()
        .filter_map(|&tm| grid_k(tm))
        .filter(after_opening)
        .collect();
    ks.extend(reframe_k);
    ks.sort_unstable();
    ks.dedup();
    let mut targets: Vec<Option<u64>> = ks.into_iter().map(Some).collect();
    targets.push(None);
    let mut live = match opening {
        // The shared opening's pieces, at its end.
        Some(o) => o
            .pieces
            .iter()
            .map(|(path, st)| Piece::opened(o, path, st))
            .collect(),
        None => {
            let wanted = (cfg.initial_pieces / own.order())
                .min(cfg.max_pieces)
                .max(1);
            initial_pieces(whole, wanted, &prob.guard)
        }
    };
    let mut finished: Vec<(Piece, Tube)> = Vec::new();
    for (ti, &target) in targets.iter().enumerate() {
        let mut next: Vec<Piece> = Vec::new();
        // Depth-first, lower half first: deterministic.
        let mut stack: Vec<Piece> = live.into_iter().rev().collect();
        while let Some(mut pc) = stack.pop() {
            if Some(pc.k) == target {
                // A merged group, already run to here.
                next.push(pc);
                continue;
            }
            let span = Span {
                start_k: pc.k,
                start_t: pc.t,
                pause_k: target,
                min_end: 0.0,
                stride: 1,
            };
            stats.runs += 1;
            let (out, st) = match target {
                Some(_) => tm::run_span(prob, tm_cfg, pc.st.clone(), &span),
                None => {
                    let t = run_to_end(prob, tm_cfg, cfg, pc.st.clone(), span, &mut stats, None);
                    (Driven::Done(t), TmState::unbounded())
                }
            };
            if trace {
                let w: Vec<String> = (0..9)
                    .map(|i| format!("{:.2}", (pc.b.hi[i] - pc.b.lo[i]) / (2.0 * prob.guard[i])))
                    .collect();
                let what = match &out {
                    Driven::Paused { t, .. } => format!("paused at {t:.2}"),
                    Driven::Done(t) => format!("{:?} at {:.2}", t.status, t.t_end),
                };
                eprintln!(
                    "piece w=[{}] from {:.2}: {what} (live {}, stack {})",
                    w.join(","),
                    pc.t,
                    next.len(),
                    stack.len()
                );
            }
            match out {
                Driven::Paused {
                    k,
                    t,
                    steps: more,
                    max_hw,
                } => {
                    pc.steps.extend(more);
                    pc.st = st;
                    pc.k = k;
                    pc.t = t;
                    pc.max_hw = pc.max_hw.max(max_hw);
                    pc.first_half = false;
                    next.push(pc);
                }
                Driven::Done(t) if t.status == Status::Verified => {
                    let mut steps = core::mem::take(&mut pc.steps);
                    steps.extend(t.steps);
                    let max_hw = pc.max_hw.max(t.max_half_width_xy);
                    let tube = Tube {
                        steps,
                        max_half_width_xy: max_hw,
                        ..t
                    };
                    finished.push((pc, tube));
                }
                Driven::Done(t) => {
                    let count = finished.len() + next.len() + stack.len() + 2;
                    if count > cfg.max_pieces.max(1) {
                        stats.pieces = count - 1;
                        let mut steps = pc.steps;
                        steps.extend(t.steps);
                        return (Tube::failed(t.status, t.t_end, steps), stats);
                    }
                    // When a lower half fails, its upper half nearly
                    // always does too (29 of 32 times on flight (0, 1) at
                    // MODEL.md's guard): cut it without a trial run.
                    let sibling = if pc.first_half && count < cfg.max_pieces {
                        stack.pop()
                    } else {
                        None
                    };
                    for p in sibling.iter().chain([&pc]) {
                        let [l, r] = p.halves(&prob.guard);
                        stack.push(r);
                        stack.push(l);
                    }
                }
            }
        }
        live = next;
        stats.pieces = stats.pieces.max(live.len() + finished.len());
        let (Some(k), true, false) = (target, finished.is_empty(), live.is_empty()) else {
            continue;
        };
        // Merge: one set for the whole flight from the box hull of every
        // piece's enclosure, closed under the flight's own mirrors.
        let t = live[0].t;
        let mut merged_box = hull_of(&live);
        own.close_box(&mut merged_box.lo, &mut merged_box.hi);
        let span = Span {
            start_k: k,
            start_t: t,
            pause_k: None,
            min_end: 0.0,
            stride: 1,
        };
        stats.runs += 1;
        // At the reframing (and with `frame_merges` at every merge), the
        // whole in the frame of the linearised flow (if it can be had:
        // otherwise from the box hull). Only the reframing's framed set
        // replaces the pieces if it fails.
        let reframing = Some(k) == reframe_k;
        let basis = (reframing || cfg.frame_merges)
            .then(|| tm::frame::secant_frame(prob, t))
            .flatten();
        let (frame, eta, start) = restart_of(&live, &own.images(), merged_box, basis.as_ref());
        let in_frame = frame.is_some();
        let frame = frame.filter(|_| reframing);
        if trace {
            if let Some(f) = &frame {
                let w: Vec<String> = (0..9)
                    .map(|i| format!("[{:.2},{:.2}]", eta.lo[i], eta.hi[i]))
                    .collect();
                eprintln!("reframe at {t:.2}: eta {} res {:?}", w.join(","), f.res);
            }
        }
        if frame.is_some() {
            stats.reframed_at = Some(t);
        }
        let mut kept = None;
        let next_k = targets.get(ti + 1).copied().flatten();
        let keep = next_k.filter(|_| frame.is_some()).map(|nk| (nk, &mut kept));
        let tail = run_to_end(prob, tm_cfg, cfg, start.clone(), span, &mut stats, keep);
        let at_once = tail.t_end <= reach::grid_time(big_t, step, k + 1);
        if trace {
            eprintln!(
                "merge of {} pieces at {t:.2}: {:?} at {:.2}",
                live.len(),
                tail.status,
                tail.t_end
            );
        }
        if tail.status == Status::Verified {
            let (mut steps, max_hw) = union_of(&live);
            steps.extend(tail.steps);
            stats.merged_at = Some(t);
            stats.merged_in_frame = in_frame;
            let max_hw = max_hw.max(tail.max_half_width_xy);
            return (
                Tube {
                    status: Status::Verified,
                    t_end: tail.t_end,
                    steps,
                    max_half_width_xy: max_hw,
                },
                stats,
            );
        }
        if let Some(f) = &frame {
            // The framed whole replaces the pieces, to be cut where it
            // fails. (Its pieces are closed under the mirrors together.)
            // From its set at the next merge time if the run got there
            // (the same set a run of the piece would give, as sound: every
            // solution from the framed whole is in it).
            let (steps, max_hw0) = union_of(&live);
            let prefix = steps.len();
            let mut pc = Piece {
                st: start,
                b: eta,
                frame: Some(f.clone()),
                k0: k,
                t0: t,
                prefix,
                max_hw0,
                path: Vec::new(),
                k,
                t,
                steps,
                max_hw: max_hw0,
                first_half: false,
            };
            if let Some(c) = kept {
                stats.resumed_at = Some(c.t);
                pc.st = c.st;
                pc.k = c.k;
                pc.t = c.t;
                pc.steps.extend(c.steps);
                pc.max_hw = pc.max_hw.max(c.max_hw);
            }
            live = vec![pc];
            continue;
        }
        // Where the whole set cannot be merged yet, merge subtrees instead,
        // each until the next pause point (default: always; measured with
        // the guided remainders of `tm::tm_step_guided`, one core: (0, 1)
        // 70.3 s → 50.7 s, (1, 1) 130.6 s → 105.6 s against merging groups
        // only when the whole fails within one grid step, which with
        // these tighter steps it no longer does: it fails at 2.04 s and
        // 2.18 s instead of at once. Before those, the one-step rule was
        // the better one.)
        let groups = match cfg.group_merge {
            GroupMerge::Never => false,
            GroupMerge::WhenWholeFailsAtOnce => at_once,
            GroupMerge::Always => true,
        };
        if let (true, Some(&Some(until))) = (groups, targets.get(ti + 1)) {
            let mut m = Merger {
                prob,
                tm_cfg,
                k,
                until,
                stats: &mut stats,
                trace,
            };
            live = m.groups(live, 0);
        }
    }
    // Every piece ran to its own end: make the ends common (a piece that
    // fits earlier is re-run from its start to the latest end; a few rounds
    // at most, each can only move t* later, up to T + settle_max).
    for _round in 0..4 {
        let t_star = finished.iter().map(|(_, t)| t.t_end).fold(0.0, f64::max);
        if finished.iter().all(|(_, t)| t.t_end == t_star) {
            let parts: Vec<&[TubeStep]> = finished.iter().map(|(_, t)| &t.steps[..]).collect();
            let max_hw = finished
                .iter()
                .map(|(_, t)| t.max_half_width_xy)
                .fold(0.0, f64::max);
            return (
                Tube {
                    status: Status::Verified,
                    t_end: t_star,
                    steps: union(&parts),
                    max_half_width_xy: max_hw,
                },
                stats,
            );
        }
        for (pc, t) in finished.iter_mut() {
            if t.t_end != t_star {
                stats.runs += 1;
                let span = Span {
                    start_k: pc.k0,
                    start_t: pc.t0,
                    pause_k: None,
                    min_end: t_star,
                    stride: 1,
                };
                let st = start_state(&pc.frame, &pc.b);
                let again = run_to_end(prob, tm_cfg, cfg, st, span, &mut stats, None);
                if again.status != Status::Verified {
                    return (Tube::failed(again.status, again.t_end, again.steps), stats);
                }
                let mut steps = t.steps[..pc.prefix].to_vec();
                steps.extend(again.steps);
                *t = Tube {
                    steps,
                    max_half_width_xy: pc.max_hw0.max(again.max_half_width_xy),
                    ..again
                };
            }
        }
    }
    let t_end = finished.iter().map(|(_, t)| t.t_end).fold(0.0, f64::max);
    (
        Tube::failed(
            Status::Unverified(Unverified::NotSettled),
            t_end,
            Vec::new(),
        ),
        stats,
    )
}

/// The set of a run at a grid point on its way ([`run_to_end`]): it
/// holds every solution from the run's start set there, and `steps` (with
/// their widest x/y half-width `max_hw`) hold them from the start to it.
struct Checkpoint {
    k: u64,
    t: f64,
    st: TmState,
    steps: Vec<TubeStep>,
    max_hw: f64,
}

/// Runs the set `st` over `span`, which has no pause point, to the
/// flight's end; at each time of `cfg.handoff` on the way, tries to finish
/// the flight with the first-order engine from the set's box instead
/// (sound either way: that box holds every state of the set, and each
/// engine's tube holds every flight from its start set). If `keep` is
/// given, the set at the grid point `keep.0` (if the run passes it) is
/// kept in `keep.1`: the reframing's whole, where it fails later, is cut
/// at the next merge time from there instead of run there again from the
/// reframing as a piece (measured at MODEL.md's guard, session 24: `(0,
/// 1)`, `(1, 0)` and `(1, 1)` fail at 1.9–2.0 s and merge at 1.26 s).
#[allow(clippy::too_many_arguments)]
fn run_to_end(
    prob: &FlightProblem,
    tm_cfg: &TmConfig,
    cfg: &SplitConfig,
    st: TmState,
    span: Span,
    stats: &mut SplitStats,
    mut keep: Option<(u64, &mut Option<Checkpoint>)>,
) -> Tube {
    let big_t = prob.leg.duration;
    let step = tm_cfg.step;
    let t_limit = big_t + prob.settle_max;
    // The grid points at or after `first`, `first + every`, … (at most one
    // per grid step, however dense the schedule) after the span's start.
    let schedule = |first: f64, every: f64| -> Vec<u64> {
        let mut ks = Vec::new();
        if first.is_finite() && every.is_finite() && every > 0.0 {
            let every = every.max(step);
            let mut h = first.max(0.0);
            while h < t_limit {
                if let Some(k) = reach::grid_k_at_or_after(big_t, step, h) {
                    if k > span.start_k && reach::grid_time(big_t, step, k) < t_limit {
                        ks.push(k);
                    }
                }
                h += every;
            }
        }
        ks.dedup();
        ks
    };
    let handoffs = cfg.handoff.map_or_else(Vec::new, |(f, e)| schedule(f, e));
    // The lowering's offers pause the run too (not offered a handoff).
    let lower = cfg.lower;
    let mut pauses = handoffs.clone();
    pauses.extend(lower.map_or_else(Vec::new, |l| schedule(l.from, 0.5)));
    // The longer steps start at a pause too (or at once, if the span
    // starts after `from`).
    let late = cfg.late;
    let late_k = late.and_then(|l| schedule(l.from, t_limit).first().copied());
    pauses.extend(late_k);
    pauses.extend(keep.as_ref().map(|(k, _)| *k).filter(|&k| k > span.start_k));
    pauses.sort_unstable();
    pauses.dedup();
    let mut tm_cfg = *tm_cfg;
    let tm_cfg = &mut tm_cfg;
    let go_late = |tm_cfg: &mut TmConfig, span: &mut Span| {
        if let Some(l) = late {
            tm_cfg.max_step_norm = l.step_norm;
            tm_cfg.dyson_terms = l.dyson_terms;
            span.stride = l.stride;
        }
    };
    let reach_cfg = reach::ReachConfig {
        step,
        ..reach::ReachConfig::default()
    };
    let (mut st, mut span) = (st, span);
    if late.is_some_and(|l| span.start_t >= l.from) {
        go_late(tm_cfg, &mut span);
    }
    let mut steps: Vec<TubeStep> = Vec::new();
    let mut max_hw = 0.0f64;
    let done = |t: Tube, mut steps: Vec<TubeStep>, max_hw: f64| {
        steps.extend(t.steps);
        Tube {
            steps,
            max_half_width_xy: max_hw.max(t.max_half_width_xy),
            ..t
        }
    };
    for k in pauses {
        let until = Span {
            pause_k: Some(k),
            ..span
        };
        let (out, at_k) = tm::run_span(prob, tm_cfg, st, &until);
        let (k, t, more, hw) = match out {
            Driven::Paused {
                k,
                t,
                steps,
                max_hw,
            } => (k, t, steps, max_hw),
            Driven::Done(t) => return done(t, steps, max_hw),
        };
        steps.extend(more);
        max_hw = max_hw.max(hw);
        st = at_k;
        span = Span {
            start_k: k,
            start_t: t,
            ..span
        };
        if let Some((kk, slot)) = keep.as_mut().filter(|(kk, _)| *kk == k) {
            **slot = Some(Checkpoint {
                k: *kk,
                t,
                st: st.clone(),
                steps: steps.clone(),
                max_hw,
            });
        }
        if Some(k) == late_k {
            go_late(tm_cfg, &mut span);
        }
        if handoffs.contains(&k) {
            // The first-order engine keeps the grid's own step: its
            // steps cost little, and its bounds are first-order in `h`.
            let grid = Span { stride: 1, ..span };
            if let Some(tail) = offer(prob, &reach_cfg, &st, &grid, t) {
                stats.handoffs += 1;
                stats.handed_off_at = Some(stats.handed_off_at.map_or(t, |h: f64| h.max(t)));
                return done(tail, steps, max_hw);
            }
        }
        // Lowered once, at the first pause from `from` on where the cubic
        // terms are small enough.
        let cubic = (st.order() > 2).then(|| st.cubic_bound());
        let lowering = lower.filter(|l| {
            t >= l.from && cubic.is_some_and(|c| (0..9).all(|i| c[i] <= l.cubic * prob.guard[i]))
        });
        if let (Some(lw), Some(c)) = (lowering, cubic) {
            if let Some(l) = st.lowered(2) {
                if std::env::var_os("SPLIT_TRACE").is_some() {
                    let w: Vec<String> = (0..9)
                        .map(|i| format!("{:.4}", c[i] / prob.guard[i]))
                        .collect();
                    eprintln!(
                        "lowered at {t:.2}: cubic terms [{}] (guard units)",
                        w.join(",")
                    );
                }
                st = l;
                tm_cfg.jacobian_order = lw.jacobian_order;
                stats.lowered_at = Some(stats.lowered_at.map_or(t, |h: f64| h.max(t)));
            }
        }
    }
    let Driven::Done(t) = tm::run_span(prob, tm_cfg, st, &span).0 else {
        unreachable!("a span without a pause point paused")
    };
    done(t, steps, max_hw)
}

/// The first-order engine's tube from the box of `st` at `t` over `span`,
/// if it verifies the flight.
fn offer(
    prob: &FlightProblem,
    reach_cfg: &reach::ReachConfig,
    st: &TmState,
    span: &Span,
    t: f64,
) -> Option<Tube> {
    let half = st.deviation_box().map(|x| x.mag());
    let clock = std::time::Instant::now();
    // The set's own zonotope keeps its shear, which its box loses
    // (measured at MODEL.md's guard: most flights hand off 0.5 s earlier).
    let handed = match st.zonotope() {
        Some(g) => reach::run_span_from_zonotope(prob, reach_cfg, g, span),
        None => reach::run_span_from_box(prob, reach_cfg, &half, span),
    };
    if std::env::var_os("SPLIT_TRACE").is_some() {
        let w: Vec<String> = (0..9)
            .map(|i| format!("{:.3}", half[i] / prob.guard[i]))
            .collect();
        let what = match &handed {
            Driven::Done(tl) => format!("{:?} at {:.2}", tl.status, tl.t_end),
            Driven::Paused { .. } => "paused".into(),
        };
        eprintln!(
            "handoff at {t:.2} from [{}] (guard units): {what}, {:.1} ms",
            w.join(","),
            clock.elapsed().as_secs_f64() * 1e3
        );
    }
    match handed {
        Driven::Done(tail) if tail.status == Status::Verified => Some(tail),
        _ => None,
    }
}

/// The first pieces of the part `whole`: whole levels of bisection, at
/// most `wanted` pieces, in depth-first order.
fn initial_pieces(whole: InitBox, wanted: usize, guard: &[f64; 9]) -> Vec<Piece> {
    let mut live = vec![Piece::root(whole, guard)];
    while live.len() * 2 <= wanted {
        live = live.iter().flat_map(|p| p.halves(guard)).collect();
        for p in live.iter_mut() {
            p.first_half = false;
        }
    }
    live
}

/// [`initial_pieces`] as boxes and their paths (for `opening`).
pub(crate) fn tiling(whole: InitBox, wanted: usize, guard: &[f64; 9]) -> Vec<(InitBox, Vec<bool>)> {
    initial_pieces(whole, wanted, guard)
        .into_iter()
        .map(|p| (p.b, p.path))
        .collect()
}

/// The set of the box `b`, in deviation coordinates or in `frame`. (A
/// frame's set of a sub-box is finite if the whole's was: the bounds only
/// shrink.)
fn start_state(frame: &Option<Arc<Frame>>, b: &InitBox) -> TmState {
    match frame {
        None => TmState::from_box(b),
        // Fail closed (the piece diverges at once).
        Some(f) => f.state(b).unwrap_or_else(TmState::unbounded),
    }
}

/// The set restarting `pieces` (and their images under `images`, the
/// identity first) at their common time: a box of `η` in the frame
/// `basis` (`tm::frame`) if one is given and the bounds are finite,
/// otherwise `hull`, the box hull of them all; and the set it stands for.
fn restart_of(
    pieces: &[Piece],
    images: &[[f64; 9]],
    hull: InitBox,
    basis: Option<&(M9, M9)>,
) -> (Option<Arc<Frame>>, InitBox, TmState) {
    let sets: Vec<&TmState> = pieces.iter().map(|p| &p.st).collect();
    match basis.and_then(|(b, c)| tm::frame::restart(&sets, images, &hull, (b, c))) {
        Some((f, eta, st)) => (Some(Arc::new(f)), eta, st),
        None => {
            let st = TmState::from_box(&hull);
            (None, hull, st)
        }
    }
}

/// The box hull of the pieces' enclosures (`range(P) + box(Z)`).
fn hull_of(pieces: &[Piece]) -> InitBox {
    let mut hull = pieces[0].st.deviation_box();
    for pc in &pieces[1..] {
        let d = pc.st.deviation_box();
        for i in 0..9 {
            hull[i] = hull[i].hull(d[i]);
        }
    }
    InitBox::of(&hull)
}

/// The pieces' tubes so far as one (`union`) and its largest x/y
/// half-width.
fn union_of(pieces: &[Piece]) -> (Vec<TubeStep>, f64) {
    let parts: Vec<&[TubeStep]> = pieces.iter().map(|p| &p.steps[..]).collect();
    let max_hw = pieces.iter().map(|p| p.max_hw).fold(0.0, f64::max);
    (union(&parts), max_hw)
}

/// Merging of subtrees of pieces paused at grid point `k`, each into one
/// set run on to grid point `until`. The hull of a group's enclosures
/// holds every solution from the group's pieces at `k`, so the flight from
/// that box is a piece standing for the group (its tube before `k` is the
/// union of theirs). Before the set has contracted only small groups merge
/// (measured on (0, 1): none at 1 s, some groups of 2–4 at 1.5 s); each
/// that does saves integrating its pieces separately.
struct Merger<'a> {
    prob: &'a FlightProblem,
    tm_cfg: &'a TmConfig,
    k: u64,
    until: u64,
    stats: &'a mut SplitStats,
    trace: bool,
}

impl Merger<'_> {
    /// `pieces` are a subtree at `depth` (their paths agree before it), in
    /// depth-first order; depth 0 is the whole, tried by the caller. Tries
    /// the group, then each half of it.
    fn groups(&mut self, pieces: Vec<Piece>, depth: usize) -> Vec<Piece> {
        if pieces.len() < 2 {
            return pieces;
        }
        if depth > 0 {
            if let Some(m) = self.merge(&pieces, depth) {
                return vec![m];
            }
        }
        // Depth-first order puts the lower subtree first.
        let (at, below): (Vec<Piece>, Vec<Piece>) =
            pieces.into_iter().partition(|p| p.path.len() <= depth);
        let (lower, upper): (Vec<Piece>, Vec<Piece>) =
            below.into_iter().partition(|p| !p.path[depth]);
        let mut out = at;
        out.extend(self.groups(lower, depth + 1));
        out.extend(self.groups(upper, depth + 1));
        out
    }

    fn merge(&mut self, group: &[Piece], depth: usize) -> Option<Piece> {
        let t = group[0].t;
        let b = hull_of(group);
        let span = Span {
            start_k: self.k,
            start_t: t,
            pause_k: Some(self.until),
            min_end: 0.0,
            stride: 1,
        };
        self.stats.runs += 1;
        let (out, st) = tm::run_span(self.prob, self.tm_cfg, TmState::from_box(&b), &span);
        if self.trace {
            let what = match &out {
                Driven::Paused { t, .. } => format!("ran to {t:.2}"),
                Driven::Done(tl) => format!("{:?} at {:.2}", tl.status, tl.t_end),
            };
            eprintln!("group of {} at {t:.2}: {what}", group.len());
        }
        let Driven::Paused {
            k,
            t: t_now,
            steps: more,
            max_hw,
        } = out
        else {
            return None;
        };
        self.stats.groups_merged += 1;
        let (mut steps, max_hw0) = union_of(group);
        let prefix = steps.len();
        steps.extend(more);
        Some(Piece {
            b,
            frame: None,
            k0: self.k,
            t0: t,
            prefix,
            max_hw0,
            path: group[0].path[..depth].to_vec(),
            st,
            k,
            t: t_now,
            steps,
            max_hw: max_hw0.max(max_hw),
            first_half: false,
        })
    }
}

/// The union of tubes that start at the same time and end at the same
/// grid point, as one tube on the step ends they all share (the main grid of
/// `reach::drive`; a piece's halved sub-steps fall inside one such interval
/// and are hulled into it).
pub(crate) fn union(parts: &[&[TubeStep]]) -> Vec<TubeStep> {
    match parts {
        [] => return Vec::new(),
        [one] => return one.to_vec(),
        _ => {}
    }
    let t_start = parts[0].first().map_or(0.0, |s| s.t0);
    // Step ends common to every tube, ascending.
    let mut common: Vec<f64> = parts[0].iter().map(|s| s.t1).collect();
    for p in &parts[1..] {
        let ends: Vec<f64> = p.iter().map(|s| s.t1).collect();
        common.retain(|x| ends.binary_search_by(|y| y.total_cmp(x)).is_ok());
    }
    let mut out: Vec<TubeStep> = Vec::with_capacity(common.len());
    let mut t0 = t_start;
    for &t1 in &common {
        out.push(TubeStep {
            t0,
            t1,
            lo: [f64::INFINITY; 9],
            hi: [f64::NEG_INFINITY; 9],
        });
        t0 = t1;
    }
    for p in parts {
        let mut k = 0;
        for s in p.iter() {
            while out[k].t1 < s.t1 {
                k += 1;
            }
            let o = &mut out[k];
            for i in 0..9 {
                o.lo[i] = o.lo[i].min(s.lo[i]);
                o.hi[i] = o.hi[i].max(s.hi[i]);
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn st(t0: f64, t1: f64, v: f64) -> TubeStep {
        TubeStep {
            t0,
            t1,
            lo: [-v; 9],
            hi: [v; 9],
        }
    }

    #[test]
    fn union_hulls_on_the_common_grid() {
        // Piece a halved its second step; piece b did not.
        let a = [st(0.0, 1.0, 1.0), st(1.0, 1.5, 3.0), st(1.5, 2.0, 2.0)];
        let b = [st(0.0, 1.0, 2.0), st(1.0, 2.0, 1.0)];
        let u = union(&[&a, &b]);
        assert_eq!(u.len(), 2);
        assert_eq!((u[0].t0, u[0].t1, u[1].t0, u[1].t1), (0.0, 1.0, 1.0, 2.0));
        assert_eq!((u[0].lo[0], u[0].hi[4]), (-2.0, 2.0));
        assert_eq!((u[1].lo[8], u[1].hi[0]), (-3.0, 3.0));
    }

    #[test]
    fn bisection_tiles_exactly() {
        // Cuts are shared doubles: the halves meet exactly, and repeated
        // cutting (even of inexact widths such as 0.1) leaves no gap.
        let g = [1.0, 1.0, 0.5, 0.5, 0.5, 0.5, 0.1, 0.1, 0.1];
        let mut boxes = vec![InitBox {
            lo: g.map(|x| -x),
            hi: g,
        }];
        for _ in 0..7 {
            boxes = boxes
                .iter()
                .flat_map(|b| {
                    let (l, r) = halves(b, cut_axis(b, &g));
                    let axis = (0..9).find(|&i| l.hi[i] != b.hi[i]).unwrap();
                    assert_eq!(l.hi[axis], r.lo[axis]);
                    assert_eq!((l.lo[axis], r.hi[axis]), (b.lo[axis], b.hi[axis]));
                    [l, r]
                })
                .collect();
        }
        // Lateral velocity and position are cut first.
        let b = &boxes[0];
        for i in [0, 1, 3, 4, 6, 7] {
            assert_eq!(b.hi[i] - b.lo[i], g[i], "component {i} cut once");
        }
        assert_eq!(b.hi[2] - b.lo[2], 2.0 * g[2], "z not cut yet");
    }

    #[test]
    fn initial_pieces_quarter_the_positions() {
        // `CUT_SCALE`: the 64 initial pieces of the whole box (as `tube`
        // cuts them) halve x and y twice, vx and vy once, nothing else.
        let g = [1.0, 1.0, 0.5, 0.5, 0.5, 0.5, 0.1, 0.1, 0.1];
        let whole = InitBox {
            lo: g.map(|x| -x),
            hi: g,
        };
        let mut live = vec![Piece::root(whole, &g)];
        for _ in 0..6 {
            live = live.iter().flat_map(|p| p.halves(&g)).collect();
        }
        assert_eq!(live.len(), 64);
        for p in &live {
            let w: Vec<f64> = (0..9).map(|i| (p.b.hi[i] - p.b.lo[i]) / g[i]).collect();
            assert_eq!(w, [0.5, 0.5, 2.0, 1.0, 1.0, 2.0, 2.0, 2.0, 2.0]);
        }
    }

    #[test]
    fn a_dense_handoff_schedule_offers_once_per_grid_step() {
        // One Taylor-model tube of the 5% guard, handed off at the first
        // offer (from 2 s); a schedule denser than the grid must not loop.
        let prob = crate::compile::default_spec_flight([0, 1]);
        let cfg = SplitConfig {
            max_pieces: 1,
            initial_pieces: 1,
            handoff: Some((2.0, 1e-300)),
            ..SplitConfig::default()
        };
        let (t, st) = tube(&prob, &TmConfig::default(), &cfg);
        assert_eq!(t.status, Status::Verified, "{st:?}");
        assert_eq!(st.handoffs, 1, "{st:?}");
        assert!(
            st.handed_off_at.is_some_and(|h| (2.0..2.02).contains(&h)),
            "{st:?}"
        );
    }

    #[test]
    fn an_unusable_step_fails_closed() {
        let prob = crate::compile::default_spec_flight([0, 1]);
        for step in [0.0, -0.01, f64::NAN, f64::INFINITY] {
            let cfg = SplitConfig {
                step,
                ..SplitConfig::default()
            };
            let (t, _) = tube(&prob, &TmConfig::default(), &cfg);
            assert_eq!(t.status, Status::Unverified(Unverified::Diverged));
        }
    }
}
