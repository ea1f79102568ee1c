//! The shield query `Sh(o, se, g)` (`ENVIRONMENT.md`, "Unsafe states U";
//! `SHIELD.md`, "The runtime"): [`check`] for one goal and [`safe_goals`]
//! for the whole action mask.
//!
//! Why it is built this way:
//! - Fail closed. Every input is checked (grid dimensions against the
//!   table's, slice lengths, cell codes, cell and goal inside the grid, the
//!   phase, the scratch size) and anything wrong is an error, never a verdict.
//! - No allocation. The propagated grids live in caller-supplied [`Scratch`]
//!   memory, sized by [`Scratch::required_len`] from the table's longest
//!   verified tube and the period; epoch 0 is the caller's grid itself.
//! - Cheap. The grid is propagated by `En` only as far as the flight's
//!   windows reach, and stops at a fixed point (`En(g) == g`: every later
//!   epoch is `g`), so a static fire costs one transition; when only states
//!   `En` never touches are unsafe (obstacles, say) it costs none. A single
//!   goal's query propagates only the cells its flight's cells depend on,
//!   and after the first epoch only from a list of fires. A fast path tests
//!   the flight's precomputed union of cells (its bounding box for the
//!   geofence in four comparisons, its cells against every epoch the whole
//!   flight spans); it may only answer "safe". Anything else goes to the exact
//!   check, which alone decides "unsafe" and names the reason: it looks only
//!   at the union cells that are outside the grid or unsafe in some spanned
//!   epoch, only within their stored window span, finds the first failing
//!   window, and reads the reason off that window's literal check (a static
//!   obstacle costs one window, not a scan of all of them).
//!   [`safe_goals`] propagates once for all goals and summarises every cell by
//!   the first epoch at which it is unsafe, so each goal's fast path is one
//!   comparison per union cell.
//!
//! Epochs: transitions happen at every multiple of the period `P`; with
//! phase `p` (time since the last transition) flight time `τ` is absolute
//! time `p + τ`. Epoch `n` is `En^n(grid)` and holds on `(nP, (n+1)P)`; at
//! exactly `nP` both `n-1` and `n` are checked. A window `[t0, t1]` therefore
//! spans epochs `max(0, ceil((p+t0)/P) - 1) ..= floor((p+t1)/P)`, computed
//! with a relative widening of 1e-12 against rounding (it may add an epoch,
//! never drop one). For an unknown phase it is the union over `p ∈ [0, P)`:
//! `max(0, ceil(t0/P) - 1) ..= floor(t1/P) + 1`.
//!
//! Reason order (deterministic, so that outside checkers can reproduce it):
//! the first window in time order that fails; in it, the geofence first (any
//! cell outside the grid), otherwise the first cell in `(dr, dc)` order that is
//! unsafe in any epoch the window spans, at the first such epoch.

use core::fmt;

use crate::env::{self, CellState, EnvError, EnvModel, Region, Tank};
use crate::table::{FlightStatus, FlightView, Table};

/// Time since the last environment transition.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Phase {
    /// Seconds, finite and in `[0, period)`.
    Known(f64),
    /// Every phase must be safe.
    Unknown,
}

/// The observation `o`: the drone's cell, its tank and the phase. The tank
/// does not influence safety (U depends on the grid only); it is part of the
/// observation so that callers pass what they observe.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Obs {
    /// `(row, col)`.
    pub cell: (u32, u32),
    pub tank: Tank,
    pub phase: Phase,
}

/// Why a goal is unsafe.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Reason {
    /// The flight to this displacement is not verified.
    Unverified { status: FlightStatus },
    /// A cell of this window lies outside the grid: the disc may leave the
    /// rectangle.
    Geofence { window: u32 },
    /// `cell` (absolute `(row, col)`) may be overlapped during `window` and is
    /// an obstacle or an unsafe state in `epoch`.
    Cell {
        cell: (u32, u32),
        state: CellState,
        epoch: u32,
        window: u32,
    },
}

impl fmt::Display for Reason {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            Reason::Unverified { status } => write!(f, "unverified flight ({})", status.name()),
            Reason::Geofence { window } => write!(f, "geofence (window {window})"),
            Reason::Cell {
                cell,
                state,
                epoch,
                window,
            } => write!(
                f,
                "{} at ({}, {}) in epoch {epoch} (window {window})",
                state.name(),
                cell.0,
                cell.1
            ),
        }
    }
}

/// The answer.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Verdict {
    Safe,
    Unsafe(Reason),
}

impl Verdict {
    pub fn is_safe(&self) -> bool {
        matches!(self, Verdict::Safe)
    }
}

