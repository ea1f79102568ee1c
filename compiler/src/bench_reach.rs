//! `shieldc bench-reach`: speed and tightness of the reach engine.
//!
//! Speed: wall time of computing every tube and footprint of a spec, over
//! several runs (median and max), plus per-tube time and step counts.
//! Tightness: for each displacement, the tube's largest x/y half-width about
//! the reference divided by the largest x/y deviation from the reference seen
//! in simulated samples (corners plus uniform random states of the guard).

use crate::compile::{self, CompileConfig};
use crate::model;
use crate::spec::ShieldSpec;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use std::time::Instant;

#[derive(Clone, Debug, serde::Serialize)]
pub struct FlightBench {
    pub d: [i32; 2],
    pub verified: bool,
    pub steps: usize,
    pub micros: f64,
    pub tube_half_width_xy: f64,
    pub sample_deviation_xy: Option<f64>,
    pub ratio: Option<f64>,
}

#[derive(Clone, Debug, serde::Serialize)]
pub struct ReachBench {
    pub spec: String,
    /// Flights of the whole spec; `flights` is how many were timed.
    pub total_flights: usize,
    pub flights: usize,
    pub verified: usize,
    pub threads: usize,
    pub runs: usize,
    /// Reach computations per build: one per mirror class with `symmetry`.
    pub tubes_computed: usize,
    pub wall_seconds: Vec<f64>,
    pub median_seconds: f64,
    pub max_seconds: f64,
    /// The same builds with the mirror symmetry off, interleaved run by run
    /// with the timed ones (same machine state): what the symmetry saves.
    pub wall_seconds_no_symmetry: Vec<f64>,
    pub median_seconds_no_symmetry: f64,
    /// Time to compute the shared opening of subdivided flights, if the
    /// per-flight timings used one (they exclude it).
    pub opening_seconds: Option<f64>,
    pub per_flight: Vec<FlightBench>,
}

fn sample_deviation(spec: &ShieldSpec, d: [i32; 2], t_end: f64, samples: usize, seed: u64) -> f64 {
    let prob = compile::flight_problem(spec, d);
    let g = prob.guard;
    let alt = spec.grid.altitude;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let starts: Vec<[f64; 9]> = (0..samples)
        .map(|k| compile::guard_sample(&g, alt, k, &mut rng))
        .collect();
    starts
        .par_iter()
        .map(|x0| {
            let mut m: f64 = 0.0;
            let n = (t_end / 2e-3).ceil() as usize;
            model::simulate(&prob.params, &prob.leg, *x0, 0.0, t_end, n, |t, x| {
                let r = model::reference(&prob.params, &prob.leg, t);
                m = m.max((x[0] - r.pos[0]).abs()).max((x[1] - r.pos[1]).abs());
            });
            m
        })
        .reduce(|| 0.0, f64::max)
}

