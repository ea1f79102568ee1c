//! Test-only helpers: table building through the runtime's own encoder
//! (`writer`, feature `std`, so runtime tests need not depend on the
//! compiler), random synthetic footprints, and a slow, obviously-correct
//! reference of `En` and of the shield query.
#![allow(dead_code, clippy::too_many_arguments)]

use forshield_runtime::table::{self, Geometry};
use forshield_runtime::writer::{self, RawFlight, RawWindow};
use forshield_runtime::{CellState, FlightStatus, Reason, Verdict};
use rand::Rng;

#[derive(Clone, Debug)]
pub struct TWindow {
    pub t0: f64,
    pub t1: f64,
    /// Sorted, unique.
    pub cells: Vec<(i16, i16)>,
}

#[derive(Clone, Debug)]
pub struct TFlight {
    pub d: (i32, i32),
    pub status: u32,
    pub duration: f64,
    pub t_end: f64,
    pub windows: Vec<TWindow>,
}

pub fn geometry(rows: u32, cols: u32) -> Geometry {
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

/// Lays out a table with the runtime's encoder (any flight order).
pub fn build(
    name: &str,
    g: &Geometry,
    flights: &[TFlight],
    provenance: &[u8],
    archive: &[u8],
) -> Vec<u8> {
    let raw: Vec<RawFlight> = flights
        .iter()
        .map(|f| RawFlight {
            d: f.d,
            status: FlightStatus::from_code(f.status).unwrap(),
            duration: f.duration,
            t_end: f.t_end,
            windows: f
                .windows
                .iter()
                .map(|w| RawWindow {
                    t0: w.t0,
                    t1: w.t1,
                    cells: w.cells.clone(),
                })
                .collect(),
        })
        .collect();
    writer::encode(name, g, &raw, provenance, archive).unwrap()
}

/// A time on a coarse grid half the time (to hit epoch boundaries exactly),
/// otherwise uniform.
pub fn nice_time<R: Rng>(rng: &mut R, lo: f64, hi: f64) -> f64 {
    if rng.random_bool(0.5) {
        let a = (lo * 2.0).ceil() as i64;
        let b = (hi * 2.0).floor() as i64;
        if a <= b {
            return rng.random_range(a..=b) as f64 / 2.0;
        }
    }
    if hi > lo {
        rng.random_range(lo..=hi)
    } else {
        lo
    }
}

/// Random synthetic footprint for displacement `d`: a straight path from the
/// start cell to `d`, a blob of cells around it per window, occasionally a
/// stray cell (possibly outside any grid).
pub fn random_flight<R: Rng>(rng: &mut R, d: (i32, i32)) -> TFlight {
    let dist = ((d.0 * d.0 + d.1 * d.1) as f64).sqrt();
    let duration = nice_time(rng, 2.0 + dist, 2.5 + 1.6 * dist);
    let t_end = nice_time(rng, duration, duration + 3.0);
    let status = if rng.random_bool(0.08) {
        rng.random_range(1..=3)
    } else {
        0
    };
    let k = rng.random_range(1..=7usize);
    let mut cuts: Vec<f64> = (0..k - 1).map(|_| nice_time(rng, 0.0, t_end)).collect();
    cuts.sort_by(|a, b| a.partial_cmp(b).unwrap());
    let mut bounds = vec![0.0];
    bounds.extend(cuts);
    bounds.push(t_end);
    let mut windows = Vec::new();
    for j in 0..k {
        let (a, b) = (bounds[j], bounds[j + 1]);
        // Occasional overlap with the previous window (t0 stays sorted).
        let t0 = if j > 0 && rng.random_bool(0.2) {
            (a - 0.25).max(bounds[j - 1])
        } else {
            a
        };
        let s = ((a + b) / 2.0 / t_end.max(1e-9)).clamp(0.0, 1.0);
        let (pr, pc) = (
            (s * d.0 as f64).round() as i32,
            (s * d.1 as f64).round() as i32,
        );
        let rad = rng.random_range(0..=1);
        let mut cells = Vec::new();
        for dr in -rad..=rad {
            for dc in -rad..=rad {
                if rad == 0 || rng.random_bool(0.7) || (dr == 0 && dc == 0) {
                    cells.push(((pr + dr) as i16, (pc + dc) as i16));
                }
            }
        }
        if j == k - 1 {
            cells.push((d.0 as i16, d.1 as i16));
        }
        if rng.random_bool(0.05) {
            cells.push((rng.random_range(-6..=6), rng.random_range(-6..=6)));
        }
        cells.sort();
        cells.dedup();
        windows.push(TWindow { t0, t1: b, cells });
    }
    if status != 0 && rng.random_bool(0.3) {
        windows.clear();
    }
    TFlight {
        d,
        status,
        duration,
        t_end,
        windows,
    }
}

/// Random flights for every displacement of an `rows x cols` table.
pub fn random_flights<R: Rng>(rng: &mut R, rows: u32, cols: u32) -> Vec<TFlight> {
    let n = table::flight_count_for(rows, cols) as usize;
    (0..n)
        .map(|i| random_flight(rng, table::displacement_at(rows, cols, i).unwrap()))
        .collect()
}

// ---------------------------------------------------------------------------
// Reference (slow, literal)
// ---------------------------------------------------------------------------

pub struct RefModel {
    pub kernel: Vec<u32>,
    pub side: usize,
    pub divisor: u32,
    pub period: f64,
    pub unsafe_mask: u16,
}

/// `En`, literally as ENVIRONMENT.md states it.
pub fn ref_en(m: &RefModel, rows: usize, cols: usize, g: &[u8]) -> Vec<u8> {
    let k = (m.side / 2) as i64;
    let mut out = g.to_vec();
    for i in 0..rows as i64 {
        for j in 0..cols as i64 {
            let s = g[(i * cols as i64 + j) as usize];
            if s > 5 {
                continue;
            }
            let mut v: u64 = 0;
            for a in 0..m.side as i64 {
                for b in 0..m.side as i64 {
                    let (r, c) = (i + a - k, j + b - k);
                    let burn = if r >= 0 && c >= 0 && r < rows as i64 && c < cols as i64 {
                        let x = g[(r * cols as i64 + c) as usize];
                        if (1..=4).contains(&x) {
                            x as u64
                        } else {
                            0
                        }
                    } else {
                        0
                    };
                    v += m.kernel[(a * m.side as i64 + b) as usize] as u64 * burn;
                }
            }
            let n = v / m.divisor as u64;
            out[(i * cols as i64 + j) as usize] = if n >= 1 { n.min(4) as u8 } else { 5 };
        }
    }
    out
}

/// Epoch span per the brief's formulas, with std floor/ceil.
pub fn ref_span(phase: Option<f64>, period: f64, t0: f64, t1: f64) -> (u32, u32) {
    let w = 1e-12;
    match phase {
        Some(p) => {
            let x0 = (p + t0) / period;
            let x1 = (p + t1) / period;
            let lo = ((x0 - x0.abs() * w).ceil() - 1.0).max(0.0) as u32;
            let hi = (x1 + x1.abs() * w).floor() as u32;
            (lo, hi)
        }
        None => {
            let x0 = t0 / period;
            let x1 = t1 / period;
            let lo = ((x0 - x0.abs() * w).ceil() - 1.0).max(0.0) as u32;
            let hi = (x1 + x1.abs() * w).floor() as u32 + 1;
            (lo, hi)
        }
    }
}

/// The shield query, literally: propagate every epoch, then every window,
/// every cell, every epoch.
pub fn ref_check(
    flights: &[TFlight],
    rows: u32,
    cols: u32,
    m: &RefModel,
    grid: &[u8],
    cell: (u32, u32),
    phase: Option<f64>,
    goal: (u32, u32),
) -> Verdict {
    let d = (goal.0 as i32 - cell.0 as i32, goal.1 as i32 - cell.1 as i32);
    let idx = table::displacement_index(rows, cols, d.0, d.1).unwrap();
    let f = &flights[idx];
    assert_eq!(f.d, d);
    if f.status != 0 {
        return Verdict::Unsafe(Reason::Unverified {
            status: forshield_runtime::FlightStatus::from_code(f.status).unwrap(),
        });
    }
    let max_hi = f
        .windows
        .iter()
        .map(|w| ref_span(phase, m.period, w.t0, w.t1).1)
        .max()
        .unwrap_or(0);
    let mut epochs = vec![grid.to_vec()];
    for _ in 0..max_hi {
        let next = ref_en(m, rows as usize, cols as usize, epochs.last().unwrap());
        epochs.push(next);
    }
    for (wi, w) in f.windows.iter().enumerate() {
        let (lo, hi) = ref_span(phase, m.period, w.t0, w.t1);
        for &(dr, dc) in &w.cells {
            let (r, c) = (cell.0 as i32 + dr as i32, cell.1 as i32 + dc as i32);
            if r < 0 || c < 0 || r >= rows as i32 || c >= cols as i32 {
                return Verdict::Unsafe(Reason::Geofence { window: wi as u32 });
            }
        }
        for &(dr, dc) in &w.cells {
            let (r, c) = (
                (cell.0 as i32 + dr as i32) as u32,
                (cell.1 as i32 + dc as i32) as u32,
            );
            for e in lo..=hi {
                let code = epochs[e as usize][(r * cols + c) as usize];
                if (m.unsafe_mask >> code) & 1 != 0 {
                    return Verdict::Unsafe(Reason::Cell {
                        cell: (r, c),
                        state: CellState::from_code(code).unwrap(),
                        epoch: e,
                        window: wi as u32,
                    });
                }
            }
        }
    }
    Verdict::Safe
}

/// A random grid: mostly unlit, some fire, obstacles, water, extinguished.
pub fn random_grid<R: Rng>(rng: &mut R, n: usize) -> Vec<u8> {
    let fire_p = rng.random_range(0.0..0.3);
    let obst_p = rng.random_range(0.0..0.15);
    (0..n)
        .map(|_| {
            let x: f64 = rng.random();
            if x < fire_p {
                rng.random_range(1..=4)
            } else if x < fire_p + obst_p {
                7
            } else if x < fire_p + obst_p + 0.05 {
                8
            } else if x < fire_p + obst_p + 0.08 {
                6
            } else {
                5
            }
        })
        .collect()
}

/// A random model: side 1, 3 or 5, sparse small weights, small divisor, an
/// unsafe mask with obstacle and sometimes fire states.
pub fn random_model<R: Rng>(rng: &mut R) -> RefModel {
    let side = [1usize, 3, 3, 3, 5][rng.random_range(0..5)];
    let kernel: Vec<u32> = (0..side * side)
        .map(|_| {
            if rng.random_bool(0.4) {
                rng.random_range(1..=5)
            } else {
                0
            }
        })
        .collect();
    let divisor = rng.random_range(1..=8);
    let period = [1.0, 2.0, 2.5, 5.0, 20.0, 3.7][rng.random_range(0..6)];
    let mut unsafe_mask = 1u16 << 7;
    for code in [1u16, 2, 3, 4, 5, 6, 8] {
        let p = if code == 4 || code == 3 { 0.4 } else { 0.08 };
        if rng.random_bool(p) {
            unsafe_mask |= 1 << code;
        }
    }
    RefModel {
        kernel,
        side,
        divisor,
        period,
        unsafe_mask,
    }
}
