//! The fire-fighting MDP at planner-step granularity (`ENVIRONMENT.md`).
//!
//! A step is a goal cell. Mission time advances by the flight's `T(d)`;
//! every environment transition `n * period <= t_arrive` (n >= 1) happens
//! before `AE` is applied at the goal. `En` and `AE` are the runtime's: the
//! shield propagates the same grid inside every query, so there must be one
//! implementation.

use forshield_runtime::env::{ae, en, Tank};
use forshield_runtime::shield::{Obs, Phase};

use crate::world::World;

/// The dynamic part of an episode.
#[derive(Clone, Debug, PartialEq)]
pub struct State {
    pub grid: Vec<u8>,
    pub cell: (u32, u32),
    pub tank: Tank,
    /// Mission time (s).
    pub time: f64,
    /// Environment transitions applied so far: `floor(time / period)`.
    pub epoch: u32,
    /// Executed goals.
    pub steps: u32,
}

/// What one executed goal did.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Outcome {
    pub duration: f64,
    /// Transitions applied during the flight (before `AE`).
    pub transitions: u32,
    /// The tank was filled at a water cell.
    pub filled: bool,
    /// A fire was lowered by one intensity.
    pub doused: bool,
    /// No FIRE cell remains.
    pub done: bool,
}

impl State {
    pub fn initial(world: &World) -> State {
        State {
            grid: world.map.clone(),
            cell: world.start,
            tank: world.start_tank(),
            time: 0.0,
            epoch: 0,
            steps: 0,
        }
    }

    /// Time since the last transition, in `[0, period)`.
    pub fn phase(&self, world: &World) -> f64 {
        let p = self.time - self.epoch as f64 * world.period;
        // `time - n P` is exact enough; guard the open upper end against rounding.
        if p >= world.period {
            f64::from_bits(world.period.to_bits() - 1)
        } else {
            p.max(0.0)
        }
    }

    /// The shield's observation with known phase.
    pub fn obs(&self, world: &World) -> Obs {
        Obs {
            cell: self.cell,
            tank: self.tank,
            phase: Phase::Known(self.phase(world)),
        }
    }

    pub fn done(&self) -> bool {
        !World::has_fire(&self.grid)
    }

    /// Flies to `goal` and applies the environment (no safety check here:
    /// that is the shield method's business).
    pub fn step(&mut self, world: &World, goal: (u32, u32)) -> Outcome {
        let duration = world.duration(self.cell, goal);
        let arrive = self.time + duration;
        let mut transitions = 0;
        let mut buf = vec![0u8; self.grid.len()];
        while (self.epoch as f64 + 1.0) * world.period <= arrive {
            if World::has_fire(&self.grid) {
                en(&world.model, world.rows, world.cols, &self.grid, &mut buf).expect("valid grid");
                std::mem::swap(&mut self.grid, &mut buf);
            }
            self.epoch += 1;
            transitions += 1;
        }
        let before = self.grid[world.index_of(goal)];
        let tank_before = self.tank;
        self.tank = ae(&mut self.grid, world.cols, goal, self.tank);
        let after = self.grid[world.index_of(goal)];
        self.cell = goal;
        self.time = arrive;
        self.steps += 1;
        Outcome {
            duration,
            transitions,
            filled: tank_before == Tank::Empty && self.tank == Tank::Full,
            doused: before != after,
            done: self.done(),
        }
    }

    /// The grid after `n` more transitions (no `AE`), for checks over time.
    pub fn propagate(world: &World, grid: &[u8], n: u32) -> Vec<u8> {
        let mut g = grid.to_vec();
        let mut buf = vec![0u8; g.len()];
        for _ in 0..n {
            if !World::has_fire(&g) {
                break;
            }
            en(&world.model, world.rows, world.cols, &g, &mut buf).expect("valid grid");
            std::mem::swap(&mut g, &mut buf);
        }
        g
    }
}

/// Length of the observation vector of a world.
pub fn obs_len(world: &World) -> usize {
    9 * world.cells() + 2
}

/// The learner's observation: one-hot cell states (8 per cell), the drone's
/// cell one-hot, the tank, and phase/period. Never the kernel.
pub fn observe(world: &World, s: &State, out: &mut [f32]) {
    let n = world.cells();
    debug_assert_eq!(out.len(), obs_len(world));
    out.fill(0.0);
    for (i, &code) in s.grid.iter().enumerate() {
        out[i * 8 + (code as usize - 1)] = 1.0;
    }
    out[8 * n + world.index_of(s.cell)] = 1.0;
    out[9 * n] = if s.tank == Tank::Full { 1.0 } else { 0.0 };
    out[9 * n + 1] = (s.phase(world) / world.period) as f32;
}
