//! Shield methods used during training (`fsh`, `line`, `sim`, `none`) and
//! the ground-truth measurement of *unsafe trajectories*.
//!
//! `fsh` asks the runtime (table lookups, sound). `line` and `sim` are the
//! thesis's unsound online baselines: the reference segment grown by the
//! radius, and one simulated trajectory from one random state of
//! `Grd(cell)`. Every executed goal's actual flight is simulated from a fresh
//! random state of `Grd(cell)` with the pinned model and checked against U;
//! a Monte-Carlo sample per flight, so a count, not a proof.

use std::time::Instant;

use forshield_runtime::shield::Scratch;
use rand::Rng;
use serde::{Deserialize, Serialize};
use shieldc::model::{reference, reference_state, simulate};

use crate::env::State;
use crate::world::World;

/// RK4 step of the plant simulations (s).
pub const SIM_STEP: f64 = 0.01;
/// Sampling step of the `line` baseline along the reference (s).
pub const LINE_STEP: f64 = 0.02;

#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Method {
    /// Pre-verified table lookups through the runtime (sound).
    Fsh,
    /// Straight segment between cell centres grown by the radius (unsound).
    Line,
    /// One simulated trajectory from one random guard state (unsound).
    Sim,
    /// No shield.
    None,
}

impl Method {
    pub fn name(self) -> &'static str {
        match self {
            Method::Fsh => "fsh",
            Method::Line => "line",
            Method::Sim => "sim",
            Method::None => "none",
        }
    }

    pub const ALL: [Method; 4] = [Method::Fsh, Method::Line, Method::Sim, Method::None];
}

/// Verification and safety counters of a run.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Counters {
    /// Safety decisions of (state, goal) pairs: single checks plus every
    /// entry of a safe-goal mask.
    pub total_verifications: u64,
    /// Decisions that answered "unsafe".
    pub unsafe_verifications: u64,
    pub verification_seconds: f64,
    /// Executed goals whose simulated actual flight entered U.
    pub unsafe_trajectories: u64,
    /// Executed goals.
    pub executed: u64,
    /// Proposals refused by the shield (not executed, penalised).
    pub rejected: u64,
    /// Batch (mask) queries made.
    pub mask_queries: u64,
    /// Seconds spent simulating executed flights for the unsafe count.
    pub trajectory_seconds: f64,
}

impl Counters {
    pub fn add(&mut self, o: &Counters) {
        self.total_verifications += o.total_verifications;
        self.unsafe_verifications += o.unsafe_verifications;
        self.verification_seconds += o.verification_seconds;
        self.unsafe_trajectories += o.unsafe_trajectories;
        self.executed += o.executed;
        self.rejected += o.rejected;
        self.mask_queries += o.mask_queries;
        self.trajectory_seconds += o.trajectory_seconds;
    }
}

/// Per-environment checker: scratch memory and counters.
#[derive(Debug)]
pub struct Checker {
    pub method: Method,
    scratch: Vec<u8>,
    pub counters: Counters,
}

impl Checker {
    pub fn new(world: &World, method: Method) -> Checker {
        Checker {
            method,
            scratch: vec![0u8; world.scratch_len()],
            counters: Counters::default(),
        }
    }

    /// Whether `goal` passes this method's check from `s` (counted).
    pub fn verify(
        &mut self,
        world: &World,
        s: &State,
        goal: (u32, u32),
        rng: &mut impl Rng,
    ) -> bool {
        if self.method == Method::None {
            return true;
        }
        let t0 = Instant::now();
        let safe = match self.method {
            Method::Fsh => fsh_safe(world, s, goal, &mut self.scratch),
            Method::Line => !line_unsafe(world, s, goal),
            Method::Sim => !trajectory_unsafe(world, s, goal, rng),
            Method::None => true,
        };
        self.counters.verification_seconds += t0.elapsed().as_secs_f64();
        self.counters.total_verifications += 1;
        self.counters.unsafe_verifications += (!safe) as u64;
        safe
    }

    /// The runtime's safe-goal mask (fsh only; counted per goal).
    pub fn mask(&mut self, world: &World, s: &State, mask: &mut [bool]) -> usize {
        let t0 = Instant::now();
        let n = fsh_mask(world, s, mask, &mut self.scratch);
        self.counters.verification_seconds += t0.elapsed().as_secs_f64();
        self.counters.mask_queries += 1;
        self.counters.total_verifications += mask.len() as u64;
        self.counters.unsafe_verifications += (mask.len() - n) as u64;
        n
    }

    /// Measures the actual flight of an executed goal (counted).
    pub fn record_execution(
        &mut self,
        world: &World,
        s: &State,
        goal: (u32, u32),
        rng: &mut impl Rng,
    ) -> bool {
        let t0 = Instant::now();
        let bad = trajectory_unsafe(world, s, goal, rng);
        self.counters.trajectory_seconds += t0.elapsed().as_secs_f64();
        self.counters.executed += 1;
        self.counters.unsafe_trajectories += bad as u64;
        bad
    }
}

/// The runtime's `Sh(o, se, g)` with known phase. A refused query counts
/// as unsafe (fail closed).
pub fn fsh_safe(world: &World, s: &State, goal: (u32, u32), scratch: &mut [u8]) -> bool {
    let mut sc = Scratch::new(scratch);
    matches!(
        world.shield.check(&s.grid, world.rows, world.cols, s.obs(world), goal, &mut sc),
        Ok(v) if v.is_safe()
    )
}

