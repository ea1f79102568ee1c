//! The fire-fighting environment of `ENVIRONMENT.md`, pinned to exact integer
//! semantics: cell states, the environment model (kernel, divisor, period,
//! unsafe states), the transition `En` and the agent–environment update `AE`.
//!
//! Why it is built this way: the shield propagates the grid inside every
//! query, so `En` must be cheap, allocation-free and bit-exact with every
//! other implementation (learner, solver, outside checkers). Grids are plain
//! row-major `&[u8]` slices of cell codes so that callers own their memory and
//! nothing here allocates; the model borrows its kernel for the same reason.
//! `EnvModel` can only be built through a validating constructor, so a query
//! never sees an invalid model. `En` is computed sparsely: every cell that is
//! not burning and has no burning cell within the kernel's reach becomes (or
//! stays) UNLIT, so only the neighbourhoods of fires are evaluated — a grid
//! with few fires costs a couple of linear byte passes.

use core::fmt;

/// Code of FIRE at intensity 1 (intensities 1..=4 have codes 1..=4).
pub const FIRE1: u8 = 1;
/// Code of FIRE at intensity 4.
pub const FIRE4: u8 = 4;
/// Code of UNLIT.
pub const UNLIT: u8 = 5;
/// Code of EXTINGUISHED.
pub const EXTINGUISHED: u8 = 6;
/// Code of OBSTACLE.
pub const OBSTACLE: u8 = 7;
/// Code of WATER.
pub const WATER: u8 = 8;

/// The unsafe-mask bit of OBSTACLE; every valid mask has it set.
pub const UNSAFE_OBSTACLE: u16 = 1 << OBSTACLE;
/// The bits an unsafe mask may have (codes 1..=8).
pub const UNSAFE_VALID_BITS: u16 = 0b1_1111_1110;
/// Largest kernel side accepted by [`EnvModel::new`]. Grids of the table
/// format have at most 256 rows and columns, so a kernel wider than 511
/// reaches no further; 1023 leaves room for larger grids in `en` while keeping
/// the influence sum far from overflowing `u64`.
pub const MAX_KERNEL_SIDE: u32 = 1023;

/// One cell's state, with the thesis's numbering (`#[repr(u8)]`: the code is
/// the discriminant).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
#[repr(u8)]
pub enum CellState {
    Fire1 = 1,
    Fire2 = 2,
    Fire3 = 3,
    Fire4 = 4,
    Unlit = 5,
    Extinguished = 6,
    Obstacle = 7,
    Water = 8,
}

impl CellState {
    /// All states in code order.
    pub const ALL: [CellState; 8] = [
        CellState::Fire1,
        CellState::Fire2,
        CellState::Fire3,
        CellState::Fire4,
        CellState::Unlit,
        CellState::Extinguished,
        CellState::Obstacle,
        CellState::Water,
    ];

    /// The state with this code, if the code is valid (1..=8).
    pub const fn from_code(code: u8) -> Option<CellState> {
        Some(match code {
            1 => CellState::Fire1,
            2 => CellState::Fire2,
            3 => CellState::Fire3,
            4 => CellState::Fire4,
            5 => CellState::Unlit,
            6 => CellState::Extinguished,
            7 => CellState::Obstacle,
            8 => CellState::Water,
            _ => return None,
        })
    }

    /// The code (1..=8).
    pub const fn code(self) -> u8 {
        self as u8
    }

    /// FIRE at intensity `k` (1..=4).
    pub const fn fire(k: u8) -> Option<CellState> {
        if k >= 1 && k <= 4 {
            CellState::from_code(k)
        } else {
            None
        }
    }

    /// Whether this is a FIRE state.
    pub const fn is_fire(self) -> bool {
        (self as u8) <= FIRE4
    }

    /// The fire intensity (1..=4), or 0 if the cell is not burning.
    pub const fn intensity(self) -> u8 {
        if self.is_fire() {
            self as u8
        } else {
            0
        }
    }

    /// The map-file token: `1`..`4`, `.`, `x`, `#`, `W`.
    pub const fn token(self) -> char {
        match self {
            CellState::Fire1 => '1',
            CellState::Fire2 => '2',
            CellState::Fire3 => '3',
            CellState::Fire4 => '4',
            CellState::Unlit => '.',
            CellState::Extinguished => 'x',
            CellState::Obstacle => '#',
            CellState::Water => 'W',
        }
    }

