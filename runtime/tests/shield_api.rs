//! Hand-made shield scenarios with known answers, the epoch arithmetic at
//! float-rounding boundaries, and every fail-closed error of the query.

mod common;

use common::{TFlight, TWindow};
use forshield_runtime::env::UNSAFE_OBSTACLE;
use forshield_runtime::shield::epoch_span;
use forshield_runtime::table::{displacement_at, flight_count_for};
use forshield_runtime::{
    shield, CellState, EnvModel, FlightStatus, Obs, Phase, QueryError, Reason, Scratch, Shield,
    Table, Tank, Verdict,
};

/// A straight-line footprint: one window per half second, the cell at the
/// interpolated position (and at the boundary between two cells, both).
fn line_flight(d: (i32, i32), status: u32) -> TFlight {
    let steps = 2 * d.0.abs().max(d.1.abs()).max(1);
    let mut windows = Vec::new();
    for s in 0..steps {
        let a = s as f64 / steps as f64;
        let b = (s + 1) as f64 / steps as f64;
        let mut cells: Vec<(i16, i16)> = [a, b]
            .iter()
            .map(|&f| {
                (
                    (f * d.0 as f64).round() as i16,
                    (f * d.1 as f64).round() as i16,
                )
            })
            .collect();
        cells.sort();
        cells.dedup();
        windows.push(TWindow {
            t0: s as f64 * 0.5,
            t1: (s + 1) as f64 * 0.5,
            cells,
        });
    }
    let t_end = steps as f64 * 0.5;
    TFlight {
        d,
        status,
        duration: t_end,
        t_end,
        windows,
    }
}

fn line_table(rows: u32, cols: u32, unverified: &[(i32, i32)]) -> Vec<u8> {
    let flights: Vec<TFlight> = (0..flight_count_for(rows, cols) as usize)
        .map(|i| {
            let d = displacement_at(rows, cols, i).unwrap();
            line_flight(d, if unverified.contains(&d) { 1 } else { 0 })
        })
        .collect();
    common::build("lines", &common::geometry(rows, cols), &flights, b"", b"")
}

fn grid(rows: &[&str]) -> Vec<u8> {
    let cols = rows[0].split_whitespace().count();
    let mut g = vec![0u8; rows.len() * cols];
    for (i, r) in rows.iter().enumerate() {
        forshield_runtime::env::parse_map_row(r, &mut g[i * cols..(i + 1) * cols]).unwrap();
    }
    g
}

fn obs(cell: (u32, u32), phase: Phase) -> Obs {
    Obs {
        cell,
        tank: Tank::Empty,
        phase,
    }
}

const IDENTITY: [u32; 9] = [0, 0, 0, 0, 1, 0, 0, 0, 0];
// FIRE spreads one cell rightward per transition at full intensity.
const RIGHT: [u32; 9] = [0, 0, 0, 1, 1, 0, 0, 0, 0];

