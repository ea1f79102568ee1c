//! Soundness of the Taylor-model engine's tubes against sampled flights.
//!
//! For the displacements (0,0), (0,1), (1,1), (3,3), (-3,2) of
//! `grid4x4-thesis-guard.toml`, sample the initial box (all 512 corners plus
//! uniform random states, ≥ 1,000 in all), simulate each flight with a
//! classical RK4 written here (h = 1e-3; it shares only the pinned vector
//! field `model::closed_loop`/`model::reference` with the engine), and
//! require that every simulated state at every RK4 instant lies in the tube
//! step covering it, and (verified flights) that the state at `t*` lies in
//! `Grd(d)`.
//!
//! Two specs: the full thesis guard (the engine does not verify it; its
//! partial tubes, up to where it stopped, must still be sound) and
//! `grid4x4-tm-guard.toml`, 0.6 of it (the largest scale, in steps of 0.1, at
//! which all 49 flights verify), where the whole flight and the final guard
//! are checked.
//!
//! Setting `TM_TEST_SHRINK=0.02` shrinks every tube box about its centre by
//! 2% of its half-width; the test must then fail (it does, also with
//! `TM_TEST_AFTER=1`, which checks only instants after 1 s: see
//! docs/SOUNDNESS.md).

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use shieldc::compile::{flight_problem, guard_half_widths};
use shieldc::flight::{Status, TubeStep};
use shieldc::model::{self, Params, RefPoint};
use shieldc::reach::{FlightProblem, Tube};
use shieldc::spec::load_spec;
use shieldc::split::{self, GroupMerge, SplitConfig};
use shieldc::tm::{self, TmConfig};
use std::path::Path;

const H: f64 = 1e-3;

fn closed(p: &Params, rf: &RefPoint<f64>, x: &[f64; 9]) -> [f64; 9] {
    model::closed_loop(p, rf, x)
}

fn rk4(
    p: &Params,
    r0: &RefPoint<f64>,
    rm: &RefPoint<f64>,
    r1: &RefPoint<f64>,
    x: &[f64; 9],
    h: f64,
) -> [f64; 9] {
    let add = |x: &[f64; 9], k: &[f64; 9], s: f64| -> [f64; 9] {
        core::array::from_fn(|i| x[i] + s * k[i])
    };
    let k1 = closed(p, r0, x);
    let k2 = closed(p, rm, &add(x, &k1, h / 2.0));
    let k3 = closed(p, rm, &add(x, &k2, h / 2.0));
    let k4 = closed(p, r1, &add(x, &k3, h));
    core::array::from_fn(|i| x[i] + h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]))
}

