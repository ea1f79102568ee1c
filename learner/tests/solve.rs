//! The optimal solver against exhaustive search over goal sequences, and the
//! merged (grid, cell, tank) search against the phase-keyed one.

use forshield_learner::solve::{exhaustive, merged_premise, solve, Search, SolveOptions};
use forshield_learner::testing::{self, RIGHTWARD, STATIC};
use forshield_learner::World;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn opts(search: Search) -> SolveOptions {
    SolveOptions {
        search,
        max_labels: 3_000_000,
        max_time: 400.0,
    }
}

/// Checks the solver (auto) against exhaustive search when its plan is short
/// enough, and merged against phase search when the latter finishes.
fn check(w: &World, depth: usize) -> Option<f64> {
    let auto = solve(w, &opts(Search::Auto));
    if merged_premise(w) {
        let phase = solve(
            w,
            &SolveOptions {
                max_labels: 200_000,
                ..opts(Search::Phase)
            },
        );
        if phase.complete {
            assert_eq!(
                auto.mission_time, phase.mission_time,
                "merged vs phase on {:?}",
                w.map
            );
        }
    }
    if let Some(t) = auto.mission_time {
        // Replay the plan through the environment.
        let mut s = forshield_learner::env::State::initial(w);
        for step in &auto.plan {
            s.step(w, (step.goal[0], step.goal[1]));
        }
        assert!(s.done() && s.time == t);
        let e = exhaustive(w, depth);
        if auto.plan.len() <= depth {
            assert_eq!(e, Some(t), "exhaustive vs solver on {:?}", w.map);
        } else if auto.complete {
            // A shorter sequence cannot beat the optimum either.
            assert!(
                e.is_none_or(|e| e >= t),
                "exhaustive {e:?} beats solver {t} on {:?}",
                w.map
            );
        }
    } else if auto.complete {
        assert_eq!(exhaustive(w, depth), None);
    }
    auto.mission_time
}

#[test]
fn tiny_static_maps() {
    let w = testing::world(&["W 1"], STATIC, 1, 20.0, &[], (0, 0));
    let hop = (7.513188404399293f64 * 10.0 / 2.5)
        .sqrt()
        .max(35.0 / 16.0 * 10.0 / 4.0);
    let t = check(&w, 6).unwrap();
    assert!((t - (2.0 + hop)).abs() < 1e-9);
    check(
        &testing::world(&["W .", "# 2"], STATIC, 1, 20.0, &[], (0, 0)),
        6,
    );
    check(
        &testing::world(&[". W .", "2 # ."], STATIC, 1, 20.0, &[], (0, 0)),
        6,
    );
    check(
        &testing::world(&["W . .", ". # .", ". . 1"], STATIC, 1, 20.0, &[], (0, 0)),
        5,
    );
}

#[test]
fn obstacle_between_water_and_fire_forces_detour() {
    // The diagonal (0,0)->(1,1) crosses the corner of both obstacles.
    let w = testing::world(&["W #", "# 1"], STATIC, 1, 20.0, &[], (0, 0));
    let s = solve(&w, &opts(Search::Auto));
    assert_eq!(s.mission_time, None);
    let w = testing::world(&["W . .", ". # .", ". . 1"], STATIC, 1, 20.0, &[], (0, 0));
    let s = solve(&w, &opts(Search::Auto));
    assert!(s.plan.iter().all(|p| p.goal != [1, 1]));
}

#[test]
fn spreading_fire_small_maps() {
    check(
        &testing::world(&["W . 4 ."], RIGHTWARD, 4, 20.0, &[], (0, 0)),
        6,
    );
    check(
        &testing::world(&["W .", "4 ."], RIGHTWARD, 4, 20.0, &[], (0, 0)),
        6,
    );
    check(
        &testing::world(&["W . .", "2 . ."], RIGHTWARD, 4, 10.0, &[], (0, 1)),
        6,
    );
    // fire4 unsafe, spreading: the premise holds (upward closed, inflationary).
    check(
        &testing::world(&["W . .", "1 . 4"], RIGHTWARD, 4, 10.0, &["fire4"], (0, 0)),
        6,
    );
}

#[test]
fn premise() {
    let w = |k: &[&[u32]], d, u: &[&str]| testing::world(&["W 1"], k, d, 20.0, u, (0, 0));
    assert!(merged_premise(&w(STATIC, 1, &[])));
    assert!(merged_premise(&w(RIGHTWARD, 4, &["fire3", "fire4"])));
    assert!(!merged_premise(&w(RIGHTWARD, 4, &["fire3"])));
    assert!(!merged_premise(&w(RIGHTWARD, 4, &["unlit"])));
    // Decaying fire (centre 3 < divisor 4).
    assert!(!merged_premise(&w(
        &[&[0, 0, 0], &[1, 3, 0], &[0, 0, 0]],
        4,
        &[]
    )));
}

/// Random 2x3 maps with random spreading kernels and periods: merged, phase
/// and exhaustive agree.
#[test]
fn random_small_maps() {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let tokens = ['.', '.', '.', '#', '1', '2', 'x'];
    let kernels: [&[&[u32]]; 4] = [
        STATIC,
        RIGHTWARD,
        &[&[0, 0, 0], &[0, 4, 1], &[0, 0, 0]],
        &[&[0, 1, 0], &[1, 2, 0], &[0, 0, 0]],
    ];
    let mut solved = 0;
    for _ in 0..40 {
        let mut cells: Vec<char> = (0..6)
            .map(|_| tokens[rng.random_range(0..tokens.len())])
            .collect();
        cells[rng.random_range(0..6)] = 'W';
        if !cells.iter().any(|c| c.is_ascii_digit()) {
            cells[rng.random_range(0..6)] = '1';
        }
        let rows: Vec<String> = cells
            .chunks(3)
            .map(|r| {
                r.iter()
                    .map(|c| c.to_string())
                    .collect::<Vec<_>>()
                    .join(" ")
            })
            .collect();
        let rows: Vec<&str> = rows.iter().map(|s| s.as_str()).collect();
        let k = kernels[rng.random_range(0..kernels.len())];
        let div = if k == STATIC { 1 } else { 4 };
        let period = [5.0, 10.0, 20.0][rng.random_range(0..3)];
        let unsafe_: &[&str] = if rng.random_bool(0.3) {
            &["fire4"]
        } else {
            &[]
        };
        let w = testing::world(&rows, k, div, period, unsafe_, (0, 0));
        if check(&w, 5).is_some() {
            solved += 1;
        }
    }
    assert!(solved >= 10, "only {solved} random maps were solvable");
}
