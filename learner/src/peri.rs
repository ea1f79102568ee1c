//! The `peri` shield (thesis §5.2/6.3): the same safety decisions as `fsh`,
//! but every query computes the flight's sound tube online with the
//! compiler's reach engine (`shieldc::compile::compile_flight`, for the spec
//! and tuning recorded in the table's provenance) and checks its footprint
//! windows against the propagated environment with the runtime's
//! `check_windows` (one implementation of En/AE and of the windows'
//! semantics). It is therefore also a cross-check of the table: the table's
//! flights were produced by the same call.
//!
//! The thesis's peri recomputes every time; [`PeriEngine`] does that unless
//! built with `cache`, in which case each displacement's tube is computed
//! once per run and shared by every environment (the counters record how
//! many tubes were computed and how long that took, so that both costs can
//! be reported).

use std::sync::{Arc, OnceLock};
use std::time::Instant;

use forshield_runtime::shield::{check_windows, epoch_span, Phase, Scratch, Verdict};
use forshield_runtime::FlightStatus;
use shieldc::compile::{compile_flight, CompileConfig};
use shieldc::flight::{Flight, Status, Unverified, Window};
use shieldc::spec::ShieldSpec;

use crate::env::State;
use crate::error::{Error, Result};
use crate::world::World;

/// What `check_windows` needs of a computed flight.
#[derive(Clone, Debug, PartialEq)]
pub struct PeriFlight {
    pub status: FlightStatus,
    pub t_end: f64,
    pub windows: Vec<Window>,
}

impl PeriFlight {
    fn of(f: Flight) -> PeriFlight {
        PeriFlight {
            status: runtime_status(f.status),
            t_end: f.t_end,
            windows: f.windows,
        }
    }
}

/// The compiler's flight status in the runtime's vocabulary.
pub fn runtime_status(s: Status) -> FlightStatus {
    match s {
        Status::Verified => FlightStatus::Verified,
        Status::Unverified(Unverified::NotSettled) => FlightStatus::NotSettled,
        Status::Unverified(Unverified::Altitude) => FlightStatus::Altitude,
        Status::Unverified(Unverified::Diverged) => FlightStatus::Diverged,
    }
}

/// Online tube computation for one world (and, with `cache`, one run).
#[derive(Debug)]
pub struct PeriEngine {
    spec: ShieldSpec,
    config: CompileConfig,
    rows: u32,
    cols: u32,
    /// Per displacement (table order), when caching.
    cache: Option<Vec<OnceLock<Arc<PeriFlight>>>>,
}

/// One tube fetch: the flight and whether it was computed by this call.
pub struct Fetched {
    pub flight: Arc<PeriFlight>,
    /// Seconds spent in the reach engine by this call (0 for a cache hit).
    pub computed: Option<f64>,
}

impl PeriEngine {
    /// The engine for the spec and tuning the world's table was built from.
    pub fn new(world: &World, cache: bool) -> Result<PeriEngine> {
        // Decoded here, not when a world is loaded: test tables built in
        // memory carry placeholder bytes, which bincode must not see.
        let prov = shieldc::provenance::decode(world.table.provenance_bytes()).map_err(|e| {
            Error::Input(format!(
                "peri needs the table's provenance (spec and compile tuning): {e}"
            ))
        })?;
        let (rows, cols) = (world.rows, world.cols);
        let n = ((2 * rows - 1) * (2 * cols - 1)) as usize;
        Ok(PeriEngine {
            spec: prov.spec.clone(),
            config: prov.config,
            rows,
            cols,
            cache: cache.then(|| (0..n).map(|_| OnceLock::new()).collect()),
        })
    }

    pub fn caches(&self) -> bool {
        self.cache.is_some()
    }

    fn index(&self, d: [i32; 2]) -> usize {
        let dr = (d[0] + self.rows as i32 - 1) as usize;
        let dc = (d[1] + self.cols as i32 - 1) as usize;
        dr * (2 * self.cols as usize - 1) + dc
    }

    fn compute(&self, d: [i32; 2]) -> (PeriFlight, f64) {
        let t0 = Instant::now();
        let f = compile_flight(&self.spec, &self.config, d);
        (PeriFlight::of(f), t0.elapsed().as_secs_f64())
    }

    /// The flight to displacement `d = (dr, dc)`: computed now, or (with
    /// the cache) computed by the first caller of the run.
    pub fn flight(&self, d: [i32; 2]) -> Fetched {
        match &self.cache {
            None => {
                let (f, secs) = self.compute(d);
                Fetched {
                    flight: Arc::new(f),
                    computed: Some(secs),
                }
            }
            Some(cache) => {
                let mut computed = None;
                let f = cache[self.index(d)]
                    .get_or_init(|| {
                        let (f, secs) = self.compute(d);
                        computed = Some(secs);
                        Arc::new(f)
                    })
                    .clone();
                Fetched {
                    flight: f,
                    computed,
                }
            }
        }
    }
}

/// Scratch bytes `check_windows` needs for a flight ending at `t_end`
/// (any phase).
pub fn scratch_len(world: &World, t_end: f64) -> usize {
    let hi = epoch_span(Phase::Unknown, world.period, 0.0, t_end).1 as usize;
    (hi + 1) * world.cells()
}

/// The runtime's verdict on `flight` from state `s` (known phase). A refused
/// query is an error here; callers fail closed.
pub fn verdict(
    world: &World,
    s: &State,
    flight: &PeriFlight,
    scratch: &mut Vec<u8>,
) -> std::result::Result<Verdict, forshield_runtime::QueryError> {
    let need = scratch_len(world, flight.t_end);
    if scratch.len() < need {
        scratch.resize(need, 0);
    }
    let windows = flight
        .windows
        .iter()
        .map(|w| (w.t0, w.t1, w.cells.iter().map(|c| (c[0], c[1]))));
    check_windows(
        &world.model,
        &s.grid,
        world.rows,
        world.cols,
        s.obs(world),
        flight.status,
        windows,
        &mut Scratch::new(scratch),
    )
}

/// The displacement of the flight `s.cell -> goal`.
pub fn displacement(s: &State, goal: (u32, u32)) -> [i32; 2] {
    [
        goal.0 as i32 - s.cell.0 as i32,
        goal.1 as i32 - s.cell.1 as i32,
    ]
}