/// Why a query was refused (fail closed: no verdict).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum QueryError {
    /// The grid's dimensions are not the table's.
    GridDims { table: (u32, u32), grid: (u32, u32) },
    /// The grid slice's length is not `rows * cols`.
    GridLen { expected: usize, got: usize },
    /// A cell code in the grid is invalid.
    BadCode { index: usize, code: u8 },
    /// The drone's cell is outside the grid.
    CellOutside { cell: (u32, u32) },
    /// The goal is outside the grid.
    GoalOutside { goal: (u32, u32) },
    /// The displacement has no flight in the table.
    DisplacementOutside { d: (i32, i32) },
    /// A known phase is not finite or not in `[0, period)`.
    Phase,
    /// The scratch memory is smaller than [`Scratch::required_len`].
    ScratchTooSmall { need: usize, have: usize },
    /// The mask slice's length is not `rows * cols`.
    MaskLen { expected: usize, got: usize },
    /// The environment model was refused.
    Model(EnvError),
}

impl fmt::Display for QueryError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            QueryError::GridDims { table, grid } => write!(
                f,
                "grid is {}x{} but the table is for {}x{}",
                grid.0, grid.1, table.0, table.1
            ),
            QueryError::GridLen { expected, got } => {
                write!(f, "grid has {got} cells, expected {expected}")
            }
            QueryError::BadCode { index, code } => {
                write!(f, "cell {index} has invalid code {code}")
            }
            QueryError::CellOutside { cell } => {
                write!(f, "cell ({}, {}) is outside the grid", cell.0, cell.1)
            }
            QueryError::GoalOutside { goal } => {
                write!(f, "goal ({}, {}) is outside the grid", goal.0, goal.1)
            }
            QueryError::DisplacementOutside { d } => {
                write!(f, "displacement ({}, {}) is not in the table", d.0, d.1)
            }
            QueryError::Phase => write!(f, "phase must be finite and in [0, period)"),
            QueryError::ScratchTooSmall { need, have } => {
                write!(f, "scratch has {have} bytes, need {need}")
            }
            QueryError::MaskLen { expected, got } => {
                write!(f, "mask has {got} entries, expected {expected}")
            }
            QueryError::Model(e) => write!(f, "environment model: {e}"),
        }
    }
}

#[cfg(feature = "std")]
impl std::error::Error for QueryError {}

impl From<EnvError> for QueryError {
    fn from(e: EnvError) -> QueryError {
        match e {
            EnvError::BadCode { index, code } => QueryError::BadCode { index, code },
            other => QueryError::Model(other),
        }
    }
}

// ---------------------------------------------------------------------------
// Epoch arithmetic
// ---------------------------------------------------------------------------

const WIDEN: f64 = 1e-12;

/// `floor(x)` for `x >= 0`, saturating (NaN and negatives give 0). `core` has
/// no `floor`; for `0 <= x < 2^32` truncation is the floor.
#[inline]
fn floor_sat(x: f64) -> u32 {
    if x.is_nan() || x <= 0.0 {
        0
    } else if x >= 4_294_967_295.0 {
        u32::MAX
    } else {
        x as u32
    }
}

#[inline]
fn ceil_sat(x: f64) -> u32 {
    let f = floor_sat(x);
    if x > f as f64 && f < u32::MAX {
        f + 1
    } else {
        f
    }
}

#[inline]
fn widen_down(x: f64) -> f64 {
    x - x.abs() * WIDEN
}

#[inline]
fn widen_up(x: f64) -> f64 {
    x + x.abs() * WIDEN
}

/// The epochs `(lo, hi)` (inclusive) that flight times `[t0, t1]` can overlap
/// (`0 <= t0 <= t1`), conservatively. A known phase's range is clamped to the
/// unknown-phase range, which contains it mathematically; this keeps every
/// query within [`Scratch::required_len`] whatever the rounding.
#[inline]
pub fn epoch_span(phase: Phase, period: f64, t0: f64, t1: f64) -> (u32, u32) {
    let hi_unknown = floor_sat(widen_up(t1 / period)).saturating_add(1);
    match phase {
        Phase::Known(p) => {
            let lo = ceil_sat(widen_down((p + t0) / period)).saturating_sub(1);
            let hi = floor_sat(widen_up((p + t1) / period)).min(hi_unknown);
            (lo.min(hi), hi)
        }
        Phase::Unknown => {
            let lo = ceil_sat(widen_down(t0 / period)).saturating_sub(1);
            (lo.min(hi_unknown), hi_unknown)
        }
    }
}

// ---------------------------------------------------------------------------
// Scratch and propagation
// ---------------------------------------------------------------------------

