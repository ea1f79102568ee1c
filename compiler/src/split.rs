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
//! contracted (about 3 s into a flight at MODEL.md's guard) this replaces
//! ~100 pieces by one and makes long flights cost little more than short.

use crate::flight::{Status, TubeStep, Unverified};
use crate::reach::{self, Driven, FlightProblem, Span, Tube};
use crate::symmetry::SelfMirrors;
use crate::tm::{self, InitBox, TmConfig, TmState};

/// Which component to bisect, in order of preference among the widest
/// (relative to the guard): lateral velocity and position first, since
/// lateral errors drive the commanded tilt, whose excursions make the loop
/// nonlinear (docs/SOUNDNESS.md); yaw last.
const PRIORITY: [usize; 9] = [3, 4, 0, 1, 7, 6, 5, 2, 8];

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
    /// Time at which the pieces were merged into one set, if they were.
    pub merged_at: Option<f64>,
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
    pub merge_at: [f64; 4],
}

impl Default for SplitConfig {
    /// No subdivision (a subdivided build of MODEL.md's guard takes many
    /// minutes: opt in with `shieldc build --max-pieces`).
    fn default() -> Self {
        SplitConfig {
            max_pieces: 1,
            merge_at: [2.0, 2.5, 3.0, 4.0],
        }
    }
}

/// A piece of the initial box and its set at grid point `k` (time `t`).
struct Piece {
    b: InitBox,
    st: TmState,
    k: u64,
    t: f64,
    steps: Vec<TubeStep>,
    max_hw: f64,
    /// A lower half not yet run, whose upper half is next on the stack.
    first_half: bool,
}

impl Piece {
    fn new(b: InitBox, guard: &[f64; 9]) -> Piece {
        Piece {
            st: TmState::from_box(&b),
            b,
            k: 0,
            t: 0.0,
            steps: Vec::new(),
            max_hw: guard[0].max(guard[1]),
            first_half: false,
        }
    }
}

