//! `En` and `AE` against the project's copy of `golden/env.json`
//! (tests/fixtures/env.json), plus `En` against a literal reference on random
//! grids and the cell-state tokens.

mod common;

use forshield_runtime::env::{self, parse_map_row, CellState, EnvModel, Tank};
use rand::{Rng, SeedableRng};
use serde_json::Value;

fn parse_map(rows: &[Value]) -> (u32, u32, Vec<u8>) {
    let lines: Vec<&str> = rows.iter().map(|r| r.as_str().unwrap()).collect();
    let cols = lines[0].split_whitespace().count();
    let mut grid = vec![0u8; lines.len() * cols];
    for (i, line) in lines.iter().enumerate() {
        parse_map_row(line, &mut grid[i * cols..(i + 1) * cols]).unwrap();
    }
    (lines.len() as u32, cols as u32, grid)
}

fn fixture() -> Value {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/env.json");
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

#[test]
fn golden_propagation() {
    let v = fixture();
    let cases = v["propagation"].as_array().unwrap();
    assert!(!cases.is_empty());
    let mut transitions = 0;
    for (ci, case) in cases.iter().enumerate() {
        let krows = case["kernel"].as_array().unwrap();
        let side = krows.len() as u32;
        let kernel: Vec<u32> = krows
            .iter()
            .flat_map(|r| {
                r.as_array()
                    .unwrap()
                    .iter()
                    .map(|x| x.as_u64().unwrap() as u32)
            })
            .collect();
        let divisor = case["divisor"].as_u64().unwrap() as u32;
        let model = EnvModel::new(&kernel, side, divisor, 20.0, env::UNSAFE_OBSTACLE).unwrap();
        let maps: Vec<(u32, u32, Vec<u8>)> = case["maps"]
            .as_array()
            .unwrap()
            .iter()
            .map(|m| parse_map(m.as_array().unwrap()))
            .collect();
        assert_eq!(maps.len(), 5);
        for step in 0..maps.len() - 1 {
            let (rows, cols, ref src) = maps[step];
            let mut dst = vec![0u8; src.len()];
            env::en(&model, rows, cols, src, &mut dst).unwrap();
            assert_eq!(dst, maps[step + 1].2, "case {ci}, transition {step}");
            transitions += 1;
        }
    }
    assert_eq!(transitions, cases.len() * 4);
}

#[test]
fn golden_arrival() {
    let v = fixture();
    let cases = v["arrival"].as_array().unwrap();
    assert!(!cases.is_empty());
    for (ci, case) in cases.iter().enumerate() {
        let (_rows, cols, mut grid) = parse_map(case["map"].as_array().unwrap());
        let (_, _, after) = parse_map(case["map_after"].as_array().unwrap());
        let cell = case["cell"].as_array().unwrap();
        let cell = (
            cell[0].as_u64().unwrap() as u32,
            cell[1].as_u64().unwrap() as u32,
        );
        let tank = if case["water"].as_bool().unwrap() {
            Tank::Full
        } else {
            Tank::Empty
        };
        let want = if case["water_after"].as_bool().unwrap() {
            Tank::Full
        } else {
            Tank::Empty
        };
        let got = env::ae(&mut grid, cols, cell, tank);
        assert_eq!(got, want, "case {ci}: tank");
        assert_eq!(grid, after, "case {ci}: map");
    }
}

#[test]
fn en_matches_literal_reference() {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    for case in 0..3000 {
        let rows = rng.random_range(1..=20u32);
        let cols = rng.random_range(1..=20u32);
        let m = common::random_model(&mut rng);
        let model =
            EnvModel::new(&m.kernel, m.side as u32, m.divisor, m.period, m.unsafe_mask).unwrap();
        let mut g = common::random_grid(&mut rng, (rows * cols) as usize);
        for _ in 0..4 {
            let want = common::ref_en(&m, rows as usize, cols as usize, &g);
            let mut got = vec![0u8; g.len()];
            env::en(&model, rows, cols, &g, &mut got).unwrap();
            assert_eq!(got, want, "case {case}");
            g = got;
        }
    }
}

#[test]
fn en_dense_kernels_match_literal_reference() {
    // More than 25 non-zero weights: the dense scatter path.
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(8);
    for case in 0..300 {
        let side = [7usize, 9][rng.random_range(0..2)];
        let kernel: Vec<u32> = (0..side * side)
            .map(|_| {
                if rng.random_bool(0.8) {
                    rng.random_range(1..=3)
                } else {
                    0
                }
            })
            .collect();
        assert!(kernel.iter().filter(|&&w| w != 0).count() > 25);
        let m = common::RefModel {
            kernel,
            side,
            divisor: rng.random_range(1..=60),
            period: 1.0,
            unsafe_mask: 1 << 7,
        };
        let model = EnvModel::new(&m.kernel, side as u32, m.divisor, 1.0, 1 << 7).unwrap();
        let (rows, cols) = (rng.random_range(1..=12u32), rng.random_range(1..=12u32));
        let mut g = common::random_grid(&mut rng, (rows * cols) as usize);
        for _ in 0..3 {
            let want = common::ref_en(&m, rows as usize, cols as usize, &g);
            let mut got = vec![0u8; g.len()];
            env::en(&model, rows, cols, &g, &mut got).unwrap();
            assert_eq!(got, want, "case {case}");
            g = got;
        }
    }
}

#[test]
fn env_inputs_are_checked() {
    let k = [0, 0, 0, 0, 1, 0, 0, 0, 0];
    assert!(EnvModel::new(&k, 3, 1, 20.0, env::UNSAFE_OBSTACLE).is_ok());
    assert!(EnvModel::new(&k, 2, 1, 20.0, env::UNSAFE_OBSTACLE).is_err());
    assert!(EnvModel::new(&k[..8], 3, 1, 20.0, env::UNSAFE_OBSTACLE).is_err());
    assert!(EnvModel::new(&k, 3, 0, 20.0, env::UNSAFE_OBSTACLE).is_err());
    assert!(EnvModel::new(&k, 3, 1, 0.0, env::UNSAFE_OBSTACLE).is_err());
    assert!(EnvModel::new(&k, 3, 1, f64::NAN, env::UNSAFE_OBSTACLE).is_err());
    assert!(EnvModel::new(&k, 3, 1, f64::INFINITY, env::UNSAFE_OBSTACLE).is_err());
    assert!(
        EnvModel::new(&k, 3, 1, 20.0, 1 << 4).is_err(),
        "obstacle bit required"
    );
    assert!(EnvModel::new(&k, 3, 1, 20.0, env::UNSAFE_OBSTACLE | 1).is_err());
    assert!(EnvModel::new(&k, 3, 1, 20.0, env::UNSAFE_OBSTACLE | 1 << 9).is_err());
    let model = EnvModel::new(&k, 3, 1, 20.0, env::UNSAFE_OBSTACLE).unwrap();
    let mut dst = [0u8; 4];
    assert!(env::en(&model, 2, 2, &[5, 5, 5, 0], &mut dst).is_err());
    assert!(env::en(&model, 2, 2, &[5, 5, 5, 9], &mut dst).is_err());
    assert!(env::en(&model, 2, 2, &[5, 5, 5], &mut dst).is_err());
    assert!(env::en(&model, 0, 2, &[], &mut []).is_err());
    assert!(env::en(&model, 2, 2, &[5, 5, 5, 5], &mut dst).is_ok());
    let mut g = [8u8, 3];
    assert_eq!(
        env::try_ae(&mut g, 2, (1, 0), Tank::Full),
        Err(env::EnvError::CellOutside { row: 1, col: 0 })
    );
    assert_eq!(env::ae(&mut g, 2, (0, 2), Tank::Empty), Tank::Empty);
    assert_eq!(env::ae(&mut g, 2, (0, 0), Tank::Empty), Tank::Full);
    assert_eq!(env::ae(&mut g, 2, (0, 1), Tank::Full), Tank::Empty);
    assert_eq!(g, [8, 2]);
}

#[test]
fn tokens_and_codes() {
    for s in CellState::ALL {
        assert_eq!(CellState::from_code(s.code()), Some(s));
        assert_eq!(CellState::from_token(s.token()), Some(s));
        assert_eq!(CellState::from_name(s.name()), Some(s));
        assert_eq!(s as u8, s.code());
    }
    assert_eq!(CellState::from_code(0), None);
    assert_eq!(CellState::from_code(9), None);
    assert_eq!(CellState::from_token('5'), None);
    assert_eq!(CellState::fire(4), Some(CellState::Fire4));
    assert_eq!(CellState::fire(0), None);
    assert_eq!(CellState::Fire3.intensity(), 3);
    assert_eq!(CellState::Water.intensity(), 0);
    let mut row = [0u8; 4];
    parse_map_row("4 . # W", &mut row).unwrap();
    assert_eq!(row, [4, 5, 7, 8]);
    assert!(parse_map_row("4 . #", &mut row).is_err());
    assert!(parse_map_row("4 . # W x", &mut row).is_err());
    assert!(parse_map_row("4 . # Q", &mut row).is_err());
    let mut out = [0u8; 7];
    assert_eq!(env::format_map_row(&row, &mut out), Some(7));
    assert_eq!(&out, b"4 . # W");
}