    /// Parses a map-file token.
    pub const fn from_token(token: char) -> Option<CellState> {
        Some(match token {
            '1' => CellState::Fire1,
            '2' => CellState::Fire2,
            '3' => CellState::Fire3,
            '4' => CellState::Fire4,
            '.' => CellState::Unlit,
            'x' => CellState::Extinguished,
            '#' => CellState::Obstacle,
            'W' => CellState::Water,
            _ => return None,
        })
    }

    /// The name used in a scenario's `unsafe` list (`SCENARIOS.md`):
    /// `fire1`..`fire4`, `unlit`, `extinguished`, `obstacle`, `water`.
    pub const fn name(self) -> &'static str {
        match self {
            CellState::Fire1 => "fire1",
            CellState::Fire2 => "fire2",
            CellState::Fire3 => "fire3",
            CellState::Fire4 => "fire4",
            CellState::Unlit => "unlit",
            CellState::Extinguished => "extinguished",
            CellState::Obstacle => "obstacle",
            CellState::Water => "water",
        }
    }

    /// Parses a name of the scenario's `unsafe` list.
    pub fn from_name(name: &str) -> Option<CellState> {
        CellState::ALL.into_iter().find(|s| s.name() == name)
    }

    /// This state's bit in an unsafe mask.
    pub const fn unsafe_bit(self) -> u16 {
        1 << (self as u8)
    }
}

impl fmt::Display for CellState {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.token())
    }
}

/// The water tank.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Tank {
    Empty,
    Full,
}

/// Why an environment input was refused.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum EnvError {
    /// The kernel side is even, zero or above [`MAX_KERNEL_SIDE`].
    KernelSide(u32),
    /// `kernel.len()` is not `side * side`.
    KernelLen { expected: usize, got: usize },
    /// The divisor is zero.
    ZeroDivisor,
    /// The period is not finite and positive.
    Period,
    /// The unsafe mask lacks the obstacle bit or has bits outside codes 1..=8.
    UnsafeMask(u16),
    /// A grid dimension is zero or `rows * cols` overflows.
    GridDims { rows: u32, cols: u32 },
    /// A grid slice has the wrong length.
    GridLen { expected: usize, got: usize },
    /// A grid holds an invalid cell code.
    BadCode { index: usize, code: u8 },
    /// A cell lies outside the grid.
    CellOutside { row: u32, col: u32 },
    /// A map row has a bad token or the wrong number of tokens.
    BadMapRow,
}

impl fmt::Display for EnvError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            EnvError::KernelSide(s) => write!(
                f,
                "kernel side {s} must be odd and in 1..={MAX_KERNEL_SIDE}"
            ),
            EnvError::KernelLen { expected, got } => {
                write!(f, "kernel has {got} entries, expected {expected}")
            }
            EnvError::ZeroDivisor => write!(f, "divisor must be positive"),
            EnvError::Period => write!(f, "period must be finite and positive"),
            EnvError::UnsafeMask(m) => write!(
                f,
                "unsafe mask {m:#06x} must include obstacle and only codes 1..=8"
            ),
            EnvError::GridDims { rows, cols } => write!(f, "bad grid dimensions {rows}x{cols}"),
            EnvError::GridLen { expected, got } => {
                write!(f, "grid has {got} cells, expected {expected}")
            }
            EnvError::BadCode { index, code } => {
                write!(f, "cell {index} has invalid code {code}")
            }
            EnvError::CellOutside { row, col } => {
                write!(f, "cell ({row}, {col}) is outside the grid")
            }
            EnvError::BadMapRow => write!(f, "bad map row"),
        }
    }
}

#[cfg(feature = "std")]
impl std::error::Error for EnvError {}

/// The scenario's environment model: influence kernel, divisor, transition
/// period and the unsafe cell states. Only constructible valid.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EnvModel<'a> {
    kernel: &'a [u32],
    side: u32,
    divisor: u32,
    period: f64,
    unsafe_mask: u16,
}

