//! Actor and critic networks (candle, CPU, f32).
//!
//! Weights are initialised from the run's seeded RNG (PyTorch's default
//! `U(-1/sqrt(fan_in), 1/sqrt(fan_in))`), not candle's unseeded generator,
//! so a run is reproducible for a fixed seed.

use std::collections::HashMap;
use std::path::Path;

use candle_core::{DType, Device, Tensor, Var, D};
use candle_nn::{AdamW, Optimizer, ParamsAdamW};
use rand::Rng;

use crate::error::Result;

/// A fully connected ReLU network with a linear output layer.
pub struct Mlp {
    name: String,
    layers: Vec<(Var, Var)>,
}

impl Mlp {
    pub fn new(name: &str, sizes: &[usize], rng: &mut impl Rng) -> Result<Mlp> {
        let mut layers = Vec::new();
        for w in sizes.windows(2) {
            let (fan_in, fan_out) = (w[0], w[1]);
            let bound = 1.0 / (fan_in as f32).sqrt();
            let wv: Vec<f32> = (0..fan_in * fan_out)
                .map(|_| rng.random_range(-bound..bound))
                .collect();
            let bv: Vec<f32> = (0..fan_out)
                .map(|_| rng.random_range(-bound..bound))
                .collect();
            let wt = Tensor::from_vec(wv, (fan_out, fan_in), &Device::Cpu)?;
            let bt = Tensor::from_vec(bv, fan_out, &Device::Cpu)?;
            layers.push((Var::from_tensor(&wt)?, Var::from_tensor(&bt)?));
        }
        Ok(Mlp {
            name: name.to_owned(),
            layers,
        })
    }

    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let mut h = x.clone();
        let last = self.layers.len() - 1;
        for (i, (w, b)) in self.layers.iter().enumerate() {
            h = h
                .matmul(&w.as_tensor().t()?)?
                .broadcast_add(b.as_tensor())?;
            if i < last {
                h = h.relu()?;
            }
        }
        Ok(h)
    }

    pub fn vars(&self) -> Vec<Var> {
        self.layers
            .iter()
            .flat_map(|(w, b)| [w.clone(), b.clone()])
            .collect()
    }

    fn tensors(&self, out: &mut HashMap<String, Tensor>) {
        for (i, (w, b)) in self.layers.iter().enumerate() {
            out.insert(format!("{}.{i}.weight", self.name), w.as_tensor().clone());
            out.insert(format!("{}.{i}.bias", self.name), b.as_tensor().clone());
        }
    }

    fn load(&self, from: &HashMap<String, Tensor>) -> Result<()> {
        for (i, (w, b)) in self.layers.iter().enumerate() {
            for (var, kind) in [(w, "weight"), (b, "bias")] {
                let key = format!("{}.{i}.{kind}", self.name);
                let t = from
                    .get(&key)
                    .ok_or_else(|| crate::Error::Other(format!("checkpoint lacks {key}")))?;
                var.set(t)?;
            }
        }
        Ok(())
    }
}

/// How the actor's output is read.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Head {
    /// The thesis: R row logits and C column logits, two softmaxes.
    Factored { rows: usize, cols: usize },
    /// One softmax over all R*C goals (maskable).
    Joint { goals: usize },
}

impl Head {
    pub fn outputs(self) -> usize {
        match self {
            Head::Factored { rows, cols } => rows + cols,
            Head::Joint { goals } => goals,
        }
    }

    pub fn goals(self) -> usize {
        match self {
            Head::Factored { rows, cols } => rows * cols,
            Head::Joint { goals } => goals,
        }
    }
}

/// Actor, critic and their optimisers.
pub struct ActorCritic {
    pub actor: Mlp,
    pub critic: Mlp,
    pub head: Head,
    opt_actor: AdamW,
    opt_critic: AdamW,
}

/// One batch of transitions for an update.
pub struct Batch<'a> {
    /// `[n, obs_len]` row-major.
    pub obs: &'a [f32],
    pub actions: &'a [u32],
    /// `[n, goals]`: 0 allowed, a large negative number masked (joint head).
    pub mask_bias: Option<&'a [f32]>,
    pub advantages: &'a [f32],
    pub returns: &'a [f32],
}

/// Losses of one update (for logging).
#[derive(Clone, Copy, Debug, Default)]
pub struct Losses {
    pub policy: f32,
    pub value: f32,
    pub entropy: f32,
}

/// The bias a masked goal gets: large, finite (0 * bias stays 0 in the
/// entropy), and far below any logit.
pub const MASKED: f32 = -1.0e9;

