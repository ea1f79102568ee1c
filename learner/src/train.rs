//! Shielded actor-critic training (`forshield train`).
//!
//! Rewards: `-T(d)/period` per executed goal, `+done_bonus` on extinguishing,
//! `-penalty` for a proposal the shield refuses (not executed, the planner
//! re-plans from the same state). Discounting is per unit of mission time
//! (`gamma^(T/period)`), so the return orders finished episodes by mission
//! time rather than by goal count.
//!
//! Determinism: every environment has its own seeded RNG, networks are
//! initialised from the run's RNG, tensor ops run single-threaded, and the
//! greedy evaluation happens every `eval_every` updates (not on a clock);
//! the wall-clock budget only decides how many updates run.

use std::collections::HashMap;
use std::path::Path;
use std::time::Instant;

use candle_core::Tensor;
use indicatif::{ProgressBar, ProgressStyle};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::agent::{ActorCritic, Batch, Head, MASKED};
use crate::env::{obs_len, observe, State};
use crate::error::{Error, Result};
use crate::safety::{fsh_safe, Checker, Counters, Method, Shared};
use crate::solve::{solve, SolveOptions};
use crate::world::World;

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Config {
    /// Vectorised A2C with GAE, entropy bonus, advantage normalisation and
    /// (for `fsh`) the runtime's safe-goal mask.
    Default,
    /// The thesis: factored row/column softmax, one-step TD, penalty only.
    Thesis,
}

/// Hyperparameters.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Hyper {
    pub n_envs: usize,
    pub n_steps: usize,
    /// Discount per `period` of mission time.
    pub gamma: f64,
    pub lambda: f64,
    pub lr_actor: f64,
    pub lr_critic: f64,
    pub entropy: f64,
    /// Entropy coefficient reached linearly after `entropy_decay_updates`
    /// updates (None: constant `entropy`).
    #[serde(default)]
    pub entropy_final: Option<f64>,
    #[serde(default)]
    pub entropy_decay_updates: u64,
    pub value_coef: f64,
    pub normalize_advantages: bool,
    pub factored: bool,
    /// Use the method's safe-goal mask as an action mask (fsh, peri: the
    /// shield's; post: its cache of unsafe pairs).
    pub mask: bool,
    pub actor_hidden: Vec<usize>,
    pub critic_hidden: Vec<usize>,
    pub penalty: f64,
    pub done_bonus: f64,
    /// Weight of the potential-based shaping (0: none).
    pub shaping: f64,
    /// Proposals per episode before truncation.
    pub max_proposals: u32,
    /// Mission time before truncation (s).
    pub max_time: f64,
    /// Updates between greedy evaluations.
    pub eval_every: u64,
}

impl Hyper {
    /// The entropy coefficient of update `u` (0-based).
    pub fn entropy_at(&self, u: u64) -> f64 {
        match self.entropy_final {
            Some(f) if self.entropy_decay_updates > 0 => {
                let x = (u as f64 / self.entropy_decay_updates as f64).min(1.0);
                self.entropy + (f - self.entropy) * x
            }
            Some(f) => f,
            None => self.entropy,
        }
    }

    pub fn for_config(config: Config, method: Method) -> Hyper {
        match config {
            Config::Default => Hyper {
                n_envs: 16,
                n_steps: 8,
                gamma: 0.95,
                lambda: 0.95,
                lr_actor: 5e-4,
                lr_critic: 1e-3,
                entropy: 0.15,
                entropy_final: None,
                entropy_decay_updates: 0,
                value_coef: 0.5,
                normalize_advantages: true,
                factored: false,
                mask: method.masks(),
                actor_hidden: vec![256, 128, 64],
                critic_hidden: vec![128, 64],
                penalty: 1.0,
                done_bonus: 1.0,
                shaping: 0.5,
                max_proposals: 150,
                max_time: 2000.0,
                eval_every: 25,
            },
            Config::Thesis => Hyper {
                n_envs: 1,
                n_steps: 1,
                gamma: 0.95,
                lambda: 0.0,
                lr_actor: 1e-4,
                lr_critic: 1e-3,
                entropy: 0.0,
                entropy_final: None,
                entropy_decay_updates: 0,
                value_coef: 1.0,
                normalize_advantages: false,
                factored: true,
                mask: false,
                actor_hidden: vec![256, 128, 64],
                critic_hidden: vec![128, 64],
                penalty: 10.0,
                done_bonus: 1.0,
                shaping: 0.0,
                max_proposals: 150,
                max_time: 2000.0,
                eval_every: 400,
            },
        }
    }
}

