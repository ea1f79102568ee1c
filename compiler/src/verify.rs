//! `shieldc verify`: Monte Carlo check of a table's tubes against simulated
//! flights, using the tube archive and the footprint as stored in the file.
//! Sampling is evidence, not proof; the proof is the reach engine. This
//! catches a table that does not match the model (wrong spec, corrupted
//! archive, an engine bug).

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
    let results: Vec<(u64, Vec<String>)> = flights
        .par_iter()
        .map(|(i, f)| {
            let (dr, dc) = f.d();
            let leg = Leg::new(&p, [0.0, 0.0, alt], [dc as f64 * l, dr as f64 * l, alt]);
            let boxes = &archive[*i];
            let mut rng =
                ChaCha8Rng::seed_from_u64(seed ^ (*i as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15));
            let mut states = 0u64;
            let mut bad = Vec::new();
            for k in 0..samples {
                // Corners only when there are enough samples to take them all.
                let kk = if samples >= 512 { k } else { 512 + k };
                let x0 = crate::compile::guard_sample(&g, alt, kk, &mut rng);
                let (n, e) = check_one(&p, &leg, f, boxes, x0, &g, spec.drone.radius, l);
                states += n;
                if let Some(e) = e {
                    if bad.len() < 5 {
                        bad.push(format!("flight ({dr:+}, {dc:+}): {e}"));
                    }
                }
            }
            (states, bad)
        })
        .collect();
    VerifyReport {
        flights_checked: flights.len(),
        samples,
        states_checked: results.iter().map(|r| r.0).sum(),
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
) -> (u64, Option<String>) {
    let t_end = f.t_end();
    let n = (t_end / 2e-3).ceil() as usize;
    let mut count = 0u64;
    let mut err = None;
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
        if let Some(i) = (0..9).find(|&i| !(b.lo[i] <= x[i] && x[i] <= b.hi[i])) {
            err = Some(format!(
                "t={t:.3}: state[{i}]={:.6} outside [{:.6}, {:.6}]",
                x[i], b.lo[i], b.hi[i]
            ));
            return;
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
    (count, err)
}
