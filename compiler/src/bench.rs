//! `shieldc bench`: latency of the runtime's [`Shield::check`] and
//! [`Shield::safe_goals`] on one scenario's map, over random observations
//! and goals, next to the memory floor of the machine.
//!
//! How it measures (and why):
//! - `Instant::now()` costs 50–70 ns here, as much as a query, so queries are
//!   timed in batches of [`BATCH`]; each batch gives one sample, the mean
//!   per-query time of that batch. Percentiles are over those samples: they
//!   smooth single-query outliers inside a batch, so `p999` is the tail of
//!   batch means, not of single calls.
//! - The floor is a chain of random byte loads in a buffer as large as the
//!   table, each address depending on the previous byte (so it measures load
//!   latency, as the query's dependent loads do, not throughput). It is
//!   timed batch by batch interleaved with the queries (the order rotates per
//!   round), so that frequency changes and noise hit all three alike.
//! - Everything is prepared before the timed loop (observations, goals, the
//!   floor's addresses, the scratch and mask buffers): nothing is allocated
//!   while timing. Every query set is run once untimed first (warm-up, and a
//!   check that every query is accepted).
//! - Results pass through `std::hint::black_box` so that nothing is elided.

use crate::spec::Scenario;
use forshield_runtime::env::EnvModel;
use forshield_runtime::{Obs, Phase, Scratch, Shield, Table, Tank};
use hdrhistogram::Histogram;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::hint::black_box;
use std::time::Instant;

/// Queries per timed batch (one `Instant::now()` pair each).
pub const BATCH: usize = 64;
/// Share of observations whose phase is unknown.
pub const UNKNOWN_PHASE_SHARE: f64 = 0.25;

/// Percentiles of the per-query batch means, in nanoseconds.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Pcts {
    pub p50: f64,
    pub p99: f64,
    pub p999: f64,
}

/// What `shieldc bench` reports (the JSON form of `--json`).
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct BenchReport {
    /// One `check` (one goal).
    pub check_ns: Pcts,
    /// One `safe_goals` (the mask of all `rows * cols` goals).
    pub mask_ns: Pcts,
    /// One dependent random byte load in a buffer of `table_bytes`.
    pub floor_ns: Pcts,
    /// `check_ns.p50 / floor_ns.p50`.
    pub ratio_check_to_floor: f64,
    /// Timed queries per kind (a multiple of `batch`).
    pub queries: usize,
    pub table_bytes: usize,
    /// Scratch memory a query needs (`Shield::scratch_len`).
    pub scratch_bytes: usize,
    /// Queries per timed batch.
    pub batch: usize,
    /// Share of the timed `check` queries answered safe.
    pub safe_fraction: f64,
    /// Mean number of safe goals per `safe_goals` mask.
    pub mean_safe_goals: f64,
}

/// The scenario's environment model (one owner: `query::env_model`).
pub fn scenario_model(scenario: &Scenario) -> Result<EnvModel<'_>, String> {
    crate::query::env_model(scenario).map_err(|e| format!("scenario {}: {e}", scenario.name))
}

/// Checks that the scenario's grid is the table's.
pub fn check_dims(table: &Table<'_>, scenario: &Scenario) -> Result<(), String> {
    if (table.rows(), table.cols()) != (scenario.rows, scenario.cols) {
        return Err(format!(
            "table {} is for a {}x{} grid, scenario {} is {}x{}",
            table.name(),
            table.rows(),
            table.cols(),
            scenario.name,
            scenario.rows,
            scenario.cols
        ));
    }
    if scenario.map.len() != (scenario.rows * scenario.cols) as usize {
        return Err(format!(
            "scenario {}: map has the wrong length",
            scenario.name
        ));
    }
    Ok(())
}

