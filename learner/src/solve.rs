//! The exact minimum mission time over safe goal sequences, safety decided
//! by the runtime's shield with known phase (the yardstick of every run).
//!
//! Two searches, both uniform-cost (Dijkstra) on mission time, popping the
//! earliest label first, so the first popped label without fire is optimal:
//!
//! - [`Search::Merged`]: one label per `(grid, cell, tank)`, the earliest
//!   arrival. Exact only under the premise of [`merged_premise`]; the
//!   argument is written there.
//! - [`Search::Phase`]: one label per `(grid, cell, tank, phase)`. Two labels
//!   with the same exact phase have identical futures up to a time shift of
//!   a multiple of the period (the transitions fall at the same offsets and
//!   the grid is the same), so keeping the earlier is exact without any
//!   premise; it explodes on long missions (phases are sums of flight
//!   times), hence the caps.
//!
//! Safety of each goal is the runtime's batch query `safe_goals` (the same
//! decision as `check` for every goal, sharing one propagation).

use std::cmp::Reverse;
use std::collections::hash_map::Entry;
use std::collections::{BinaryHeap, HashMap};
use std::time::Instant;

use forshield_runtime::env::{CellState, Tank};
use serde::Serialize;

use crate::env::State;
use crate::safety::fsh_mask;
use crate::world::World;

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Search {
    /// `Merged` when its premise holds, else `Phase`.
    Auto,
    Merged,
    Phase,
}

#[derive(Clone, Copy, Debug)]
pub struct SolveOptions {
    pub search: Search,
    /// Labels pushed before giving up (phase search).
    pub max_labels: usize,
    /// Labels arriving later than this are dropped (s).
    pub max_time: f64,
}

impl Default for SolveOptions {
    fn default() -> Self {
        SolveOptions {
            search: Search::Auto,
            max_labels: 20_000_000,
            max_time: 3600.0,
        }
    }
}

#[derive(Clone, Debug, Serialize)]
pub struct PlanStep {
    pub goal: [u32; 2],
    /// Arrival time (s).
    pub time: f64,
    pub tank: &'static str,
    /// The map after arrival (transitions, then `AE`).
    pub map: Vec<String>,
}

#[derive(Clone, Debug, Serialize)]
pub struct Solution {
    pub scenario: String,
    /// `None`: no safe goal sequence extinguishes the fire (within the caps).
    pub mission_time: Option<f64>,
    pub plan: Vec<PlanStep>,
    pub search: Search,
    /// Whether the search finished (not cut by `max_labels`).
    pub complete: bool,
    pub labels: usize,
    pub seconds: f64,
}

/// Whether the merged search is exact for this world.
///
/// Premise: U's states are obstacles plus an upward-closed set of fire
/// intensities (none, or fire_k..fire4), and the fire never dies down by
/// itself (kernel centre >= divisor, so `En(g) >= g`).
///
/// Argument. Order the states extinguished < unlit < fire1 < ... < fire4
/// (obstacle and water only equal to themselves) and grids pointwise. `En` is
/// monotone in this order (burn values are monotone, weights are
/// non-negative, `FIRE(min(n, 4))`/UNLIT is monotone in `n`, extinguished is
/// fixed below everything it can be compared with); with the centre weight
/// at least the divisor it is also inflationary. So for two labels with the
/// same `(grid, cell, tank)` at times `t < t'`, the earlier one following the
/// later one's goal sequence meets at every flight a grid that is `<=` the
/// later one's: it has undergone no more transitions on a grid that is
/// never higher. The unsafe set is upward closed in the order, so every goal
/// that is safe for the later label is safe for the earlier, and the earlier
/// arrives earlier. The one place where this simulation is not literal is
/// `AE` on a cell the earlier label finds unlit where the later one finds
/// fire1 (the earlier keeps its water); the tests compare this search with
/// the phase search and with exhaustive search on small maps. Where the fire
/// cannot spread (a kernel whose only weight is a centre equal to the
/// divisor, scenarios 1 and 3) `En` is the identity, the two labels' futures
/// are the same up to the time shift, and the argument is literal. Measured
/// for the spreading scenarios (`forshield solve --search phase`, which is
/// exact without any premise and is seeded with the merged plan as a bound):
/// scenario 5 completes (1.83 M labels, 9.7 s) and confirms the merged
/// optimum 145.00 s; scenarios 2 and 4 hit the label cap, so their merged
/// optima rest on this argument.
pub fn merged_premise(world: &World) -> bool {
    let mask = world.model.unsafe_mask();
    let mut ok = true;
    let mut seen_unsafe_fire = false;
    for s in CellState::ALL {
        let bad = mask & s.unsafe_bit() != 0;
        match s {
            CellState::Obstacle => {}
            CellState::Fire1 | CellState::Fire2 | CellState::Fire3 | CellState::Fire4 => {
                if seen_unsafe_fire && !bad {
                    ok = false;
                }
                seen_unsafe_fire |= bad;
            }
            _ => ok &= !bad,
        }
    }
    let side = world.model.side() as usize;
    let centre = world.model.kernel()[(side / 2) * side + side / 2];
    ok && centre >= world.model.divisor()
}