#[derive(Clone, Debug)]
pub struct TrainOptions {
    pub method: Method,
    pub seed: u64,
    pub config: Config,
    /// Wall-clock budget.
    pub minutes: f64,
    /// Stop once the greedy planner is within this fraction of the optimum
    /// (negative: never stop early).
    pub target_gap: f64,
    /// Stop after this many updates (reproducible budget).
    pub max_updates: Option<u64>,
    pub progress: bool,
    /// Overrides the configuration's hyperparameters.
    pub hyper: Option<Hyper>,
    /// `peri`: compute each displacement's tube once per run (shared by all
    /// environments) instead of at every query.
    pub peri_cache: bool,
}

impl Default for TrainOptions {
    fn default() -> Self {
        TrainOptions {
            method: Method::Fsh,
            seed: 0,
            config: Config::Default,
            minutes: 10.0,
            target_gap: 0.0,
            max_updates: None,
            progress: false,
            hyper: None,
            peri_cache: true,
        }
    }
}

/// One point of the learning curve.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct CurvePoint {
    pub seconds: f64,
    pub updates: u64,
    pub episodes: u64,
    /// Mean return of the last finished episodes.
    pub mean_return: f64,
    /// Mean mission time of the last extinguishing episodes.
    pub mean_mission_time: Option<f64>,
    pub greedy_mission_time: Option<f64>,
}

/// `result.json`.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct RunResult {
    pub scenario: String,
    pub method: String,
    pub seed: u64,
    pub config: Config,
    /// The greedy learned planner's mission time (null: it does not extinguish).
    pub mission_time: Option<f64>,
    pub optimal_mission_time: Option<f64>,
    /// `mission_time / optimal - 1`.
    pub gap: Option<f64>,
    pub training_seconds: f64,
    /// Training seconds until the greedy planner first reached its final mission time.
    pub seconds_to_best: Option<f64>,
    pub verification_seconds: f64,
    pub total_verifications: u64,
    pub unsafe_verifications: u64,
    pub unsafe_trajectories: u64,
    pub executed_goals: u64,
    pub rejected_proposals: u64,
    pub mask_queries: u64,
    pub trajectory_seconds: f64,
    /// `peri`: tubes the reach engine computed, and their seconds (included
    /// in `verification_seconds`).
    #[serde(default)]
    pub tube_computations: u64,
    #[serde(default)]
    pub tube_seconds: f64,
    /// `peri`: whether tubes were cached per displacement within the run.
    #[serde(default)]
    pub peri_cache: bool,
    /// Executed goals of the final greedy plan that the sound shield (the
    /// table) refuses, for every method.
    #[serde(default)]
    pub greedy_unsafe_goals: u64,
    /// `post`: greedy evaluations whose plan had a goal the sound shield
    /// refused (each added its unsafe pairs to the cache), and the cache's
    /// final size.
    #[serde(default)]
    pub post_rounds: u64,
    #[serde(default)]
    pub post_cached_pairs: u64,
    /// `post`: training seconds until the first greedy plan with no unsafe
    /// goal that extinguishes.
    #[serde(default)]
    pub post_seconds_to_clean: Option<f64>,
    pub episodes: u64,
    pub updates: u64,
    /// The greedy plan (goal cells).
    pub greedy_plan: Vec<[u32; 2]>,
    /// Unsafe trajectories of the greedy plan's flights (one sample each).
    pub greedy_unsafe_trajectories: u64,
    pub table_hash: String,
    pub hyper: Hyper,
    pub curve: Vec<CurvePoint>,
}

/// One environment of the vector.
struct Slot {
    state: State,
    rng: ChaCha8Rng,
    checker: Checker,
    mask: Vec<bool>,
    proposals: u32,
    ret: f64,
    discount: f64,
}

