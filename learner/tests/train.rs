//! Training: a short seeded run on a tiny map reaches its optimum; runs are
//! deterministic for a fixed seed and update count; `fsh` never executes a
//! goal its shield refuses.

use forshield_learner::env::State;
use forshield_learner::safety::{fsh_safe, Checker, Method};
use forshield_learner::solve::{solve, SolveOptions};
use forshield_learner::testing::{self, STATIC};
use forshield_learner::train::{train, Config, Hyper, TrainOptions};
use proptest::prelude::*;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

fn tiny() -> forshield_learner::World {
    // Water top left, fire2 bottom right, an obstacle in between.
    testing::world(&["W . .", ". # 2"], STATIC, 1, 20.0, &[], (0, 0))
}

#[test]
fn short_training_reaches_the_optimum() {
    let w = tiny();
    let opt = solve(&w, &SolveOptions::default()).mission_time.unwrap();
    let mut h = Hyper::for_config(Config::Default, Method::Fsh);
    h.actor_hidden = vec![64, 64];
    h.critic_hidden = vec![64];
    h.max_proposals = 60;
    h.eval_every = 10;
    let opts = TrainOptions {
        method: Method::Fsh,
        seed: 1,
        minutes: 0.75,
        target_gap: 0.0,
        hyper: Some(h),
        ..TrainOptions::default()
    };
    let r = train(&w, &opts, None).unwrap();
    assert_eq!(r.optimal_mission_time, Some(opt));
    let t = r
        .mission_time
        .expect("the greedy planner extinguishes the fire");
    assert!(
        (t - opt).abs() < 1e-9,
        "greedy {t} vs optimum {opt} after {} s",
        r.training_seconds
    );
    assert_eq!(r.unsafe_trajectories, 0);
    assert_eq!(r.rejected_proposals, 0, "the mask leaves nothing to reject");
}

#[test]
fn deterministic_for_a_fixed_seed() {
    let w = tiny();
    let mut h = Hyper::for_config(Config::Default, Method::Fsh);
    h.actor_hidden = vec![32];
    h.critic_hidden = vec![32];
    h.n_envs = 4;
    h.eval_every = 5;
    let opts = TrainOptions {
        seed: 3,
        minutes: 5.0,
        target_gap: -1.0,
        max_updates: Some(20),
        hyper: Some(h),
        ..TrainOptions::default()
    };
    let a = train(&w, &opts, None).unwrap();
    let b = train(&w, &opts, None).unwrap();
    assert_eq!(a.episodes, b.episodes);
    assert_eq!(a.executed_goals, b.executed_goals);
    assert_eq!(a.greedy_plan, b.greedy_plan);
    let ga: Vec<_> = a
        .curve
        .iter()
        .map(|c| (c.mean_return, c.greedy_mission_time))
        .collect();
    let gb: Vec<_> = b
        .curve
        .iter()
        .map(|c| (c.mean_return, c.greedy_mission_time))
        .collect();
    assert_eq!(ga, gb);
}

#[test]
fn thesis_config_runs() {
    let w = tiny();
    let mut h = Hyper::for_config(Config::Thesis, Method::Fsh);
    h.eval_every = 50;
    let opts = TrainOptions {
        config: Config::Thesis,
        minutes: 5.0,
        target_gap: -1.0,
        max_updates: Some(200),
        hyper: Some(h),
        ..TrainOptions::default()
    };
    let r = train(&w, &opts, None).unwrap();
    assert_eq!(r.updates, 200);
    // Without a mask the shield refuses proposals; none is executed unsafely.
    assert!(r.total_verifications >= r.executed_goals);
    assert_eq!(r.unsafe_trajectories, 0);
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 64, ..ProptestConfig::default() })]

    /// Random states and goals: the fsh checker passes exactly the goals the
    /// runtime's `check` calls safe, and its safe-goal mask agrees with it.
    #[test]
    fn fsh_passes_only_safe_goals(seed in 0u64..1000, moves in proptest::collection::vec(0usize..6, 0..12), goal in 0usize..6) {
        let w = testing::world(&["W . 4", ". # ."], testing::RIGHTWARD, 4, 20.0, &["fire4"], (0, 0));
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut s = State::initial(&w);
        let mut checker = Checker::new(&w, Method::Fsh);
        let mut scratch = vec![0u8; w.scratch_len()];
        // Walk through random executed-if-safe goals.
        for m in moves {
            let g = w.cell_of(m);
            if checker.verify(&w, &s, g, &mut rng) {
                prop_assert!(fsh_safe(&w, &s, g, &mut scratch));
                s.step(&w, g);
            }
        }
        let mut mask = vec![false; w.cells()];
        checker.mask(&w, &s, &mut mask);
        let g = w.cell_of(goal);
        let safe = fsh_safe(&w, &s, g, &mut scratch);
        prop_assert_eq!(mask[goal], safe);
        prop_assert_eq!(checker.verify(&w, &s, g, &mut rng), safe);
        if w.shield.check(&s.grid, w.rows, w.cols, s.obs(&w), g, &mut forshield_runtime::Scratch::new(&mut scratch)).unwrap().is_safe() {
            prop_assert!(safe);
        } else {
            prop_assert!(!safe);
        }
    }
}