#[derive(Clone, PartialEq, Eq, Hash)]
struct Key {
    grid: Vec<u8>,
    cell: (u32, u32),
    full: bool,
    /// Phase bits (phase search) or 0 (merged).
    phase: u64,
}

struct Node {
    state: State,
    parent: usize,
    goal: (u32, u32),
}

/// A lower bound on the remaining mission time, valid when fires never die
/// down by themselves (kernel centre >= divisor): each remaining intensity
/// unit needs its own douse with a fill before it, and every leg between a
/// water cell and a fire cell moves at least one cell (`T(L)`); a fill on
/// the water cell the drone stands on is a hover (`t_min`). Zero otherwise.
fn lower_bound(world: &World, s: &State, inflationary: bool, hop: f64) -> f64 {
    if !inflationary {
        return 0.0;
    }
    let units: u32 = s
        .grid
        .iter()
        .map(|&c| if (1..=4).contains(&c) { c as u32 } else { 0 })
        .sum();
    if units == 0 {
        return 0.0;
    }
    let moving = 2 * units - 1;
    match s.tank {
        Tank::Full => moving as f64 * hop,
        Tank::Empty if s.grid[world.index_of(s.cell)] == forshield_runtime::env::WATER => {
            world.params.t_min + moving as f64 * hop
        }
        Tank::Empty => (moving + 1) as f64 * hop,
    }
}

/// Solves the world from its initial state. The phase search is seeded with
/// the merged search's plan as an upper bound (any plan is one) and uses
/// A* with [`lower_bound`]; if it hits `max_labels` the merged plan is
/// returned with `complete: false`.
pub fn solve(world: &World, opts: &SolveOptions) -> Solution {
    let t0 = Instant::now();
    let search = match opts.search {
        Search::Auto if merged_premise(world) => Search::Merged,
        Search::Auto => Search::Phase,
        s => s,
    };
    let merged = search_once(world, opts, false, f64::INFINITY);
    let mut out = if search == Search::Merged {
        merged
    } else {
        let ub = merged.mission_time.unwrap_or(opts.max_time);
        let phase = search_once(world, opts, true, ub);
        if !phase.complete {
            Solution {
                complete: false,
                ..merged
            }
        } else if phase.mission_time.is_none() && merged.mission_time.is_some() {
            // Nothing strictly better than the bound: the merged plan is optimal.
            Solution {
                labels: merged.labels + phase.labels,
                ..merged
            }
        } else {
            Solution {
                labels: merged.labels + phase.labels,
                ..phase
            }
        }
    };
    out.search = search;
    out.seconds = t0.elapsed().as_secs_f64();
    out
}