impl<'a> EnvModel<'a> {
    /// `kernel` is `side * side` non-negative weights, row-major; `side` is
    /// odd; `divisor > 0`; `period` finite and `> 0` seconds; bit `k` of
    /// `unsafe_mask` set means code `k` is unsafe, and the obstacle bit must be
    /// set.
    pub fn new(
        kernel: &'a [u32],
        side: u32,
        divisor: u32,
        period: f64,
        unsafe_mask: u16,
    ) -> Result<EnvModel<'a>, EnvError> {
        if side % 2 == 0 || side > MAX_KERNEL_SIDE {
            return Err(EnvError::KernelSide(side));
        }
        let expected = (side as usize) * (side as usize);
        if kernel.len() != expected {
            return Err(EnvError::KernelLen {
                expected,
                got: kernel.len(),
            });
        }
        if divisor == 0 {
            return Err(EnvError::ZeroDivisor);
        }
        if !(period.is_finite() && period > 0.0) {
            return Err(EnvError::Period);
        }
        if unsafe_mask & UNSAFE_OBSTACLE == 0 || unsafe_mask & !UNSAFE_VALID_BITS != 0 {
            return Err(EnvError::UnsafeMask(unsafe_mask));
        }
        Ok(EnvModel {
            kernel,
            side,
            divisor,
            period,
            unsafe_mask,
        })
    }

    pub fn kernel(&self) -> &'a [u32] {
        self.kernel
    }
    pub fn side(&self) -> u32 {
        self.side
    }
    pub fn divisor(&self) -> u32 {
        self.divisor
    }
    pub fn period(&self) -> f64 {
        self.period
    }
    pub fn unsafe_mask(&self) -> u16 {
        self.unsafe_mask
    }

    /// Whether a cell with this code is unsafe to overfly. Invalid codes
    /// (which a validated grid never holds) are reported unsafe.
    #[inline]
    pub fn is_unsafe_code(&self, code: u8) -> bool {
        if code == 0 || code > WATER {
            return true;
        }
        (self.unsafe_mask >> code) & 1 != 0
    }

    /// Whether a cell in this state is unsafe to overfly.
    #[inline]
    pub fn is_unsafe(&self, state: CellState) -> bool {
        self.is_unsafe_code(state.code())
    }

    /// Whether only states that `En` never changes or creates (EXTINGUISHED,
    /// OBSTACLE, WATER) are unsafe. `En` keeps every such cell and turns
    /// every other cell into UNLIT or a FIRE, so every epoch then has exactly
    /// the unsafe cells of the first: a query need not propagate at all.
    /// (All five thesis scenarios are of this kind: only obstacles are
    /// unsafe.)
    #[inline]
    pub fn unsafe_is_static(&self) -> bool {
        self.unsafe_mask & 0b11_1110 == 0
    }
}

/// `rows * cols`, refusing zero dimensions and overflow.
pub(crate) fn grid_len(rows: u32, cols: u32) -> Result<usize, EnvError> {
    if rows == 0 || cols == 0 {
        return Err(EnvError::GridDims { rows, cols });
    }
    (rows as usize)
        .checked_mul(cols as usize)
        .ok_or(EnvError::GridDims { rows, cols })
}

/// Checks that every byte is a valid cell code; returns the first bad one.
#[inline]
pub fn validate_grid(grid: &[u8]) -> Result<(), EnvError> {
    // Branch-free fold first (vectorises), exact position only on failure.
    let bad = grid
        .iter()
        .fold(0u8, |acc, &b| acc | (b.wrapping_sub(1) & 0xF8));
    if bad == 0 {
        return Ok(());
    }
    match grid.iter().position(|&b| b.wrapping_sub(1) >= 8) {
        Some(index) => Err(EnvError::BadCode {
            index,
            code: grid[index],
        }),
        None => Ok(()),
    }
}

/// One environment transition `dst = En(src)` on a `rows x cols` grid
/// (`ENVIRONMENT.md`): lengths and codes are checked, then the update is
/// applied simultaneously (every value is computed from `src`).
pub fn en(
    model: &EnvModel<'_>,
    rows: u32,
    cols: u32,
    src: &[u8],
    dst: &mut [u8],
) -> Result<(), EnvError> {
    let n = grid_len(rows, cols)?;
    if src.len() != n {
        return Err(EnvError::GridLen {
            expected: n,
            got: src.len(),
        });
    }
    if dst.len() != n {
        return Err(EnvError::GridLen {
            expected: n,
            got: dst.len(),
        });
    }
    validate_grid(src)?;
    en_raw(model, rows as usize, cols as usize, src, dst);
    Ok(())
}

