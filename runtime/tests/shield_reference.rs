//! `check` and `safe_goals` against the slow literal reference of
//! `tests/common` on random maps, kernels, unsafe sets, phases (known, on and
//! off epoch boundaries, and unknown), cells and goals, over several grid
//! sizes with random synthetic footprints. Verdicts must agree exactly,
//! reasons included.

#![allow(clippy::needless_range_loop)]

mod common;

use common::{RefModel, TFlight};
use forshield_runtime::{
    shield, EnvModel, Obs, Phase, Reason, Scratch, Shield, Table, Tank, Verdict,
};
use rand::{Rng, SeedableRng};

#[derive(Default, Debug)]
struct Stats {
    cases: usize,
    safe: usize,
    unverified: usize,
    geofence: usize,
    cell: usize,
    cell_late_epoch: usize,
    masks: usize,
}

fn random_phase<R: Rng>(rng: &mut R, period: f64) -> Phase {
    match rng.random_range(0..10) {
        0..=2 => Phase::Unknown,
        3 => Phase::Known(0.0),
        4..=6 => {
            // On a 0.5 s grid inside [0, period).
            let steps = ((period * 2.0).ceil() as i64 - 1).max(0);
            let p = rng.random_range(0..=steps) as f64 / 2.0;
            Phase::Known(if p < period { p } else { 0.0 })
        }
        _ => Phase::Known(rng.random_range(0.0..period)),
    }
}

fn run_table<R: Rng>(rng: &mut R, rows: u32, cols: u32, queries: usize, stats: &mut Stats) {
    let flights: Vec<TFlight> = common::random_flights(rng, rows, cols);
    let bytes = common::build("ref", &common::geometry(rows, cols), &flights, b"p", b"a");
    let table = Table::from_bytes_verified(&bytes).expect("builder output must validate");
    let rc = (rows * cols) as usize;
    for _ in 0..queries {
        let m: RefModel = common::random_model(rng);
        let model =
            EnvModel::new(&m.kernel, m.side as u32, m.divisor, m.period, m.unsafe_mask).unwrap();
        let grid = common::random_grid(rng, rc);
        let cell = (rng.random_range(0..rows), rng.random_range(0..cols));
        let goal = (rng.random_range(0..rows), rng.random_range(0..cols));
        let phase = random_phase(rng, m.period);
        let ref_phase = match phase {
            Phase::Known(p) => Some(p),
            Phase::Unknown => None,
        };
        let obs = Obs {
            cell,
            tank: if rng.random_bool(0.5) {
                Tank::Full
            } else {
                Tank::Empty
            },
            phase,
        };
        let need = Scratch::required_len(&table, &model);
        // Sometimes give more scratch than needed.
        let mut buf = vec![0xAAu8; need + if rng.random_bool(0.3) { 17 } else { 0 }];
        let mut scratch = Scratch::new(&mut buf);
        let got =
            shield::check(&table, &model, &grid, rows, cols, obs, goal, &mut scratch).unwrap();
        let want = common::ref_check(&flights, rows, cols, &m, &grid, cell, ref_phase, goal);
        assert_eq!(
            got, want,
            "rows {rows} cols {cols} cell {cell:?} goal {goal:?} phase {phase:?} grid {grid:?} kernel {:?}/{} side {} period {} mask {:#x}",
            m.kernel, m.divisor, m.side, m.period, m.unsafe_mask
        );
        stats.cases += 1;
        match want {
            Verdict::Safe => stats.safe += 1,
            Verdict::Unsafe(Reason::Unverified { .. }) => stats.unverified += 1,
            Verdict::Unsafe(Reason::Geofence { .. }) => stats.geofence += 1,
            Verdict::Unsafe(Reason::Cell { epoch, .. }) => {
                stats.cell += 1;
                if epoch > 0 {
                    stats.cell_late_epoch += 1;
                }
            }
        }
        if rng.random_bool(0.2) {
            let mut mask = vec![false; rc];
            let shield = Shield::new(table, model);
            let n = shield
                .safe_goals(&grid, rows, cols, obs, &mut mask, &mut scratch)
                .unwrap();
            let mut count = 0;
            for g in 0..rc {
                let goal = ((g / cols as usize) as u32, (g % cols as usize) as u32);
                let want =
                    common::ref_check(&flights, rows, cols, &m, &grid, cell, ref_phase, goal);
                assert_eq!(
                    mask[g],
                    want.is_safe(),
                    "mask goal {goal:?} cell {cell:?} phase {phase:?} grid {grid:?}"
                );
                count += want.is_safe() as usize;
            }
            assert_eq!(n, count);
            stats.masks += 1;
        }
    }
}

#[test]
fn check_and_mask_agree_with_reference() {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(2024);
    let mut stats = Stats::default();
    let sizes: [(u32, u32, usize, usize); 9] = [
        // rows, cols, tables, queries per table
        (1, 1, 2, 200),
        (1, 4, 3, 400),
        (2, 3, 3, 600),
        (3, 3, 4, 600),
        (4, 4, 6, 600),
        (5, 7, 4, 500),
        (8, 8, 3, 500),
        (12, 9, 2, 400),
        (16, 16, 1, 300),
    ];
    for (rows, cols, tables, queries) in sizes {
        for _ in 0..tables {
            run_table(&mut rng, rows, cols, queries, &mut stats);
        }
    }
    println!("{stats:?}");
    assert!(stats.cases >= 10_000, "{stats:?}");
    // Every kind of answer must have been exercised.
    assert!(stats.safe > 500, "{stats:?}");
    assert!(stats.unverified > 100, "{stats:?}");
    assert!(stats.geofence > 100, "{stats:?}");
    assert!(stats.cell > 500, "{stats:?}");
    assert!(stats.cell_late_epoch > 100, "{stats:?}");
    assert!(stats.masks > 1000, "{stats:?}");
}
