//! Criterion benchmarks of `Shield::check` (one goal) and
//! `Shield::safe_goals` (the mask of all goals) over random observations and
//! goals: `cargo bench -p forshield-runtime --bench query`.
//!
//! Table: with `FORSHIELD_BENCH_TABLE=path/to/table.shield` (absolute, or
//! relative to the workspace root) the benchmarks run on that (real,
//! compiled) table with a random map of its grid;
//! otherwise on synthetic tables built here (line footprints with one window
//! per 0.1 s, as an unmerged reach engine would emit), with the thesis's
//! scenario 1 and 2 maps on 4x4 and a random map on 16x16. The synthetic
//! tables have the right shape but not the compiler's footprints, so the
//! latencies quoted in the docs come from `shieldc bench TABLE SCENARIO`,
//! which runs on real tables and scenario maps and reports p50/p99/p99.9
//! against the machine's memory floor; these benchmarks are for comparing
//! runtime changes.
//!
//! The synthetic tables are laid out by the runtime's own encoder
//! (`forshield_runtime::writer`, feature `std`, enabled for benches by the
//! crate's self dev-dependency), so the bench does not depend on the
//! compiler and never drifts from the format.

use std::hint::black_box;

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use forshield_runtime::table::{displacement_at, flight_count_for};
use forshield_runtime::{EnvModel, FlightStatus, Obs, Phase, Scratch, Shield, Table, Tank};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

// ---------------------------------------------------------------------------
// Synthetic tables
// ---------------------------------------------------------------------------

// The synthetic-table helpers are the tests' (one copy).
#[path = "../tests/common/mod.rs"]
mod common;
use common::{build, geometry, TFlight, TWindow};

/// Line footprint: the position along the septic reference profile of
/// MODEL.md, the cells of a 0.15-cell box around it per 0.1 s window.
fn line_flight(d: (i32, i32)) -> TFlight {
    let dist = ((d.0 * d.0 + d.1 * d.1) as f64).sqrt() * 10.0;
    let duration = if dist == 0.0 {
        2.0
    } else {
        (35.0 / 16.0 * dist / 4.0)
            .max((7.513188404399293 * dist / 2.5).sqrt())
            .max(2.0)
    };
    let t_end = (duration + 1.0).ceil();
    let n = (t_end / 0.1).round() as usize;
    let mut windows = Vec::with_capacity(n);
    for k in 0..n {
        let (t0, t1) = (
            k as f64 * 0.1,
            if k + 1 == n {
                t_end
            } else {
                (k + 1) as f64 * 0.1
            },
        );
        let mut cells = Vec::new();
        for t in [t0, t1] {
            let u = (t / duration).min(1.0);
            let s = 35.0 * u.powi(4) - 84.0 * u.powi(5) + 70.0 * u.powi(6) - 20.0 * u.powi(7);
            let (y, x) = (0.5 + s * d.0 as f64, 0.5 + s * d.1 as f64);
            for (yy, xx) in [
                (y - 0.15, x - 0.15),
                (y + 0.15, x + 0.15),
                (y - 0.15, x + 0.15),
                (y + 0.15, x - 0.15),
            ] {
                cells.push((yy.floor() as i16, xx.floor() as i16));
            }
        }
        cells.sort();
        cells.dedup();
        windows.push(TWindow { t0, t1, cells });
    }
    TFlight {
        d,
        status: FlightStatus::Verified.code(),
        duration,
        t_end,
        windows,
    }
}

fn synthetic_table(rows: u32, cols: u32) -> Vec<u8> {
    let flights: Vec<TFlight> = (0..flight_count_for(rows, cols) as usize)
        .map(|i| line_flight(displacement_at(rows, cols, i).expect("index in range")))
        .collect();
    build("bench", &geometry(rows, cols), &flights, b"", b"")
}

// ---------------------------------------------------------------------------
// Cases and queries
// ---------------------------------------------------------------------------

const STATIC: [u32; 9] = [0, 0, 0, 0, 1, 0, 0, 0, 0];
const SPREADING: [u32; 9] = [0, 0, 0, 1, 4, 0, 0, 0, 0];
const PERIOD: f64 = 20.0;
/// Only obstacles are unsafe (bit 7).
const UNSAFE_OBSTACLE: u16 = 1 << 7;
/// Power of two, so the query index wraps with a mask.
const QUERIES: usize = 4096;

struct Case {
    label: String,
    bytes: Vec<u8>,
    grid: Vec<u8>,
    kernel: &'static [u32],
    divisor: u32,
}

fn thesis_map() -> Vec<u8> {
    let mut g = vec![0u8; 16];
    for (i, r) in [". . . W", ". . # .", ". . . .", "4 . . ."]
        .iter()
        .enumerate()
    {
        forshield_runtime::env::parse_map_row(r, &mut g[i * 4..i * 4 + 4]).expect("valid map row");
    }
    g
}