/// A rectangle of cells, rows `r0..=r1` and columns `c0..=c1`, inside the
/// grid and never empty.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) struct Region {
    pub r0: usize,
    pub r1: usize,
    pub c0: usize,
    pub c1: usize,
}

impl Region {
    /// The whole grid (`rows, cols >= 1`).
    pub fn full(rows: usize, cols: usize) -> Region {
        Region {
            r0: 0,
            r1: rows.saturating_sub(1),
            c0: 0,
            c1: cols.saturating_sub(1),
        }
    }

    /// Grown by `k` cells on every side, clipped to the grid.
    pub fn dilate(self, k: usize, rows: usize, cols: usize) -> Region {
        Region {
            r0: self.r0.saturating_sub(k),
            r1: self.r1.saturating_add(k).min(rows.saturating_sub(1)),
            c0: self.c0.saturating_sub(k),
            c1: self.c1.saturating_add(k).min(cols.saturating_sub(1)),
        }
    }

    /// The byte range of rows `r0..=r1` of a row-major grid.
    pub fn rows_range(&self, cols: usize) -> core::ops::Range<usize> {
        self.r0 * cols..(self.r1 + 1) * cols
    }
}

/// `En` on inputs already checked: `src.len() == dst.len() == rows * cols`,
/// codes valid (1..=8). Returns whether `src` holds any fire; when it holds
/// none, `dst == src` (a fixed point). Never panics for any input of matching
/// lengths (invalid codes give an unspecified grid).
pub(crate) fn en_raw(
    model: &EnvModel<'_>,
    rows: usize,
    cols: usize,
    src: &[u8],
    dst: &mut [u8],
) -> bool {
    en_region(model, rows, cols, src, dst, Region::full(rows, cols))
}

/// `En` computed only where it is asked for: `dst` is exact on the cells of
/// `reg` and unspecified elsewhere (only rows `reg.r0..=reg.r1` are written).
///
/// Why: a single-goal query needs the future only on its flight's cells, and
/// a cell's state at epoch `n` depends on epoch 0 only within `n` kernel
/// radii, so the caller can shrink the region epoch by epoch instead of
/// propagating the whole grid. The value of a cell reads the cells within the
/// kernel's half-side `k` of it, so only fires in rows `r0 - k..=r1 + k` are
/// visited. Returns whether those rows of `src` hold a fire; when they hold
/// none, `dst == src` on `reg`.
pub(crate) fn en_region(
    model: &EnvModel<'_>,
    rows: usize,
    cols: usize,
    src: &[u8],
    dst: &mut [u8],
    reg: Region,
) -> bool {
    // Pass A: every FIRE/UNLIT cell becomes UNLIT, 6..=8 stay (codes are
    // ordered so that this is `max(code, UNLIT)`; the loop vectorises).
    let band = reg.rows_range(cols);
    for (d, &s) in dst[band.clone()].iter_mut().zip(&src[band]) {
        *d = s.max(UNLIT);
    }
    // Built on the first fire only: a grid without fire costs two passes.
    let mut taps: Option<Option<Taps>> = None;
    // Pass B: only cells a fire can reach may end up burning. For each fire,
    // visit the cells of `reg` its non-zero kernel weights reach and evaluate
    // them. A cell evaluated to UNLIT may be evaluated again by another fire,
    // which gives the same value.
    let mut fire = |at: usize| {
        let (r, c) = (at / cols, at % cols);
        match taps.get_or_insert_with(|| Taps::of(model)) {
            Some(t) => t.scatter(reg, cols, src, dst, r, c, &mut |_| {}),
            None => scatter_dense(model, rows, cols, src, dst, reg, r, c, &mut |_| {}),
        }
    };
    let k = (model.side / 2) as usize;
    scan_fires(src, reg.dilate(k, rows, cols).rows_range(cols), &mut fire)
}