/// `subset`: time only this many displacements (a deterministic sample,
/// always including the longest flight) instead of the whole spec, and skip
/// the whole-spec wall-clock runs — for grids too large to build in a
/// benchmark session (the report then extrapolates).
pub fn run(
    spec: &ShieldSpec,
    cfg: &CompileConfig,
    runs: usize,
    tightness_samples: Option<usize>,
    subset: Option<usize>,
) -> ReachBench {
    let all = compile::displacements(spec.grid.rows, spec.grid.cols);
    let total_flights = all.len();
    let chosen: Vec<[i32; 2]> = match subset {
        Some(n) if n < all.len() => {
            let mut rng = ChaCha8Rng::seed_from_u64(12345);
            let mut v = all.clone();
            // Fisher–Yates with the seeded generator; deterministic.
            for i in (1..v.len()).rev() {
                let j = rand::Rng::random_range(&mut rng, 0..=i);
                v.swap(i, j);
            }
            let far = [spec.grid.rows as i32 - 1, spec.grid.cols as i32 - 1];
            let mut pick: Vec<[i32; 2]> = vec![far];
            pick.extend(
                v.into_iter()
                    .filter(|d| *d != far)
                    .take(n.saturating_sub(1)),
            );
            pick
        }
        _ => all,
    };
    let mut wall = Vec::new();
    let mut wall_plain = Vec::new();
    let plain = CompileConfig {
        symmetry: false,
        ..*cfg
    };
    let time = |c: &CompileConfig| {
        let t0 = Instant::now();
        let f = compile::compile_flights(spec, c, &|| {});
        std::hint::black_box(&f);
        t0.elapsed().as_secs_f64()
    };
    for _ in 0..if subset.is_some() { 0 } else { runs.max(1) } {
        wall.push(time(cfg));
        if cfg.symmetry {
            wall_plain.push(time(&plain));
        }
    }
    let median = |w: &[f64]| {
        let mut v = w.to_vec();
        v.sort_by(|a, b| a.total_cmp(b));
        v.get(v.len() / 2).copied().unwrap_or(f64::NAN)
    };
    let mut sorted = wall.clone();
    sorted.sort_by(|a, b| a.total_cmp(b));
    let tubes_computed = if cfg.symmetry {
        (spec.grid.rows * spec.grid.cols) as usize
    } else {
        total_flights
    };
    // Per-flight, single-threaded timings (one pass), from the shared
    // opening as in a build (timed on its own).
    let t0 = Instant::now();
    let opening = compile::opening_for(spec, cfg);
    let opening_seconds = opening.as_ref().map(|_| t0.elapsed().as_secs_f64());
    let per_flight: Vec<FlightBench> = chosen
        .into_iter()
        .map(|d| {
            let prob = compile::flight_problem(spec, d);
            let t0 = Instant::now();
            let tube = compile::tube_with_opening(&prob, cfg, opening.as_ref());
            let micros = t0.elapsed().as_secs_f64() * 1e6;
            let dev = tightness_samples
                .map(|n| sample_deviation(spec, d, tube.t_end, n, 7 + (d[0] * 131 + d[1]) as u64));
            FlightBench {
                d,
                verified: tube.status == crate::flight::Status::Verified,
                steps: tube.steps.len(),
                micros,
                tube_half_width_xy: tube.max_half_width_xy,
                sample_deviation_xy: dev,
                ratio: dev.map(|s| tube.max_half_width_xy / s),
            }
        })
        .collect();
    ReachBench {
        spec: spec.name.clone(),
        total_flights,
        flights: per_flight.len(),
        verified: per_flight.iter().filter(|f| f.verified).count(),
        threads: rayon::current_num_threads(),
        runs: wall.len(),
        tubes_computed,
        median_seconds: median(&wall),
        max_seconds: sorted.last().copied().unwrap_or(f64::NAN),
        wall_seconds: wall,
        median_seconds_no_symmetry: median(&wall_plain),
        wall_seconds_no_symmetry: wall_plain,
        opening_seconds,
        per_flight,
    }
}

pub fn format(b: &ReachBench) -> String {
    use std::fmt::Write;
    let mut s = String::new();
    if b.runs > 0 {
        let _ = writeln!(
            s,
            "{}: {} flights ({} verified) from {} reach computations, {} threads, {} runs: median {:.3} s, max {:.3} s",
            b.spec,
            b.flights,
            b.verified,
            b.tubes_computed,
            b.threads,
            b.runs,
            b.median_seconds,
            b.max_seconds
        );
        if !b.wall_seconds_no_symmetry.is_empty() {
            let _ = writeln!(
                s,
                "  same runs without the mirror symmetry ({} reach computations): median {:.3} s",
                b.total_flights, b.median_seconds_no_symmetry
            );
        }
    } else {
        let us: f64 = b.per_flight.iter().map(|f| f.micros).sum();
        let est = us / b.flights.max(1) as f64 * b.total_flights as f64 / 1e6;
        let _ = writeln!(
            s,
            "{}: sample of {} of {} flights ({} verified); extrapolated: {:.0} s CPU, ~{:.0} s wall on {} threads",
            b.spec,
            b.flights,
            b.total_flights,
            b.verified,
            est,
            est / b.threads.max(1) as f64,
            b.threads
        );
    }
    if let Some(t) = b.opening_seconds {
        let _ = writeln!(s, "shared opening (`opening`, once per build): {t:.3} s");
    }
    let steps: usize = b.per_flight.iter().map(|f| f.steps).sum();
    let us: f64 = b.per_flight.iter().map(|f| f.micros).sum();
    let _ = writeln!(
        s,
        "per tube (1 thread): mean {:.0} µs, {} steps total, {:.1} µs/step",
        us / b.flights as f64,
        steps,
        us / steps.max(1) as f64
    );
    let ratios: Vec<f64> = b.per_flight.iter().filter_map(|f| f.ratio).collect();
    if !ratios.is_empty() {
        let mut r = ratios.clone();
        r.sort_by(|a, b| a.partial_cmp(b).unwrap());
        let _ = writeln!(
            s,
            "tightness (tube half-width / sampled deviation, x/y): min {:.3}, median {:.3}, max {:.3}",
            r[0],
            r[r.len() / 2],
            r[r.len() - 1]
        );
    }
    s
}
