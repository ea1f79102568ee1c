//! Soundness of the tubes and footprints against sampled flights.
//!
//! For several displacements of the shipped 4×4 spec, sample the whole guard
//! box (all 512 corners plus uniform random states), simulate each flight with
//! an integrator written here (classical RK4, h = 1e-3, sharing no code with
//! the enclosure beyond the pinned vector field, which the golden tests check
//! independently), and require that every simulated state at every step lies
//! in the tube step that covers that instant, that every cell the disc
//! actually overlaps is listed in the footprint window covering that instant,
//! and that the final state lies in `Grd(d)` at `t*`.

#![allow(clippy::needless_range_loop)] // parallel arrays indexed by state component

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use shieldc::compile::{compile_flight, flight_problem, guard_half_widths, CompileConfig};
use shieldc::flight::Flight;
use shieldc::model::{self, Leg, Params};
use shieldc::spec::{load_spec, ShieldSpec};
use std::path::Path;

fn spec() -> ShieldSpec {
    load_spec(&Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/grid4x4.toml")).unwrap()
}

/// RK4, independent of `model::simulate`.
fn rk4_step(p: &Params, leg: &Leg, t: f64, x: &[f64; 9], h: f64) -> [f64; 9] {
    let f = |t: f64, x: &[f64; 9]| model::rhs(p, leg, t, x);
    let add = |x: &[f64; 9], k: &[f64; 9], s: f64| -> [f64; 9] {
        core::array::from_fn(|i| x[i] + s * k[i])
    };
    let k1 = f(t, x);
    let k2 = f(t + h / 2.0, &add(x, &k1, h / 2.0));
    let k3 = f(t + h / 2.0, &add(x, &k2, h / 2.0));
    let k4 = f(t + h, &add(x, &k3, h));
    core::array::from_fn(|i| x[i] + h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]))
}

/// Cells the closed disc of radius `r` around `(x, y)` (relative to the start
/// cell's centre) overlaps, computed exactly (no slack), for comparison.
fn disc_cells(l: f64, r: f64, x: f64, y: f64) -> Vec<[i32; 2]> {
    let mut out = vec![];
    let c0 = ((x - r) / l + 0.5).floor() as i32;
    let c1 = ((x + r) / l + 0.5).floor() as i32;
    let r0 = ((y - r) / l + 0.5).floor() as i32;
    let r1 = ((y + r) / l + 0.5).floor() as i32;
    for dr in r0..=r1 {
        for dc in c0..=c1 {
            let (cx0, cx1) = ((dc as f64 - 0.5) * l, (dc as f64 + 0.5) * l);
            let (cy0, cy1) = ((dr as f64 - 0.5) * l, (dr as f64 + 0.5) * l);
            let gx = (cx0 - x).max(x - cx1).max(0.0);
            let gy = (cy0 - y).max(y - cy1).max(0.0);
            if gx * gx + gy * gy < r * r {
                out.push([dr, dc]);
            }
        }
    }
    out
}