/// Calls `f` with the index of every fire in `src[range]`, in order, and
/// returns whether there was one. Eight codes at a time (SWAR): for a code x
/// in 1..=8, x + 0x7B has its high bit clear exactly when x <= 4, and no
/// carry crosses into the next byte; most words hold no fire.
fn scan_fires(src: &[u8], range: core::ops::Range<usize>, f: &mut impl FnMut(usize)) -> bool {
    const LANES: usize = 8;
    let base0 = range.start;
    let scanned = &src[range];
    let words = scanned.chunks_exact(LANES);
    let tail = words.remainder();
    let mut any = false;
    for (wi, word) in words.enumerate() {
        let mut w = [0u8; LANES];
        w.copy_from_slice(word);
        let mut bits =
            !u64::from_le_bytes(w).wrapping_add(0x7B7B_7B7B_7B7B_7B7B) & 0x8080_8080_8080_8080;
        any |= bits != 0;
        while bits != 0 {
            f(base0 + wi * LANES + (bits.trailing_zeros() / 8) as usize);
            bits &= bits - 1;
        }
    }
    let base = base0 + scanned.len() - tail.len();
    for (o, &x) in tail.iter().enumerate() {
        if x.wrapping_sub(1) < FIRE4 {
            any = true;
            f(base + o);
        }
    }
    any
}

/// A list of grid indices in a byte buffer, two bytes each, little-endian
/// (grids of at most 65,536 cells). Pushes past the buffer's end are
/// dropped; callers size it for every cell.
struct FireList<'a> {
    out: &'a mut [u8],
    len: usize,
}

impl FireList<'_> {
    fn push(&mut self, at: usize) {
        if let Some(slot) = self.out.get_mut(2 * self.len..2 * self.len + 2) {
            slot.copy_from_slice(&(at as u16).to_le_bytes());
            self.len += 1;
        }
    }
}

/// Writes the index of every fire of `src` inside `reg` to `out` (two bytes
/// each, little-endian; grids of at most 65,536 cells) and returns how many.
/// `out` holds at least `2 * rows * cols` bytes.
pub(crate) fn collect_fires(src: &[u8], cols: usize, reg: Region, out: &mut [u8]) -> usize {
    let mut list = FireList { out, len: 0 };
    // Whole rows are scanned; fires in the rows but outside the columns are
    // dropped.
    scan_fires(src, reg.rows_range(cols), &mut |at| {
        let c = at % cols;
        if c >= reg.c0 && c <= reg.c1 {
            list.push(at);
        }
    });
    list.len
}

/// [`en_region`] driven by a list of the fires of `src` instead of a scan:
/// `fires` (as written by [`collect_fires`]) must hold every fire of `src`
/// inside `reg` grown by the kernel's half-side. Writes the fires of `dst`
/// inside `reg` to `out` in the same format and returns their number, so the
/// next step needs no scan either: a cell can only burn if a tap reads a
/// fire, and then that fire's scatter visits it.
///
/// Why: the scan of every epoch was the larger part of a spreading-fire
/// query; a list costs in proportion to the fires alone.
#[allow(clippy::too_many_arguments)]
pub(crate) fn en_listed(
    model: &EnvModel<'_>,
    rows: usize,
    cols: usize,
    src: &[u8],
    dst: &mut [u8],
    reg: Region,
    fires: &[u8],
    out: &mut [u8],
    taps: Option<&Taps>,
) -> usize {
    // Pass A on `reg`'s rows: a copy, then the fires (the only codes that
    // `max(code, UNLIT)` changes) to UNLIT.
    let band = reg.r0 * cols..(reg.r1 + 1) * cols;
    dst[band.clone()].copy_from_slice(&src[band.clone()]);
    let index = |f: &[u8]| u16::from_le_bytes([f[0], f[1]]) as usize;
    for f in fires.chunks_exact(2) {
        let at = index(f);
        if band.contains(&at) {
            dst[at] = UNLIT;
        }
    }
    let mut list = FireList { out, len: 0 };
    let mut push = |at: usize| list.push(at);
    for f in fires.chunks_exact(2) {
        let at = index(f);
        if at >= src.len() {
            continue;
        }
        let (r, c) = (at / cols, at % cols);
        match taps {
            Some(t) => t.scatter(reg, cols, src, dst, r, c, &mut push),
            None => scatter_dense(model, rows, cols, src, dst, reg, r, c, &mut push),
        }
    }
    list.len
}

/// The non-zero weights of a small kernel as `(da, db, w)` offsets from the
/// centre, so that a fire touches only cells it can influence.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Taps {
    list: [(i16, i16, u32); Taps::MAX],
    len: usize,
    divisor: u64,
    /// Largest `|da|` or `|db|` of the list.
    reach: usize,
}

