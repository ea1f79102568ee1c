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
//! The table builder below mirrors `tables/FORMAT.md` with the runtime's own
//! constants (a copy of the runtime tests' helper, so that the bench does
//! not depend on the compiler or on the tests' files).

use std::hint::black_box;

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use forshield_runtime::hash::content_hash;
use forshield_runtime::table::{
    self, displacement_at, flight_count_for, flight_rec, header, section, window_rec, Geometry,
};
use forshield_runtime::{EnvModel, Obs, Phase, Scratch, Shield, Table, Tank};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

// ---------------------------------------------------------------------------
// Synthetic tables
// ---------------------------------------------------------------------------

struct TWindow {
    t0: f64,
    t1: f64,
    /// Sorted, unique.
    cells: Vec<(i16, i16)>,
}

struct TFlight {
    d: (i32, i32),
    duration: f64,
    t_end: f64,
    windows: Vec<TWindow>,
}

fn geometry(rows: u32, cols: u32) -> Geometry {
    Geometry {
        rows,
        cols,
        cell_size: 10.0,
        altitude: 10.0,
        radius: 0.5,
        guard_xy: 1.0,
        guard_z: 0.5,
        guard_v: 0.5,
        guard_att: 0.1,
        guard_psi: 0.1,
        z_min: 5.0,
        z_max: 15.0,
        settle_max: 10.0,
    }
}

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
        duration,
        t_end,
        windows,
    }
}

fn put_u32(b: &mut [u8], at: usize, v: u32) {
    b[at..at + 4].copy_from_slice(&v.to_le_bytes());
}
fn put_u64(b: &mut [u8], at: usize, v: u64) {
    b[at..at + 8].copy_from_slice(&v.to_le_bytes());
}
fn put_i16(b: &mut [u8], at: usize, v: i16) {
    b[at..at + 2].copy_from_slice(&v.to_le_bytes());
}
fn put_f64(b: &mut [u8], at: usize, v: f64) {
    b[at..at + 8].copy_from_slice(&v.to_le_bytes());
}

