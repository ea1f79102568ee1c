//! `peri` against `fsh`: the tubes recomputed online by the compiler's reach
//! engine, checked by the runtime's `check_windows`, give exactly the
//! table's verdicts (reason included) on random (map, cell, goal, phase)
//! cases of several scenarios — a cross-check of the table. A footprint
//! missing one cell is caught by the same comparison.

use std::path::Path;
use std::sync::{Arc, OnceLock};

use forshield_learner::env::State;
use forshield_learner::peri::{self, PeriEngine, PeriFlight};
use forshield_learner::safety::{Checker, Method, Shared};
use forshield_learner::World;
use forshield_runtime::env::{CellState, Tank};
use forshield_runtime::{Scratch, Verdict};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn load(name: &str) -> World {
    let p = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../scenarios")
        .join(format!("{name}.toml"));
    World::load(&p, None).expect("scenario and table load")
}

/// One cached engine for every test: all scenarios share the grid4x4 table
/// (asserted by hash), so its 49 tubes are computed once.
fn engine(w: &World) -> Arc<PeriEngine> {
    static ENGINE: OnceLock<(Arc<PeriEngine>, [u8; 32])> = OnceLock::new();
    let (e, hash) = ENGINE.get_or_init(|| {
        (
            Arc::new(PeriEngine::new(w, true).expect("table has a provenance")),
            w.table.stored_hash(),
        )
    });
    assert_eq!(*hash, w.table.stored_hash(), "scenarios share one table");
    e.clone()
}

/// A random map: obstacles and burning cells rarer than the rest, so that
/// both verdicts are common.
fn random_state(w: &World, rng: &mut impl Rng) -> State {
    let grid: Vec<u8> = (0..w.cells())
        .map(|_| match rng.random_range(0..20) {
            0 => 7,
            1 => rng.random_range(1..=4),
            2..=3 => 8,
            4..=6 => 6,
            _ => 5,
        })
        .collect();
    let phase = rng.random_range(0.0..w.period);
    State {
        grid,
        cell: w.cell_of(rng.random_range(0..w.cells())),
        tank: if rng.random() {
            Tank::Full
        } else {
            Tank::Empty
        },
        time: phase,
        epoch: 0,
        steps: 0,
    }
}

fn table_verdict(w: &World, s: &State, goal: (u32, u32), scratch: &mut [u8]) -> Verdict {
    w.shield
        .check(
            &s.grid,
            w.rows,
            w.cols,
            s.obs(w),
            goal,
            &mut Scratch::new(scratch),
        )
        .expect("valid query")
}

/// The flight with the goal cell (offset `d`) removed from every window.
fn without_goal_cell(f: &PeriFlight, d: [i32; 2]) -> PeriFlight {
    let mut g = f.clone();
    for w in &mut g.windows {
        w.cells.retain(|c| *c != d);
    }
    g
}

#[test]
fn peri_gives_the_tables_verdicts_on_random_cases() {
    let mut rng = ChaCha8Rng::seed_from_u64(2024);
    for name in ["scenario2", "scenario3", "scenario5"] {
        let w = load(name);
        let engine = engine(&w);
        let mut scratch = vec![0u8; w.scratch_len()];
        let mut pscratch = Vec::new();
        let (mut safe, mut unsafe_, mut caught) = (0, 0, 0);
        for _ in 0..2500 {
            let s = random_state(&w, &mut rng);
            let goal = w.cell_of(rng.random_range(0..w.cells()));
            let d = peri::displacement(&s, goal);
            let f = engine.flight(d).flight;
            let want = table_verdict(&w, &s, goal, &mut scratch);
            let got = peri::verdict(&w, &s, &f, &mut pscratch).expect("valid query");
            assert_eq!(
                got, want,
                "{name}: grid {:?} cell {:?} goal {goal:?} phase {}",
                s.grid, s.cell, s.time
            );
            if want.is_safe() {
                safe += 1;
            } else {
                unsafe_ += 1;
            }
            let broken = peri::verdict(&w, &s, &without_goal_cell(&f, d), &mut pscratch).unwrap();
            caught += (broken != want) as u32;
        }
        assert!(
            safe > 300 && unsafe_ > 300,
            "{name}: {safe} safe, {unsafe_} unsafe"
        );
        assert!(
            caught > 30,
            "{name}: a footprint without its goal cell changed only {caught} verdicts"
        );
    }
}

#[test]
fn peri_masks_equal_fsh_masks() {
    let w = load("scenario4");
    let shared = Shared {
        peri: Some(engine(&w)),
        post: None,
    };
    let mut peri = Checker::with_shared(&w, Method::Peri, &shared);
    let mut fsh = Checker::new(&w, Method::Fsh);
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let (mut a, mut b) = (vec![false; w.cells()], vec![false; w.cells()]);
    for _ in 0..400 {
        let s = random_state(&w, &mut rng);
        let n = peri.mask(&w, &s, &mut a);
        let m = fsh.mask(&w, &s, &mut b);
        assert_eq!((n, &a), (m, &b), "grid {:?} cell {:?}", s.grid, s.cell);
        let g = w.cell_of(rng.random_range(0..w.cells()));
        assert_eq!(
            peri.verify(&w, &s, g, &mut rng),
            fsh.verify(&w, &s, g, &mut rng)
        );
    }
    assert_eq!(
        peri.counters.total_verifications,
        fsh.counters.total_verifications
    );
    assert_eq!(
        peri.counters.unsafe_verifications,
        fsh.counters.unsafe_verifications
    );
    // With the cache, each of the 49 displacements is computed at most once
    // per run (here shared with the other test, so maybe by it).
    assert!(peri.counters.tube_computations <= 49);
}

