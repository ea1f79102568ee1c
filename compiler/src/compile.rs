//! The compile pipeline: a shield spec → one flight problem per displacement
//! → sound tubes (in parallel) → footprints.
//!
//! Translation invariance (MODEL.md): the closed loop depends on position
//! only through `r - r_d`, so the flight from cell `a` to cell `b` is the
//! flight from the origin to `b - a`, translated. An R×C grid therefore needs
//! `(2R-1)(2C-1)` flights. They are independent and computed with rayon;
//! results are collected in displacement order, and every flight's
//! computation is sequential and deterministic, so the output is bit-for-bit
//! the same whatever the thread count.
//!
//! The loop's two mirror symmetries (`symmetry`) then cut the reach
//! computations from `(2R-1)(2C-1)` to `R·C`: the tube to `(-dr, dc)` is the
//! exact mirror image of the tube to `(dr, dc)`.

use crate::flight::Flight;
use crate::footprint::{self, FootprintConfig};
use crate::model::{Leg, Params};
use crate::opening::Opening;
use crate::reach::{self, FlightProblem, ReachConfig};
use crate::spec::ShieldSpec;
use crate::split::{self, SplitConfig};
use crate::symmetry;
use crate::tm::{self, TmConfig};
use rayon::prelude::*;

/// Which sound reach engine computes the tubes. Every engine's verified
/// tube is a proof on its own, so mixing them per flight is sound.
#[derive(
    Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize, clap::ValueEnum,
)]
pub enum Engine {
    /// First-order Lohner with zonotopes (`reach`): milliseconds per tube;
    /// proves guard boxes up to about 7% of MODEL.md's.
    Lohner,
    /// Taylor models of degree 3 (`tm`): a few hundred times slower; proves
    /// up to 60% of MODEL.md's guard box.
    Taylor,
    /// Lohner first; Taylor models only for the flights Lohner leaves
    /// unverified.
    Auto,
}

/// Compiler tuning; soundness does not depend on it.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct CompileConfig {
    pub engine: Engine,
    pub reach: ReachConfig,
    pub tm: TmConfig,
    /// Subdivision of the initial box for the Taylor-model engine (`split`);
    /// `max_pieces = 1` (the default) computes one tube per flight.
    pub split: SplitConfig,
    /// Longest footprint window (s).
    pub max_window: f64,
    /// Compute one tube per mirror class and mirror it (exact; see
    /// `symmetry`). Off only to measure what the symmetry saves.
    pub symmetry: bool,
}

impl Default for CompileConfig {
    fn default() -> Self {
        CompileConfig {
            engine: Engine::Auto,
            reach: ReachConfig::default(),
            tm: TmConfig::default(),
            split: SplitConfig::default(),
            max_window: 0.25,
            symmetry: true,
        }
    }
}

/// The model parameters of a spec.
pub fn params(spec: &ShieldSpec) -> Params {
    let d = &spec.drone;
    Params {
        mass: d.mass,
        v_max: d.v_max,
        a_max: d.a_max,
        t_min: d.t_min,
        kp_z: d.kp_z,
        kd_z: d.kd_z,
        kp_xy: d.kp_xy,
        kd_xy: d.kd_xy,
        k_att: d.k_att,
    }
}

/// `Grd` half-widths in state order.
pub fn guard_half_widths(spec: &ShieldSpec) -> [f64; 9] {
    let g = &spec.guard;
    [g.xy, g.xy, g.z, g.v, g.v, g.v, g.att, g.att, g.psi]
}

/// All displacements of the grid in table order: `dr` major, then `dc`,
/// each ascending from `-(n-1)` to `n-1`.
pub fn displacements(rows: u32, cols: u32) -> Vec<[i32; 2]> {
    let (r, c) = (rows as i32, cols as i32);
    let mut out = Vec::with_capacity(((2 * r - 1) * (2 * c - 1)) as usize);
    for dr in -(r - 1)..r {
        for dc in -(c - 1)..c {
            out.push([dr, dc]);
        }
    }
    out
}

/// The flight to `d` of the shipped `scenarios/grid4x4.toml` (for tests).
#[cfg(test)]
pub(crate) fn default_spec_flight(d: [i32; 2]) -> FlightProblem {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/grid4x4.toml");
    flight_problem(&crate::spec::load_spec(&path).unwrap(), d)
}

/// The flight problem for displacement `d = (dr, dc)`, in coordinates
/// relative to the start cell's centre (x east = columns, y = rows).
pub fn flight_problem(spec: &ShieldSpec, d: [i32; 2]) -> FlightProblem {
    let p = params(spec);
    let l = spec.grid.cell_size;
    let z = spec.grid.altitude;
    let leg = Leg::new(&p, [0.0, 0.0, z], [d[1] as f64 * l, d[0] as f64 * l, z]);
    FlightProblem {
        params: p,
        leg,
        guard: guard_half_widths(spec),
        z_band: (spec.safety.z_min, spec.safety.z_max),
        settle_max: spec.safety.settle_max,
    }
}