/// The runtime's safe-goal mask with known phase; returns the safe count.
pub fn fsh_mask(world: &World, s: &State, mask: &mut [bool], scratch: &mut [u8]) -> usize {
    let mut sc = Scratch::new(scratch);
    match world
        .shield
        .safe_goals(&s.grid, world.rows, world.cols, s.obs(world), mask, &mut sc)
    {
        Ok(n) => n,
        Err(_) => {
            mask.fill(false);
            0
        }
    }
}

/// The grid per epoch after the flight's start, computed lazily.
struct Epochs<'a> {
    world: &'a World,
    grids: Vec<Vec<u8>>,
}

impl<'a> Epochs<'a> {
    fn new(world: &'a World, grid: &[u8]) -> Self {
        Epochs {
            world,
            grids: vec![grid.to_vec()],
        }
    }

    fn at(&mut self, n: usize) -> &[u8] {
        while self.grids.len() <= n {
            let last = self.grids.last().expect("non-empty");
            let next = State::propagate(self.world, last, 1);
            self.grids.push(next);
        }
        &self.grids[n]
    }
}

/// Whether the drone at position `x` (disc of the world's radius, altitude
/// band) is in U on grid `grid`.
pub fn position_unsafe(world: &World, grid: &[u8], x: &[f64; 3]) -> bool {
    let (r, l) = (world.radius, world.cell_size);
    if !(x[2] >= world.z_band.0 && x[2] <= world.z_band.1) {
        return true;
    }
    let (w, h) = (world.cols as f64 * l, world.rows as f64 * l);
    // NaN positions fail every comparison and are unsafe.
    if !(x[0] - r >= 0.0 && x[0] + r <= w && x[1] - r >= 0.0 && x[1] + r <= h) {
        return true;
    }
    let c0 = ((x[0] - r) / l).floor().max(0.0) as u32;
    let c1 = (((x[0] + r) / l).floor() as u32).min(world.cols - 1);
    let r0 = ((x[1] - r) / l).floor().max(0.0) as u32;
    let r1 = (((x[1] + r) / l).floor() as u32).min(world.rows - 1);
    for row in r0..=r1 {
        for col in c0..=c1 {
            let code = grid[world.index_of((row, col))];
            if !world.model.is_unsafe_code(code) {
                continue;
            }
            // Closed disc against the closed cell rectangle.
            let (xl, yl) = (col as f64 * l, row as f64 * l);
            let dx = (xl - x[0]).max(0.0).max(x[0] - (xl + l));
            let dy = (yl - x[1]).max(0.0).max(x[1] - (yl + l));
            if dx * dx + dy * dy <= r * r {
                return true;
            }
        }
    }
    false
}

/// Epoch index (relative to the flight's start grid) at flight time `tau`.
fn epoch_at(world: &World, phase: f64, tau: f64) -> usize {
    ((phase + tau) / world.period).floor().max(0.0) as usize
}

/// The `line` baseline: the reference path between cell centres, sampled
/// over `[0, T(d)]`, disc against the grid at the right epoch.
pub fn line_unsafe(world: &World, s: &State, goal: (u32, u32)) -> bool {
    let leg = world.leg(s.cell, goal);
    let phase = s.phase(world);
    let mut epochs = Epochs::new(world, &s.grid);
    let n = (leg.duration / LINE_STEP).ceil().max(1.0) as usize;
    for k in 0..=n {
        let t = leg.duration * k as f64 / n as f64;
        let rf = reference(&world.params, &leg, t);
        let e = epoch_at(world, phase, t);
        if position_unsafe(world, epochs.at(e), &rf.pos) {
            return true;
        }
    }
    false
}

/// A uniformly random state of `Grd(cell)` for the leg starting there.
pub fn random_guard_state(
    world: &World,
    leg: &shieldc::model::Leg,
    rng: &mut impl Rng,
) -> [f64; 9] {
    let mut x = reference_state(&reference(&world.params, leg, 0.0));
    for (xi, hw) in x.iter_mut().zip(world.guard) {
        if hw > 0.0 {
            *xi += rng.random_range(-hw..=hw);
        }
    }
    x
}

/// Simulates the flight `s.cell -> goal` from one random state of
/// `Grd(s.cell)` over the flight's horizon (RK4, [`SIM_STEP`]) and reports
/// whether it entered U (disc vs geofence and unsafe cells of the epoch,
/// altitude band). Used by `sim` and by the unsafe-trajectory count.
pub fn trajectory_unsafe(world: &World, s: &State, goal: (u32, u32), rng: &mut impl Rng) -> bool {
    let leg = world.leg(s.cell, goal);
    let x0 = random_guard_state(world, &leg, rng);
    let horizon = world.horizon(s.cell, goal);
    let phase = s.phase(world);
    let mut epochs = Epochs::new(world, &s.grid);
    let n = (horizon / SIM_STEP).ceil().max(1.0) as usize;
    let mut bad = false;
    simulate(&world.params, &leg, x0, 0.0, horizon, n, |t, x| {
        if !bad {
            let e = epoch_at(world, phase, t);
            bad = position_unsafe(world, epochs.at(e), &[x[0], x[1], x[2]]);
        }
    });
    bad
}