/// ~3% obstacles, ~2% fire, ~1% water, the rest unlit.
fn random_map(rows: u32, cols: u32, seed: u64) -> Vec<u8> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..rows * cols)
        .map(|_| match rng.random_range(0..100) {
            0..=2 => 7,
            3..=4 => rng.random_range(1..=4),
            5 => 8,
            _ => 5,
        })
        .collect()
}

fn cases() -> Vec<Case> {
    if let Some(path) = std::env::var_os("FORSHIELD_BENCH_TABLE") {
        // Cargo runs benches in the package directory; a relative path that
        // is not there is taken relative to the workspace root.
        let mut path = std::path::PathBuf::from(path);
        let in_workspace = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("..")
            .join(&path);
        if path.is_relative() && !path.exists() && in_workspace.exists() {
            path = in_workspace;
        }
        let bytes = std::fs::read(&path)
            .unwrap_or_else(|e| panic!("FORSHIELD_BENCH_TABLE={}: {e}", path.display()));
        let t = Table::from_bytes_verified(&bytes)
            .unwrap_or_else(|e| panic!("FORSHIELD_BENCH_TABLE: {e}"));
        let (rows, cols, name) = (t.rows(), t.cols(), t.name().to_owned());
        let grid = random_map(rows, cols, 3);
        return vec![
            Case {
                label: format!("{name} random static"),
                bytes: bytes.clone(),
                grid: grid.clone(),
                kernel: &STATIC,
                divisor: 1,
            },
            Case {
                label: format!("{name} random spreading"),
                bytes,
                grid,
                kernel: &SPREADING,
                divisor: 4,
            },
        ];
    }
    let t4 = synthetic_table(4, 4);
    vec![
        Case {
            label: "synthetic 4x4 scenario1 static".into(),
            bytes: t4.clone(),
            grid: thesis_map(),
            kernel: &STATIC,
            divisor: 1,
        },
        Case {
            label: "synthetic 4x4 scenario2 spreading".into(),
            bytes: t4,
            grid: thesis_map(),
            kernel: &SPREADING,
            divisor: 4,
        },
        Case {
            label: "synthetic 16x16 random spreading".into(),
            bytes: synthetic_table(16, 16),
            grid: random_map(16, 16, 3),
            kernel: &SPREADING,
            divisor: 4,
        },
    ]
}

/// Random observations (a quarter with an unknown phase) and goals.
fn queries(rows: u32, cols: u32) -> Vec<(Obs, (u32, u32))> {
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    (0..QUERIES)
        .map(|_| {
            let phase = if rng.random_bool(0.25) {
                Phase::Unknown
            } else {
                Phase::Known(rng.random_range(0.0..PERIOD))
            };
            let obs = Obs {
                cell: (rng.random_range(0..rows), rng.random_range(0..cols)),
                tank: if rng.random_bool(0.5) {
                    Tank::Empty
                } else {
                    Tank::Full
                },
                phase,
            };
            (obs, (rng.random_range(0..rows), rng.random_range(0..cols)))
        })
        .collect()
}

// ---------------------------------------------------------------------------
// Benchmarks
// ---------------------------------------------------------------------------

fn bench_queries(c: &mut Criterion) {
    for case in cases() {
        let table = Table::from_bytes_verified(&case.bytes).expect("bench table validates");
        let (rows, cols) = (table.rows(), table.cols());
        let model = EnvModel::new(case.kernel, 3, case.divisor, PERIOD, UNSAFE_OBSTACLE)
            .expect("valid model");
        let shield = Shield::new(table, model);
        let mut buf = vec![0u8; shield.scratch_len()];
        let mut mask = vec![false; (rows * cols) as usize];
        let qs = queries(rows, cols);
        // Every query is accepted (the timed closures never see an error).
        for &(obs, goal) in &qs {
            shield
                .check(
                    &case.grid,
                    rows,
                    cols,
                    obs,
                    goal,
                    &mut Scratch::new(&mut buf),
                )
                .expect("check accepted");
        }

        let mut group = c.benchmark_group("query");
        group.bench_function(BenchmarkId::new("check", &case.label), |b| {
            let mut i = 0usize;
            b.iter(|| {
                let (obs, goal) = qs[i & (QUERIES - 1)];
                i = i.wrapping_add(1);
                let v = shield.check(
                    black_box(&case.grid),
                    rows,
                    cols,
                    black_box(obs),
                    black_box(goal),
                    &mut Scratch::new(&mut buf),
                );
                black_box(v)
            })
        });
        group.bench_function(BenchmarkId::new("safe_goals", &case.label), |b| {
            let mut i = 0usize;
            b.iter(|| {
                let (obs, _) = qs[i & (QUERIES - 1)];
                i = i.wrapping_add(1);
                let k = shield.safe_goals(
                    black_box(&case.grid),
                    rows,
                    cols,
                    black_box(obs),
                    &mut mask,
                    &mut Scratch::new(&mut buf),
                );
                black_box(k)
            })
        });
        group.finish();
    }
}

criterion_group!(benches, bench_queries);
criterion_main!(benches);