#[test]
fn obstacle_on_the_path() {
    let bytes = line_table(4, 4, &[]);
    let table = Table::from_bytes_verified(&bytes).unwrap();
    let model = EnvModel::new(&IDENTITY, 3, 1, 20.0, UNSAFE_OBSTACLE).unwrap();
    let g = grid(&[". # . W", ". . . .", ". . . .", "4 . . ."]);
    let mut buf = vec![0u8; Scratch::required_len(&table, &model)];
    let mut s = Scratch::new(&mut buf);
    let v = shield::check(
        &table,
        &model,
        &g,
        4,
        4,
        obs((0, 0), Phase::Known(0.0)),
        (0, 2),
        &mut s,
    )
    .unwrap();
    // Windows of d = (0, 2): [0,.5]{(0,0),(0,1)} (0.25 * 2 rounds to 1), ...
    assert_eq!(
        v,
        Verdict::Unsafe(Reason::Cell {
            cell: (0, 1),
            state: CellState::Obstacle,
            epoch: 0,
            window: 0
        })
    );
    // Around it is fine; the fire is not unsafe by default.
    for goal in [(1, 0), (1, 1), (2, 2), (3, 1), (3, 0)] {
        let v = shield::check(
            &table,
            &model,
            &g,
            4,
            4,
            obs((0, 0), Phase::Unknown),
            goal,
            &mut s,
        )
        .unwrap();
        assert_eq!(v, Verdict::Safe, "goal {goal:?}");
    }
    // The obstacle itself.
    let v = shield::check(
        &table,
        &model,
        &g,
        4,
        4,
        obs((1, 1), Phase::Unknown),
        (0, 1),
        &mut s,
    )
    .unwrap();
    assert!(matches!(
        v,
        Verdict::Unsafe(Reason::Cell { cell: (0, 1), .. })
    ));
    // Mask agrees with check everywhere.
    let shield = Shield::new(table, model);
    for cell in [(0, 0), (2, 3), (3, 3)] {
        let mut mask = [false; 16];
        let n = shield
            .safe_goals(&g, 4, 4, obs(cell, Phase::Unknown), &mut mask, &mut s)
            .unwrap();
        let mut count = 0;
        for (i, &m) in mask.iter().enumerate() {
            let goal = (i as u32 / 4, i as u32 % 4);
            let v = shield
                .check(&g, 4, 4, obs(cell, Phase::Unknown), goal, &mut s)
                .unwrap();
            assert_eq!(m, v.is_safe(), "cell {cell:?} goal {goal:?}");
            count += m as usize;
        }
        assert_eq!(n, count);
        assert!(n > 0);
    }
}

#[test]
fn unverified_and_geofence() {
    let bytes = line_table(3, 3, &[(1, 1)]);
    let table = Table::from_bytes_verified(&bytes).unwrap();
    let model = EnvModel::new(&IDENTITY, 3, 1, 20.0, UNSAFE_OBSTACLE).unwrap();
    let g = vec![5u8; 9];
    let mut buf = vec![0u8; Scratch::required_len(&table, &model)];
    let mut s = Scratch::new(&mut buf);
    let v = shield::check(
        &table,
        &model,
        &g,
        3,
        3,
        obs((0, 0), Phase::Unknown),
        (1, 1),
        &mut s,
    )
    .unwrap();
    assert_eq!(
        v,
        Verdict::Unsafe(Reason::Unverified {
            status: FlightStatus::NotSettled
        })
    );
    let v = shield::check(
        &table,
        &model,
        &g,
        3,
        3,
        obs((0, 0), Phase::Unknown),
        (2, 2),
        &mut s,
    )
    .unwrap();
    assert_eq!(v, Verdict::Safe);

    // A footprint that pokes out of the grid (a disc wider than a cell).
    let mut flights: Vec<TFlight> = (0..flight_count_for(3, 3) as usize)
        .map(|i| line_flight(displacement_at(3, 3, i).unwrap(), 0))
        .collect();
    let idx = forshield_runtime::table::displacement_index(3, 3, 0, 1).unwrap();
    flights[idx].windows[1].cells.insert(0, (-1, 0));
    let bytes = common::build("poke", &common::geometry(3, 3), &flights, b"", b"");
    let table = Table::from_bytes_verified(&bytes).unwrap();
    let v = shield::check(
        &table,
        &model,
        &g,
        3,
        3,
        obs((0, 0), Phase::Unknown),
        (0, 1),
        &mut s,
    )
    .unwrap();
    assert_eq!(v, Verdict::Unsafe(Reason::Geofence { window: 1 }));
    let v = shield::check(
        &table,
        &model,
        &g,
        3,
        3,
        obs((1, 0), Phase::Unknown),
        (1, 1),
        &mut s,
    )
    .unwrap();
    assert_eq!(v, Verdict::Safe);
}

