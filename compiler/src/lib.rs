//! `shieldc`: the FoRShield offline compiler.
//!
//! Data flows spec → [`model`] → [`reach`] (sound tubes) → [`footprint`]
//! (cells per time window) → table. See `docs/ARCHITECTURE.md`.

// `a * &b` with `b: Copy` is deliberate: a Taylor model is kilobytes, and
// by value every use copies it (`scalar::Scalar`).
#![allow(clippy::op_ref)]

pub mod archive;
pub mod bench;
pub mod bench_reach;
pub mod build;
pub mod compile;
pub(crate) mod delta;
pub mod flight;
pub mod footprint;
pub mod inspect;
pub mod interval;
pub mod model;
pub mod opening;
pub mod plot;
pub mod provenance;
pub mod query;
pub mod reach;
pub mod scalar;
pub(crate) mod simd;
pub mod spec;
pub mod split;
pub mod symmetry;
pub mod table;
pub mod tm;
pub mod verify;