struct StepResult {
    reward: f32,
    /// Truncated (time or proposal cap, not extinguished): the observation
    /// of the final state and its discount, to bootstrap from.
    truncated: Option<(Vec<f32>, f32)>,
    /// Discount to the next state (0 at episode end).
    gamma: f32,
    /// Finished episode: (return, mission time if extinguished).
    finished: Option<(f64, Option<f64>)>,
}

impl Slot {
    fn reset(&mut self, world: &World, h: &Hyper) {
        self.state = State::initial(world);
        self.proposals = 0;
        self.ret = 0.0;
        self.discount = 1.0;
        self.refresh_mask(world, h);
    }

    fn refresh_mask(&mut self, world: &World, h: &Hyper) {
        if h.mask {
            let n = self.checker.mask(world, &self.state, &mut self.mask);
            if n == 0 {
                // No safe goal at all: nothing is allowed; the episode is stuck.
                self.mask.fill(false);
            }
        } else {
            self.mask.fill(true);
        }
    }

    fn step(&mut self, world: &World, h: &Hyper, action: usize) -> StepResult {
        let goal = world.cell_of(action);
        self.proposals += 1;
        let safe = if h.mask {
            self.mask[action]
        } else {
            let s = self.state.clone();
            self.checker.allowed(world, &s, goal, &mut self.rng)
        };
        let (reward, gamma, done) = if !safe {
            self.checker.counters.rejected += 1;
            (-h.penalty, 1.0, false)
        } else {
            let s = self.state.clone();
            let phi0 = potential(&s, h);
            self.checker
                .record_execution(world, &s, goal, &mut self.rng);
            let o = self.state.step(world, goal);
            let g = h.gamma.powf(o.duration / world.period);
            let phi1 = if o.done {
                0.0
            } else {
                potential(&self.state, h)
            };
            let r = -o.duration / world.period + if o.done { h.done_bonus } else { 0.0 };
            (r + g * phi1 - phi0, g, o.done)
        };
        self.ret += self.discount * reward;
        self.discount *= gamma;
        let truncated = self.proposals >= h.max_proposals || self.state.time >= h.max_time;
        let stuck = h.mask && !done && {
            self.refresh_mask(world, h);
            !self.mask.iter().any(|&m| m)
        };
        if done || truncated || stuck {
            let finished = Some((self.ret, done.then_some(self.state.time)));
            let boot = (!done && !stuck).then(|| {
                let mut o = vec![0f32; obs_len(world)];
                observe(world, &self.state, &mut o);
                (o, gamma as f32)
            });
            self.reset(world, h);
            StepResult {
                reward: reward as f32,
                truncated: boot,
                gamma: 0.0,
                finished,
            }
        } else {
            StepResult {
                reward: reward as f32,
                truncated: None,
                gamma: gamma as f32,
                finished: None,
            }
        }
    }
}

/// Shaping potential (potential-based, so optimal policies are kept): minus
/// the legs still needed, about two per fire intensity unit, one fewer with
/// a full tank, times `h.shaping`.
fn potential(s: &State, h: &Hyper) -> f64 {
    let units: u32 = s
        .grid
        .iter()
        .map(|&c| if (1..=4).contains(&c) { c as u32 } else { 0 })
        .sum();
    let full = (s.tank == forshield_runtime::env::Tank::Full) as u32;
    -h.shaping * (2 * units).saturating_sub(full) as f64
}

fn sample(probs: &[f32], rng: &mut impl Rng) -> usize {
    let total: f32 = probs.iter().sum();
    let mut u = rng.random::<f32>() * total;
    for (i, &p) in probs.iter().enumerate() {
        if u < p {
            return i;
        }
        u -= p;
    }
    probs.iter().rposition(|&p| p > 0.0).unwrap_or(0)
}

/// A greedy rollout.
#[derive(Debug)]
pub struct Greedy {
    /// Mission time if it extinguished.
    pub mission_time: Option<f64>,
    pub plan: Vec<[u32; 2]>,
    /// Executed goals whose simulated flight entered U.
    pub unsafe_trajectories: u64,
    /// Executed goals the sound shield (the table) refuses.
    pub unsafe_goals: u64,
    /// The rollout's checker counters (for `post`: its verifications).
    pub counters: Counters,
}