#[test]
fn spreading_fire_depends_on_phase() {
    let bytes = line_table(1, 4, &[]);
    let table = Table::from_bytes_verified(&bytes).unwrap();
    let fire4 = UNSAFE_OBSTACLE | CellState::Fire4.unsafe_bit();
    let model = EnvModel::new(&RIGHT, 3, 1, 20.0, fire4).unwrap();
    // (0,1) becomes FIRE4 at the first transition, (0,2) at the second.
    let g = grid(&["4 . . ."]);
    let mut buf = vec![0u8; Scratch::required_len(&table, &model)];
    let mut s = Scratch::new(&mut buf);
    let run = |p: Phase, s: &mut Scratch<'_>| {
        shield::check(&table, &model, &g, 1, 4, obs((0, 3), p), (0, 1), s).unwrap()
    };
    // d = (0,-2): 4 windows of 0.5 s; t_end = 2. Phase 0: epoch 0 only.
    assert_eq!(run(Phase::Known(0.0), &mut s), Verdict::Safe);
    assert_eq!(run(Phase::Known(17.9), &mut s), Verdict::Safe);
    // Phase 18: window 3 ([1.5, 2]) reaches t = 20 exactly: epochs 0 and 1.
    assert_eq!(
        run(Phase::Known(18.0), &mut s),
        Verdict::Unsafe(Reason::Cell {
            cell: (0, 1),
            state: CellState::Fire4,
            epoch: 1,
            window: 3
        })
    );
    // Phase 19: window 2 ([1, 1.5]) touches (0,1) at t = 20..20.5.
    assert!(matches!(
        run(Phase::Known(19.0), &mut s),
        Verdict::Unsafe(Reason::Cell {
            cell: (0, 1),
            epoch: 1,
            window: 2,
            ..
        })
    ));
    assert!(matches!(
        run(Phase::Unknown, &mut s),
        Verdict::Unsafe(Reason::Cell { cell: (0, 1), .. })
    ));
}

#[test]
fn epoch_span_boundaries() {
    // Exactly on a transition: both neighbouring epochs.
    assert_eq!(epoch_span(Phase::Known(0.0), 20.0, 20.0, 20.0), (0, 1));
    assert_eq!(epoch_span(Phase::Known(0.0), 20.0, 0.0, 19.9), (0, 0));
    assert_eq!(epoch_span(Phase::Known(5.0), 20.0, 15.0, 35.0), (0, 2));
    assert_eq!(epoch_span(Phase::Known(5.0), 20.0, 15.1, 34.9), (1, 1));
    assert_eq!(epoch_span(Phase::Unknown, 20.0, 0.0, 10.0), (0, 1));
    assert_eq!(epoch_span(Phase::Unknown, 20.0, 20.0, 40.0), (0, 3));
    assert_eq!(epoch_span(Phase::Unknown, 20.0, 21.0, 39.0), (1, 2));
    // Rounding: (0.1 + 0.2) / 0.3 = 1.0000000000000002 in floats, truly 1:
    // epoch 0 must still be included.
    assert!((std::hint::black_box(0.1f64) + 0.2) / 0.3 > 1.0);
    assert_eq!(epoch_span(Phase::Known(0.1), 0.3, 0.2, 0.2).0, 0);
    // 0.7 / 0.1 = 6.999999999999999 in floats, truly 7: epoch 7 included.
    assert!(std::hint::black_box(0.7f64) / 0.1 < 7.0);
    assert_eq!(epoch_span(Phase::Known(0.0), 0.1, 0.0, 0.7).1, 7);
    assert_eq!(epoch_span(Phase::Unknown, 0.1, 0.0, 0.7).1, 8);
    // Known phase never exceeds the unknown-phase range.
    for i in 0..1000 {
        let p = 20.0 * (i as f64 / 1000.0);
        let (_, hk) = epoch_span(Phase::Known(p), 20.0, 0.0, 37.3);
        let (_, hu) = epoch_span(Phase::Unknown, 20.0, 0.0, 37.3);
        assert!(hk <= hu);
    }
}

#[test]
fn static_fire_needs_little_scratch_but_size_rule_is_fixed() {
    let bytes = line_table(2, 2, &[]);
    let table = Table::from_bytes(&bytes).unwrap();
    // Period 0.25 s: t_end 1 s spans epochs up to 5 with an unknown phase;
    // one slot per epoch 0..=5 plus four for the two fire lists.
    let model = EnvModel::new(&IDENTITY, 3, 1, 0.25, UNSAFE_OBSTACLE).unwrap();
    let need = Scratch::required_len(&table, &model);
    assert_eq!(need, (5 + 1 + 4) * 4);
    let g = grid(&["4 .", ". #"]);
    let mut buf = vec![0u8; need];
    let v = shield::check(
        &table,
        &model,
        &g,
        2,
        2,
        obs((0, 0), Phase::Unknown),
        (0, 1),
        &mut Scratch::new(&mut buf),
    )
    .unwrap();
    assert_eq!(v, Verdict::Safe);
    let mut small = vec![0u8; need - 1];
    assert_eq!(
        shield::check(
            &table,
            &model,
            &g,
            2,
            2,
            obs((0, 0), Phase::Unknown),
            (0, 1),
            &mut Scratch::new(&mut small)
        ),
        Err(QueryError::ScratchTooSmall {
            need,
            have: need - 1
        })
    );
}

