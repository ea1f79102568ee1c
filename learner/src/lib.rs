//! FoRShield learner: the fire-fighting MDP ([`env`]), the exact optimal
//! planner ([`solve`]), the shield methods and unsafe-trajectory measurement
//! ([`safety`]), the actor-critic ([`agent`], [`train`]) and the thesis's
//! experiments ([`experiment`]).

#![allow(clippy::needless_range_loop)] // loops over parallel per-environment arrays

pub mod agent;
pub mod env;
pub mod error;
pub mod experiment;
pub mod figures;
pub mod peri;
pub mod safety;
pub mod solve;
pub mod testing;
pub mod train;
pub mod world;

pub use error::{Error, Result};
pub use world::World;