/// Greedy rollout of the learned planner: the most probable goal allowed by
/// the mask; a goal the method refuses is excluded and the planner re-plans
/// in the same state. Every executed goal is also checked with the table's
/// shield (`unsafe_goals`); for `post` that check is the method's counted
/// verification, and every goal of every state the plan passes is verified
/// too, the refused ones going to the cache (the rollout still flies a
/// refused goal: it verifies what the policy would do).
pub fn greedy(
    world: &World,
    ac: &ActorCritic,
    h: &Hyper,
    method: Method,
    shared: &Shared,
    seed: u64,
) -> Result<Greedy> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x9e37_79b9_7f4a_7c15);
    let mut checker = Checker::with_shared(world, method, shared);
    let mut scratch = vec![0u8; world.scratch_len()];
    let mut s = State::initial(world);
    let n = world.cells();
    let mut obs = vec![0f32; obs_len(world)];
    let mut mask = vec![true; n];
    let mut rejected = vec![false; n];
    let mut plan = Vec::new();
    let mut unsafe_trajectories = 0;
    let mut unsafe_goals = 0;
    for _ in 0..h.max_proposals {
        if s.done() {
            break;
        }
        if h.mask {
            checker.mask(world, &s, &mut mask);
        }
        observe(world, &s, &mut obs);
        let bias: Vec<f32> = mask.iter().map(|&m| if m { 0.0 } else { MASKED }).collect();
        let p = ac.probs(
            &obs,
            1,
            if h.mask && !h.factored {
                Some(&bias)
            } else {
                None
            },
        )?;
        let best = (0..n)
            .filter(|&g| mask[g] && !rejected[g])
            .max_by(|&a, &b| p[a].total_cmp(&p[b]).then(b.cmp(&a)));
        let Some(g) = best else {
            break;
        };
        let goal = world.cell_of(g);
        if !h.mask && !checker.allowed(world, &s, goal, &mut rng) {
            rejected[g] = true;
            continue;
        }
        let safe = if method == Method::Post {
            // Cache every refused goal of the states the plan passes, not
            // only the policy's: the next greedy plan would try another one.
            checker.post_verify_all(world, &s);
            checker.verify(world, &s, goal, &mut rng)
        } else {
            fsh_safe(world, &s, goal, &mut scratch)
        };
        unsafe_goals += !safe as u64;
        unsafe_trajectories += checker.record_execution(world, &s, goal, &mut rng) as u64;
        s.step(world, goal);
        plan.push([goal.0, goal.1]);
        rejected.fill(false);
        if s.time >= h.max_time {
            break;
        }
    }
    Ok(Greedy {
        mission_time: s.done().then_some(s.time),
        plan,
        unsafe_trajectories,
        unsafe_goals,
        counters: checker.counters,
    })
}

/// Threads stepping the environments (`FORSHIELD_ENV_THREADS`, default:
/// the machine's cores up to 4). Stepping dominates (each executed goal's
/// flight is simulated), so it is parallel while tensor ops stay on one thread.
fn env_threads() -> usize {
    std::env::var("FORSHIELD_ENV_THREADS")
        .ok()
        .and_then(|s| s.parse().ok())
        .filter(|&n: &usize| n > 0)
        .unwrap_or_else(|| {
            std::thread::available_parallelism()
                .map_or(1, |n| n.get())
                .min(4)
        })
}