/// Caller-supplied memory for the propagated grids.
///
/// Layout: `rows * cols` bytes per slot; slot 0 holds the per-cell first
/// unsafe epoch (used by [`safe_goals`]), slot `n >= 1` holds epoch `n`
/// (epoch 0 is the caller's grid), and the last four slots hold two lists of
/// fire positions, so that no epoch after the first needs a scan for fires.
#[derive(Debug)]
pub struct Scratch<'s> {
    buf: &'s mut [u8],
}

impl<'s> Scratch<'s> {
    pub fn new(buf: &'s mut [u8]) -> Scratch<'s> {
        Scratch { buf }
    }

    pub fn len(&self) -> usize {
        self.buf.len()
    }

    pub fn is_empty(&self) -> bool {
        self.buf.is_empty()
    }

    /// Bytes any query on `table` with `model` may need (known or unknown
    /// phase): `(max_epoch + 1 + 4) * rows * cols`, where `max_epoch` is the
    /// last epoch the longest verified tube can reach with an unknown phase
    /// (one slot per epoch, plus two lists of fire positions of two bytes
    /// per cell).
    /// Saturates at `usize::MAX` (then no scratch is large enough and queries
    /// fail closed).
    pub fn required_len(table: &Table<'_>, model: &EnvModel<'_>) -> usize {
        let rc = table.rows() as usize * table.cols() as usize;
        let max_epoch = epoch_span(Phase::Unknown, model.period(), 0.0, table.max_t_end()).1;
        (max_epoch as usize)
            .saturating_add(1 + FIRE_LISTS)
            .saturating_mul(rc)
    }
}

/// Slots (of `rows * cols` bytes) taken by the two fire lists at the end of
/// the scratch.
const FIRE_LISTS: usize = 4;

/// Marks "not unsafe in any epoch computed" in the first-unsafe summary.
const NEVER: u8 = u8::MAX;
/// Saturation of the first-unsafe summary: "first unsafe at epoch >= 254".
const SATURATED: u8 = u8::MAX - 1;

struct Prop<'q> {
    model: &'q EnvModel<'q>,
    rows: usize,
    cols: usize,
    rc: usize,
    grid: &'q [u8],
    /// Slot 0 of the scratch.
    summary: &'q mut [u8],
    /// Slots 1.. of the scratch: epoch `n` at `(n - 1) * rc`.
    slots: &'q mut [u8],
    /// Two lists of fire positions (`2 * rc` bytes each) at the end of the
    /// scratch: the first holds the `listed` fires of epoch `last` inside
    /// `region(last + 1)` grown by the kernel's half-side, the second
    /// receives the next epoch's. Empty if the scratch has no room or the
    /// grid is too large for two-byte positions: then every epoch is scanned.
    lists: &'q mut [u8],
    /// Fires in the current list (`usize::MAX`: not collected yet).
    listed: usize,
    /// The kernel's taps (`None`: too many for the list form).
    taps: Option<&'q env::Taps>,
    /// Highest epoch computed (0: only the input grid).
    last: u32,
    /// `En(epoch last) == epoch last` (on the cells computed): every later
    /// epoch equals it there. Also set from the start when the unsafe states
    /// are static (`EnvModel::unsafe_is_static`): every epoch then has the
    /// unsafe cells, in the same states, of epoch 0.
    fixed: bool,
    /// Highest epoch the slots can hold.
    cap: u32,
    /// Cells needed at epoch `goal`; `None`: the whole grid at every epoch.
    /// Epoch `n <= goal` is exact on `target` grown by `(goal - n)` kernel
    /// half-sides (all that epoch `goal` on `target` depends on) and
    /// unspecified elsewhere.
    target: Option<(Region, u32)>,
}

/// How a propagation finds the fires of each epoch.
#[derive(Clone, Copy)]
enum Fires<'q> {
    /// Scan every epoch; the whole scratch holds epochs.
    Scan,
    /// Keep lists in the scratch's last [`FIRE_LISTS`] slots (sized by
    /// [`Scratch::required_len`]); the kernel's taps (`None`: too many).
    Listed(Option<&'q env::Taps>),
}