/// Lays out a table of verified flights, in displacement-index order.
fn build(name: &str, g: &Geometry, flights: &[TFlight]) -> Vec<u8> {
    let mut fl = vec![0u8; flights.len() * flight_rec::LEN];
    let mut wins: Vec<u8> = Vec::new();
    let mut cells: Vec<u8> = Vec::new();
    let (mut wcount, mut ccount) = (0u32, 0u32);
    let mut max_t_end = 0.0f64;
    let push_cell = |cells: &mut Vec<u8>, c: (i16, i16)| {
        cells.extend_from_slice(&c.0.to_le_bytes());
        cells.extend_from_slice(&c.1.to_le_bytes());
    };
    for (i, f) in flights.iter().enumerate() {
        let mut union: Vec<(i16, i16)> = f
            .windows
            .iter()
            .flat_map(|w| w.cells.iter().copied())
            .collect();
        union.sort();
        union.dedup();
        let r = &mut fl[i * flight_rec::LEN..(i + 1) * flight_rec::LEN];
        put_i16(r, flight_rec::DR, f.d.0 as i16);
        put_i16(r, flight_rec::DC, f.d.1 as i16);
        put_u32(r, flight_rec::STATUS, table::STATUS_VERIFIED);
        put_f64(r, flight_rec::DURATION, f.duration);
        put_f64(r, flight_rec::T_END, f.t_end);
        put_u32(r, flight_rec::WINDOW_FIRST, wcount);
        put_u32(r, flight_rec::WINDOW_COUNT, f.windows.len() as u32);
        put_u32(r, flight_rec::UNION_FIRST, ccount);
        put_u32(r, flight_rec::UNION_COUNT, union.len() as u32);
        put_i16(
            r,
            flight_rec::BBOX_DR_MIN,
            union.iter().map(|c| c.0).min().unwrap_or(0),
        );
        put_i16(
            r,
            flight_rec::BBOX_DR_MAX,
            union.iter().map(|c| c.0).max().unwrap_or(0),
        );
        put_i16(
            r,
            flight_rec::BBOX_DC_MIN,
            union.iter().map(|c| c.1).min().unwrap_or(0),
        );
        put_i16(
            r,
            flight_rec::BBOX_DC_MAX,
            union.iter().map(|c| c.1).max().unwrap_or(0),
        );
        for &c in &union {
            push_cell(&mut cells, c);
        }
        ccount += union.len() as u32;
        for w in &f.windows {
            let mut rec = [0u8; window_rec::LEN];
            put_f64(&mut rec, window_rec::T0, w.t0);
            put_f64(&mut rec, window_rec::T1, w.t1);
            put_u32(&mut rec, window_rec::CELL_FIRST, ccount);
            put_u32(&mut rec, window_rec::CELL_COUNT, w.cells.len() as u32);
            wins.extend_from_slice(&rec);
            for &c in &w.cells {
                push_cell(&mut cells, c);
            }
            ccount += w.cells.len() as u32;
        }
        wcount += f.windows.len() as u32;
        max_t_end = max_t_end.max(f.t_end);
    }
    let mut h = vec![0u8; header::LEN];
    put_u32(&mut h, header::ROWS, g.rows);
    put_u32(&mut h, header::COLS, g.cols);
    put_u32(&mut h, header::FLIGHT_COUNT, flights.len() as u32);
    put_u32(&mut h, header::WINDOW_COUNT, wcount);
    put_u32(&mut h, header::CELL_COUNT, ccount);
    put_f64(&mut h, header::CELL_SIZE, g.cell_size);
    put_f64(&mut h, header::ALTITUDE, g.altitude);
    put_f64(&mut h, header::RADIUS, g.radius);
    put_f64(&mut h, header::GUARD_XY, g.guard_xy);
    put_f64(&mut h, header::GUARD_Z, g.guard_z);
    put_f64(&mut h, header::GUARD_V, g.guard_v);
    put_f64(&mut h, header::GUARD_ATT, g.guard_att);
    put_f64(&mut h, header::GUARD_PSI, g.guard_psi);
    put_f64(&mut h, header::Z_MIN, g.z_min);
    put_f64(&mut h, header::Z_MAX, g.z_max);
    put_f64(&mut h, header::SETTLE_MAX, g.settle_max);
    put_f64(&mut h, header::MAX_T_END, max_t_end);
    let secs: [&[u8]; 7] = [&h, &fl, &wins, &cells, name.as_bytes(), b"", b""];
    let mut out = vec![0u8; table::DIRECTORY_END];
    out[..8].copy_from_slice(&table::MAGIC);
    put_u32(&mut out, table::OFF_VERSION, table::FORMAT_VERSION);
    put_u32(&mut out, table::OFF_ENDIAN, table::ENDIAN_MARKER);
    put_u32(
        &mut out,
        table::OFF_SECTION_COUNT,
        table::SECTION_COUNT as u32,
    );
    for (s, bytes) in secs.iter().enumerate() {
        let off = table::align_up(out.len());
        out.resize(off, 0);
        let e = table::PREAMBLE_LEN + s * table::DIR_ENTRY_LEN;
        put_u32(&mut out, e, section::ALL[s]);
        put_u64(&mut out, e + 8, off as u64);
        put_u64(&mut out, e + 16, bytes.len() as u64);
        out.extend_from_slice(bytes);
    }
    let len = table::align_up(out.len());
    out.resize(len, 0);
    put_u64(&mut out, table::OFF_FILE_LEN, len as u64);
    let hash = content_hash(&out);
    out[table::HASH_OFFSET..table::HASH_OFFSET + table::HASH_LEN].copy_from_slice(&hash);
    out
}

fn synthetic_table(rows: u32, cols: u32) -> Vec<u8> {
    let flights: Vec<TFlight> = (0..flight_count_for(rows, cols) as usize)
        .map(|i| line_flight(displacement_at(rows, cols, i).expect("index in range")))
        .collect();
    build("bench", &geometry(rows, cols), &flights)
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
