//! Environment stepping: the golden cases of `ENVIRONMENT.md` driven through
//! the learner's `State::step`, and hand-worked episodes (transition timing
//! against arrival).

use forshield_learner::env::{obs_len, observe, State};
use forshield_learner::testing::{self, RIGHTWARD, STATIC};
use forshield_runtime::env::Tank;
use serde_json::Value;

fn golden() -> Value {
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/fixtures/env.json"
    ))
    .unwrap();
    serde_json::from_str(&text).unwrap()
}

fn strs(v: &Value) -> Vec<String> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|s| s.as_str().unwrap().to_owned())
        .collect()
}

fn kernel(v: &Value) -> Vec<Vec<u32>> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|r| {
            r.as_array()
                .unwrap()
                .iter()
                .map(|x| x.as_u64().unwrap() as u32)
                .collect()
        })
        .collect()
}

fn map_of(w: &forshield_learner::World, s: &State) -> Vec<String> {
    shieldc::spec::map_to_strings(w.rows, w.cols, &s.grid)
}

/// Ten hovers of exactly 2 s reach t = 20 = the period: the transition at
/// `n * period <= t_arrive` must have happened on arrival. Every hover is
/// with an empty tank, so `AE` leaves the grid alone.
#[test]
fn golden_propagation_through_steps() {
    let g = golden();
    for (case_no, case) in g["propagation"].as_array().unwrap().iter().enumerate() {
        let k = kernel(&case["kernel"]);
        let kref: Vec<&[u32]> = k.iter().map(|r| r.as_slice()).collect();
        let maps: Vec<Vec<String>> = case["maps"].as_array().unwrap().iter().map(strs).collect();
        let rows: Vec<&str> = maps[0].iter().map(|s| s.as_str()).collect();
        let div = case["divisor"].as_u64().unwrap() as u32;
        let w = testing::world(&rows, &kref, div, 20.0, &[], (0, 0));
        let mut s = State::initial(&w);
        assert_eq!(map_of(&w, &s), maps[0]);
        for (n, expected) in maps.iter().enumerate().skip(1) {
            for hover in 0..10 {
                let o = s.step(&w, (0, 0));
                assert_eq!(o.duration, 2.0);
                assert_eq!(o.transitions, (hover == 9) as u32, "case {case_no}");
                s.tank = Tank::Empty;
            }
            assert_eq!(s.time, 20.0 * n as f64);
            assert_eq!(s.epoch, n as u32);
            assert_eq!(
                &map_of(&w, &s),
                expected,
                "case {case_no} after {n} transitions"
            );
        }
    }
}

#[test]
fn golden_arrival_through_steps() {
    let g = golden();
    for case in g["arrival"].as_array().unwrap() {
        let map = strs(&case["map"]);
        let rows: Vec<&str> = map.iter().map(|s| s.as_str()).collect();
        let cell = case["cell"].as_array().unwrap();
        let cell = (
            cell[0].as_u64().unwrap() as u32,
            cell[1].as_u64().unwrap() as u32,
        );
        let w = testing::world(&rows, STATIC, 1, 20.0, &[], cell);
        let mut s = State::initial(&w);
        s.tank = if case["water"].as_bool().unwrap() {
            Tank::Full
        } else {
            Tank::Empty
        };
        // A hover (2 s) onto the cell itself: no transition, then AE.
        s.step(&w, cell);
        assert_eq!(map_of(&w, &s), strs(&case["map_after"]));
        assert_eq!(s.tank == Tank::Full, case["water_after"].as_bool().unwrap());
    }
}