impl<'q> Prop<'q> {
    fn new(
        model: &'q EnvModel<'q>,
        rows: usize,
        cols: usize,
        grid: &'q [u8],
        buf: &'q mut [u8],
        fires: Fires<'q>,
    ) -> Prop<'q> {
        let rc = rows * cols;
        let list_len = FIRE_LISTS * rc;
        let (taps, listed) = match fires {
            Fires::Scan => (None, false),
            Fires::Listed(t) => (t, true),
        };
        let (buf, lists) = if listed && rc <= 1 << 16 && buf.len() >= rc + list_len {
            let at = buf.len() - list_len;
            buf.split_at_mut(at)
        } else {
            (buf, &mut [][..])
        };
        let (summary, slots) = buf.split_at_mut(rc.min(buf.len()));
        let cap = u32::try_from(slots.len() / rc).unwrap_or(u32::MAX);
        Prop {
            model,
            rows,
            cols,
            rc,
            grid,
            summary,
            slots,
            lists,
            listed: usize::MAX,
            taps,
            last: 0,
            // Unsafe-ness never changes under `En`: epoch 0 stands for all
            // (the only thing read from the epochs is which cells are
            // unsafe, and the state reported for them, which `En` keeps).
            fixed: model.unsafe_is_static(),
            cap,
            target: None,
        }
    }

    /// A propagation that only needs the cells of `target` up to epoch
    /// `goal` (a single-goal query: its flight's cells and epochs).
    fn restricted(mut self, target: Region, goal: u32) -> Prop<'q> {
        self.target = Some((target, goal));
        self
    }

    /// Where epoch `n` must be exact.
    fn region(&self, n: u32) -> Region {
        match self.target {
            None => Region::full(self.rows, self.cols),
            Some((reg, goal)) => {
                let k = (self.model.side() / 2) as usize;
                let steps = goal.saturating_sub(n) as usize;
                reg.dilate(k.saturating_mul(steps), self.rows, self.cols)
            }
        }
    }

    /// Makes epochs `0..=n` available (or a fixed point before `n`).
    fn ensure(&mut self, n: u32) -> Result<(), QueryError> {
        if let Some((_, goal)) = self.target {
            if n > goal {
                // Not needed by the queries (they never look past their
                // flight), but never answer from cells left unspecified:
                // start over on the whole grid.
                self.target = None;
                self.last = 0;
                self.fixed = self.model.unsafe_is_static();
                self.listed = usize::MAX;
            }
        }
        while self.last < n && !self.fixed {
            let e = self.last as usize;
            if self.last >= self.cap {
                return Err(QueryError::ScratchTooSmall {
                    need: (n as usize).saturating_add(1).saturating_mul(self.rc),
                    have: self.summary.len() + self.slots.len(),
                });
            }
            let rc = self.rc;
            let reg = self.region(self.last + 1);
            // Epoch e + 1 goes to slots[e*rc..], epoch e (if e >= 1) is just before.
            let (head, tail) = self.slots.split_at_mut(e * rc);
            let src: &[u8] = if e == 0 {
                self.grid
            } else {
                &head[(e - 1) * rc..]
            };
            let dst = &mut tail[..rc];
            let any_fire = if self.lists.is_empty() {
                env::en_region(self.model, self.rows, self.cols, src, dst, reg)
            } else {
                // The fires of epoch e inside reg(e + 1) grown by k: for
                // epoch 0 by a scan, later from the previous step's output.
                let k = (self.model.side() / 2) as usize;
                let (cur, next) = self.lists.split_at_mut(2 * rc);
                if self.listed == usize::MAX {
                    self.listed = env::collect_fires(
                        src,
                        self.cols,
                        reg.dilate(k, self.rows, self.cols),
                        cur,
                    );
                }
                let fires = &cur[..2 * self.listed];
                let n = env::en_listed(
                    self.model, self.rows, self.cols, src, dst, reg, fires, next, self.taps,
                );
                let any = self.listed > 0;
                // The new list becomes the current one.
                cur[..2 * n].copy_from_slice(&next[..2 * n]);
                self.listed = n;
                any
            };
            // Equal on the rows of `reg` implies equal on `reg`, where both
            // epochs are exact; later regions are smaller.
            let band = reg.rows_range(self.cols);
            if !any_fire || dst[band.clone()] == src[band] {
                self.fixed = true;
            } else {
                self.last += 1;
            }
        }
        Ok(())
    }

    /// Epoch `n` (epochs past the last computed one equal it).
    #[inline]
    fn epoch(&self, n: u32) -> &[u8] {
        let e = n.min(self.last) as usize;
        if e == 0 {
            self.grid
        } else {
            &self.slots[(e - 1) * self.rc..e * self.rc]
        }
    }

    /// Fills the summary: per cell the first computed epoch at which it is
    /// unsafe (saturated at 254), or `NEVER`.
    fn summarise(&mut self, unsafe_lut: &[bool; 16]) {
        self.summary.fill(NEVER);
        for n in 0..=self.last {
            let e = n as usize;
            let g: &[u8] = if e == 0 {
                self.grid
            } else {
                &self.slots[(e - 1) * self.rc..e * self.rc]
            };
            let first = if n >= SATURATED as u32 {
                SATURATED
            } else {
                n as u8
            };
            for (s, &code) in self.summary.iter_mut().zip(g) {
                if *s == NEVER && unsafe_lut[(code & 15) as usize] {
                    *s = first;
                }
            }
        }
    }
}