/// Trains on `world` and returns the result (see [`train_and_write`]).
pub fn train(world: &World, opts: &TrainOptions, checkpoint: Option<&Path>) -> Result<RunResult> {
    // Single-threaded tensor ops (candle reads this per matmul); the
    // environments get their own pool below.
    if std::env::var_os("RAYON_NUM_THREADS").is_none() {
        std::env::set_var("RAYON_NUM_THREADS", "1");
    }
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(env_threads())
        .build()
        .map_err(|e| Error::Other(e.to_string()))?;
    let h = opts
        .hyper
        .clone()
        .unwrap_or_else(|| Hyper::for_config(opts.config, opts.method));
    let optimum = solve(world, &SolveOptions::default()).mission_time;
    let shared = Shared::new(world, opts.method, opts.peri_cache)?;
    // post's verifications happen in the greedy evaluations.
    let mut post_counters = Counters::default();
    let mut post_rounds = 0u64;
    let mut post_seconds_to_clean = None;
    let started = Instant::now();
    let budget = opts.minutes * 60.0;
    let mut rng = ChaCha8Rng::seed_from_u64(opts.seed);
    let n_goals = world.cells();
    let head = if h.factored {
        Head::Factored {
            rows: world.rows as usize,
            cols: world.cols as usize,
        }
    } else {
        Head::Joint { goals: n_goals }
    };
    let olen = obs_len(world);
    let mut ac = ActorCritic::new(
        olen,
        head,
        &h.actor_hidden,
        &h.critic_hidden,
        h.lr_actor,
        h.lr_critic,
        &mut rng,
    )?;
    let mut slots: Vec<Slot> = (0..h.n_envs)
        .map(|i| {
            let mut s = Slot {
                state: State::initial(world),
                rng: ChaCha8Rng::seed_from_u64(
                    opts.seed.wrapping_mul(1_000_003).wrapping_add(i as u64 + 1),
                ),
                checker: Checker::with_shared(world, opts.method, &shared),
                mask: vec![true; n_goals],
                proposals: 0,
                ret: 0.0,
                discount: 1.0,
            };
            s.reset(world, &h);
            s
        })
        .collect();
    let bar = if opts.progress {
        let b = ProgressBar::new(budget.ceil() as u64);
        b.set_style(
            ProgressStyle::with_template("{elapsed_precise} [{bar:30}] {msg}")
                .unwrap_or_else(|_| ProgressStyle::default_bar())
                .progress_chars("=> "),
        );
        b
    } else {
        ProgressBar::hidden()
    };
    let (ne, ns) = (h.n_envs, h.n_steps);
    let mut obs_buf = vec![0f32; ne * olen];
    let mut b_obs = vec![0f32; ns * ne * olen];
    let mut b_act = vec![0u32; ns * ne];
    let mut b_bias = vec![0f32; ns * ne * n_goals];
    let mut b_rew = vec![0f32; ns * ne];
    let mut b_gam = vec![0f32; ns * ne];
    let mut recent_returns: std::collections::VecDeque<f64> = Default::default();
    let mut recent_times: std::collections::VecDeque<f64> = Default::default();
    let mut episodes = 0u64;
    let mut updates = 0u64;
    let mut curve = Vec::new();
    let mut best: Option<(f64, HashMap<String, Tensor>, f64)> = None;
    let mut last_greedy = None;
    let within = |t: f64| {
        optimum.is_some_and(|o| opts.target_gap >= 0.0 && t <= o * (1.0 + opts.target_gap) + 1e-9)
    };
    loop {
        let elapsed = started.elapsed().as_secs_f64();
        if elapsed >= budget || opts.max_updates.is_some_and(|m| updates >= m) {
            break;
        }
        // Rollout.
        for t in 0..ns {
            for (i, s) in slots.iter().enumerate() {
                observe(world, &s.state, &mut obs_buf[i * olen..(i + 1) * olen]);
                let bias = &mut b_bias[(t * ne + i) * n_goals..(t * ne + i + 1) * n_goals];
                for (b, &m) in bias.iter_mut().zip(&s.mask) {
                    *b = if m { 0.0 } else { MASKED };
                }
            }
            b_obs[t * ne * olen..(t + 1) * ne * olen].copy_from_slice(&obs_buf);
            let bias_t = &b_bias[t * ne * n_goals..(t + 1) * ne * n_goals];
            let probs = ac.probs(&obs_buf, ne, if h.mask { Some(bias_t) } else { None })?;
            let actions: Vec<usize> = (0..ne)
                .map(|i| {
                    let p = &probs[i * n_goals..(i + 1) * n_goals];
                    sample(p, &mut slots[i].rng)
                })
                .collect();
            let results: Vec<StepResult> = pool.install(|| {
                slots
                    .par_iter_mut()
                    .zip(actions.par_iter())
                    .map(|(s, &a)| s.step(world, &h, a))
                    .collect()
            });
            // Bootstrap truncated episodes from their final state's value.
            let trunc: Vec<(usize, Vec<f32>, f32)> = results
                .iter()
                .enumerate()
                .filter_map(|(i, r)| r.truncated.as_ref().map(|(o, g)| (i, o.clone(), *g)))
                .collect();
            let mut boot_add = vec![0f32; ne];
            if !trunc.is_empty() {
                let flat: Vec<f32> = trunc
                    .iter()
                    .flat_map(|(_, o, _)| o.iter().copied())
                    .collect();
                let v = ac.values(&flat, trunc.len())?;
                for ((i, _, g), v) in trunc.iter().zip(v) {
                    boot_add[*i] = g * v;
                }
            }
            for (i, r) in results.into_iter().enumerate() {
                b_act[t * ne + i] = actions[i] as u32;
                b_rew[t * ne + i] = r.reward + boot_add[i];
                b_gam[t * ne + i] = r.gamma;
                if let Some((ret, time)) = r.finished {
                    episodes += 1;
                    recent_returns.push_back(ret);
                    if recent_returns.len() > 100 {
                        recent_returns.pop_front();
                    }
                    if let Some(t) = time {
                        recent_times.push_back(t);
                        if recent_times.len() > 100 {
                            recent_times.pop_front();
                        }
                    }
                }
            }
        }
        // Advantages (GAE with per-transition discounts).
        for (i, s) in slots.iter().enumerate() {
            observe(world, &s.state, &mut obs_buf[i * olen..(i + 1) * olen]);
        }
        let boot = ac.values(&obs_buf, ne)?;
        let vals = ac.values(&b_obs, ns * ne)?;
        let mut adv = vec![0f32; ns * ne];
        let mut ret = vec![0f32; ns * ne];
        for i in 0..ne {
            let mut next_v = boot[i];
            let mut next_a = 0f32;
            for t in (0..ns).rev() {
                let k = t * ne + i;
                let g = b_gam[k];
                let delta = b_rew[k] + g * next_v - vals[k];
                next_a = delta + g * h.lambda as f32 * next_a;
                adv[k] = next_a;
                ret[k] = next_a + vals[k];
                next_v = vals[k];
            }
        }
        if h.normalize_advantages && adv.len() > 1 {
            let m = adv.iter().sum::<f32>() / adv.len() as f32;
            let v = adv.iter().map(|a| (a - m) * (a - m)).sum::<f32>() / adv.len() as f32;
            let sd = v.sqrt().max(1e-6);
            for a in &mut adv {
                *a = (*a - m) / sd;
            }
        }
        ac.update(
            &Batch {
                obs: &b_obs,
                actions: &b_act,
                mask_bias: if h.mask { Some(&b_bias) } else { None },
                advantages: &adv,
                returns: &ret,
            },
            h.entropy_at(updates),
            h.value_coef,
        )?;
        updates += 1;
        if updates % h.eval_every == 0 {
            let g = greedy(world, &ac, &h, opts.method, &shared, opts.seed)?;
            let secs = started.elapsed().as_secs_f64();
            if opts.method == Method::Post {
                post_counters.add(&g.counters);
                post_rounds += (g.unsafe_goals > 0) as u64;
                if g.unsafe_goals == 0 && g.mission_time.is_some() {
                    post_seconds_to_clean.get_or_insert(secs);
                }
            }
            // post: only a plan the sound shield passes entirely counts.
            let gt = g
                .mission_time
                .filter(|_| opts.method != Method::Post || g.unsafe_goals == 0);
            last_greedy = gt;
            let mean_return = if recent_returns.is_empty() {
                0.0
            } else {
                recent_returns.iter().sum::<f64>() / recent_returns.len() as f64
            };
            let mean_time = (!recent_times.is_empty())
                .then(|| recent_times.iter().sum::<f64>() / recent_times.len() as f64);
            curve.push(CurvePoint {
                seconds: secs,
                updates,
                episodes,
                mean_return,
                mean_mission_time: mean_time,
                greedy_mission_time: gt,
            });
            if let Some(t) = gt {
                if best.as_ref().is_none_or(|(b, _, _)| t < *b - 1e-9) {
                    best = Some((t, ac.snapshot()?, secs));
                }
            }
            bar.set_position(secs as u64);
            bar.set_message(format!(
                "ep {episodes} return {mean_return:.2} mission {} greedy {} best {} opt {}",
                mean_time.map_or("-".into(), |t| format!("{t:.1}")),
                gt.map_or("-".into(), |t| format!("{t:.1}")),
                best.as_ref().map_or("-".into(), |b| format!("{:.1}", b.0)),
                optimum.map_or("-".into(), |t| format!("{t:.1}")),
            ));
            if best.as_ref().is_some_and(|b| within(b.0)) {
                break;
            }
        }
    }
    let _ = last_greedy;
    bar.finish_and_clear();
    let training_seconds = started.elapsed().as_secs_f64();
    let seconds_to_best = best.as_ref().map(|b| b.2);
    if let Some((_, snap, _)) = &best {
        ac.restore(snap)?;
    }
    if let Some(p) = checkpoint {
        ac.save(p)?;
    }
    let fin = greedy(world, &ac, &h, opts.method, &shared, opts.seed)?;
    let mut counters = Counters::default();
    for s in &slots {
        counters.add(&s.checker.counters);
    }
    if opts.method == Method::Post {
        post_counters.add(&fin.counters);
        counters.add(&post_counters);
    }
    let (mission_time, greedy_plan, greedy_unsafe) =
        (fin.mission_time, fin.plan, fin.unsafe_trajectories);
    let hash = world.table.stored_hash();
    Ok(RunResult {
        scenario: world.name.clone(),
        method: opts.method.name().into(),
        seed: opts.seed,
        config: opts.config,
        mission_time,
        optimal_mission_time: optimum,
        gap: mission_time.zip(optimum).map(|(m, o)| m / o - 1.0),
        training_seconds,
        seconds_to_best,
        verification_seconds: counters.verification_seconds,
        total_verifications: counters.total_verifications,
        unsafe_verifications: counters.unsafe_verifications,
        unsafe_trajectories: counters.unsafe_trajectories,
        executed_goals: counters.executed,
        rejected_proposals: counters.rejected,
        mask_queries: counters.mask_queries,
        trajectory_seconds: counters.trajectory_seconds,
        tube_computations: counters.tube_computations,
        tube_seconds: counters.tube_seconds,
        peri_cache: opts.method == Method::Peri && opts.peri_cache,
        greedy_unsafe_goals: fin.unsafe_goals,
        post_rounds,
        post_cached_pairs: shared.post.as_ref().map_or(0, |c| c.len() as u64),
        post_seconds_to_clean,
        episodes,
        updates,
        greedy_plan,
        greedy_unsafe_trajectories: greedy_unsafe,
        table_hash: hash.iter().map(|b| format!("{b:02x}")).collect(),
        hyper: h,
        curve,
    })
}