/// The tube of a flight from the whole initial box, bisecting pieces that
/// fail (at most `cfg.max_pieces` pieces) and merging them once contracted.
/// Fails closed: if some piece cannot be verified within the budget, the
/// flight is unverified.
pub fn tube(prob: &FlightProblem, tm_cfg: &TmConfig, cfg: &SplitConfig) -> (Tube, SplitStats) {
    // Only the part of the box that the flight's own mirrors do not map
    // from elsewhere (`symmetry`, "A flight's own mirrors"): the tube is
    // closed under them at the end (`close`).
    let own = SelfMirrors::of(&prob.leg);
    let mut whole = InitBox {
        lo: prob.guard.map(|g| -g),
        hi: prob.guard,
    };
    for i in own.cut_components() {
        whole.lo[i] = 0.0;
    }
    let (tube, mut stats) = tube_of_part(prob, tm_cfg, cfg, whole, own);
    stats.images = own.order();
    // After a merge the set was restarted from a closed box and holds the
    // images already.
    let until = stats.merged_at.unwrap_or(f64::INFINITY);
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
/// `own` cover the rest: every set restarted from a box (a merge) is
/// closed under `own` first, so that from then on it holds the images too.
fn tube_of_part(
    prob: &FlightProblem,
    tm_cfg: &TmConfig,
    cfg: &SplitConfig,
    whole: InitBox,
    own: SelfMirrors,
) -> (Tube, SplitStats) {
    let big_t = prob.leg.duration;
    let step = tm_cfg.step;
    let mut stats = SplitStats::default();
    // Pause points: the merge times' grid points, then the flight's end.
    let mut targets: Vec<Option<u64>> = Vec::new();
    let n_before = (big_t / step).ceil().max(1.0) as u64;
    for &tm in &cfg.merge_at {
        let k = (1..n_before).find(|&k| reach::grid_time(big_t, step, k) >= tm);
        if let Some(k) = k {
            if targets.last().is_none_or(|&l| l < Some(k)) {
                targets.push(Some(k));
            }
        }
    }
    targets.push(None);
    let mut live = vec![Piece::new(whole, &prob.guard)];
    let mut finished: Vec<(InitBox, Tube)> = Vec::new();
    let fail = |status, t_end, steps| Tube {
        status,
        t_end,
        steps,
        max_half_width_xy: f64::INFINITY,
    };
    for &target in &targets {
        let mut next: Vec<Piece> = Vec::new();
        // Depth-first, left piece first: deterministic.
        let mut stack: Vec<Piece> = live.into_iter().rev().collect();
        for pc in stack.iter_mut() {
            pc.first_half = false;
        }
        while let Some(pc) = stack.pop() {
            let span = Span {
                start_k: pc.k,
                start_t: pc.t,
                pause_k: target,
                min_end: 0.0,
            };
            stats.runs += 1;
            let (out, st) = tm::run_span(prob, tm_cfg, pc.st, &span);
            if std::env::var("SPLIT_TRACE").is_ok() {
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
            let mut steps = pc.steps;
            match out {
                Driven::Paused {
                    k,
                    t,
                    steps: more,
                    max_hw,
                } => {
                    steps.extend(more);
                    next.push(Piece {
                        b: pc.b,
                        st,
                        k,
                        t,
                        steps,
                        max_hw: pc.max_hw.max(max_hw),
                        first_half: false,
                    });
                }
                Driven::Done(t) if t.status == Status::Verified => {
                    steps.extend(t.steps);
                    let max_hw = pc.max_hw.max(t.max_half_width_xy);
                    finished.push((
                        pc.b,
                        Tube {
                            steps,
                            max_half_width_xy: max_hw,
                            ..t
                        },
                    ));
                }
                Driven::Done(t) => {
                    let count = finished.len() + next.len() + stack.len() + 2;
                    if count > cfg.max_pieces.max(1) {
                        stats.pieces = count - 1;
                        steps.extend(t.steps);
                        return (fail(t.status, t.t_end, steps), stats);
                    }
                    // When a lower half fails, its upper half nearly
                    // always does too (29 of 32 times on flight (0, 1) at
                    // MODEL.md's guard): cut it without a trial run.
                    let sibling = if pc.first_half && count < cfg.max_pieces {
                        stack.pop()
                    } else {
                        None
                    };
                    for b in sibling.map(|s| s.b).into_iter().chain([pc.b]) {
                        let (l, r) = halves(&b, cut_axis(&b, &prob.guard));
                        stack.push(Piece::new(r, &prob.guard));
                        stack.push(Piece {
                            first_half: true,
                            ..Piece::new(l, &prob.guard)
                        });
                    }
                }
            }
        }
        live = next;
        stats.pieces = stats.pieces.max(live.len() + finished.len());
        // Merge: one set from the box hull of every piece's enclosure.
        if let (Some(k), true, Some(first)) = (target, finished.is_empty(), live.first()) {
            let t = first.t;
            let mut hull = first.st.deviation_box();
            for pc in &live[1..] {
                let d = pc.st.deviation_box();
                for i in 0..9 {
                    hull[i] = hull[i].hull(d[i]);
                }
            }
            let span = Span {
                start_k: k,
                start_t: t,
                pause_k: None,
                min_end: 0.0,
            };
            stats.runs += 1;
            let mut merged_box = InitBox::of(&hull);
            own.close_box(&mut merged_box.lo, &mut merged_box.hi);
            let st = TmState::from_box(&merged_box);
            let merged = tm::run_span(prob, tm_cfg, st, &span).0;
            if std::env::var("SPLIT_TRACE").is_ok() {
                if let Driven::Done(tl) = &merged {
                    eprintln!(
                        "merge of {} pieces at {t:.2}: {:?} at {:.2}",
                        live.len(),
                        tl.status,
                        tl.t_end
                    );
                }
            }
            if let Driven::Done(tail) = merged {
                if tail.status == Status::Verified {
                    let parts: Vec<&[TubeStep]> = live.iter().map(|p| &p.steps[..]).collect();
                    let mut steps = union(&parts);
                    steps.extend(tail.steps);
                    stats.merged_at = Some(t);
                    let max_hw = live
                        .iter()
                        .map(|p| p.max_hw)
                        .fold(tail.max_half_width_xy, f64::max);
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
            }
        }
    }
    // Every piece ran to its own end: make the ends common (a piece that
    // fits earlier is re-run to the latest end; a few rounds at most, each
    // can only move t* later, up to T + settle_max).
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
        for (b, t) in finished.iter_mut() {
            if t.t_end != t_star {
                stats.runs += 1;
                *t = tm::tube_from(prob, tm_cfg, b, t_star, &mut |_, _, _| {});
                if t.status != Status::Verified {
                    return (t.clone(), stats);
                }
            }
        }
    }
    let t_end = finished.iter().map(|(_, t)| t.t_end).fold(0.0, f64::max);
    (
        fail(
            Status::Unverified(Unverified::NotSettled),
            t_end,
            Vec::new(),
        ),
        stats,
    )
}

/// The union of tubes that start at the same time and end at the same
/// grid point, as one tube on the step ends they all share (the main grid of
/// `reach::drive`; a piece's halved sub-steps fall inside one such interval
/// and are hulled into it).
fn union(parts: &[&[TubeStep]]) -> Vec<TubeStep> {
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
}