/// The tube of one flight by the configured engine.
pub fn tube(prob: &FlightProblem, cfg: &CompileConfig) -> reach::Tube {
    tube_after(prob, cfg, None, None)
}

/// [`tube`] for subdivided flights from a shared `opening` (what
/// [`compile_flights`] does; `bench-reach` times flights this way).
pub fn tube_with_opening(
    prob: &FlightProblem,
    cfg: &CompileConfig,
    opening: Option<&Opening>,
) -> reach::Tube {
    tube_after(prob, cfg, None, opening)
}

/// The shared opening `compile_flights` computes for `spec` when its
/// flights may need subdivided Taylor models (`None` otherwise, or if it
/// cannot be had).
pub fn opening_for(spec: &ShieldSpec, cfg: &CompileConfig) -> Option<Opening> {
    let wanted = cfg.engine != Engine::Lohner
        && cfg.split.max_pieces > 1
        && cfg.split.share_opening.is_some();
    wanted
        .then(|| Opening::compute(&flight_problem(spec, [0, 0]), &cfg.tm, &cfg.split))
        .flatten()
}

/// [`tube`], given the first-order tube if it was computed already, and
/// the shared opening of subdivided flights (`opening`) if there is one.
fn tube_after(
    prob: &FlightProblem,
    cfg: &CompileConfig,
    first: Option<reach::Tube>,
    opening: Option<&Opening>,
) -> reach::Tube {
    let taylor = || {
        if cfg.split.max_pieces > 1 {
            split::tube_opened(prob, &cfg.tm, &cfg.split, opening).0
        } else {
            tm::tube(prob, &cfg.tm)
        }
    };
    let first = || first.unwrap_or_else(|| reach::tube(prob, &cfg.reach));
    match cfg.engine {
        Engine::Lohner => first(),
        Engine::Taylor => taylor(),
        Engine::Auto => {
            let first = first();
            if first.status == crate::flight::Status::Verified {
                return first;
            }
            let second = taylor();
            if second.status == crate::flight::Status::Verified {
                second
            } else {
                first
            }
        }
    }
}

/// Computes one flight: tube and footprint.
pub fn compile_flight(spec: &ShieldSpec, cfg: &CompileConfig, d: [i32; 2]) -> Flight {
    let (c, mirror) = if cfg.symmetry {
        symmetry::canonical(d)
    } else {
        (d, symmetry::Mirror::NONE)
    };
    let tube = tube(&flight_problem(spec, c), cfg);
    assemble(spec, cfg, d, mirror, &tube)
}

/// The flight to `d` from the tube of its canonical displacement: the
/// tube's boxes mirrored, then the footprint computed from them.
fn assemble(
    spec: &ShieldSpec,
    cfg: &CompileConfig,
    d: [i32; 2],
    mirror: symmetry::Mirror,
    tube: &reach::Tube,
) -> Flight {
    let prob = flight_problem(spec, d);
    let steps = symmetry::mirror_steps(&tube.steps, mirror);
    let fp = FootprintConfig {
        cell_size: spec.grid.cell_size,
        radius: spec.drone.radius,
        max_window: cfg.max_window,
    };
    let windows = footprint::windows(&fp, &steps);
    Flight {
        d,
        duration: prob.leg.duration,
        status: tube.status,
        t_end: tube.t_end,
        steps,
        windows,
    }
}

/// Computes every flight of the spec in parallel, in table order.
/// `progress` is called once per finished flight (from worker threads).
pub fn compile_flights(
    spec: &ShieldSpec,
    cfg: &CompileConfig,
    progress: &(dyn Fn() + Sync),
) -> Vec<Flight> {
    crate::tm::in_big_stack_pool(|| flights_in_pool(spec, cfg, progress))
}