fn samples(guard: &[f64; 9], alt: f64, n_random: usize, seed: u64) -> Vec<[f64; 9]> {
    let centre = [0.0, 0.0, alt, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0];
    let mut out = Vec::new();
    for mask in 0..512u32 {
        out.push(core::array::from_fn(|i| {
            let s = if mask >> i & 1 == 1 { 1.0 } else { -1.0 };
            centre[i] + s * guard[i]
        }));
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    for _ in 0..n_random {
        out.push(core::array::from_fn(|i| {
            centre[i] + guard[i] * rng.random_range(-1.0..=1.0)
        }));
    }
    out
}

fn shrink_frac() -> f64 {
    std::env::var("TM_TEST_SHRINK")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(0.0)
}

/// With `TM_TEST_AFTER=s`, only instants `t ≥ s` are checked (to show
/// that shrunk boxes fail away from the initial box too).
fn after() -> f64 {
    std::env::var("TM_TEST_AFTER")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(0.0)
}

/// Is `x`, after `n` RK4 steps, in the step's box (shrunk by `shrink`)?
/// The simulation's own rounding is allowed for, `n ε (|x| + 1)` as in
/// `shieldc verify`: on long flights a contracted tube is as narrow as
/// that (about 1e-13 m in `z` after 80 s; here at most ~1e-11 m, against
/// boxes of 1e-3 m and more while anything moves).
fn in_box(st: &TubeStep, x: &[f64; 9], shrink: f64, n: usize) -> bool {
    (0..9).all(|i| {
        let c = 0.5 * (st.lo[i] + st.hi[i]);
        let r = 0.5 * (st.hi[i] - st.lo[i]) * (1.0 - shrink);
        let e = n as f64 * f64::EPSILON * (x[i].abs() + 1.0);
        x[i] >= c - r - e && x[i] <= c + r + e
    })
}

/// Checks every sample against the tube; returns (violations, samples).
fn check_flight(
    prob: &FlightProblem,
    guard0: &[f64; 9],
    alt: f64,
    seed: u64,
) -> (usize, usize, Status) {
    let tube = tm::tube(prob, &TmConfig::default());
    check_tube(prob, &tube, guard0, alt, seed)
}

/// Checks every sample against a given tube of the flight.
fn check_tube(
    prob: &FlightProblem,
    tube: &Tube,
    guard0: &[f64; 9],
    alt: f64,
    seed: u64,
) -> (usize, usize, Status) {
    let steps = &tube.steps;
    assert!(!steps.is_empty());
    // Steps cover [0, t_end] without gaps.
    assert_eq!(steps[0].t0, 0.0);
    for w in steps.windows(2) {
        assert_eq!(w[0].t1, w[1].t0);
    }
    let t_end = steps.last().unwrap().t1;
    let p = prob.params;
    let leg = prob.leg;
    let n = (t_end / H).floor() as usize;
    // Reference at grid points and midpoints, shared by all samples.
    let refs: Vec<RefPoint<f64>> = (0..=n)
        .map(|k| model::reference(&p, &leg, k as f64 * H))
        .collect();
    let mids: Vec<RefPoint<f64>> = (0..n)
        .map(|k| model::reference(&p, &leg, (k as f64 + 0.5) * H))
        .collect();
    let t_last = n as f64 * H;
    let shrink = shrink_frac();
    let t_after = after();
    let xs = samples(guard0, alt, 500, seed);
    let nsamp = xs.len();
    let verified = tube.status == Status::Verified;
    let bad: usize = xs
        .par_iter()
        .map(|x0| {
            let mut x = *x0;
            let mut idx = 0usize;
            let mut bad = 0usize;
            let check = |t: f64, x: &[f64; 9], idx: &mut usize| -> bool {
                while *idx < steps.len() && steps[*idx].t1 < t {
                    *idx += 1;
                }
                if *idx >= steps.len() || t < t_after {
                    return true; // beyond the tube (t > t_end): not claimed
                }
                let n = (t / H).ceil() as usize;
                let mut ok = in_box(&steps[*idx], x, shrink, n);
                // A shared step end lies in both steps.
                if steps[*idx].t1 == t && *idx + 1 < steps.len() {
                    ok &= in_box(&steps[*idx + 1], x, shrink, n);
                }
                ok
            };
            for k in 0..=n {
                let t = k as f64 * H;
                if !check(t, &x, &mut idx) {
                    bad += 1;
                    break;
                }
                if k < n {
                    x = rk4(&p, &refs[k], &mids[k], &refs[k + 1], &x, H);
                }
            }
            if bad == 0 && t_end > t_last {
                // Last partial step to t_end exactly.
                let h = t_end - t_last;
                let rm = model::reference(&p, &leg, t_last + 0.5 * h);
                let r1 = model::reference(&p, &leg, t_end);
                x = rk4(&p, &refs[n], &rm, &r1, &x, h);
                if !check(t_end, &x, &mut idx) {
                    bad += 1;
                }
            }
            if bad == 0 && verified {
                // Final state in Grd(d) at t*.
                let goal = [
                    leg.r1[0], leg.r1[1], leg.r1[2], 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
                ];
                if !(0..9).all(|i| (x[i] - goal[i]).abs() <= prob.guard[i]) {
                    bad += 1;
                }
            }
            bad
        })
        .sum();
    (bad, nsamp, tube.status)
}

const DS: [[i32; 2]; 5] = [[0, 0], [0, 1], [1, 1], [3, 3], [-3, 2]];

fn load(name: &str) -> shieldc::spec::ShieldSpec {
    load_spec(
        &Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../scenarios")
            .join(name),
    )
    .unwrap()
}

fn spec() -> shieldc::spec::ShieldSpec {
    load("grid4x4-thesis-guard.toml")
}

#[test]
fn tm_tubes_contain_sampled_flights_full_guard() {
    let spec = spec();
    for (k, d) in DS.iter().enumerate() {
        let prob = flight_problem(&spec, *d);
        let (bad, n, status) = check_flight(
            &prob,
            &prob.guard.clone(),
            spec.grid.altitude,
            100 + k as u64,
        );
        eprintln!("full guard d={d:?}: {status:?}, {bad}/{n} samples outside");
        assert!(n >= 1000);
        assert_eq!(bad, 0, "d={d:?}: {bad} of {n} samples leave the tube");
    }
}

#[test]
fn tm_tubes_contain_sampled_flights_tm_guard_spec() {
    let spec = load("grid4x4-tm-guard.toml");
    let full = guard_half_widths(&load("grid4x4-thesis-guard.toml"));
    for (k, d) in DS.iter().enumerate() {
        let prob = flight_problem(&spec, *d);
        for (g, f) in prob.guard.iter().zip(full.iter()) {
            assert!((g - 0.6 * f).abs() < 1e-12);
        }
        let (bad, n, status) = check_flight(
            &prob,
            &prob.guard.clone(),
            spec.grid.altitude,
            200 + k as u64,
        );
        eprintln!("0.6 guard d={d:?}: {status:?}, {bad}/{n} samples outside or not in Grd at t*");
        assert!(n >= 1000);
        assert_eq!(status, Status::Verified, "d={d:?}");
        assert_eq!(bad, 0, "d={d:?}: {bad} of {n} samples leave the tube");
    }
}

/// Subdivision (`split`): at 0.8 of the thesis guard one Taylor-model tube
/// cannot verify the flight to (0, 1); cut into pieces (merged once they
/// have contracted) it can, and the union tube must hold every sampled
/// flight from the whole box. With too small a budget it fails closed.
#[test]
fn split_tubes_contain_sampled_flights() {
    let spec = spec();
    let mut prob = flight_problem(&spec, [0, 1]);
    prob.guard = prob.guard.map(|g| 0.8 * g);
    let cfg = TmConfig::default();
    assert_ne!(tm::tube(&prob, &cfg).status, Status::Verified);
    // Without the reframing (`tm::frame`): pieces merged in a box hull.
    let small = SplitConfig {
        max_pieces: 2,
        initial_pieces: 1,
        reframe_at: None,
        frame_merges: false,
        ..SplitConfig::default()
    };
    assert_ne!(split::tube(&prob, &cfg, &small).0.status, Status::Verified);
    // (Taylor models to the end: no handoff to the first-order engine.)
    let big = SplitConfig {
        max_pieces: 64,
        initial_pieces: 1,
        reframe_at: None,
        handoff: None,
        frame_merges: false,
        ..SplitConfig::default()
    };
    let (tube, st) = split::tube(&prob, &cfg, &big);
    eprintln!("split 0.8 guard: {:?}, {st:?}", tube.status);
    assert_eq!(tube.status, Status::Verified);
    assert!(st.pieces > 1 && st.merged_at.is_some(), "{st:?}");
    // The flight is its own y mirror: only the half y ≥ 0 was computed.
    assert_eq!(st.images, 2, "{st:?}");
    let (bad, n, _) = check_tube(&prob, &tube, &prob.guard.clone(), spec.grid.altitude, 300);
    eprintln!("split 0.8 guard: {bad}/{n} samples outside or not in Grd at t*");
    assert!(n >= 1000);
    assert_eq!(bad, 0, "{bad} of {n} samples leave the tube");
    // Merging groups of pieces where the whole does not merge (forced, and
    // tried early, so that groups merge, merged groups fail and are cut,
    // and the pieces finish without a merge of the whole).
    let groups = SplitConfig {
        max_pieces: 64,
        merge_at: [1.0, 1.5, 2.0, 2.5],
        group_merge: GroupMerge::Always,
        initial_pieces: 1,
        reframe_at: None,
        step: 0.015,
        handoff: None,
        frame_merges: false,
        share_opening: None,
        lower: None,
        late: SplitConfig::default().late,
    };
    let (tube, st) = split::tube(&prob, &cfg, &groups);
    eprintln!("split 0.8 guard, group merges: {:?}, {st:?}", tube.status);
    assert_eq!(tube.status, Status::Verified);
    assert!(st.groups_merged > 0, "{st:?}");
    let (bad, n, _) = check_tube(&prob, &tube, &prob.guard.clone(), spec.grid.altitude, 302);
    eprintln!("split 0.8 guard, group merges: {bad}/{n} samples outside or not in Grd at t*");
    assert_eq!(bad, 0, "{bad} of {n} samples leave the tube");
    // Reframed at 0.5 s (the default): the pieces' union, with its mirror
    // image, restarted in the frame of the linearised flow. From 4 pieces
    // of the half box it verifies at once; from the half box alone,
    // reframed earlier (0.4 s: from the half box at 0.5 s it now verifies
    // at once too), the framed set fails and is cut in frame coordinates,
    // and those pieces merge again later.
    for (initial, reframe, whole_at_once, seed) in [(8, 0.5, true, 303), (2, 0.4, false, 304)] {
        let framed = SplitConfig {
            max_pieces: 64,
            initial_pieces: initial,
            reframe_at: Some(reframe),
            ..SplitConfig::default()
        };
        let (tube, st) = split::tube(&prob, &cfg, &framed);
        eprintln!(
            "split 0.8 guard, reframed from {initial}: {:?}, {st:?}",
            tube.status
        );
        assert_eq!(tube.status, Status::Verified);
        if whole_at_once {
            assert!(st.merged_at.is_some_and(|t| t < 0.6), "{st:?}");
            // The first-order engine finished the flight (`handoff`): the
            // samples below check its part of the tube too.
            assert!(st.handoffs == 1 && st.handed_off_at.is_some(), "{st:?}");
            // Before it, the set went on at order 2 (`Lower`): checked too.
            assert!(
                st.lowered_at.is_some_and(|t| t < st.handed_off_at.unwrap()),
                "{st:?}"
            );
        } else {
            // A later merge, restarted in its own frame (`frame_merges`).
            assert!(
                st.reframed_at.is_some() && st.merged_at.is_some_and(|t| t > 0.6),
                "{st:?}"
            );
            assert!(st.merged_in_frame, "{st:?}");
        }
        let (bad, n, _) = check_tube(&prob, &tube, &prob.guard.clone(), spec.grid.altitude, seed);
        eprintln!("split 0.8 guard, reframed from {initial}: {bad}/{n} samples outside or not in Grd at t*");
        assert!(n >= 1000);
        assert_eq!(bad, 0, "{bad} of {n} samples leave the tube");
    }
    // A hover is its own x and y mirror: a quarter of the box computed.
    let mut hover = flight_problem(&spec, [0, 0]);
    hover.guard = hover.guard.map(|g| 0.8 * g);
    let reframed = SplitConfig {
        max_pieces: 64,
        initial_pieces: 16,
        ..SplitConfig::default()
    };
    let (tube, st) = split::tube(&hover, &cfg, &reframed);
    eprintln!("split 0.8 guard hover: {:?}, {st:?}", tube.status);
    assert_eq!(tube.status, Status::Verified);
    assert_eq!(st.images, 4, "{st:?}");
    let (bad, n, _) = check_tube(&hover, &tube, &hover.guard.clone(), spec.grid.altitude, 301);
    eprintln!("split 0.8 guard hover: {bad}/{n} samples outside or not in Grd at t*");
    assert!(n >= 1000);
    assert_eq!(bad, 0, "{bad} of {n} samples leave the tube");
}

/// Flights that take over the shared opening (`opening`, with their
/// differences from the hover carried by `delta`) at MODEL.md's guard:
/// (3, 3), (1, 2) and (1, 1) (the largest difference taken whole) at its
/// end (every piece, a quarter of them mirror
/// images of the hover's), (0, 2) at its end with the pieces of its own
/// half of the box, (2, 1) at an earlier mark when the difference's
/// zonotope may be at most 1% of the guard at the end (the rest of the
/// way on its own pieces), and (0, 1) at an early mark by default (its
/// difference is far too large at the end); sampled flights stay in
/// their tubes.
#[test]
fn opened_tubes_contain_sampled_flights() {
    use shieldc::opening::Opening;
    let spec = spec();
    let cfg = TmConfig::default();
    let split_cfg = SplitConfig {
        max_pieces: 1000,
        ..SplitConfig::default()
    };
    let opening = Opening::compute(&flight_problem(&spec, [0, 0]), &cfg, &split_cfg).unwrap();
    let share = split_cfg.share_opening.unwrap();
    for (d, at_end, whole, images, seed) in [
        ([3, 3], share.whole, true, 1, 501),
        ([0, 2], share.whole, true, 2, 502),
        ([1, 2], share.whole, true, 1, 503),
        // The largest difference taken whole (19.6% of the guard).
        ([1, 1], share.whole, true, 1, 505),
        ([2, 1], 0.01, false, 1, 504),
        ([0, 1], share.whole, false, 2, 506),
    ] {
        let prob = flight_problem(&spec, d);
        let split_cfg = SplitConfig {
            share_opening: Some(split::ShareOpening {
                whole: at_end,
                ..share
            }),
            ..split_cfg
        };
        let (tube, st) = split::tube_opened(&prob, &cfg, &split_cfg, Some(&opening));
        eprintln!("opened {d:?}: {:?}, {st:?}", tube.status);
        assert_eq!(tube.status, Status::Verified);
        let (t, delta) = st.opening.expect("took over the opening");
        assert_eq!(st.reframed_at == Some(t), whole, "{st:?}");
        assert!(t >= 0.2 && delta > 0.0, "{st:?}");
        assert_eq!(st.images, images, "{st:?}");
        // (1, 1)'s framed whole fails after the first merge time and is
        // cut from its own set there (`SplitStats::resumed_at`): the
        // samples check that part of the tube too.
        if d == [1, 1] {
            assert!(st.resumed_at.is_some_and(|t| t > 1.0), "{st:?}");
        }
        let (bad, n, _) = check_tube(&prob, &tube, &prob.guard.clone(), spec.grid.altitude, seed);
        eprintln!("opened {d:?}: {bad}/{n} samples outside or not in Grd at t*");
        assert!(n >= 1000);
        assert_eq!(bad, 0, "{bad} of {n} samples leave the tube");
    }
}

/// MODEL.md's own guard, the whole 4×4 table, subdivided: every flight
/// verified, and sampled flights of five displacements inside their tubes.
/// About 2 minutes on two cores since the reframing (`tm::frame`; it took
/// 10 before and was left out of the default suite then).
#[test]
fn thesis_guard_all_flights_verified_with_subdivision() {
    use shieldc::compile::{compile_flights, CompileConfig};
    let spec = spec();
    let mut cfg = CompileConfig::default();
    cfg.split.max_pieces = 1000;
    let flights = compile_flights(&spec, &cfg, &|| {});
    assert_eq!(flights.len(), 49);
    assert!(flights.iter().all(|f| f.verified()));
    for (k, d) in DS.iter().enumerate() {
        let f = flights.iter().find(|f| f.d == *d).unwrap();
        let prob = flight_problem(&spec, *d);
        let tube = Tube {
            status: f.status,
            t_end: f.t_end,
            steps: f.steps.clone(),
            max_half_width_xy: 0.0,
        };
        let (bad, n, _) = check_tube(
            &prob,
            &tube,
            &prob.guard.clone(),
            spec.grid.altitude,
            400 + k as u64,
        );
        eprintln!("thesis guard d={d:?}: {bad}/{n} samples outside or not in Grd at t*");
        assert_eq!(bad, 0, "d={d:?}");
    }
}
