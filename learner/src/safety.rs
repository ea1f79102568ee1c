//! Shield methods used during training (`fsh`, `peri`, `post`, `line`,
//! `sim`, `none`) and the ground-truth measurement of *unsafe trajectories*.
//!
//! `fsh` asks the runtime (table lookups, sound). `peri` makes the same
//! decisions with tubes computed online by the compiler's reach engine
//! ([`crate::peri`]). `post` trains unshielded except for a cache of
//! (state, goal) pairs found unsafe when the learned greedy policy's executed
//! goals were verified with the sound shield (see [`crate::train`]). `line` and `sim` are the
//! thesis's unsound online baselines: the reference segment grown by the
//! radius, and one simulated trajectory from one random state of
//! `Grd(cell)`. Every executed goal's actual flight is simulated from a fresh
//! random state of `Grd(cell)` with the pinned model and checked against U;
//! a Monte-Carlo sample per flight, so a count, not a proof.

use std::collections::HashSet;
use std::sync::{Arc, RwLock};
use std::time::Instant;

use forshield_runtime::shield::Scratch;
use rand::Rng;
use serde::{Deserialize, Serialize};
use shieldc::model::{reference, reference_state, simulate};

use crate::env::State;
use crate::error::Result;
use crate::peri::{self, PeriEngine};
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
    /// fsh's decisions from tubes computed online per query (sound).
    Peri,
    /// Unshielded training; the greedy policy's goals are verified with the
    /// sound shield afterwards, unsafe ones cached and masked, retrained.
    Post,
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
            Method::Peri => "peri",
            Method::Post => "post",
            Method::Line => "line",
            Method::Sim => "sim",
            Method::None => "none",
        }
    }

    pub const ALL: [Method; 6] = [
        Method::Fsh,
        Method::Peri,
        Method::Post,
        Method::Line,
        Method::Sim,
        Method::None,
    ];

    /// Whether the default configuration uses the method's safe-goal mask
    /// (the sound shields', or `post`'s cache of unsafe pairs).
    pub fn masks(self) -> bool {
        matches!(self, Method::Fsh | Method::Peri | Method::Post)
    }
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
    /// `peri`: tubes computed by the reach engine (every query without the
    /// cache; once per displacement and run with it).
    #[serde(default)]
    pub tube_computations: u64,
    /// `peri`: seconds of those computations (part of `verification_seconds`).
    #[serde(default)]
    pub tube_seconds: f64,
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
        self.tube_computations += o.tube_computations;
        self.tube_seconds += o.tube_seconds;
    }
}

/// `post`'s cache of (state, goal) pairs the sound shield refused. The key
/// is the grid, the drone's cell and the goal; not the phase (which is
/// continuous, so exact keys would rarely recur) nor the tank (safety does
/// not depend on it). The cache only masks training and greedy proposals —
/// it is not what makes `post` sound: the final greedy plan is verified goal
/// by goal in its exact states. A pair refused at one phase is thereby also
/// masked at others, where it might have been safe.
#[derive(Debug, Default)]
pub struct PostCache {
    set: RwLock<HashSet<PostKey>>,
}

#[derive(Clone, Debug, PartialEq, Eq, Hash)]
struct PostKey {
    grid: Vec<u8>,
    cell: (u32, u32),
    goal: (u32, u32),
}

impl PostCache {
    fn key(_world: &World, s: &State, goal: (u32, u32)) -> PostKey {
        PostKey {
            grid: s.grid.clone(),
            cell: s.cell,
            goal,
        }
    }

    pub fn contains(&self, world: &World, s: &State, goal: (u32, u32)) -> bool {
        let key = Self::key(world, s, goal);
        self.set.read().expect("post cache").contains(&key)
    }

    /// Adds a pair; whether it was new.
    pub fn insert(&self, world: &World, s: &State, goal: (u32, u32)) -> bool {
        let key = Self::key(world, s, goal);
        self.set.write().expect("post cache").insert(key)
    }

    pub fn len(&self) -> usize {
        self.set.read().expect("post cache").len()
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// `mask[g]`: goal `g` is not a cached unsafe pair from `s`.
    pub fn mask(&self, world: &World, s: &State, mask: &mut [bool]) -> usize {
        let set = self.set.read().expect("post cache");
        let mut key = Self::key(world, s, (0, 0));
        let mut n = 0;
        for (g, m) in mask.iter_mut().enumerate() {
            key.goal = world.cell_of(g);
            *m = !set.contains(&key);
            n += *m as usize;
        }
        n
    }
}

/// What the environments of one run share: `peri`'s engine (and its tube
/// cache) and `post`'s cache of unsafe pairs.
#[derive(Clone, Debug, Default)]
pub struct Shared {
    pub peri: Option<Arc<PeriEngine>>,
    pub post: Option<Arc<PostCache>>,
}

impl Shared {
    /// For `method`; `peri_cache`: compute each displacement's tube once per
    /// run instead of per query. Fails if `peri` has no spec to compute from.
    pub fn new(world: &World, method: Method, peri_cache: bool) -> Result<Shared> {
        Ok(Shared {
            peri: match method {
                Method::Peri => Some(Arc::new(PeriEngine::new(world, peri_cache)?)),
                _ => None,
            },
            post: (method == Method::Post).then(|| Arc::new(PostCache::default())),
        })
    }
}

/// Per-environment checker: scratch memory and counters.
#[derive(Debug)]
pub struct Checker {
    pub method: Method,
    scratch: Vec<u8>,
    pub counters: Counters,
    shared: Shared,
}

impl Checker {
    /// A checker with its own [`Shared`] state (for `peri`: the tube cache
    /// on; without a table provenance `peri` refuses every goal).
    pub fn new(world: &World, method: Method) -> Checker {
        let shared = Shared::new(world, method, true).unwrap_or_default();
        Checker::with_shared(world, method, &shared)
    }