fn unsafe_lut(model: &EnvModel<'_>) -> [bool; 16] {
    let mut lut = [true; 16];
    for (code, slot) in lut.iter_mut().enumerate() {
        *slot = model.is_unsafe_code(code as u8);
    }
    lut
}

// ---------------------------------------------------------------------------
// The query
// ---------------------------------------------------------------------------

/// A table and an environment model bundled for queries. Cheap to build and
/// to copy; caches the scratch requirement.
#[derive(Clone, Copy, Debug)]
pub struct Shield<'t, 'm> {
    table: Table<'t>,
    model: EnvModel<'m>,
    required: usize,
    /// The kernel's non-zero taps, built once here rather than per query.
    taps: Option<env::Taps>,
}

impl<'t, 'm> Shield<'t, 'm> {
    pub fn new(table: Table<'t>, model: EnvModel<'m>) -> Shield<'t, 'm> {
        let required = Scratch::required_len(&table, &model);
        Shield {
            taps: env::Taps::of(&model),
            table,
            model,
            required,
        }
    }

    pub fn table(&self) -> &Table<'t> {
        &self.table
    }

    pub fn model(&self) -> &EnvModel<'m> {
        &self.model
    }

    /// [`Scratch::required_len`] for this table and model.
    pub fn scratch_len(&self) -> usize {
        self.required
    }

    fn validate(
        &self,
        grid: &[u8],
        rows: u32,
        cols: u32,
        obs: &Obs,
        scratch: &Scratch<'_>,
    ) -> Result<usize, QueryError> {
        let (tr, tc) = (self.table.rows(), self.table.cols());
        if (rows, cols) != (tr, tc) {
            return Err(QueryError::GridDims {
                table: (tr, tc),
                grid: (rows, cols),
            });
        }
        let rc = rows as usize * cols as usize;
        if grid.len() != rc {
            return Err(QueryError::GridLen {
                expected: rc,
                got: grid.len(),
            });
        }
        if let Phase::Known(p) = obs.phase {
            if !(p.is_finite() && p >= 0.0 && p < self.model.period()) {
                return Err(QueryError::Phase);
            }
        }
        if obs.cell.0 >= rows || obs.cell.1 >= cols {
            return Err(QueryError::CellOutside { cell: obs.cell });
        }
        if scratch.buf.len() < self.required {
            return Err(QueryError::ScratchTooSmall {
                need: self.required,
                have: scratch.buf.len(),
            });
        }
        env::validate_grid(grid)?;
        Ok(rc)
    }

    /// `Sh(o, se, g)` for one goal.
    pub fn check(
        &self,
        grid: &[u8],
        rows: u32,
        cols: u32,
        obs: Obs,
        goal: (u32, u32),
        scratch: &mut Scratch<'_>,
    ) -> Result<Verdict, QueryError> {
        self.validate(grid, rows, cols, &obs, scratch)?;
        if goal.0 >= rows || goal.1 >= cols {
            return Err(QueryError::GoalOutside { goal });
        }
        let start = (obs.cell.0 as i32, obs.cell.1 as i32);
        let d = (goal.0 as i32 - start.0, goal.1 as i32 - start.1);
        let flight = self
            .table
            .flight(d.0, d.1)
            .ok_or(QueryError::DisplacementOutside { d })?;
        let status = flight.status();
        if !status.is_verified() {
            return Ok(Verdict::Unsafe(Reason::Unverified { status }));
        }
        let period = self.model.period();
        let hi = epoch_span(obs.phase, period, 0.0, flight.t_end()).1;
        let mut prop = Prop::new(
            &self.model,
            rows as usize,
            cols as usize,
            grid,
            scratch.buf,
            Fires::Listed(self.taps.as_ref()),
        )
        .restricted(flight_region(&flight, start, rows, cols), hi);
        let inside = bbox_inside(&flight, start, rows, cols);
        if inside {
            prop.ensure(hi)?;
            if fast_direct(&flight, start, cols, hi, &prop) {
                return Ok(Verdict::Safe);
            }
        }
        exact(&flight, hi, start, rows, cols, obs.phase, period, &mut prop)
    }

    /// The safe-goal mask for one `(o, se)`: `mask[r * cols + c]` is whether
    /// goal `(r, c)` is safe. Returns the number of safe goals. One
    /// propagation serves every goal.
    pub fn safe_goals(
        &self,
        grid: &[u8],
        rows: u32,
        cols: u32,
        obs: Obs,
        mask: &mut [bool],
        scratch: &mut Scratch<'_>,
    ) -> Result<usize, QueryError> {
        let rc = self.validate(grid, rows, cols, &obs, scratch)?;
        if mask.len() != rc {
            return Err(QueryError::MaskLen {
                expected: rc,
                got: mask.len(),
            });
        }
        let period = self.model.period();
        let lut = unsafe_lut(&self.model);
        let mut prop = Prop::new(
            &self.model,
            rows as usize,
            cols as usize,
            grid,
            scratch.buf,
            Fires::Listed(self.taps.as_ref()),
        );
        let max_hi = epoch_span(obs.phase, period, 0.0, self.table.max_t_end()).1;
        prop.ensure(max_hi)?;
        prop.summarise(&lut);
        let start = (obs.cell.0 as i32, obs.cell.1 as i32);
        let mut count = 0;
        for (g, slot) in mask.iter_mut().enumerate() {
            let goal = ((g / cols as usize) as i32, (g % cols as usize) as i32);
            let d = (goal.0 - start.0, goal.1 - start.1);
            let flight = self
                .table
                .flight(d.0, d.1)
                .ok_or(QueryError::DisplacementOutside { d })?;
            let safe = if !flight.verified() {
                false
            } else {
                let hi = epoch_span(obs.phase, period, 0.0, flight.t_end()).1;
                let fast = bbox_inside(&flight, start, rows, cols)
                    && fast_summary(&flight, start, cols, hi, prop.summary);
                fast || exact(&flight, hi, start, rows, cols, obs.phase, period, &mut prop)?
                    .is_safe()
            };
            *slot = safe;
            count += safe as usize;
        }
        Ok(count)
    }
}