/// [`try_run`], panicking on inputs it refuses (grid mismatch, invalid model).
pub fn run(table: &Table<'_>, scenario: &Scenario, queries: usize, seed: u64) -> BenchReport {
    try_run(table, scenario, queries, seed).unwrap_or_else(|e| panic!("bench: {e}"))
}

/// Times `queries` (rounded up to a multiple of [`BATCH`], at least one
/// batch) random `check`s, as many `safe_goals` and as many floor loads.
/// Deterministic inputs for a given `seed`.
pub fn try_run(
    table: &Table<'_>,
    scenario: &Scenario,
    queries: usize,
    seed: u64,
) -> Result<BenchReport, String> {
    check_dims(table, scenario)?;
    let model = scenario_model(scenario)?;
    let shield = Shield::new(*table, model);
    let (rows, cols) = (scenario.rows, scenario.cols);
    let rc = (rows * cols) as usize;
    let grid: &[u8] = &scenario.map;
    let period = model.period();

    let batches = queries.div_ceil(BATCH).max(1);
    let n = batches * BATCH;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let obs: Vec<Obs> = (0..n)
        .map(|_| {
            let phase = if rng.random_bool(UNKNOWN_PHASE_SHARE) {
                Phase::Unknown
            } else {
                // [0, period): random_range on a half-open float range.
                Phase::Known(rng.random_range(0.0..period))
            };
            Obs {
                cell: (rng.random_range(0..rows), rng.random_range(0..cols)),
                tank: if rng.random_bool(0.5) {
                    Tank::Empty
                } else {
                    Tank::Full
                },
                phase,
            }
        })
        .collect();
    let goals: Vec<(u32, u32)> = (0..n)
        .map(|_| (rng.random_range(0..rows), rng.random_range(0..cols)))
        .collect();

    let table_bytes = table.as_bytes().len();
    // The floor's buffer: random bytes, as large as the table (at least 2).
    let floor_len = table_bytes.max(2);
    let floor_buf: Vec<u8> = (0..floor_len).map(|_| rng.random()).collect();
    // Addresses below len - 1, so that adding the previous byte's low bit
    // stays in bounds: the dependency costs one add, no division.
    let floor_idx: Vec<usize> = (0..n).map(|_| rng.random_range(0..floor_len - 1)).collect();

    let mut scratch_buf = vec![0u8; shield.scratch_len()];
    let mut mask = vec![false; rc];

    // Warm-up, and proof that every query is accepted (the timed loop then
    // never sees an error).
    let mut safe_checks = 0usize;
    let mut safe_goals_total = 0usize;
    for (o, g) in obs.iter().zip(&goals) {
        let v = shield
            .check(
                grid,
                rows,
                cols,
                *o,
                *g,
                &mut Scratch::new(&mut scratch_buf),
            )
            .map_err(|e| format!("check {o:?} -> {g:?}: {e}"))?;
        let k = shield
            .safe_goals(
                grid,
                rows,
                cols,
                *o,
                &mut mask,
                &mut Scratch::new(&mut scratch_buf),
            )
            .map_err(|e| format!("safe_goals {o:?}: {e}"))?;
        safe_checks += v.is_safe() as usize;
        safe_goals_total += k;
    }
    black_box(floor_chain(&floor_buf, &floor_idx, 0));

    let mut h_check = new_hist();
    let mut h_mask = new_hist();
    let mut h_floor = new_hist();
    let mut sink = 0usize;
    let mut acc = 0u8;
    for b in 0..batches {
        let range = b * BATCH..(b + 1) * BATCH;
        for k in 0..3 {
            match (b + k) % 3 {
                0 => {
                    let t = Instant::now();
                    for i in range.clone() {
                        let v = shield.check(
                            black_box(grid),
                            rows,
                            cols,
                            black_box(obs[i]),
                            black_box(goals[i]),
                            &mut Scratch::new(&mut scratch_buf),
                        );
                        sink += matches!(black_box(v), Ok(v) if v.is_safe()) as usize;
                    }
                    record(&mut h_check, t.elapsed().as_nanos(), BATCH);
                }
                1 => {
                    let t = Instant::now();
                    for i in range.clone() {
                        let k = shield.safe_goals(
                            black_box(grid),
                            rows,
                            cols,
                            black_box(obs[i]),
                            &mut mask,
                            &mut Scratch::new(&mut scratch_buf),
                        );
                        sink += black_box(k).unwrap_or(0);
                    }
                    record(&mut h_mask, t.elapsed().as_nanos(), BATCH);
                }
                _ => {
                    let t = Instant::now();
                    acc = floor_chain(&floor_buf, &floor_idx[range.clone()], acc);
                    record(&mut h_floor, t.elapsed().as_nanos(), BATCH);
                }
            }
        }
    }
    black_box((sink, acc));

    let check_ns = pcts(&h_check);
    let floor_ns = pcts(&h_floor);
    Ok(BenchReport {
        check_ns,
        mask_ns: pcts(&h_mask),
        floor_ns,
        ratio_check_to_floor: if floor_ns.p50 > 0.0 {
            check_ns.p50 / floor_ns.p50
        } else {
            f64::INFINITY
        },
        queries: n,
        table_bytes,
        scratch_bytes: shield.scratch_len(),
        batch: BATCH,
        safe_fraction: safe_checks as f64 / n as f64,
        mean_safe_goals: safe_goals_total as f64 / n as f64,
    })
}