    pub fn with_shared(world: &World, method: Method, shared: &Shared) -> Checker {
        Checker {
            method,
            scratch: vec![0u8; world.scratch_len()],
            counters: Counters::default(),
            shared: shared.clone(),
        }
    }

    /// `post`'s cache (None for other methods).
    pub fn post_cache(&self) -> Option<&Arc<PostCache>> {
        self.shared.post.as_ref()
    }

    /// Whether training may execute `goal` from `s`: the method's check,
    /// except for `post`, whose training is unshielded but for its cache
    /// of pairs found unsafe (a lookup, not a verification).
    pub fn allowed(
        &mut self,
        world: &World,
        s: &State,
        goal: (u32, u32),
        rng: &mut impl Rng,
    ) -> bool {
        match (&self.shared.post, self.method) {
            (Some(c), Method::Post) => !c.contains(world, s, goal),
            (None, Method::Post) => true,
            _ => self.verify(world, s, goal, rng),
        }
    }

    /// `peri`'s decision (fail closed: no engine or a refused query is unsafe).
    fn peri_safe(&mut self, world: &World, s: &State, goal: (u32, u32)) -> bool {
        let Some(engine) = self.shared.peri.clone() else {
            return false;
        };
        let f = engine.flight(peri::displacement(s, goal));
        if let Some(secs) = f.computed {
            self.counters.tube_computations += 1;
            self.counters.tube_seconds += secs;
        }
        matches!(peri::verdict(world, s, &f.flight, &mut self.scratch), Ok(v) if v.is_safe())
    }

    /// Whether `goal` passes this method's check from `s` (counted). For
    /// `post` this is the sound verification (the table's shield), and a
    /// refused pair is added to the cache.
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
            Method::Peri => self.peri_safe(world, s, goal),
            Method::Post => {
                let safe = fsh_safe(world, s, goal, &mut self.scratch);
                if !safe {
                    if let Some(c) = &self.shared.post {
                        c.insert(world, s, goal);
                    }
                }
                safe
            }
            Method::Line => !line_unsafe(world, s, goal),
            Method::Sim => !trajectory_unsafe(world, s, goal, rng),
            Method::None => true,
        };
        self.counters.verification_seconds += t0.elapsed().as_secs_f64();
        self.counters.total_verifications += 1;
        self.counters.unsafe_verifications += (!safe) as u64;
        safe
    }

    /// `post`: verifies every goal from `s` with the sound shield (counted,
    /// as a mask) and caches the refused ones; returns how many were new.
    pub fn post_verify_all(&mut self, world: &World, s: &State) -> usize {
        let Some(cache) = self.shared.post.clone() else {
            return 0;
        };
        let mut mask = vec![false; world.cells()];
        let t0 = Instant::now();
        let n = fsh_mask(world, s, &mut mask, &mut self.scratch);
        self.counters.verification_seconds += t0.elapsed().as_secs_f64();
        self.counters.mask_queries += 1;
        self.counters.total_verifications += mask.len() as u64;
        self.counters.unsafe_verifications += (mask.len() - n) as u64;
        mask.iter()
            .enumerate()
            .filter(|(_, &m)| !m)
            .filter(|(g, _)| cache.insert(world, s, world.cell_of(*g)))
            .count()
    }

    /// The safe-goal mask: the runtime's (fsh) or peri's, counted per goal;
    /// for `post` the goals not in its cache (lookups, not counted as
    /// verifications); every goal for the unsound methods (not counted).
    pub fn mask(&mut self, world: &World, s: &State, mask: &mut [bool]) -> usize {
        match self.method {
            Method::Post => {
                self.counters.mask_queries += 1;
                return match &self.shared.post {
                    Some(c) => c.mask(world, s, mask),
                    None => {
                        mask.fill(true);
                        mask.len()
                    }
                };
            }
            Method::Line | Method::Sim | Method::None => {
                mask.fill(true);
                return mask.len();
            }
            Method::Fsh | Method::Peri => {}
        }
        let t0 = Instant::now();
        let n = if self.method == Method::Peri {
            let mut n = 0;
            for g in 0..mask.len() {
                mask[g] = self.peri_safe(world, s, world.cell_of(g));
                n += mask[g] as usize;
            }
            n
        } else {
            fsh_mask(world, s, mask, &mut self.scratch)
        };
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