impl Taps {
    const MAX: usize = 25;

    /// `None` for kernels with more than [`Taps::MAX`] non-zero weights.
    pub(crate) fn of(model: &EnvModel<'_>) -> Option<Taps> {
        let side = model.side as usize;
        let k = (side / 2) as isize;
        let mut t = Taps {
            list: [(0, 0, 0); Taps::MAX],
            len: 0,
            divisor: model.divisor as u64,
            reach: 0,
        };
        for (i, &w) in model.kernel.iter().enumerate() {
            if w == 0 {
                continue;
            }
            let slot = t.list.get_mut(t.len)?;
            // Offsets are at most MAX_KERNEL_SIDE / 2 and fit an i16.
            let (da, db) = ((i / side) as isize - k, (i % side) as isize - k);
            *slot = (i16::try_from(da).ok()?, i16::try_from(db).ok()?, w);
            t.len += 1;
            t.reach = t.reach.max(da.unsigned_abs()).max(db.unsigned_abs());
        }
        Some(t)
    }

    #[inline]
    #[allow(clippy::too_many_arguments)]
    fn scatter(
        &self,
        reg: Region,
        cols: usize,
        src: &[u8],
        dst: &mut [u8],
        r: usize,
        c: usize,
        push: &mut impl FnMut(usize),
    ) {
        // Target (i, j) reads (r, c) through tap (da, db) when
        // r = i + da and c = j + db. Targets outside `reg` are not needed;
        // `reg` lies inside the grid, so every source read below that is
        // inside the grid is in bounds.
        let rows = src.len() / cols.max(1);
        let taps = &self.list[..self.len];
        for &(da, db, _) in taps {
            let (i, j) = (r as isize - da as isize, c as isize - db as isize);
            if i < reg.r0 as isize
                || j < reg.c0 as isize
                || i > reg.r1 as isize
                || j > reg.c1 as isize
            {
                continue;
            }
            let t = i as usize * cols + j as usize;
            if dst[t] != UNLIT {
                continue;
            }
            let mut v: u64 = 0;
            // Away from the grid's edges every tap reads inside it: no
            // per-tap bounds test.
            let m = self.reach as isize;
            if i >= m && j >= m && i + m < rows as isize && j + m < cols as isize {
                for &(ea, eb, w) in taps {
                    let s = src[(t as isize + ea as isize * cols as isize + eb as isize) as usize];
                    v += w as u64 * if s <= FIRE4 { s as u64 } else { 0 };
                }
                let new = level(v, self.divisor);
                dst[t] = new;
                if new != UNLIT {
                    push(t);
                }
                continue;
            }
            for &(ea, eb, w) in taps {
                let (y, x) = (i + ea as isize, j + eb as isize);
                if y < 0 || x < 0 || y >= rows as isize || x >= cols as isize {
                    continue;
                }
                let s = src[y as usize * cols + x as usize];
                v += w as u64 * if s <= FIRE4 { s as u64 } else { 0 };
            }
            let new = level(v, self.divisor);
            dst[t] = new;
            if new != UNLIT {
                push(t);
            }
        }
    }
}

/// `FIRE(min(v / divisor, 4))`, or UNLIT for 0, without a division.
#[inline]
fn level(v: u64, divisor: u64) -> u8 {
    let n = (v >= divisor) as u8
        + (v >= 2 * divisor) as u8
        + (v >= 3 * divisor) as u8
        + (v >= 4 * divisor) as u8;
    if n >= 1 {
        n
    } else {
        UNLIT
    }
}