fn search_once(world: &World, opts: &SolveOptions, by_phase: bool, upper: f64) -> Solution {
    let key_of = |s: &State| Key {
        grid: s.grid.clone(),
        cell: s.cell,
        full: s.tank == Tank::Full,
        phase: if by_phase {
            s.phase(world).to_bits()
        } else {
            0
        },
    };
    let side = world.model.side() as usize;
    let inflationary = world.model.kernel()[(side / 2) * side + side / 2] >= world.model.divisor();
    let hop = world
        .duration((0, 0), (0, 1.min(world.cols - 1)))
        .min(world.duration((0, 0), (1.min(world.rows - 1), 0)));
    let hop = if world.rows * world.cols > 1 {
        hop.max(world.params.t_min)
    } else {
        0.0
    };
    let h = |s: &State| {
        if by_phase {
            lower_bound(world, s, inflationary, hop)
        } else {
            0.0
        }
    };
    let limit = upper.min(opts.max_time);
    let n = world.cells();
    let mut nodes: Vec<Node> = Vec::new();
    let mut best: HashMap<Key, f64> = HashMap::new();
    // (f bits, insertion order) — non-negative f64 order equals bit order.
    let mut heap: BinaryHeap<Reverse<(u64, usize)>> = BinaryHeap::new();
    let start = State::initial(world);
    best.insert(key_of(&start), 0.0);
    heap.push(Reverse((h(&start).to_bits(), 0)));
    nodes.push(Node {
        state: start,
        parent: usize::MAX,
        goal: world.start,
    });
    let mut scratch = vec![0u8; world.scratch_len()];
    let mut mask = vec![false; n];
    let mut complete = true;
    let mut found = None;
    'search: while let Some(Reverse((_, id))) = heap.pop() {
        let state = nodes[id].state.clone();
        if best.get(&key_of(&state)).is_some_and(|&t| t < state.time) {
            continue;
        }
        if state.done() {
            found = Some(id);
            break;
        }
        fsh_mask(world, &state, &mut mask, &mut scratch);
        for g in 0..n {
            if !mask[g] {
                continue;
            }
            let goal = world.cell_of(g);
            let mut next = state.clone();
            next.step(world, goal);
            let f = next.time + h(&next);
            // The phase search only looks for plans strictly better than `upper`.
            if f > limit || (by_phase && f >= upper) {
                continue;
            }
            match best.entry(key_of(&next)) {
                Entry::Occupied(mut e) => {
                    if *e.get() <= next.time {
                        continue;
                    }
                    e.insert(next.time);
                }
                Entry::Vacant(e) => {
                    e.insert(next.time);
                }
            }
            if nodes.len() >= opts.max_labels {
                complete = false;
                break 'search;
            }
            nodes.push(Node {
                state: next,
                parent: id,
                goal,
            });
            heap.push(Reverse((f.to_bits(), nodes.len() - 1)));
        }
    }
    let mut plan = Vec::new();
    let mission_time = found.map(|id| {
        let mut i = id;
        while nodes[i].parent != usize::MAX {
            let s = &nodes[i].state;
            plan.push(PlanStep {
                goal: [nodes[i].goal.0, nodes[i].goal.1],
                time: s.time,
                tank: if s.tank == Tank::Full {
                    "full"
                } else {
                    "empty"
                },
                map: shieldc::spec::map_to_strings(world.rows, world.cols, &s.grid),
            });
            i = nodes[i].parent;
        }
        plan.reverse();
        nodes[id].state.time
    });
    Solution {
        scenario: world.name.clone(),
        mission_time,
        plan,
        search: if by_phase {
            Search::Phase
        } else {
            Search::Merged
        },
        complete: complete || found.is_some(),
        labels: nodes.len(),
        seconds: 0.0,
    }
}

/// Exhaustive depth-first search over all safe goal sequences of at most
/// `depth` goals (safety by the runtime's single-goal `check`): the minimum
/// mission time, for testing the solver. Exponential; small maps only.
pub fn exhaustive(world: &World, depth: usize) -> Option<f64> {
    fn go(world: &World, s: &State, depth: usize, scratch: &mut [u8], best: &mut Option<f64>) {
        if s.done() {
            if best.is_none_or(|b| s.time < b) {
                *best = Some(s.time);
            }
            return;
        }
        if depth == 0 || best.is_some_and(|b| s.time >= b) {
            return;
        }
        for g in 0..world.cells() {
            let goal = world.cell_of(g);
            if !crate::safety::fsh_safe(world, s, goal, scratch) {
                continue;
            }
            let mut next = s.clone();
            next.step(world, goal);
            go(world, &next, depth - 1, scratch, best);
        }
    }
    let mut scratch = vec![0u8; world.scratch_len()];
    let mut best = None;
    go(
        world,
        &State::initial(world),
        depth,
        &mut scratch,
        &mut best,
    );
    best
}

/// Human-readable plan.
pub fn render(world: &World, sol: &Solution) -> String {
    use std::fmt::Write;
    let mut out = String::new();
    let _ = writeln!(
        out,
        "scenario {} ({}x{}), start ({}, {}), tank empty",
        world.name, world.rows, world.cols, world.start.0, world.start.1
    );
    for row in shieldc::spec::map_to_strings(world.rows, world.cols, &world.map) {
        let _ = writeln!(out, "  {row}");
    }
    match sol.mission_time {
        None => {
            let _ = writeln!(
                out,
                "no safe goal sequence extinguishes the fire{}",
                if sol.complete {
                    ""
                } else {
                    " (search cut at its label cap)"
                }
            );
        }
        Some(t) => {
            for (i, s) in sol.plan.iter().enumerate() {
                let _ = writeln!(
                    out,
                    "{:>3}. goal ({}, {})  arrive {:>8.3} s  tank {:<5}  map {}",
                    i + 1,
                    s.goal[0],
                    s.goal[1],
                    s.time,
                    s.tank,
                    s.map.join(" / ")
                );
            }
            let _ = writeln!(
                out,
                "mission time {t:.3} s in {} goals ({:?} search{}, {} labels, {:.2} s)",
                sol.plan.len(),
                sol.search,
                if sol.complete {
                    ""
                } else {
                    ", NOT proven optimal: label cap"
                },
                sol.labels,
                sol.seconds
            );
        }
    }
    out
}
