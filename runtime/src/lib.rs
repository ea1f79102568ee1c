//! FoRShield runtime: reads a compiled safety table in place and answers the
//! shield query `Sh(o, se, g)` of `ENVIRONMENT.md` — for one goal
//! ([`shield::check`]) or as the safe-goal mask a learner needs
//! ([`shield::safe_goals`]).
//!
//! Why it is built this way: an onboard planner embeds it (the table from an
//! aligned `include_bytes!` or a memory map) and a learner links against it,
//! so it is `#![no_std]`, never allocates (scratch memory is supplied by the
//! caller), and treats the table as untrusted input: [`table::Table::from_bytes`]
//! validates every offset, count and enum up front, and everything after that
//! only indexes with proven ranges. Its only dependency is `blake3` (without
//! default features) for the content hash.
//!
//! Unsafe code: the crate denies it everywhere. The one exception is the
//! `std`-only memory map in [`file`] (`memmap2::Mmap::map` is `unsafe`
//! because another process could modify or truncate a mapped file); that
//! module alone allows it, for that one call, and documents the rule that
//! makes it sound here: a table file is never modified once written — the
//! compiler only renames complete new files into place. Without the `std`
//! feature the crate contains no unsafe code at all.
//!
//! Modules:
//! - [`env`]: cell states, the environment model, `En` and `AE`;
//! - [`table`]: the wire format, its validating reader and lookups;
//! - [`shield`]: the query, verdicts and scratch memory;
//! - [`hash`]: the content hash;
//! - `file` (feature `std`): `file::TableFile`, a table opened from disk;
//! - `writer` (feature `std`): `writer::encode`, the one encoder of the
//!   format (the compiler's writer, tests and benches all use it).

#![no_std]
#![deny(unsafe_code)]

#[cfg(feature = "std")]
extern crate std;

pub mod env;
pub mod hash;
pub mod shield;
pub mod table;

#[cfg(feature = "std")]
pub mod file;
#[cfg(feature = "std")]
pub mod writer;

pub use env::{ae, en, CellState, EnvError, EnvModel, Tank};
pub use shield::{check, safe_goals, Obs, Phase, QueryError, Reason, Scratch, Shield, Verdict};
pub use table::{FlightStatus, Geometry, Table, TableError};

#[cfg(feature = "std")]
pub use file::{OpenError, TableFile};