#[test]
fn errors_fail_closed() {
    let bytes = line_table(3, 3, &[]);
    let table = Table::from_bytes(&bytes).unwrap();
    let model = EnvModel::new(&IDENTITY, 3, 1, 20.0, UNSAFE_OBSTACLE).unwrap();
    let g = vec![5u8; 9];
    let mut buf = vec![0u8; Scratch::required_len(&table, &model)];
    let mut s = Scratch::new(&mut buf);
    let o = obs((0, 0), Phase::Known(1.0));
    let mut q = |g: &[u8], rows, cols, o: Obs, goal| {
        shield::check(&table, &model, g, rows, cols, o, goal, &mut s)
    };
    assert!(matches!(
        q(&g, 3, 4, o, (0, 0)),
        Err(QueryError::GridDims { .. })
    ));
    assert!(matches!(
        q(&g, 4, 3, o, (0, 0)),
        Err(QueryError::GridDims { .. })
    ));
    assert!(matches!(
        q(&g[..8], 3, 3, o, (0, 0)),
        Err(QueryError::GridLen {
            expected: 9,
            got: 8
        })
    ));
    let mut bad = g.clone();
    bad[4] = 0;
    assert_eq!(
        q(&bad, 3, 3, o, (0, 0)),
        Err(QueryError::BadCode { index: 4, code: 0 })
    );
    bad[4] = 9;
    assert_eq!(
        q(&bad, 3, 3, o, (0, 0)),
        Err(QueryError::BadCode { index: 4, code: 9 })
    );
    assert!(matches!(
        q(&g, 3, 3, obs((3, 0), Phase::Unknown), (0, 0)),
        Err(QueryError::CellOutside { .. })
    ));
    assert!(matches!(
        q(&g, 3, 3, obs((0, 3), Phase::Unknown), (0, 0)),
        Err(QueryError::CellOutside { .. })
    ));
    assert!(matches!(
        q(&g, 3, 3, o, (0, 3)),
        Err(QueryError::GoalOutside { .. })
    ));
    assert!(matches!(
        q(&g, 3, 3, o, (7, 0)),
        Err(QueryError::GoalOutside { .. })
    ));
    for p in [
        -1.0,
        -1e-300,
        20.0,
        25.0,
        f64::NAN,
        f64::INFINITY,
        f64::NEG_INFINITY,
    ] {
        assert_eq!(
            q(&g, 3, 3, obs((0, 0), Phase::Known(p)), (1, 1)),
            Err(QueryError::Phase),
            "phase {p}"
        );
    }
    assert_eq!(
        q(&g, 3, 3, obs((0, 0), Phase::Known(19.999)), (1, 1)),
        Ok(Verdict::Safe)
    );
    assert_eq!(
        q(&g, 3, 3, obs((0, 0), Phase::Known(-0.0)), (1, 1)),
        Ok(Verdict::Safe)
    );
    let shield = Shield::new(table, model);
    let mut mask = [false; 8];
    assert_eq!(
        shield.safe_goals(&g, 3, 3, o, &mut mask, &mut Scratch::new(&mut buf)),
        Err(QueryError::MaskLen {
            expected: 9,
            got: 8
        })
    );
    let mut mask = [false; 9];
    assert_eq!(
        shield.safe_goals(&g, 3, 3, o, &mut mask, &mut Scratch::new(&mut buf)),
        Ok(9)
    );
    assert_eq!(
        shield.safe_goals(&g, 3, 3, o, &mut mask, &mut Scratch::new(&mut [])),
        Err(QueryError::ScratchTooSmall {
            need: shield.scratch_len(),
            have: 0
        })
    );
}