impl ActorCritic {
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        obs_len: usize,
        head: Head,
        actor_hidden: &[usize],
        critic_hidden: &[usize],
        lr_actor: f64,
        lr_critic: f64,
        rng: &mut impl Rng,
    ) -> Result<ActorCritic> {
        let mut a = vec![obs_len];
        a.extend_from_slice(actor_hidden);
        a.push(head.outputs());
        let mut c = vec![obs_len];
        c.extend_from_slice(critic_hidden);
        c.push(1);
        let actor = Mlp::new("actor", &a, rng)?;
        let critic = Mlp::new("critic", &c, rng)?;
        let p = |lr| ParamsAdamW {
            lr,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
            weight_decay: 0.0,
        };
        let opt_actor = AdamW::new(actor.vars(), p(lr_actor))?;
        let opt_critic = AdamW::new(critic.vars(), p(lr_critic))?;
        Ok(ActorCritic {
            actor,
            critic,
            head,
            opt_actor,
            opt_critic,
        })
    }

    fn obs_tensor(obs: &[f32], n: usize) -> Result<Tensor> {
        Ok(Tensor::from_slice(obs, (n, obs.len() / n), &Device::Cpu)?)
    }

    /// Goal probabilities `[n * goals]` (row-major), masked if given.
    pub fn probs(&self, obs: &[f32], n: usize, mask_bias: Option<&[f32]>) -> Result<Vec<f32>> {
        let x = Self::obs_tensor(obs, n)?;
        let logits = self.actor.forward(&x)?;
        let p = match self.head {
            Head::Joint { goals } => {
                let l = match mask_bias {
                    Some(m) => logits.add(&Tensor::from_slice(m, (n, goals), &Device::Cpu)?)?,
                    None => logits,
                };
                candle_nn::ops::softmax(&l, D::Minus1)?
            }
            Head::Factored { rows, cols } => {
                let pr = candle_nn::ops::softmax(&logits.narrow(1, 0, rows)?, D::Minus1)?;
                let pc = candle_nn::ops::softmax(&logits.narrow(1, rows, cols)?, D::Minus1)?;
                // Outer product per row: p(r, c) = p_row(r) p_col(c).
                pr.unsqueeze(2)?
                    .broadcast_mul(&pc.unsqueeze(1)?)?
                    .reshape((n, rows * cols))?
            }
        };
        Ok(p.flatten_all()?.to_vec1::<f32>()?)
    }

    /// State values `[n]`.
    pub fn values(&self, obs: &[f32], n: usize) -> Result<Vec<f32>> {
        let x = Self::obs_tensor(obs, n)?;
        Ok(self.critic.forward(&x)?.flatten_all()?.to_vec1::<f32>()?)
    }

    /// One actor-critic update: policy gradient with the given advantages
    /// and an entropy bonus, critic regression to the returns.
    pub fn update(&mut self, b: &Batch<'_>, entropy_coef: f64, value_coef: f64) -> Result<Losses> {
        let n = b.actions.len();
        let dev = Device::Cpu;
        let x = Self::obs_tensor(b.obs, n)?;
        let adv = Tensor::from_slice(b.advantages, n, &dev)?;
        let ret = Tensor::from_slice(b.returns, n, &dev)?;
        let logits = self.actor.forward(&x)?;
        let (logp, entropy) = match self.head {
            Head::Joint { goals } => {
                let l = match b.mask_bias {
                    Some(m) => logits.add(&Tensor::from_slice(m, (n, goals), &dev)?)?,
                    None => logits,
                };
                let lp = candle_nn::ops::log_softmax(&l, D::Minus1)?;
                let a = Tensor::from_slice(b.actions, (n, 1), &dev)?;
                let chosen = lp.gather(&a, 1)?.squeeze(1)?;
                let ent = (lp.exp()? * &lp)?.sum(1)?.neg()?;
                (chosen, ent)
            }
            Head::Factored { rows, cols } => {
                let lr = candle_nn::ops::log_softmax(&logits.narrow(1, 0, rows)?, D::Minus1)?;
                let lc = candle_nn::ops::log_softmax(&logits.narrow(1, rows, cols)?, D::Minus1)?;
                let ar: Vec<u32> = b.actions.iter().map(|&a| a / cols as u32).collect();
                let ac: Vec<u32> = b.actions.iter().map(|&a| a % cols as u32).collect();
                let ar = Tensor::from_vec(ar, (n, 1), &dev)?;
                let ac = Tensor::from_vec(ac, (n, 1), &dev)?;
                let chosen = (lr.gather(&ar, 1)?.squeeze(1)? + lc.gather(&ac, 1)?.squeeze(1)?)?;
                let er = (lr.exp()? * &lr)?.sum(1)?.neg()?;
                let ec = (lc.exp()? * &lc)?.sum(1)?.neg()?;
                (chosen, (er + ec)?)
            }
        };
        let policy_loss = (logp * &adv)?.mean_all()?.neg()?;
        let ent = entropy.mean_all()?;
        let actor_loss = (&policy_loss - (&ent * entropy_coef)?)?;
        self.opt_actor.backward_step(&actor_loss)?;
        let v = self.critic.forward(&x)?.squeeze(1)?;
        let value_loss = (v - &ret)?.sqr()?.mean_all()?;
        self.opt_critic
            .backward_step(&(&value_loss * value_coef)?)?;
        Ok(Losses {
            policy: policy_loss.to_dtype(DType::F32)?.to_scalar::<f32>()?,
            value: value_loss.to_scalar::<f32>()?,
            entropy: ent.to_scalar::<f32>()?,
        })
    }

    /// Copies of the current weights (for keeping the best policy).
    pub fn snapshot(&self) -> Result<HashMap<String, Tensor>> {
        let mut m = HashMap::new();
        self.actor.tensors(&mut m);
        self.critic.tensors(&mut m);
        // Deep copies: the Vars are updated in place.
        let mut out = HashMap::new();
        for (k, t) in m {
            out.insert(k, t.copy()?);
        }
        Ok(out)
    }

    pub fn restore(&self, snap: &HashMap<String, Tensor>) -> Result<()> {
        self.actor.load(snap)?;
        self.critic.load(snap)
    }

    pub fn save(&self, path: &Path) -> Result<()> {
        let snap = self.snapshot()?;
        candle_core::safetensors::save(&snap, path)?;
        Ok(())
    }

    pub fn load(&self, path: &Path) -> Result<()> {
        let m = candle_core::safetensors::load(path, &Device::Cpu)?;
        self.restore(&m)
    }
}
