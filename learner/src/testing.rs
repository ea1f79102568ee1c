//! Test support: small worlds built in memory, with a *synthetic* table
//! (footprints of the reference path grown by a margin; not a proof) so that
//! tests on arbitrary small grids do not need the reach engine. Real runs
//! use compiled tables.

use shieldc::flight::{Flight, Status, Window};
use shieldc::model::{reference, Leg};
use shieldc::spec::{DroneSpec, FireSpec, GridSpec, GuardSpec, SafetySpec, Scenario, ShieldSpec};

use crate::world::{spec_geometry, World};

/// A shield spec for an `rows x cols` grid with MODEL.md's drone and a
/// small guard.
pub fn spec(rows: u32, cols: u32) -> ShieldSpec {
    ShieldSpec {
        name: format!("synthetic{rows}x{cols}"),
        grid: GridSpec {
            rows,
            cols,
            cell_size: 10.0,
            altitude: 10.0,
        },
        drone: DroneSpec::default(),
        guard: GuardSpec {
            xy: 0.05,
            z: 0.025,
            v: 0.025,
            att: 0.005,
            psi: 0.005,
        },
        safety: SafetySpec {
            z_min: 5.0,
            z_max: 15.0,
            settle_max: 10.0,
        },
    }
}

/// Table bytes whose windows (0.25 s) cover the reference path's disc grown
/// by `margin` metres, ending 0.5 s after `T(d)`.
pub fn synthetic_table(spec: &ShieldSpec, margin: f64) -> Vec<u8> {
    let p = shieldc::compile::params(spec);
    let l = spec.grid.cell_size;
    let z = spec.grid.altitude;
    let reach = spec.drone.radius + margin;
    let mut flights = Vec::new();
    for d in shieldc::compile::displacements(spec.grid.rows, spec.grid.cols) {
        let leg = Leg::new(&p, [0.0, 0.0, z], [d[1] as f64 * l, d[0] as f64 * l, z]);
        let t_end = leg.duration + 0.5;
        let mut windows = Vec::new();
        let mut t0 = 0.0;
        while t0 < t_end {
            let t1 = (t0 + 0.25f64).min(t_end);
            let mut cells = Vec::new();
            for k in 0..=10 {
                let t = t0 + (t1 - t0) * k as f64 / 10.0;
                let pos = reference(&p, &leg, t).pos;
                // Relative to the start cell's centre; sample spacing is
                // well under 0.1 m, covered by one extra 0.1 m of reach.
                let (x, y) = (pos[0] + 0.5 * l, pos[1] + 0.5 * l);
                let rr = reach + 0.1;
                let c0 = ((x - rr) / l).floor() as i32;
                let c1 = ((x + rr) / l).floor() as i32;
                let r0 = ((y - rr) / l).floor() as i32;
                let r1 = ((y + rr) / l).floor() as i32;
                for r in r0..=r1 {
                    for c in c0..=c1 {
                        let (xl, yl) = (c as f64 * l, r as f64 * l);
                        let dx = (xl - x).max(0.0).max(x - (xl + l));
                        let dy = (yl - y).max(0.0).max(y - (yl + l));
                        if dx * dx + dy * dy <= rr * rr && !cells.contains(&[r, c]) {
                            cells.push([r, c]);
                        }
                    }
                }
            }
            cells.sort();
            windows.push(Window { t0, t1, cells });
            t0 = t1;
        }
        flights.push(Flight {
            d,
            duration: leg.duration,
            status: Status::Verified,
            t_end,
            steps: Vec::new(),
            windows,
        });
    }
    shieldc::table::encode(
        &spec.name,
        &spec_geometry(spec),
        &flights,
        b"synthetic",
        b"",
    )
}

/// A scenario on a synthetic grid: `map` rows top first, `kernel` square.
pub fn scenario(
    map: &[&str],
    kernel: &[&[u32]],
    divisor: u32,
    period: f64,
    unsafe_states: &[&str],
    start: (u32, u32),
) -> Scenario {
    let (rows, cols, cells) = shieldc::spec::parse_map_rows(map).expect("valid map");
    let side = kernel.len() as u32;
    let mut unsafe_codes: Vec<u8> = unsafe_states
        .iter()
        .map(|n| shieldc::spec::unsafe_state_code(n).expect("state name"))
        .collect();
    unsafe_codes.push(7);
    unsafe_codes.sort();
    unsafe_codes.dedup();
    Scenario {
        name: "test".into(),
        shield_path: "synthetic.toml".into(),
        shield: spec(rows, cols),
        start: [start.0, start.1],
        map: cells,
        rows,
        cols,
        fire: FireSpec {
            period,
            kernel: kernel.iter().flat_map(|r| r.iter().copied()).collect(),
            side,
            divisor,
            unsafe_states: unsafe_codes,
        },
    }
}

/// A world on a synthetic table (margin 0.3 m).
pub fn world(
    map: &[&str],
    kernel: &[&[u32]],
    divisor: u32,
    period: f64,
    unsafe_states: &[&str],
    start: (u32, u32),
) -> World {
    let sc = scenario(map, kernel, divisor, period, unsafe_states, start);
    let bytes = synthetic_table(&sc.shield, 0.3);
    World::new(&sc, bytes).expect("synthetic world")
}

/// The identity kernel (static fire).
pub const STATIC: &[&[u32]] = &[&[0, 0, 0], &[0, 1, 0], &[0, 0, 0]];
/// Fire spreading rightward from FIRE4 (SCENARIOS.md, scenario 2).
pub const RIGHTWARD: &[&[u32]] = &[&[0, 0, 0], &[1, 4, 0], &[0, 0, 0]];