/// `W . 4 .` with the rightward kernel: the fire at (0,2) ignites (0,3) at
/// t = 20. A flight that arrives at 18.4 finds (0,3) unlit and keeps its
/// water; the hover that follows arrives at 20.4, after the transition, and
/// douses the new fire1 in the same step.
#[test]
fn transition_happens_before_arrival_update() {
    let w = testing::world(&["W . 4 ."], RIGHTWARD, 4, 20.0, &[], (0, 0));
    let mut s = State::initial(&w);
    let o = s.step(&w, (0, 0));
    assert!(o.filled && s.tank == Tank::Full && s.time == 2.0);
    // T(30 m) = max(2, 35/16 * 30 / 4, sqrt(7.513188404399293 * 30 / 2.5)) = 16.40625.
    let o = s.step(&w, (0, 3));
    assert_eq!(o.duration, 16.40625);
    assert_eq!(s.time, 18.40625);
    assert_eq!(o.transitions, 0);
    assert!(!o.doused && s.tank == Tank::Full);
    assert_eq!(map_of(&w, &s), vec!["W . 4 ."]);
    let o = s.step(&w, (0, 3));
    assert_eq!(o.transitions, 1);
    assert!(o.doused && s.tank == Tank::Empty);
    assert_eq!(map_of(&w, &s), vec!["W . 4 x"]);
    assert_eq!(s.epoch, 1);
    assert!((s.phase(&w) - 0.40625).abs() < 1e-12);
}

/// A whole static episode: fill, douse a fire2 twice, done at the arrival of
/// the last douse. One-cell hops take T(10 m) = max(35/16*10/4, sqrt(7.513188404399293*10/2.5)).
#[test]
fn static_episode_mission_time() {
    let w = testing::world(&["W 2"], STATIC, 1, 20.0, &[], (0, 0));
    let hop = (7.513188404399293f64 * 10.0 / 2.5)
        .sqrt()
        .max(35.0 / 16.0 * 10.0 / 4.0);
    let mut s = State::initial(&w);
    s.step(&w, (0, 0));
    assert!(!s.step(&w, (0, 1)).done);
    assert_eq!(map_of(&w, &s), vec!["W 1"]);
    s.step(&w, (0, 0));
    let o = s.step(&w, (0, 1));
    assert!(o.done && s.done());
    assert_eq!(map_of(&w, &s), vec!["W x"]);
    let expected = 2.0 + hop + hop + hop;
    assert!((s.time - expected).abs() < 1e-9, "{} vs {expected}", s.time);
    assert_eq!(s.steps, 4);
}

/// Several transitions during one long flight all happen before `AE`.
#[test]
fn long_flight_applies_every_due_transition() {
    // Period 5 s; a 3-cell flight (16.4 s) from t = 2 spans transitions at 5, 10, 15.
    let w = testing::world(&["4 . . . W"], RIGHTWARD, 4, 5.0, &[], (0, 4));
    let mut s = State::initial(&w);
    s.step(&w, (0, 4));
    let o = s.step(&w, (0, 1));
    assert_eq!(o.transitions, 3);
    assert_eq!(s.epoch, 3);
    // (0,1) ignites at 5 (4/4 = 1), grows to 2 at 10 ((4+4)/4), 3 at 15 ((4+8)/4);
    // (0,2) stays unlit (at most 2/4). Then AE douses (0,1) to 2.
    assert_eq!(map_of(&w, &s), vec!["4 2 . . W"]);
}

#[test]
fn observation_layout() {
    let w = testing::world(&["W 2", ". #"], STATIC, 1, 20.0, &[], (1, 0));
    let s = State::initial(&w);
    let mut o = vec![0.0f32; obs_len(&w)];
    observe(&w, &s, &mut o);
    assert_eq!(o.len(), 9 * 4 + 2);
    // Cell 0 is water (code 8), cell 1 fire2, cell 2 unlit, cell 3 obstacle.
    assert_eq!(o[7], 1.0);
    assert_eq!(o[8 + 1], 1.0);
    assert_eq!(o[16 + 4], 1.0);
    assert_eq!(o[24 + 6], 1.0);
    assert_eq!(o.iter().take(32).sum::<f32>(), 4.0);
    assert_eq!(o[32 + 2], 1.0); // drone at (1, 0)
    assert_eq!(o[36], 0.0); // tank empty
    assert_eq!(o[37], 0.0); // phase 0
}