/// Scatter of one fire for kernels with more than [`Taps::MAX`] non-zero
/// weights.
#[allow(clippy::too_many_arguments)]
fn scatter_dense(
    model: &EnvModel<'_>,
    rows: usize,
    cols: usize,
    src: &[u8],
    dst: &mut [u8],
    reg: Region,
    r: usize,
    c: usize,
    push: &mut impl FnMut(usize),
) {
    let side = model.side as usize;
    let k = side / 2;
    let kernel = model.kernel;
    let divisor = model.divisor as u64;
    // Target (i, j) reads (r, c) through weight K[a][b] when
    // r = i + a - k and c = j + b - k.
    for a in 0..side {
        let Some(i) = (r + k).checked_sub(a) else {
            continue;
        };
        if i < reg.r0 || i > reg.r1 {
            continue;
        }
        for b in 0..side {
            if kernel[a * side + b] == 0 {
                continue;
            }
            let Some(j) = (c + k).checked_sub(b) else {
                continue;
            };
            if j < reg.c0 || j > reg.c1 {
                continue;
            }
            let t = i * cols + j;
            if dst[t] == UNLIT {
                let new = evaluate(kernel, side, divisor, rows, cols, src, i, j);
                dst[t] = new;
                if new != UNLIT {
                    push(t);
                }
            }
        }
    }
}

/// The new state of cell `(i, j)`, which holds FIRE or UNLIT.
#[allow(clippy::too_many_arguments)]
fn evaluate(
    kernel: &[u32],
    side: usize,
    divisor: u64,
    rows: usize,
    cols: usize,
    src: &[u8],
    i: usize,
    j: usize,
) -> u8 {
    let k = side / 2;
    // Rows a with 0 <= i + a - k < rows; likewise columns.
    let a_lo = k.saturating_sub(i);
    let a_hi = side.min(rows + k - i);
    let b_lo = k.saturating_sub(j);
    let b_hi = side.min(cols + k - j);
    let mut v: u64 = 0;
    for a in a_lo..a_hi {
        let row = (i + a - k) * cols;
        let krow = &kernel[a * side + b_lo..a * side + b_hi];
        let srow = &src[row + j + b_lo - k..row + j + b_hi - k];
        for (&w, &s) in krow.iter().zip(srow) {
            let burn = if s <= FIRE4 { s } else { 0 };
            v += w as u64 * burn as u64;
        }
    }
    level(v, divisor)
}

/// The agent–environment update `AE` when the drone reaches `cell`:
/// WATER fills the tank; a full tank on FIRE(k) lowers it to FIRE(k-1) (or
/// EXTINGUISHED for k = 1) and empties the tank; anything else changes
/// nothing. A cell outside the grid (or a grid whose length is not a
/// multiple of `cols`, or an invalid code) is "anything else"; use
/// [`try_ae`] to have those reported.
pub fn ae(grid: &mut [u8], cols: u32, cell: (u32, u32), tank: Tank) -> Tank {
    try_ae(grid, cols, cell, tank).unwrap_or(tank)
}

/// [`ae`], reporting a malformed grid or an outside cell as an error.
pub fn try_ae(grid: &mut [u8], cols: u32, cell: (u32, u32), tank: Tank) -> Result<Tank, EnvError> {
    let cols_us = cols as usize;
    if cols == 0 || grid.len() % cols_us != 0 {
        return Err(EnvError::GridDims { rows: 0, cols });
    }
    let rows_us = grid.len() / cols_us;
    let (r, c) = (cell.0 as usize, cell.1 as usize);
    if r >= rows_us || c >= cols_us {
        return Err(EnvError::CellOutside {
            row: cell.0,
            col: cell.1,
        });
    }
    let index = r * cols_us + c;
    let code = grid[index];
    if CellState::from_code(code).is_none() {
        return Err(EnvError::BadCode { index, code });
    }
    Ok(match (code, tank) {
        (WATER, _) => Tank::Full,
        (FIRE1, Tank::Full) => {
            grid[index] = EXTINGUISHED;
            Tank::Empty
        }
        (2..=4, Tank::Full) => {
            grid[index] = code - 1;
            Tank::Empty
        }
        _ => tank,
    })
}

/// Parses one map row (`cols` space-separated tokens) into `out`
/// (`out.len()` tokens expected).
pub fn parse_map_row(row: &str, out: &mut [u8]) -> Result<(), EnvError> {
    let mut n = 0;
    for tok in row.split_ascii_whitespace() {
        let mut chars = tok.chars();
        let (Some(ch), None) = (chars.next(), chars.next()) else {
            return Err(EnvError::BadMapRow);
        };
        let state = CellState::from_token(ch).ok_or(EnvError::BadMapRow)?;
        let slot = out.get_mut(n).ok_or(EnvError::BadMapRow)?;
        *slot = state.code();
        n += 1;
    }
    if n != out.len() {
        return Err(EnvError::BadMapRow);
    }
    Ok(())
}

