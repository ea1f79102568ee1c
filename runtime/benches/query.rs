//! Latency of `check` and `safe_goals` on synthetic line-footprint tables
//! (one window per 0.1 s, as an unmerged reach engine would emit), with the
//! thesis's scenario 1 and 2 maps on 4x4 and random maps on 32x32.
//! `cargo bench -p forshield-runtime --bench query`. Plain `Instant` timing
//! over batches (p50/p99 of per-call means), so the runtime keeps no
//! benchmark dependency.

#[path = "../tests/common/mod.rs"]
mod common;

use std::hint::black_box;
use std::time::Instant;

use common::{TFlight, TWindow};
use forshield_runtime::table::{displacement_at, flight_count_for};
use forshield_runtime::{shield, EnvModel, Obs, Phase, Scratch, Shield, Table, Tank};
use rand::{Rng, SeedableRng};

/// Line footprint: position interpolated along the septic-like profile, the
/// disc's cells (radius 0.05 cell) per 0.1 s window.
fn flight(d: (i32, i32)) -> TFlight {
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
    let mut windows = Vec::new();
    for k in 0..n {
        let (t0, t1) = (k as f64 * 0.1, (k + 1) as f64 * 0.1);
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
        status: 0,
        duration,
        t_end,
        windows,
    }
}

fn table_bytes(rows: u32, cols: u32) -> Vec<u8> {
    let flights: Vec<TFlight> = (0..flight_count_for(rows, cols) as usize)
        .map(|i| flight(displacement_at(rows, cols, i).unwrap()))
        .collect();
    common::build("bench", &common::geometry(rows, cols), &flights, b"", b"")
}

fn percentiles(mut v: Vec<f64>) -> (f64, f64) {
    v.sort_by(f64::total_cmp);
    (v[v.len() / 2], v[v.len() * 99 / 100])
}

fn bench(label: &str, rows: u32, cols: u32, grid: &[u8], kernel: &[u32], divisor: u32) {
    let bytes = table_bytes(rows, cols);
    let table = Table::from_bytes_verified(&bytes).unwrap();
    let model = EnvModel::new(kernel, 3, divisor, 20.0, 1 << 7).unwrap();
    let shield = Shield::new(table, model);
    let mut buf = vec![0u8; shield.scratch_len()];
    let mut mask = vec![false; (rows * cols) as usize];
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    let queries: Vec<(Obs, (u32, u32))> = (0..4096)
        .map(|_| {
            let phase = if rng.random_bool(0.5) {
                Phase::Unknown
            } else {
                Phase::Known(rng.random_range(0.0..20.0))
            };
            let obs = Obs {
                cell: (rng.random_range(0..rows), rng.random_range(0..cols)),
                tank: Tank::Empty,
                phase,
            };
            (obs, (rng.random_range(0..rows), rng.random_range(0..cols)))
        })
        .collect();
    let batch = 64;
    let mut check_ns = Vec::new();
    let mut mask_ns = Vec::new();
    let mut safe = 0usize;
    for _round in 0..20 {
        for chunk in queries.chunks(batch) {
            let start = Instant::now();
            for &(obs, goal) in chunk {
                let v = shield::check(
                    &table,
                    &model,
                    black_box(grid),
                    rows,
                    cols,
                    obs,
                    goal,
                    &mut Scratch::new(&mut buf),
                )
                .unwrap();
                safe += v.is_safe() as usize;
            }
            check_ns.push(start.elapsed().as_nanos() as f64 / chunk.len() as f64);
            let start = Instant::now();
            for &(obs, _) in chunk {
                safe += shield
                    .safe_goals(
                        black_box(grid),
                        rows,
                        cols,
                        obs,
                        &mut mask,
                        &mut Scratch::new(&mut buf),
                    )
                    .unwrap();
            }
            mask_ns.push(start.elapsed().as_nanos() as f64 / chunk.len() as f64);
        }
    }
    let (c50, c99) = percentiles(check_ns);
    let (m50, m99) = percentiles(mask_ns);
    println!(
        "{label:28} check p50 {c50:8.1} ns p99 {c99:8.1} ns | safe_goals({}) p50 {m50:9.1} ns p99 {m99:9.1} ns  [{} windows, {safe} safe]",
        rows * cols,
        table.window_count()
    );
}

fn main() {
    let mut g = vec![0u8; 16];
    for (i, r) in [". . . W", ". . # .", ". . . .", "4 . . ."]
        .iter()
        .enumerate()
    {
        forshield_runtime::env::parse_map_row(r, &mut g[i * 4..i * 4 + 4]).unwrap();
    }
    bench(
        "4x4 scenario1 (static)",
        4,
        4,
        &g,
        &[0, 0, 0, 0, 1, 0, 0, 0, 0],
        1,
    );
    bench(
        "4x4 scenario2 (spreading)",
        4,
        4,
        &g,
        &[0, 0, 0, 1, 4, 0, 0, 0, 0],
        4,
    );
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    let g32: Vec<u8> = (0..1024)
        .map(|_| match rng.random_range(0..100) {
            0..=2 => 7,
            3..=4 => rng.random_range(1..=4),
            5 => 8,
            _ => 5,
        })
        .collect();
    bench(
        "32x32 random (static)",
        32,
        32,
        &g32,
        &[0, 0, 0, 0, 1, 0, 0, 0, 0],
        1,
    );
    bench(
        "32x32 random (spreading)",
        32,
        32,
        &g32,
        &[0, 1, 0, 1, 4, 0, 0, 0, 0],
        4,
    );
}