/// Dependent random loads: each address is `idx[i]` plus the low bit of the
/// previous byte. `idx[i] < buf.len() - 1`.
#[inline(never)]
fn floor_chain(buf: &[u8], idx: &[usize], mut acc: u8) -> u8 {
    for &i in idx {
        acc = black_box(buf[i + (acc & 1) as usize]);
    }
    acc
}

/// Histogram of picoseconds, 1 ps to 100 s, 3 significant digits (fixed
/// bounds: `saturating_record` never resizes, so an auto-resizing histogram
/// would clamp at its initial 2 ns).
fn new_hist() -> Histogram<u64> {
    Histogram::<u64>::new_with_bounds(1, 100_000_000_000_000, 3).expect("valid histogram bounds")
}

/// Records one batch's per-query mean, in picoseconds.
fn record(h: &mut Histogram<u64>, batch_ns: u128, batch: usize) {
    let ps = (batch_ns.saturating_mul(1000) / batch as u128).clamp(1, u64::MAX as u128) as u64;
    h.saturating_record(ps);
}

fn pcts(h: &Histogram<u64>) -> Pcts {
    let at = |q: f64| h.value_at_quantile(q) as f64 / 1000.0;
    Pcts {
        p50: at(0.5),
        p99: at(0.99),
        p999: at(0.999),
    }
}

/// The human form of a report.
pub fn format_report(r: &BenchReport) -> String {
    let row = |name: &str, p: &Pcts| {
        format!(
            "{name:<22} p50 {:>10.1} ns   p99 {:>10.1} ns   p99.9 {:>10.1} ns\n",
            p.p50, p.p99, p.p999
        )
    };
    let mut s = String::new();
    s.push_str(&format!(
        "{} queries per kind, timed in batches of {} (percentiles of per-query batch means)\n",
        r.queries, r.batch
    ));
    s.push_str(&row("check (one goal)", &r.check_ns));
    s.push_str(&row("safe_goals (mask)", &r.mask_ns));
    s.push_str(&row("floor (random load)", &r.floor_ns));
    s.push_str(&format!(
        "check / floor (p50)    {:.1}x\n",
        r.ratio_check_to_floor
    ));
    s.push_str(&format!(
        "table {} bytes, scratch {} bytes; {:.1}% of checks safe, {:.1} safe goals per mask\n",
        r.table_bytes,
        r.scratch_bytes,
        100.0 * r.safe_fraction,
        r.mean_safe_goals
    ));
    s
}