fn flights_in_pool(
    spec: &ShieldSpec,
    cfg: &CompileConfig,
    progress: &(dyn Fn() + Sync),
) -> Vec<Flight> {
    let all = displacements(spec.grid.rows, spec.grid.cols);
    if !cfg.symmetry {
        return all
            .into_par_iter()
            .map(|d| {
                let f = compile_flight(spec, cfg, d);
                progress();
                f
            })
            .collect();
    }
    // Canonical displacements (dr, dc >= 0) in table order; the longest
    // flights last, so give rayon the work longest-first for balance.
    let canon: Vec<[i32; 2]> = all
        .iter()
        .copied()
        .filter(|d| d[0] >= 0 && d[1] >= 0)
        .rev()
        .collect();
    // One tube stands for up to four flights.
    let tick = |c: [i32; 2]| {
        for _ in 0..(1 + (c[0] > 0) as u32) * (1 + (c[1] > 0) as u32) {
            progress();
        }
    };
    // First-order tubes first (`Auto` tries them before Taylor models), so
    // that the shared opening is computed only if some flight needs it. A
    // flight is counted done once its tube is final.
    let is_final = |t: &reach::Tube| {
        cfg.engine == Engine::Lohner || t.status == crate::flight::Status::Verified
    };
    let needs_taylor = |t: &Option<reach::Tube>| t.as_ref().is_none_or(|t| !is_final(t));
    let first: Vec<Option<reach::Tube>> = match cfg.engine {
        Engine::Taylor => vec![None; canon.len()],
        _ => canon
            .par_iter()
            .map(|&c| {
                let t = Some(reach::tube(&flight_problem(spec, c), &cfg.reach));
                if !needs_taylor(&t) {
                    tick(c);
                }
                t
            })
            .collect(),
    };
    let opening = first
        .iter()
        .any(needs_taylor)
        .then(|| opening_for(spec, cfg))
        .flatten();
    // The flights still open, most expensive first, handed out one at a
    // time as workers come free (longest-processing-time first): with
    // subdivision the short flights cost most (their pieces cannot take
    // the opening over), without it the long ones (more steps). Rayon's
    // halving of the list in table order left one core idle at the end:
    // the 4×4 table at MODEL.md's guard took 18.5 s instead of 17.1–17.8 s.
    // The tubes do not depend on the order.
    let mut open: Vec<usize> = (0..canon.len())
        .filter(|&k| needs_taylor(&first[k]))
        .collect();
    if cfg.split.max_pieces > 1 {
        // Short first; the hover (the opening itself, taken whole) last.
        open.sort_by_key(|&k| (canon[k] == [0, 0], canon[k][0].pow(2) + canon[k][1].pow(2)));
    } else {
        open.sort_by_key(|&k| core::cmp::Reverse(canon[k][0].pow(2) + canon[k][1].pow(2)));
    }
    let done = longest_first(&open, |k| {
        let prob = flight_problem(spec, canon[k]);
        let t = tube_after(&prob, cfg, first[k].clone(), opening.as_ref());
        tick(canon[k]);
        t
    });
    let mut tubes: Vec<Option<reach::Tube>> = first;
    for (&k, t) in open.iter().zip(done) {
        tubes[k] = Some(t);
    }
    let tubes: Vec<reach::Tube> = tubes
        .into_iter()
        .map(|t| t.expect("a final first-order tube or a computed one"))
        .collect();
    let cols = spec.grid.cols as usize;
    all.into_par_iter()
        .map(|d| {
            let (c, mirror) = symmetry::canonical(d);
            // `canon` is reversed table order over the quadrant.
            let k = canon.len() - 1 - (c[0] as usize * cols + c[1] as usize);
            debug_assert_eq!(canon[k], c);
            assemble(spec, cfg, d, mirror, &tubes[k])
        })
        .collect()
}

/// `f(k)` for every `k` of `order`, in parallel, handed out in that order
/// one at a time as the pool's workers come free; results in `order`'s
/// order.
fn longest_first<T: Send>(order: &[usize], f: impl Fn(usize) -> T + Sync) -> Vec<T> {
    use std::sync::atomic::{AtomicUsize, Ordering};
    use std::sync::Mutex;
    let next = AtomicUsize::new(0);
    let slots: Vec<Mutex<Option<T>>> = order.iter().map(|_| Mutex::new(None)).collect();
    let work = || loop {
        let i = next.fetch_add(1, Ordering::Relaxed);
        let Some(&k) = order.get(i) else { break };
        let t = f(k);
        if let Ok(mut slot) = slots[i].lock() {
            *slot = Some(t);
        }
    };
    rayon::scope(|s| {
        for _ in 1..rayon::current_num_threads().min(order.len()) {
            s.spawn(|_| work());
        }
        work();
    });
    slots
        .into_iter()
        .map(|m| {
            m.into_inner()
                .ok()
                .flatten()
                .expect("every index was taken by a worker")
        })
        .collect()
}

/// The `k`-th sample state of `Grd(origin)` (relative x, y; absolute z):
/// the 512 corners first (bit `j` of `k` picks the sign of component `j`),
/// then uniform random states. Shared by `verify` and `bench-reach`.
pub fn guard_sample(
    guard: &[f64; 9],
    altitude: f64,
    k: usize,
    rng: &mut impl rand::Rng,
) -> [f64; 9] {
    core::array::from_fn(|j| {
        let u = if k < 512 {
            if k >> j & 1 == 1 {
                1.0
            } else {
                -1.0
            }
        } else {
            rng.random_range(-1.0..=1.0)
        };
        let centre = if j == 2 { altitude } else { 0.0 };
        centre + guard[j] * u
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::{AtomicUsize, Ordering};

    /// Every flight is counted done exactly once, whichever engine made
    /// its tube (the first-order pass counts the final ones itself).
    #[test]
    fn progress_counts_every_flight_once() {
        let path =
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/grid4x4.toml");
        let spec = crate::spec::load_spec(&path).unwrap();
        for engine in [Engine::Auto, Engine::Lohner] {
            let cfg = CompileConfig {
                engine,
                ..CompileConfig::default()
            };
            let n = AtomicUsize::new(0);
            let flights = compile_flights(&spec, &cfg, &|| {
                n.fetch_add(1, Ordering::Relaxed);
            });
            assert_eq!(flights.len(), 49);
            assert!(flights.iter().all(|f| f.verified()), "{engine:?}");
            assert_eq!(n.load(Ordering::Relaxed), 49, "{engine:?}");
        }
    }
}