#[test]
fn a_fresh_cached_engine_computes_each_displacement_once() {
    let w = load("scenario1");
    let shared = Shared::new(&w, Method::Peri, true).unwrap();
    assert!(shared.peri.as_ref().unwrap().caches());
    let mut peri = Checker::with_shared(&w, Method::Peri, &shared);
    let mut other = Checker::with_shared(&w, Method::Peri, &shared);
    let s = State::initial(&w);
    let mut mask = vec![false; w.cells()];
    peri.mask(&w, &s, &mut mask);
    peri.mask(&w, &s, &mut mask);
    other.mask(&w, &s, &mut mask);
    // 16 goals from (0, 0): 16 displacements, computed once for both checkers.
    assert_eq!(peri.counters.tube_computations, 16);
    assert_eq!(other.counters.tube_computations, 0);
    assert!(peri.counters.tube_seconds > 0.0);
    assert_eq!(peri.counters.total_verifications, 32);
}

#[test]
fn uncached_peri_recomputes_every_query() {
    let w = load("scenario1");
    let shared = Shared::new(&w, Method::Peri, false).unwrap();
    assert!(!shared.peri.as_ref().map(Arc::clone).unwrap().caches());
    let mut peri = Checker::with_shared(&w, Method::Peri, &shared);
    let mut scratch = vec![0u8; w.scratch_len()];
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let s = State::initial(&w);
    for g in [(0, 3), (1, 2), (3, 0)] {
        let want = table_verdict(&w, &s, g, &mut scratch).is_safe();
        assert_eq!(peri.verify(&w, &s, g, &mut rng), want);
    }
    assert_eq!(peri.counters.tube_computations, 3);
    assert_eq!(peri.counters.total_verifications, 3);
    // (1, 2) is the obstacle of scenario 1.
    assert_eq!(peri.counters.unsafe_verifications, 1);
}

/// `check_windows` fails closed on tubes that are not verified or not
/// well formed, and reports the geofence before any cell.
#[test]
fn check_windows_fails_closed() {
    use forshield_runtime::shield::{check_windows, Reason};
    use forshield_runtime::FlightStatus;
    let w = load("scenario1");
    let s = State::initial(&w);
    let mut buf = vec![0u8; w.scratch_len()];
    type Windows = Vec<(f64, f64, Vec<(i32, i32)>)>;
    let run = |status, windows: Windows, buf: &mut Vec<u8>| {
        check_windows(
            &w.model,
            &s.grid,
            w.rows,
            w.cols,
            s.obs(&w),
            status,
            windows,
            &mut Scratch::new(buf),
        )
        .unwrap()
    };
    let diverged = Verdict::Unsafe(Reason::Unverified {
        status: FlightStatus::Diverged,
    });
    let ok = vec![(0.0, 1.0, vec![(0, 0)])];
    assert_eq!(
        run(FlightStatus::Verified, ok.clone(), &mut buf),
        Verdict::Safe
    );
    assert_eq!(
        run(FlightStatus::NotSettled, ok, &mut buf),
        Verdict::Unsafe(Reason::Unverified {
            status: FlightStatus::NotSettled
        })
    );
    assert_eq!(run(FlightStatus::Verified, vec![], &mut buf), diverged);
    for bad in [
        (f64::NAN, 1.0),
        (0.0, f64::INFINITY),
        (-1.0, 1.0),
        (2.0, 1.0),
    ] {
        let v = run(
            FlightStatus::Verified,
            vec![(bad.0, bad.1, vec![(0, 0)])],
            &mut buf,
        );
        assert_eq!(v, diverged, "{bad:?}");
    }
    // From (0, 0), offset (0, -1) is outside the grid; (1, 2) is the obstacle.
    let v = run(
        FlightStatus::Verified,
        vec![(0.0, 1.0, vec![(0, 0)]), (1.0, 2.0, vec![(0, -1), (1, 2)])],
        &mut buf,
    );
    assert_eq!(v, Verdict::Unsafe(Reason::Geofence { window: 1 }));
    let v = run(
        FlightStatus::Verified,
        vec![(0.0, 1.0, vec![(0, 0), (1, 2)])],
        &mut buf,
    );
    assert!(
        matches!(
            v,
            Verdict::Unsafe(Reason::Cell {
                cell: (1, 2),
                window: 0,
                ..
            })
        ),
        "{v:?}"
    );
    // Too little scratch for a late window: refused, not answered. (With
    // scenario 1's model, where only obstacles are unsafe, no propagation is
    // needed and any scratch would do; with FIRE4 unsafe it is.)
    let fire_unsafe = forshield_runtime::env::EnvModel::new(
        w.model.kernel(),
        w.model.side(),
        w.model.divisor(),
        w.model.period(),
        w.model.unsafe_mask() | CellState::Fire4.unsafe_bit(),
    )
    .unwrap();
    let mut small = vec![0u8; w.cells()];
    let r = check_windows(
        &fire_unsafe,
        &s.grid,
        w.rows,
        w.cols,
        s.obs(&w),
        FlightStatus::Verified,
        vec![(0.0, 10.0 * w.period, vec![(0, 0)])],
        &mut Scratch::new(&mut small),
    );
    assert!(r.is_err(), "{r:?}");
}