/// On the real compiled table (the workspace's `tables/`, or compiled
/// in-process): random walks whose goals pass `fsh` never fly an unsafe
/// trajectory, while unshielded walks do (so the measurement can see them).
#[test]
fn fsh_random_walks_fly_no_unsafe_trajectory_on_the_real_table() {
    use rand::Rng;
    let path = std::path::Path::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../scenarios/scenario5.toml"
    ));
    let w = forshield_learner::World::load(path, None).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let mut shielded = Checker::new(&w, Method::Fsh);
    let mut unshielded = Checker::new(&w, Method::None);
    for _ in 0..40 {
        let mut s = State::initial(&w);
        let mut u = State::initial(&w);
        for _ in 0..25 {
            let g = w.cell_of(rng.random_range(0..w.cells()));
            if shielded.verify(&w, &s, g, &mut rng) {
                shielded.record_execution(&w, &s, g, &mut rng);
                s.step(&w, g);
            }
            let g = w.cell_of(rng.random_range(0..w.cells()));
            unshielded.record_execution(&w, &u, g, &mut rng);
            u.step(&w, g);
        }
    }
    assert!(shielded.counters.executed > 300);
    assert_eq!(shielded.counters.unsafe_trajectories, 0);
    assert!(unshielded.counters.unsafe_trajectories > 0);
}

/// `post` on a tiny map: unshielded training finds unsafe shortcuts past
/// the obstacle; verifying the greedy plans with the sound shield caches
/// them, and retraining ends with an optimal plan the shield passes whole.
#[test]
fn post_retrains_until_the_greedy_plan_is_verified() {
    let w = tiny();
    let opt = solve(&w, &SolveOptions::default()).mission_time.unwrap();
    let mut h = Hyper::for_config(Config::Default, Method::Post);
    assert!(h.mask, "post masks its cached unsafe pairs");
    h.actor_hidden = vec![64, 64];
    h.critic_hidden = vec![64];
    h.max_proposals = 60;
    h.eval_every = 5;
    let opts = TrainOptions {
        method: Method::Post,
        seed: 1,
        minutes: 0.75,
        target_gap: 0.0,
        hyper: Some(h.clone()),
        ..TrainOptions::default()
    };
    let r = train(&w, &opts, None).unwrap();
    eprintln!(
        "post: {:?} vs {opt}, rounds {}, cached {}, verifications {}/{}, {} s, clean at {:?}",
        r.mission_time,
        r.post_rounds,
        r.post_cached_pairs,
        r.unsafe_verifications,
        r.total_verifications,
        r.training_seconds,
        r.post_seconds_to_clean
    );
    assert!(r.post_rounds > 0, "some greedy plan had an unsafe goal");
    assert!(r.post_cached_pairs > 0 && r.unsafe_verifications > 0);
    assert_eq!(r.greedy_unsafe_goals, 0, "final plan {:?}", r.greedy_plan);
    assert_eq!(r.greedy_unsafe_trajectories, 0);
    let t = r.mission_time.expect("the verified plan extinguishes");
    assert!((t - opt).abs() < 1e-9, "post {t} vs optimum {opt}");
    // Unshielded training alone ends on a plan the shield refuses.
    let none = train(
        &w,
        &TrainOptions {
            method: Method::None,
            target_gap: -1.0,
            max_updates: Some(r.updates),
            hyper: Some(Hyper { mask: false, ..h }),
            ..opts
        },
        None,
    )
    .unwrap();
    eprintln!("none: {:?} {:?}", none.mission_time, none.greedy_plan);
    assert!(
        none.greedy_unsafe_goals > 0,
        "none's plan {:?}",
        none.greedy_plan
    );
}