fn samples(guard: &[f64; 9], alt: f64, n_random: usize, seed: u64) -> Vec<[f64; 9]> {
    let centre = [0.0, 0.0, alt, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0];
    let mut out = Vec::new();
    for mask in 0..512u32 {
        out.push(core::array::from_fn(|i| {
            let s = if mask >> i & 1 == 1 { 1.0 } else { -1.0 };
            centre[i] + s * guard[i]
        }));
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    for _ in 0..n_random {
        out.push(core::array::from_fn(|i| {
            centre[i] + guard[i] * rng.random_range(-1.0..=1.0)
        }));
    }
    out
}

/// Simulates one sample and checks it against the flight; returns the
/// largest x/y deviation from the reference seen (for the tightness report).
fn check_sample(spec: &ShieldSpec, flight: &Flight, x0: [f64; 9]) -> Result<f64, String> {
    let prob = flight_problem(spec, flight.d);
    let (p, leg) = (prob.params, prob.leg);
    let h = 1e-3;
    let n = (flight.t_end / h).ceil() as usize;
    let hh = flight.t_end / n as f64;
    let mut x = x0;
    let mut step_i = 0;
    let mut win_i = 0;
    let mut max_dev: f64 = 0.0;
    let (l, r) = (spec.grid.cell_size, spec.drone.radius);
    for k in 0..=n {
        let t = if k == n { flight.t_end } else { k as f64 * hh };
        while step_i + 1 < flight.steps.len() && flight.steps[step_i].t1 < t {
            step_i += 1;
        }
        let st = &flight.steps[step_i];
        if !(st.t0 <= t && t <= st.t1) {
            return Err(format!("no tube step covers t={t}"));
        }
        for i in 0..9 {
            // The simulation's own rounding after k RK4 steps, as in
            // `shieldc verify` (`k ε (|x| + 1)`, at most ~1e-11 here).
            let e = k as f64 * f64::EPSILON * (x[i].abs() + 1.0);
            if !(st.lo[i] - e <= x[i] && x[i] <= st.hi[i] + e) {
                return Err(format!(
                    "d={:?} t={t:.4}: x[{i}]={} outside [{}, {}] (x0={x0:?})",
                    flight.d, x[i], st.lo[i], st.hi[i]
                ));
            }
        }
        while win_i + 1 < flight.windows.len() && flight.windows[win_i].t1 < t {
            win_i += 1;
        }
        let w = &flight.windows[win_i];
        for c in disc_cells(l, r, x[0], x[1]) {
            if !w.cells.contains(&c) {
                return Err(format!(
                    "d={:?} t={t:.4}: disc overlaps {c:?}, not in window {:?}",
                    flight.d, w.cells
                ));
            }
        }
        let rf = model::reference(&p, &leg, t);
        max_dev = max_dev
            .max((x[0] - rf.pos[0]).abs())
            .max((x[1] - rf.pos[1]).abs());
        if k < n {
            x = rk4_step(&p, &leg, t, &x, hh);
        }
    }
    // Final state inside Grd(d): the goal centre state ± guard.
    let g = guard_half_widths(spec);
    let goal = [
        leg.r1[0], leg.r1[1], leg.r1[2], 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
    ];
    for i in 0..9 {
        if (x[i] - goal[i]).abs() > g[i] {
            return Err(format!(
                "d={:?}: final x[{i}]={} not in Grd(d)",
                flight.d, x[i]
            ));
        }
    }
    Ok(max_dev)
}

#[test]
fn tubes_and_footprints_contain_sampled_flights() {
    let spec = spec();
    let cfg = CompileConfig::default();
    let guard = guard_half_widths(&spec);
    let ds = [[0, 0], [0, 1], [1, 1], [3, 3], [-3, 2], [2, -1], [-1, -3]];
    for (k, d) in ds.iter().enumerate() {
        let flight = compile_flight(&spec, &cfg, *d);
        assert!(
            flight.verified(),
            "flight {d:?} not verified: {:?}",
            flight.status
        );
        assert!(flight.t_end >= flight.duration);
        // Steps and windows cover [0, t_end] without gaps.
        assert_eq!(flight.steps[0].t0, 0.0);
        for w in flight.steps.windows(2) {
            assert_eq!(w[0].t1, w[1].t0);
        }
        assert_eq!(flight.steps.last().unwrap().t1, flight.t_end);
        assert_eq!(flight.windows.last().unwrap().t1, flight.t_end);
        let xs = samples(&guard, spec.grid.altitude, 600, 1000 + k as u64);
        assert!(xs.len() >= 1000);
        let results: Vec<Result<f64, String>> = xs
            .par_iter()
            .map(|x0| check_sample(&spec, &flight, *x0))
            .collect();
        for r in &results {
            if let Err(e) = r {
                panic!("{e}");
            }
        }
    }
}

#[test]
fn unverifiable_guard_fails_closed() {
    // The MODEL.md guard is beyond the engine: the flight must be reported
    // unverified (never "verified" by accident).
    let spec = load_spec(
        &Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/grid4x4-thesis-guard.toml"),
    )
    .unwrap();
    let flight = compile_flight(&spec, &CompileConfig::default(), [0, 1]);
    assert!(!flight.verified());
}

#[test]
fn mirrored_tubes_match_direct_computations() {
    // The mirror theorem (`shieldc::symmetry`) applied to the engine: the
    // tube of a mirrored displacement computed directly is, up to rounding
    // asymmetries of the interval library, the mirror image the compiler
    // ships. A broken mirror map (a wrong component, a lost sign) differs by
    // the tube's whole extent.
    let spec = spec();
    let with = CompileConfig::default();
    let without = CompileConfig {
        symmetry: false,
        ..with
    };
    for d in [[-3, 2], [2, -1], [-1, -3], [0, -2], [-2, 0]] {
        let a = compile_flight(&spec, &with, d);
        let b = compile_flight(&spec, &without, d);
        assert_eq!(a.status, b.status, "{d:?}");
        assert_eq!(a.t_end, b.t_end, "{d:?}");
        assert_eq!(a.steps.len(), b.steps.len(), "{d:?}");
        for (s, t) in a.steps.iter().zip(&b.steps) {
            assert_eq!((s.t0, s.t1), (t.t0, t.t1));
            for i in 0..9 {
                let tol = 1e-9 * (1.0 + s.hi[i].abs().max(s.lo[i].abs()));
                assert!(
                    (s.lo[i] - t.lo[i]).abs() <= tol && (s.hi[i] - t.hi[i]).abs() <= tol,
                    "{d:?} at t = {}: component {i}: [{}, {}] vs [{}, {}]",
                    s.t0,
                    s.lo[i],
                    s.hi[i],
                    t.lo[i],
                    t.hi[i]
                );
            }
        }
        assert_eq!(a.windows, b.windows, "{d:?}");
    }
}