/// The flight's union bounding box translated to `start` and clipped to the
/// grid: every cell of the grid a window of the flight can name. Contains
/// `start` (so it is never empty, even for a corrupt-but-valid bbox).
fn flight_region(flight: &FlightView<'_>, start: (i32, i32), rows: u32, cols: u32) -> Region {
    let b = flight.bbox();
    let clip = |lo: i32, hi: i32, at: i32, n: u32| {
        let top = n as i32 - 1;
        (
            lo.saturating_add(at).clamp(0, top).min(at) as usize,
            hi.saturating_add(at).clamp(0, top).max(at) as usize,
        )
    };
    let (r0, r1) = clip(b.dr_min, b.dr_max, start.0, rows);
    let (c0, c1) = clip(b.dc_min, b.dc_max, start.1, cols);
    Region { r0, r1, c0, c1 }
}

/// Whether the flight's union bounding box, translated to `start`, lies in
/// the grid (then no window has a cell outside it).
#[inline]
fn bbox_inside(flight: &FlightView<'_>, start: (i32, i32), rows: u32, cols: u32) -> bool {
    let b = flight.bbox();
    start.0 + b.dr_min >= 0
        && start.0 + b.dr_max < rows as i32
        && start.1 + b.dc_min >= 0
        && start.1 + b.dc_max < cols as i32
}

#[inline]
fn cell_index(start: (i32, i32), cols: u32, d: (i32, i32)) -> usize {
    ((start.0 + d.0) as usize) * cols as usize + (start.1 + d.1) as usize
}

/// Fast path (single goal): no union cell is unsafe in any epoch `0..=hi`.
/// Requires `bbox_inside` and `prop.ensure(hi)`.
#[inline]
fn fast_direct(
    flight: &FlightView<'_>,
    start: (i32, i32),
    cols: u32,
    hi: u32,
    prop: &Prop<'_>,
) -> bool {
    let model = prop.model;
    let union = flight.union_cells();
    for n in 0..=hi.min(prop.last) {
        let g = prop.epoch(n);
        for d in union.iter() {
            if model.is_unsafe_code(g[cell_index(start, cols, d)]) {
                return false;
            }
        }
    }
    true
}

/// Fast path (mask): via the first-unsafe summary. Requires `bbox_inside`
/// and a summary over epochs up to at least `min(hi, fixed point)`.
#[inline]
fn fast_summary(
    flight: &FlightView<'_>,
    start: (i32, i32),
    cols: u32,
    hi: u32,
    summary: &[u8],
) -> bool {
    flight.union_cells().iter().all(|d| {
        let s = summary[cell_index(start, cols, d)];
        s == NEVER || s as u32 > hi
    })
}

