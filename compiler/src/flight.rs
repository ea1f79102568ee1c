//! What the reach engine hands to the table builder: one sound tube per
//! displacement, and its footprint. Plain data, no behaviour, so that the
//! table writer, `inspect`, `verify` and `plot` share one vocabulary.

/// Why a flight could not be verified. Every goal with this displacement is
/// then unsafe (fail closed).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
pub enum Unverified {
    /// The enclosure did not fit inside `Grd(d)` by `T(d) + settle_max`.
    NotSettled,
    /// The enclosure left the altitude band `[z_min, z_max]`.
    Altitude,
    /// The enclosure stopped being finite or an a-priori bound failed.
    Diverged,
}

/// A flight's verdict.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
pub enum Status {
    Verified,
    Unverified(Unverified),
}

/// Enclosure of the full 9-D state over one integration step `[t0, t1]`
/// (seconds from the flight's start). Positions are relative to the start
/// cell's centre in x and y; z is absolute altitude. `lo[i] <= hi[i]`.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct TubeStep {
    pub t0: f64,
    pub t1: f64,
    pub lo: [f64; 9],
    pub hi: [f64; 9],
}

/// A footprint window: every cell (as `(dr, dc)` offset from the start cell)
/// that the drone's disc may overlap at any time in `[t0, t1]`. A superset of
/// the truth, never a subset. Cells are sorted and unique.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Window {
    pub t0: f64,
    pub t1: f64,
    pub cells: Vec<[i32; 2]>,
}

/// One compiled flight from the whole box `Grd(origin)` to displacement `d`.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Flight {
    /// `(dr, dc)` in cells.
    pub d: [i32; 2],
    /// Reference duration `T(|d| L)` (MODEL.md): what mission time advances by.
    pub duration: f64,
    pub status: Status,
    /// `t*`: the first checked time `>= duration` at which the whole
    /// enclosure lies in `Grd(d)`. For an unverified flight, the time at which
    /// the computation stopped.
    pub t_end: f64,
    /// The tube, step by step, covering `[0, t_end]` without gaps.
    pub steps: Vec<TubeStep>,
    /// The footprint, covering `[0, t_end]` without gaps, in time order.
    pub windows: Vec<Window>,
}

impl Flight {
    pub fn verified(&self) -> bool {
        self.status == Status::Verified
    }
}
