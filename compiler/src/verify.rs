//! `shieldc verify`: Monte Carlo check of a table's tubes against simulated
//! flights, using the tube archive and the footprint as stored in the file.
//! Sampling is evidence, not proof; the proof is the reach engine. This
//! catches a table that does not match the model (wrong spec, corrupted
//! archive, an engine bug).
//!
//! The simulation rounds too: RK4 updates the absolute state once per
//! step, each time with an error of about an ulp of it, so after `n` steps
//! a sampled state is only known to about `n ε (|x| + 1)`. Late in a long
//! flight the tube can be narrower than that (the loop has contracted the
//! set to nearly a point): on a 150 m leg at 81.8 s the tube's `z` is 10 m
//! ± 1e-13 m, while the sampled `z` is off by 4.2e-13 m, 8.5e-13 m,
//! 1.7e-12 m and 3.5e-12 m with 1, 2, 4 and 8 times as many steps —
//! growing with the step count, so rounding, not the tube. A sample is
//! therefore compared with the box grown by [`rounding_allowance`] (about
//! 1e-10 m there; the boxes are 1e-3–1 m wide while anything moves), and
//! the samples that needed it are counted and reported.

use crate::archive::ArchivedBox;
use crate::model::{self, Leg, Params};
use crate::provenance::Provenance;
use forshield_runtime::table::Table;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

#[derive(Clone, Debug, serde::Serialize)]
pub struct VerifyReport {
    pub flights_checked: usize,
    pub samples: usize,
    pub states_checked: u64,
    pub violations: Vec<String>,
    /// Sampled flights that left a box by no more than the simulation's
    /// own rounding ([`rounding_allowance`]), and the largest such excess.
    pub within_rounding: u64,
    pub largest_rounding_excess: f64,
}

/// What `n` RK4 steps may have rounded a state component `x` by: `n ε
/// (|x| + 1)` (module doc).
pub fn rounding_allowance(n: usize, x: f64) -> f64 {
    n as f64 * f64::EPSILON * (x.abs() + 1.0)
}

/// Checks every verified flight with `samples` random initial states of
/// `Grd(origin)` (the 512 corners are added when `samples >= 512`).
pub fn run(
    table: &Table<'_>,
    prov: &Provenance,
    archive: &[Vec<ArchivedBox>],
    samples: usize,
    seed: u64,
) -> VerifyReport {
    let spec = &prov.spec;
    let p = crate::compile::params(spec);
    let g = crate::compile::guard_half_widths(spec);
    let alt = spec.grid.altitude;
    let l = spec.grid.cell_size;
    let flights: Vec<_> = table
        .flights()
        .enumerate()
        .filter(|(_, f)| f.verified())
        .collect();
    let results: Vec<(u64, Vec<String>, u64, f64)> = flights
        .par_iter()
        .map(|(i, f)| {
            let (dr, dc) = f.d();
            let leg = Leg::new(&p, [0.0, 0.0, alt], [dc as f64 * l, dr as f64 * l, alt]);
            let boxes = &archive[*i];
            let mut rng =
                ChaCha8Rng::seed_from_u64(seed ^ (*i as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15));
            let mut states = 0u64;
            let mut bad = Vec::new();
            let (mut near, mut excess) = (0u64, 0.0f64);
            for k in 0..samples {
                // Corners only when there are enough samples to take them all.
                let kk = if samples >= 512 { k } else { 512 + k };
                let x0 = crate::compile::guard_sample(&g, alt, kk, &mut rng);
                let (n, e, ex) = check_one(&p, &leg, f, boxes, x0, &g, spec.drone.radius, l);
                states += n;
                if ex > 0.0 {
                    near += 1;
                    excess = excess.max(ex);
                }
                if let Some(e) = e {
                    if bad.len() < 5 {
                        bad.push(format!("flight ({dr:+}, {dc:+}): {e}"));
                    }
                }
            }
            (states, bad, near, excess)
        })
        .collect();
    VerifyReport {
        flights_checked: flights.len(),
        samples,
        states_checked: results.iter().map(|r| r.0).sum(),
        within_rounding: results.iter().map(|r| r.2).sum(),
        largest_rounding_excess: results.iter().map(|r| r.3).fold(0.0, f64::max),
        violations: results.into_iter().flat_map(|r| r.1).collect(),
    }
}

#[allow(clippy::too_many_arguments)]
fn check_one(
    p: &Params,
    leg: &Leg,
    f: &forshield_runtime::table::FlightView<'_>,
    boxes: &[ArchivedBox],
    x0: [f64; 9],
    g: &[f64; 9],
    radius: f64,
    l: f64,
) -> (u64, Option<String>, f64) {
    let t_end = f.t_end();
    let n = (t_end / 2e-3).ceil() as usize;
    let mut count = 0u64;
    let mut err = None;
    let mut excess = 0.0f64;
    let mut bi = 0usize;
    let mut wi = 0u32;
    let windows: Vec<_> = f.windows().collect();
    let fin = model::simulate(p, leg, x0, 0.0, t_end, n, |t, x| {
        if err.is_some() {
            return;
        }
        count += 1;
        while bi + 1 < boxes.len() && boxes[bi].t1 < t {
            bi += 1;
        }
        let b = &boxes[bi];
        for (i, &xi) in x.iter().enumerate() {
            let out = (b.lo[i] - xi).max(xi - b.hi[i]);
            // (A NaN state is outside.)
            if out > 0.0 || xi.is_nan() {
                if out <= rounding_allowance(n, xi) {
                    excess = excess.max(out);
                } else {
                    err = Some(format!(
                        "t={t:.3}: state[{i}]={xi:.6} outside [{:.6}, {:.6}] by {out:.3e}",
                        b.lo[i], b.hi[i]
                    ));
                    return;
                }
            }
        }
        while (wi as usize) + 1 < windows.len() && windows[wi as usize].t1() < t {
            wi += 1;
        }
        let w = &windows[wi as usize];
        // The cell under the drone and any cell the disc reaches.
        for (ddr, ddc) in [
            (0.0, 0.0),
            (radius, 0.0),
            (-radius, 0.0),
            (0.0, radius),
            (0.0, -radius),
        ] {
            let c = (
                ((x[1] + ddr) / l + 0.5).floor() as i32,
                ((x[0] + ddc) / l + 0.5).floor() as i32,
            );
            if !w.cells().iter().any(|cc| cc == c) {
                err = Some(format!(
                    "t={t:.3}: disc reaches cell {c:?}, not in window {}",
                    w.index()
                ));
                return;
            }
        }
    });
    if err.is_none() {
        let goal = [
            leg.r1[0], leg.r1[1], leg.r1[2], 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
        ];
        if let Some(i) = (0..9).find(|&i| (fin[i] - goal[i]).abs() > g[i]) {
            err = Some(format!("final state[{i}] = {:.6} outside Grd(d)", fin[i]));
        }
    }
    (count, err, excess)
}