/// The exact check: the only place that answers "unsafe". `hi_flight` is
/// the last epoch the whole flight spans (`epoch_span` of `[0, t_end]`).
///
/// A window fails if one of its cells is outside the grid or unsafe in an
/// epoch the window spans; such a cell is in the union, and is outside the
/// grid or unsafe in some epoch the whole flight spans. So only those union
/// cells ("candidates") need looking at, and only in the windows of their
/// span (`first_window..=last_window`, stored in the table). The earliest
/// failing window over all candidates is the first failing window; the
/// literal check of the windows from there on gives the reason exactly as a
/// scan of every window would. For a static obstacle the candidate's first
/// window already fails, so this is O(union) instead of O(windows).
#[allow(clippy::too_many_arguments)]
fn exact(
    flight: &FlightView<'_>,
    hi_flight: u32,
    start: (i32, i32),
    rows: u32,
    cols: u32,
    phase: Phase,
    period: f64,
    prop: &mut Prop<'_>,
) -> Result<Verdict, QueryError> {
    let window_count = flight.window_count();
    prop.ensure(hi_flight)?;
    let top = hi_flight.min(prop.last);
    let model = prop.model;
    let mut best = window_count;
    for u in flight.union_cells().spans() {
        if u.first_window >= best {
            continue;
        }
        let (r, c) = (start.0 + u.d.0, start.1 + u.d.1);
        if r < 0 || c < 0 || r >= rows as i32 || c >= cols as i32 {
            best = u.first_window;
            continue;
        }
        let index = r as usize * cols as usize + c as usize;
        if !(0..=top).any(|n| model.is_unsafe_code(prop.epoch(n)[index])) {
            continue;
        }
        for j in u.first_window..=u.last_window.min(best - 1) {
            let Some(window) = flight.window(j) else {
                break;
            };
            if !window.cells().contains(u.d) {
                continue;
            }
            let (lo, hi) = epoch_span(phase, period, window.t0(), window.t1());
            let end = hi.min(lo.max(prop.last));
            if (lo..=end).any(|n| model.is_unsafe_code(prop.epoch(n)[index])) {
                best = j;
                break;
            }
        }
    }
    if best == window_count {
        return Ok(Verdict::Safe);
    }
    literal(flight, best, start, rows, cols, phase, period, prop)
}

/// Where a flight starts and how its times map to epochs.
struct Place {
    start: (i32, i32),
    rows: u32,
    cols: u32,
    phase: Phase,
    period: f64,
}

/// The literal check of one window `w` spanning flight times `[t0, t1]`:
/// geofence first, then every cell in order, every epoch in order. `None`
/// if the window is safe. The one place that names a window's reason, for
/// table flights ([`literal`]) and online ones ([`check_windows`]).
fn window_verdict<C>(
    cells: C,
    w: u32,
    t0: f64,
    t1: f64,
    at: &Place,
    prop: &mut Prop<'_>,
) -> Result<Option<Verdict>, QueryError>
where
    C: IntoIterator<Item = (i32, i32)> + Clone,
{
    let (start, rows, cols) = (at.start, at.rows, at.cols);
    let out = cells.clone().into_iter().any(|(dr, dc)| {
        let (r, c) = (start.0.saturating_add(dr), start.1.saturating_add(dc));
        r < 0 || c < 0 || r >= rows as i32 || c >= cols as i32
    });
    if out {
        return Ok(Some(Verdict::Unsafe(Reason::Geofence { window: w })));
    }
    let (lo, hi) = epoch_span(at.phase, at.period, t0, t1);
    prop.ensure(hi)?;
    // Past the last computed epoch (a fixed point) all epochs are equal,
    // so one representative suffices.
    let end = hi.min(lo.max(prop.last));
    for d in cells {
        let index = cell_index(start, cols, d);
        for n in lo..=end {
            let code = prop.epoch(n)[index];
            if prop.model.is_unsafe_code(code) {
                return Ok(Some(Verdict::Unsafe(Reason::Cell {
                    cell: ((start.0 + d.0) as u32, (start.1 + d.1) as u32),
                    state: CellState::from_code(code).unwrap_or(CellState::Obstacle),
                    epoch: n,
                    window: w,
                })));
            }
        }
    }
    Ok(None)
}

/// The literal per-window check from window `from` on: every window in time
/// order, geofence first, then every cell in order, every epoch in order.
#[allow(clippy::too_many_arguments)]
fn literal(
    flight: &FlightView<'_>,
    from: u32,
    start: (i32, i32),
    rows: u32,
    cols: u32,
    phase: Phase,
    period: f64,
    prop: &mut Prop<'_>,
) -> Result<Verdict, QueryError> {
    let at = Place {
        start,
        rows,
        cols,
        phase,
        period,
    };
    for w in from..flight.window_count() {
        let Some(window) = flight.window(w) else {
            break;
        };
        if let Some(v) = window_verdict(window.cells(), w, window.t0(), window.t1(), &at, prop)? {
            return Ok(v);
        }
    }
    Ok(Verdict::Safe)
}