/// Writes one grid row as space-separated tokens into `out`; returns the
/// number of bytes written (`2 * codes.len() - 1`), or `None` if `out` is too
/// short or a code is invalid.
pub fn format_map_row(codes: &[u8], out: &mut [u8]) -> Option<usize> {
    let mut n = 0;
    for (i, &code) in codes.iter().enumerate() {
        if i > 0 {
            *out.get_mut(n)? = b' ';
            n += 1;
        }
        *out.get_mut(n)? = CellState::from_code(code)?.token() as u8;
        n += 1;
    }
    Some(n)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    /// The restricted `En` chain the single-goal query uses (region grown by
    /// one kernel half-side per epoch still to go) agrees with the full `En`
    /// on every cell it promises, for random grids, kernels and regions.
    #[test]
    fn restricted_propagation_is_exact_where_promised() {
        let mut rng = rand::rngs::StdRng::seed_from_u64(11);
        let mut kernel_buf = [0u32; 49];
        for case in 0..3000 {
            let rows = rng.random_range(1..=12usize);
            let cols = rng.random_range(1..=12usize);
            // Side 7 with dense weights takes the path for more than Taps::MAX taps.
            let side = [1u32, 3, 5, 7][case % 4];
            let kernel = &mut kernel_buf[..(side * side) as usize];
            for w in kernel.iter_mut() {
                *w = if rng.random_bool(0.5) {
                    rng.random_range(0..5)
                } else {
                    0
                };
            }
            let divisor = rng.random_range(1..=6);
            let model = EnvModel::new(kernel, side, divisor, 1.0, UNSAFE_OBSTACLE).unwrap();
            let grid: [u8; 144] = core::array::from_fn(|_| {
                if rng.random_bool(0.3) {
                    rng.random_range(1..=4)
                } else {
                    rng.random_range(5..=8)
                }
            });
            let grid = &grid[..rows * cols];
            let r0 = rng.random_range(0..rows);
            let c0 = rng.random_range(0..cols);
            let target = Region {
                r0,
                r1: rng.random_range(r0..rows),
                c0,
                c1: rng.random_range(c0..cols),
            };
            let goal = rng.random_range(1..=5u32);
            let k = (side / 2) as usize;
            let mut full = [[0u8; 144]; 6];
            let mut part = [[0u8; 144]; 6];
            let mut listed = [[0u8; 144]; 6];
            full[0][..rows * cols].copy_from_slice(grid);
            part[0][..rows * cols].copy_from_slice(grid);
            listed[0][..rows * cols].copy_from_slice(grid);
            let (mut cur, mut next) = ([0u8; 288], [0u8; 288]);
            let mut nf = collect_fires(
                grid,
                cols,
                target.dilate(k * goal as usize, rows, cols),
                &mut cur,
            );
            for n in 1..=goal as usize {
                let (a, b) = full.split_at_mut(n);
                en_raw(
                    &model,
                    rows,
                    cols,
                    &a[n - 1][..rows * cols],
                    &mut b[0][..rows * cols],
                );
                let reg = target.dilate(k * (goal as usize - n), rows, cols);
                let (a, b) = part.split_at_mut(n);
                en_region(
                    &model,
                    rows,
                    cols,
                    &a[n - 1][..rows * cols],
                    &mut b[0][..rows * cols],
                    reg,
                );
                let (a, b) = listed.split_at_mut(n);
                nf = en_listed(
                    &model,
                    rows,
                    cols,
                    &a[n - 1][..rows * cols],
                    &mut b[0][..rows * cols],
                    reg,
                    &cur[..2 * nf],
                    &mut next,
                    Taps::of(&model).as_ref(),
                );
                core::mem::swap(&mut cur, &mut next);
                for r in reg.r0..=reg.r1 {
                    for c in reg.c0..=reg.c1 {
                        assert_eq!(
                            part[n][r * cols + c],
                            full[n][r * cols + c],
                            "case {case}: epoch {n}, cell ({r}, {c}), region {reg:?}"
                        );
                        assert_eq!(
                            listed[n][r * cols + c],
                            full[n][r * cols + c],
                            "listed, case {case}: epoch {n}, cell ({r}, {c}), region {reg:?}"
                        );
                    }
                }
            }
        }
    }
}