/// Trains and writes `out/result.json`, `out/checkpoint.safetensors` and
/// `out/curve.csv`.
pub fn train_and_write(world: &World, opts: &TrainOptions, out: &Path) -> Result<RunResult> {
    std::fs::create_dir_all(out).map_err(|e| Error::io(out, e))?;
    let r = train(world, opts, Some(&out.join("checkpoint.safetensors")))?;
    let json = serde_json::to_string_pretty(&r).map_err(|e| Error::Other(e.to_string()))?;
    let p = out.join("result.json");
    std::fs::write(&p, json).map_err(|e| Error::io(&p, e))?;
    let mut csv = String::from(
        "seconds,updates,episodes,mean_return,mean_mission_time,greedy_mission_time\n",
    );
    for c in &r.curve {
        csv.push_str(&format!(
            "{:.3},{},{},{:.4},{},{}\n",
            c.seconds,
            c.updates,
            c.episodes,
            c.mean_return,
            c.mean_mission_time
                .map_or(String::new(), |t| format!("{t:.3}")),
            c.greedy_mission_time
                .map_or(String::new(), |t| format!("{t:.3}"))
        ));
    }
    let p = out.join("curve.csv");
    std::fs::write(&p, csv).map_err(|e| Error::io(&p, e))?;
    Ok(r)
}