/// `Sh(o, se, g)`: see [`Shield::check`].
#[allow(clippy::too_many_arguments)]
pub fn check(
    table: &Table<'_>,
    model: &EnvModel<'_>,
    grid: &[u8],
    rows: u32,
    cols: u32,
    obs: Obs,
    goal: (u32, u32),
    scratch: &mut Scratch<'_>,
) -> Result<Verdict, QueryError> {
    Shield::new(*table, *model).check(grid, rows, cols, obs, goal, scratch)
}

/// The safe-goal mask: see [`Shield::safe_goals`].
#[allow(clippy::too_many_arguments)]
pub fn safe_goals(
    table: &Table<'_>,
    model: &EnvModel<'_>,
    grid: &[u8],
    rows: u32,
    cols: u32,
    obs: Obs,
    mask: &mut [bool],
    scratch: &mut Scratch<'_>,
) -> Result<usize, QueryError> {
    Shield::new(*table, *model).safe_goals(grid, rows, cols, obs, mask, scratch)
}

/// `Sh(o, se, g)` for a flight whose footprint windows come from outside a
/// table: the learner's online `peri` shield, which recomputes each tube
/// with the compiler's reach engine, calls this so that there is one
/// implementation of the windows' semantics (epochs, geofence, unsafe
/// states, reason order) for both.
///
/// `windows` are the flight's windows in time order, each `(t0, t1, cells)`
/// with cells as `(dr, dc)` offsets from `obs.cell` (the goal is implied by
/// the flight). The verdict is the one [`Shield::check`] gives for a table
/// holding this flight: the first window in time order that fails decides,
/// geofence first, then the first cell in the order given (sorted, as the
/// table stores them) at the first unsafe epoch. A flight whose `status` is
/// not verified is unsafe. Fail closed: a window with non-finite or negative
/// times or `t0 > t1`, or no window at all, is treated as a diverged
/// flight; the scratch must hold every epoch the windows reach (for an
/// unknown phase `(epoch_span(Unknown, period, 0, t_end).1 + 1) * rows *
/// cols` bytes), else [`QueryError::ScratchTooSmall`].
#[allow(clippy::too_many_arguments)]
pub fn check_windows<W, C>(
    model: &EnvModel<'_>,
    grid: &[u8],
    rows: u32,
    cols: u32,
    obs: Obs,
    status: FlightStatus,
    windows: W,
    scratch: &mut Scratch<'_>,
) -> Result<Verdict, QueryError>
where
    W: IntoIterator<Item = (f64, f64, C)>,
    C: IntoIterator<Item = (i32, i32)> + Clone,
{
    let rc = match (rows as usize).checked_mul(cols as usize) {
        Some(rc) if rc > 0 && rows <= i32::MAX as u32 && cols <= i32::MAX as u32 => rc,
        _ => return Err(QueryError::Model(EnvError::GridDims { rows, cols })),
    };
    if grid.len() != rc {
        return Err(QueryError::GridLen {
            expected: rc,
            got: grid.len(),
        });
    }
    if let Phase::Known(p) = obs.phase {
        if !(p.is_finite() && p >= 0.0 && p < model.period()) {
            return Err(QueryError::Phase);
        }
    }
    if obs.cell.0 >= rows || obs.cell.1 >= cols {
        return Err(QueryError::CellOutside { cell: obs.cell });
    }
    env::validate_grid(grid)?;
    if !status.is_verified() {
        return Ok(Verdict::Unsafe(Reason::Unverified { status }));
    }
    let diverged = Verdict::Unsafe(Reason::Unverified {
        status: FlightStatus::Diverged,
    });
    let start = (obs.cell.0 as i32, obs.cell.1 as i32);
    let at = Place {
        start,
        rows,
        cols,
        phase: obs.phase,
        period: model.period(),
    };
    // Scratch sized for the epochs alone (no fire lists), as documented.
    let mut prop = Prop::new(
        model,
        rows as usize,
        cols as usize,
        grid,
        scratch.buf,
        Fires::Scan,
    );
    let mut count = 0u32;
    for (t0, t1, cells) in windows {
        let w = count;
        count = count.saturating_add(1);
        if !(t0.is_finite() && t1.is_finite() && 0.0 <= t0 && t0 <= t1) {
            return Ok(diverged);
        }
        if let Some(v) = window_verdict(cells, w, t0, t1, &at, &mut prop)? {
            return Ok(v);
        }
    }
    if count == 0 {
        return Ok(diverged);
    }
    Ok(Verdict::Safe)
}
