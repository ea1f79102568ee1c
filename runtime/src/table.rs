//! The table wire format (documented in `tables/FORMAT.md`), its validating
//! reader and zero-copy lookups.
//!
//! Why it is built this way: the table arrives as an untrusted byte slice
//! (a memory map, an `include_bytes!`, a network buffer), so
//! [`Table::from_bytes`] checks everything a lookup will later rely on —
//! magic, version, the endianness marker, the section directory (ids,
//! canonical 8-byte-aligned offsets, bounds, zero padding), every count,
//! every range, every enum value, every float, the ordering of cells and
//! windows and the consistency of the precomputed aggregates — in one linear
//! pass and without allocating. After that, lookups only slice with ranges the
//! validation proved in bounds, so they cannot fail; the crate forbids
//! `unsafe` here, so there is no unchecked indexing either. All integers are
//! little-endian and read with `from_le_bytes` on sub-slices, so the base
//! address needs no particular alignment (8-byte alignment, which a page-aligned
//! map or the `Aligned` wrapper of the onboard example gives, only helps speed).
//! The layout is canonical (sections in id order, each at the first 8-aligned
//! offset after the previous one, records stored flight by flight in index
//! order), so one table has exactly one encoding and the writer is
//! deterministic by construction. The format's constants live here, and the
//! writer in the compiler uses them, so the format has one owner.

use core::fmt;

use crate::hash;

// ---------------------------------------------------------------------------
// Constants: the format's single owner.
// ---------------------------------------------------------------------------

/// File magic.
pub const MAGIC: [u8; 8] = *b"FSHIELD\0";
/// The format version this crate reads and the compiler writes.
pub const FORMAT_VERSION: u32 = 1;
/// Written as a little-endian `u32`; a reader sees `04 03 02 01` on disk.
pub const ENDIAN_MARKER: u32 = 0x0102_0304;
/// Alignment of every section offset (and of the file length).
pub const ALIGN: usize = 8;

/// Preamble field offsets.
pub const OFF_MAGIC: usize = 0;
pub const OFF_VERSION: usize = 8;
pub const OFF_ENDIAN: usize = 12;
pub const OFF_FILE_LEN: usize = 16;
pub const OFF_SECTION_COUNT: usize = 24;
pub const OFF_FLAGS: usize = 28;
/// Offset of the 32-byte BLAKE3 content hash.
pub const HASH_OFFSET: usize = 32;
pub const HASH_LEN: usize = 32;
/// Length of the preamble; the directory follows it.
pub const PREAMBLE_LEN: usize = 64;
/// Directory entry: id u32, reserved u32 (0), offset u64, length u64.
pub const DIR_ENTRY_LEN: usize = 24;

/// Section ids, in the order they appear in the directory and in the file.
pub mod section {
    pub const HEADER: u32 = 1;
    pub const FLIGHTS: u32 = 2;
    pub const WINDOWS: u32 = 3;
    pub const CELLS: u32 = 4;
    pub const UNION: u32 = 5;
    pub const NAME: u32 = 6;
    pub const PROVENANCE: u32 = 7;
    pub const ARCHIVE: u32 = 8;
    /// All sections, in directory and file order.
    pub const ALL: [u32; 8] = [
        HEADER, FLIGHTS, WINDOWS, CELLS, UNION, NAME, PROVENANCE, ARCHIVE,
    ];
}
/// Number of sections in a version-1 file.
pub const SECTION_COUNT: usize = 8;
/// End of the directory, where the first section starts (already 8-aligned).
pub const DIRECTORY_END: usize = PREAMBLE_LEN + SECTION_COUNT * DIR_ENTRY_LEN;

/// Header section fields (offsets inside the section).
pub mod header {
    pub const ROWS: usize = 0;
    pub const COLS: usize = 4;
    pub const FLIGHT_COUNT: usize = 8;
    pub const WINDOW_COUNT: usize = 12;
    pub const CELL_COUNT: usize = 16;
    pub const UNION_COUNT: usize = 20;
    pub const CELL_SIZE: usize = 24;
    pub const ALTITUDE: usize = 32;
    pub const RADIUS: usize = 40;
    pub const GUARD_XY: usize = 48;
    pub const GUARD_Z: usize = 56;
    pub const GUARD_V: usize = 64;
    pub const GUARD_ATT: usize = 72;
    pub const GUARD_PSI: usize = 80;
    pub const Z_MIN: usize = 88;
    pub const Z_MAX: usize = 96;
    pub const SETTLE_MAX: usize = 104;
    pub const MAX_T_END: usize = 112;
    /// Length of the header section.
    pub const LEN: usize = 120;
}

/// Flight record fields (one record per displacement, in index order).
pub mod flight_rec {
    pub const DR: usize = 0;
    pub const DC: usize = 2;
    pub const STATUS: usize = 4;
    pub const DURATION: usize = 8;
    pub const T_END: usize = 16;
    pub const WINDOW_FIRST: usize = 24;
    pub const WINDOW_COUNT: usize = 28;
    pub const UNION_FIRST: usize = 32;
    pub const UNION_COUNT: usize = 36;
    pub const BBOX_DR_MIN: usize = 40;
    pub const BBOX_DR_MAX: usize = 42;
    pub const BBOX_DC_MIN: usize = 44;
    pub const BBOX_DC_MAX: usize = 46;
    /// Record length.
    pub const LEN: usize = 48;
}

/// Window record fields.
pub mod window_rec {
    pub const T0: usize = 0;
    pub const T1: usize = 8;
    pub const CELL_FIRST: usize = 16;
    pub const CELL_COUNT: usize = 20;
    /// Record length.
    pub const LEN: usize = 24;
}

/// Cell record: `dr: i16, dc: i16`.
pub const CELL_RECORD_LEN: usize = 4;

/// Union record: one cell of a flight's union of window cells, with the
/// first and last window (indices within the flight) that contain it.
pub mod union_rec {
    pub const DR: usize = 0;
    pub const DC: usize = 2;
    pub const FIRST_WINDOW: usize = 4;
    pub const LAST_WINDOW: usize = 8;
    /// Record length.
    pub const LEN: usize = 12;
}

/// Largest number of rows or columns.
pub const MAX_DIM: u32 = 256;
/// Longest table name.
pub const MAX_NAME_LEN: usize = 64;

/// Flight status codes.
pub const STATUS_VERIFIED: u32 = 0;
pub const STATUS_NOT_SETTLED: u32 = 1;
pub const STATUS_ALTITUDE: u32 = 2;
pub const STATUS_DIVERGED: u32 = 3;

/// Number of flights of an `rows x cols` grid: `(2R-1)(2C-1)`.
pub const fn flight_count_for(rows: u32, cols: u32) -> u64 {
    (2 * rows as u64).saturating_sub(1) * (2 * cols as u64).saturating_sub(1)
}

/// Index of displacement `(dr, dc)` in an `rows x cols` table, if
/// `|dr| < rows` and `|dc| < cols`: `(dr + R - 1) * (2C - 1) + (dc + C - 1)`.
pub const fn displacement_index(rows: u32, cols: u32, dr: i32, dc: i32) -> Option<usize> {
    let r = rows as i64;
    let c = cols as i64;
    let (dr, dc) = (dr as i64, dc as i64);
    if dr <= -r || dr >= r || dc <= -c || dc >= c {
        return None;
    }
    Some(((dr + r - 1) * (2 * c - 1) + (dc + c - 1)) as usize)
}

/// The displacement stored at `index` (inverse of [`displacement_index`]).
pub const fn displacement_at(rows: u32, cols: u32, index: usize) -> Option<(i32, i32)> {
    if (index as u64) >= flight_count_for(rows, cols) {
        return None;
    }
    let width = 2 * cols as usize - 1;
    let dr = (index / width) as i64 - (rows as i64 - 1);
    let dc = (index % width) as i64 - (cols as i64 - 1);
    Some((dr as i32, dc as i32))
}

/// Whether `name` may name a table: 1..=64 bytes of `[A-Za-z0-9._-]`, not
/// starting with `.` (it becomes part of a file name).
pub fn valid_name(name: &[u8]) -> bool {
    !name.is_empty()
        && name.len() <= MAX_NAME_LEN
        && name[0] != b'.'
        && name
            .iter()
            .all(|&b| b.is_ascii_alphanumeric() || b == b'.' || b == b'_' || b == b'-')
}

/// Rounds up to [`ALIGN`].
pub const fn align_up(x: usize) -> usize {
    (x + (ALIGN - 1)) & !(ALIGN - 1)
}

// ---------------------------------------------------------------------------
// Types
// ---------------------------------------------------------------------------

/// The geometry and spec values a table is built for (the header section).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Geometry {
    pub rows: u32,
    pub cols: u32,
    /// Cell side `L` in metres.
    pub cell_size: f64,
    /// Cruise altitude of every goal, metres.
    pub altitude: f64,
    /// Drone disc radius, metres.
    pub radius: f64,
    /// Half-widths of `Grd(cell)`.
    pub guard_xy: f64,
    pub guard_z: f64,
    pub guard_v: f64,
    pub guard_att: f64,
    pub guard_psi: f64,
    /// Allowed altitude band.
    pub z_min: f64,
    pub z_max: f64,
    /// Seconds allowed after `T(d)` for the reach set to enter `Grd(goal)`.
    pub settle_max: f64,
}

impl Geometry {
    /// Checks the values a table may hold: `1 <= rows, cols <= 256`,
    /// `cell_size > 0`, `radius`, guards and `settle_max >= 0`,
    /// `z_min <= z_max`, everything finite.
    pub fn validate(&self) -> Result<(), &'static str> {
        if self.rows == 0 || self.rows > MAX_DIM || self.cols == 0 || self.cols > MAX_DIM {
            return Err("rows and cols must be in 1..=256");
        }
        let finite = [
            self.cell_size,
            self.altitude,
            self.radius,
            self.guard_xy,
            self.guard_z,
            self.guard_v,
            self.guard_att,
            self.guard_psi,
            self.z_min,
            self.z_max,
            self.settle_max,
        ];
        if finite.iter().any(|x| !x.is_finite()) {
            return Err("a geometry value is not finite");
        }
        if self.cell_size <= 0.0 {
            return Err("cell_size must be positive");
        }
        let nonneg = [
            self.radius,
            self.guard_xy,
            self.guard_z,
            self.guard_v,
            self.guard_att,
            self.guard_psi,
            self.settle_max,
        ];
        if nonneg.iter().any(|&x| x < 0.0) {
            return Err("radius, guard half-widths and settle_max must be >= 0");
        }
        if self.z_min > self.z_max {
            return Err("z_min must not exceed z_max");
        }
        Ok(())
    }
}

/// A flight's status as stored in the table.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[repr(u32)]
pub enum FlightStatus {
    /// The tube is sound and ends inside `Grd(d)`.
    Verified = STATUS_VERIFIED,
    /// The enclosure did not fit inside `Grd(d)` by `T(d) + settle_max`.
    NotSettled = STATUS_NOT_SETTLED,
    /// The enclosure left the altitude band.
    Altitude = STATUS_ALTITUDE,
    /// The enclosure stopped being finite or an a-priori bound failed.
    Diverged = STATUS_DIVERGED,
}

impl FlightStatus {
    pub const fn from_code(code: u32) -> Option<FlightStatus> {
        Some(match code {
            STATUS_VERIFIED => FlightStatus::Verified,
            STATUS_NOT_SETTLED => FlightStatus::NotSettled,
            STATUS_ALTITUDE => FlightStatus::Altitude,
            STATUS_DIVERGED => FlightStatus::Diverged,
            _ => return None,
        })
    }
    pub const fn code(self) -> u32 {
        self as u32
    }
    pub const fn is_verified(self) -> bool {
        matches!(self, FlightStatus::Verified)
    }
    /// A short name: `verified`, `not_settled`, `altitude`, `diverged`.
    pub const fn name(self) -> &'static str {
        match self {
            FlightStatus::Verified => "verified",
            FlightStatus::NotSettled => "not_settled",
            FlightStatus::Altitude => "altitude",
            FlightStatus::Diverged => "diverged",
        }
    }
}

/// A problem with one directory entry.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SectionProblem {
    /// The entry has another id than the one expected at its position.
    WrongId(u32),
    /// The entry's reserved field is not zero.
    Reserved,
    /// The offset is not the canonical one (first 8-aligned offset after the
    /// previous section), so it is misaligned, overlapping or leaves a gap.
    Misplaced { offset: u64, expected: u64 },
    /// The section extends past the end of the file.
    OutOfBounds,
    /// The length does not fit the section's contents.
    Length(u64),
    /// A padding byte before the section is not zero.
    Padding,
}

/// Why a table was refused.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TableError {
    /// The input is shorter than the fixed part of the format.
    Truncated {
        need: usize,
        have: usize,
    },
    BadMagic,
    UnsupportedVersion(u32),
    BadEndianMarker(u32),
    /// The recorded file length differs from the input's length, or is not
    /// the canonical end of the last section.
    FileLength {
        recorded: u64,
        actual: usize,
    },
    SectionCount(u32),
    /// Non-zero flags or reserved fields, or non-zero trailing padding.
    Reserved,
    Section {
        id: u32,
        problem: SectionProblem,
    },
    Header(&'static str),
    /// The name is not a valid table name.
    Name,
    Flight {
        index: u32,
        problem: &'static str,
    },
    Window {
        flight: u32,
        window: u32,
        problem: &'static str,
    },
    /// The stored hash is not the content hash.
    HashMismatch,
}

impl fmt::Display for TableError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            TableError::Truncated { need, have } => {
                write!(
                    f,
                    "table truncated: need at least {need} bytes, have {have}"
                )
            }
            TableError::BadMagic => write!(f, "not a shield table (bad magic)"),
            TableError::UnsupportedVersion(v) => write!(
                f,
                "unsupported table format version {v} (this runtime reads {FORMAT_VERSION})"
            ),
            TableError::BadEndianMarker(m) => write!(f, "bad endianness marker {m:#010x}"),
            TableError::FileLength { recorded, actual } => write!(
                f,
                "file length mismatch: header says {recorded} bytes, input has {actual}"
            ),
            TableError::SectionCount(n) => {
                write!(f, "expected {SECTION_COUNT} sections, found {n}")
            }
            TableError::Reserved => write!(f, "non-zero reserved field or padding"),
            TableError::Section { id, problem } => write!(f, "section {id}: {problem:?}"),
            TableError::Header(p) => write!(f, "header: {p}"),
            TableError::Name => write!(f, "invalid table name"),
            TableError::Flight { index, problem } => write!(f, "flight {index}: {problem}"),
            TableError::Window {
                flight,
                window,
                problem,
            } => write!(f, "flight {flight}, window {window}: {problem}"),
            TableError::HashMismatch => write!(f, "content hash mismatch (corrupted table)"),
        }
    }
}

#[cfg(feature = "std")]
impl std::error::Error for TableError {}

// ---------------------------------------------------------------------------
// Byte readers
// ---------------------------------------------------------------------------

// Checked readers for the preamble and directory (before sizes are known).
fn get_u32(b: &[u8], at: usize) -> Option<u32> {
    let s = b.get(at..at.checked_add(4)?)?;
    Some(u32::from_le_bytes(s.try_into().ok()?))
}
fn get_u64(b: &[u8], at: usize) -> Option<u64> {
    let s = b.get(at..at.checked_add(8)?)?;
    Some(u64::from_le_bytes(s.try_into().ok()?))
}

// Readers for offsets already proved in bounds (record inside a section whose
// length was checked). Written with fixed-size copies so they compile to plain
// loads; they cannot fail for validated offsets.
#[inline(always)]
pub(crate) fn rd_u32(b: &[u8], at: usize) -> u32 {
    let mut a = [0u8; 4];
    a.copy_from_slice(&b[at..at + 4]);
    u32::from_le_bytes(a)
}
#[inline(always)]
pub(crate) fn rd_i16(b: &[u8], at: usize) -> i16 {
    let mut a = [0u8; 2];
    a.copy_from_slice(&b[at..at + 2]);
    i16::from_le_bytes(a)
}
#[inline(always)]
pub(crate) fn rd_f64(b: &[u8], at: usize) -> f64 {
    let mut a = [0u8; 8];
    a.copy_from_slice(&b[at..at + 8]);
    f64::from_le_bytes(a)
}

// ---------------------------------------------------------------------------
// Layout (validated offsets) and Table
// ---------------------------------------------------------------------------

/// Validated section ranges and decoded header values: everything a
/// [`Table`] needs to be re-assembled over the same bytes without
/// re-validation (used by the `std` file wrapper).
#[derive(Clone, Copy, Debug)]
pub(crate) struct Layout {
    sections: [(usize, usize); SECTION_COUNT],
    geometry: Geometry,
    flight_count: u32,
    window_count: u32,
    cell_count: u32,
    union_count: u32,
    max_t_end: f64,
}

/// A validated table borrowing its bytes. Cheap to copy.
#[derive(Clone, Copy, Debug)]
pub struct Table<'a> {
    bytes: &'a [u8],
    geometry: Geometry,
    flights: &'a [u8],
    windows: &'a [u8],
    cells: &'a [u8],
    unions: &'a [u8],
    name: &'a str,
    provenance: &'a [u8],
    archive: &'a [u8],
    flight_count: u32,
    window_count: u32,
    cell_count: u32,
    union_count: u32,
    max_t_end: f64,
}

/// Bounding box of a set of cell offsets (inclusive).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct Bbox {
    pub dr_min: i32,
    pub dr_max: i32,
    pub dc_min: i32,
    pub dc_max: i32,
}

impl<'a> Table<'a> {
    /// Validates `bytes` completely (not the hash: see
    /// [`verify_hash`](Self::verify_hash)) and returns a table reading them in
    /// place. Never panics; any malformed input is an `Err`.
    pub fn from_bytes(bytes: &'a [u8]) -> Result<Table<'a>, TableError> {
        let layout = validate(bytes)?;
        Ok(Table::assemble(bytes, &layout))
    }

    /// [`from_bytes`](Self::from_bytes) followed by
    /// [`verify_hash`](Self::verify_hash): what a reader of an untrusted file
    /// should call.
    pub fn from_bytes_verified(bytes: &'a [u8]) -> Result<Table<'a>, TableError> {
        let table = Table::from_bytes(bytes)?;
        table.verify_hash()?;
        Ok(table)
    }

    /// Builds the table over bytes that `layout` was validated from.
    pub(crate) fn assemble(bytes: &'a [u8], layout: &Layout) -> Table<'a> {
        let sec = |i: usize| {
            let (off, len) = layout.sections[i];
            &bytes[off..off + len]
        };
        Table {
            bytes,
            geometry: layout.geometry,
            flights: sec(1),
            windows: sec(2),
            cells: sec(3),
            unions: sec(4),
            name: core::str::from_utf8(sec(5)).unwrap_or(""),
            provenance: sec(6),
            archive: sec(7),
            flight_count: layout.flight_count,
            window_count: layout.window_count,
            cell_count: layout.cell_count,
            union_count: layout.union_count,
            max_t_end: layout.max_t_end,
        }
    }

    #[cfg(feature = "std")]
    pub(crate) fn layout_of(bytes: &[u8]) -> Result<Layout, TableError> {
        validate(bytes)
    }

    /// Checks the stored BLAKE3 content hash (no std needed).
    pub fn verify_hash(&self) -> Result<(), TableError> {
        if hash::content_hash(self.bytes) == self.stored_hash() {
            Ok(())
        } else {
            Err(TableError::HashMismatch)
        }
    }

    /// The hash recorded in the file.
    pub fn stored_hash(&self) -> [u8; 32] {
        let mut h = [0u8; 32];
        h.copy_from_slice(&self.bytes[HASH_OFFSET..HASH_OFFSET + HASH_LEN]);
        h
    }

    /// The first 16 hex digits of the stored hash (ASCII), as in file names.
    pub fn hash_hex16(&self) -> [u8; 16] {
        hash::hex16(&self.stored_hash())
    }

    /// The whole file.
    pub fn as_bytes(&self) -> &'a [u8] {
        self.bytes
    }
    pub fn format_version(&self) -> u32 {
        FORMAT_VERSION
    }
    /// The table's name (the spec's file stem, e.g. `grid4x4`).
    pub fn name(&self) -> &'a str {
        self.name
    }
    pub fn geometry(&self) -> Geometry {
        self.geometry
    }
    pub fn rows(&self) -> u32 {
        self.geometry.rows
    }
    pub fn cols(&self) -> u32 {
        self.geometry.cols
    }
    /// Largest `t_end` over the verified flights (0 if there are none): the
    /// longest time a query has to look ahead.
    pub fn max_t_end(&self) -> f64 {
        self.max_t_end
    }
    pub fn flight_count(&self) -> usize {
        self.flight_count as usize
    }
    pub fn window_count(&self) -> usize {
        self.window_count as usize
    }
    /// Number of window cell records (all flights).
    pub fn cell_count(&self) -> usize {
        self.cell_count as usize
    }
    /// Number of union records (all flights).
    pub fn union_count(&self) -> usize {
        self.union_count as usize
    }
    /// Opaque provenance bytes (the compiler's bincode of the spec after
    /// defaults and the compiler version).
    pub fn provenance_bytes(&self) -> &'a [u8] {
        self.provenance
    }
    /// Opaque tube archive (zstd-compressed per-step enclosures); the runtime
    /// never reads it.
    pub fn archive_bytes(&self) -> &'a [u8] {
        self.archive
    }

    /// Index of displacement `(dr, dc)`, if the table has it.
    pub fn index_of(&self, dr: i32, dc: i32) -> Option<usize> {
        displacement_index(self.geometry.rows, self.geometry.cols, dr, dc)
    }

    /// The flight to displacement `(dr, dc)`.
    #[inline]
    pub fn flight(&self, dr: i32, dc: i32) -> Option<FlightView<'a>> {
        let index = self.index_of(dr, dc)?;
        self.flight_at(index)
    }

    /// The flight stored at `index` (`0..flight_count()`).
    #[inline]
    pub fn flight_at(&self, index: usize) -> Option<FlightView<'a>> {
        if index >= self.flight_count as usize {
            return None;
        }
        let at = index * flight_rec::LEN;
        Some(FlightView {
            rec: &self.flights[at..at + flight_rec::LEN],
            windows: self.windows,
            cells: self.cells,
            unions: self.unions,
            index: index as u32,
        })
    }

    /// All flights in index order.
    pub fn flights(&self) -> impl Iterator<Item = FlightView<'a>> + 'a {
        let t = *self;
        (0..self.flight_count as usize).filter_map(move |i| t.flight_at(i))
    }
}

/// One flight record, read in place.
#[derive(Clone, Copy, Debug)]
pub struct FlightView<'a> {
    rec: &'a [u8],
    windows: &'a [u8],
    cells: &'a [u8],
    unions: &'a [u8],
    index: u32,
}

impl<'a> FlightView<'a> {
    pub fn index(&self) -> u32 {
        self.index
    }
    /// Displacement `(dr, dc)` in cells.
    pub fn d(&self) -> (i32, i32) {
        (
            rd_i16(self.rec, flight_rec::DR) as i32,
            rd_i16(self.rec, flight_rec::DC) as i32,
        )
    }
    /// The status (validated; an impossible code would read as `Diverged`,
    /// i.e. fail closed).
    #[inline]
    pub fn status(&self) -> FlightStatus {
        FlightStatus::from_code(rd_u32(self.rec, flight_rec::STATUS))
            .unwrap_or(FlightStatus::Diverged)
    }
    #[inline]
    pub fn verified(&self) -> bool {
        self.status().is_verified()
    }
    /// Reference duration `T(d)`: what mission time advances by.
    pub fn duration(&self) -> f64 {
        rd_f64(self.rec, flight_rec::DURATION)
    }
    /// `t*`: end of the tube.
    #[inline]
    pub fn t_end(&self) -> f64 {
        rd_f64(self.rec, flight_rec::T_END)
    }
    #[inline]
    pub fn window_count(&self) -> u32 {
        rd_u32(self.rec, flight_rec::WINDOW_COUNT)
    }
    #[inline]
    fn window_first(&self) -> u32 {
        rd_u32(self.rec, flight_rec::WINDOW_FIRST)
    }
    /// Window `i` of this flight (time order).
    #[inline]
    pub fn window(&self, i: u32) -> Option<WindowView<'a>> {
        if i >= self.window_count() {
            return None;
        }
        let at = (self.window_first() as usize + i as usize) * window_rec::LEN;
        Some(WindowView {
            rec: &self.windows[at..at + window_rec::LEN],
            cells: self.cells,
            index: i,
        })
    }
    /// All windows in time order.
    pub fn windows(&self) -> impl Iterator<Item = WindowView<'a>> + 'a {
        let f = *self;
        (0..self.window_count()).filter_map(move |i| f.window(i))
    }
    /// The union of all windows' cells (sorted, unique), each with the
    /// first and last window containing it.
    #[inline]
    pub fn union_cells(&self) -> UnionCells<'a> {
        let first = rd_u32(self.rec, flight_rec::UNION_FIRST) as usize;
        let count = rd_u32(self.rec, flight_rec::UNION_COUNT) as usize;
        UnionCells {
            bytes: &self.unions[first * union_rec::LEN..(first + count) * union_rec::LEN],
        }
    }
    /// Bounding box of the union (all zero if the union is empty).
    #[inline]
    pub fn bbox(&self) -> Bbox {
        Bbox {
            dr_min: rd_i16(self.rec, flight_rec::BBOX_DR_MIN) as i32,
            dr_max: rd_i16(self.rec, flight_rec::BBOX_DR_MAX) as i32,
            dc_min: rd_i16(self.rec, flight_rec::BBOX_DC_MIN) as i32,
            dc_max: rd_i16(self.rec, flight_rec::BBOX_DC_MAX) as i32,
        }
    }
}

/// One footprint window, read in place.
#[derive(Clone, Copy, Debug)]
pub struct WindowView<'a> {
    rec: &'a [u8],
    cells: &'a [u8],
    index: u32,
}

impl<'a> WindowView<'a> {
    /// Position of the window in its flight.
    pub fn index(&self) -> u32 {
        self.index
    }
    #[inline]
    pub fn t0(&self) -> f64 {
        rd_f64(self.rec, window_rec::T0)
    }
    #[inline]
    pub fn t1(&self) -> f64 {
        rd_f64(self.rec, window_rec::T1)
    }
    /// The cells the disc may overlap during `[t0, t1]`, as `(dr, dc)` offsets
    /// from the start cell, sorted and unique.
    #[inline]
    pub fn cells(&self) -> Cells<'a> {
        let first = rd_u32(self.rec, window_rec::CELL_FIRST) as usize;
        let count = rd_u32(self.rec, window_rec::CELL_COUNT) as usize;
        Cells {
            bytes: &self.cells[first * CELL_RECORD_LEN..(first + count) * CELL_RECORD_LEN],
        }
    }
}

/// A run of cell records; iterates `(dr, dc)`.
#[derive(Clone, Copy, Debug)]
pub struct Cells<'a> {
    bytes: &'a [u8],
}

impl<'a> Cells<'a> {
    pub fn len(&self) -> usize {
        self.bytes.len() / CELL_RECORD_LEN
    }
    pub fn is_empty(&self) -> bool {
        self.bytes.is_empty()
    }
    pub fn as_bytes(&self) -> &'a [u8] {
        self.bytes
    }
    pub fn iter(&self) -> CellIter<'a> {
        CellIter {
            chunks: self.bytes.chunks_exact(CELL_RECORD_LEN),
        }
    }
}

impl Cells<'_> {
    /// Whether the run holds `(dr, dc)` (binary search: runs are sorted).
    #[inline]
    pub fn contains(&self, d: (i32, i32)) -> bool {
        match (i16::try_from(d.0), i16::try_from(d.1)) {
            (Ok(r), Ok(c)) => run_contains(self.bytes, (r, c)),
            _ => false,
        }
    }
}

impl<'a> IntoIterator for Cells<'a> {
    type Item = (i32, i32);
    type IntoIter = CellIter<'a>;
    fn into_iter(self) -> CellIter<'a> {
        self.iter()
    }
}

/// Iterator over `(dr, dc)` cell offsets.
#[derive(Clone, Debug)]
pub struct CellIter<'a> {
    chunks: core::slice::ChunksExact<'a, u8>,
}

impl Iterator for CellIter<'_> {
    type Item = (i32, i32);
    #[inline]
    fn next(&mut self) -> Option<(i32, i32)> {
        let c = self.chunks.next()?;
        Some((
            i16::from_le_bytes([c[0], c[1]]) as i32,
            i16::from_le_bytes([c[2], c[3]]) as i32,
        ))
    }
    fn size_hint(&self) -> (usize, Option<usize>) {
        self.chunks.size_hint()
    }
}

impl ExactSizeIterator for CellIter<'_> {}

/// One cell of a flight's union of window cells.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct UnionCell {
    /// `(dr, dc)` from the start cell.
    pub d: (i32, i32),
    /// The first window (index within the flight) whose cells include it.
    pub first_window: u32,
    /// The last window whose cells include it.
    pub last_window: u32,
}

/// A flight's union records, sorted by `(dr, dc)`.
#[derive(Clone, Copy, Debug)]
pub struct UnionCells<'a> {
    bytes: &'a [u8],
}

impl<'a> UnionCells<'a> {
    pub fn len(&self) -> usize {
        self.bytes.len() / union_rec::LEN
    }
    pub fn is_empty(&self) -> bool {
        self.bytes.is_empty()
    }
    /// The cells `(dr, dc)`.
    #[inline]
    pub fn iter(&self) -> impl Iterator<Item = (i32, i32)> + 'a {
        self.bytes.chunks_exact(union_rec::LEN).map(|r| {
            (
                i16::from_le_bytes([r[0], r[1]]) as i32,
                i16::from_le_bytes([r[2], r[3]]) as i32,
            )
        })
    }
    /// The cells with their window spans.
    #[inline]
    pub fn spans(&self) -> impl Iterator<Item = UnionCell> + 'a {
        self.bytes.chunks_exact(union_rec::LEN).map(|r| UnionCell {
            d: (
                i16::from_le_bytes([r[0], r[1]]) as i32,
                i16::from_le_bytes([r[2], r[3]]) as i32,
            ),
            first_window: u32::from_le_bytes([r[4], r[5], r[6], r[7]]),
            last_window: u32::from_le_bytes([r[8], r[9], r[10], r[11]]),
        })
    }
}

// ---------------------------------------------------------------------------
// Validation
// ---------------------------------------------------------------------------

/// The `(dr, dc)` key of record `i` of a run of records of `stride` bytes
/// that start with `dr: i16, dc: i16`.
#[inline]
fn key_at(run: &[u8], stride: usize, i: usize) -> (i16, i16) {
    (rd_i16(run, i * stride), rd_i16(run, i * stride + 2))
}

/// Whether the run is strictly increasing in `(dr, dc)` order.
fn strictly_sorted(run: &[u8], stride: usize) -> bool {
    let n = run.len() / stride;
    (1..n).all(|i| key_at(run, stride, i - 1) < key_at(run, stride, i))
}

/// Binary search of `key` in a strictly sorted run.
#[inline]
fn find(run: &[u8], stride: usize, key: (i16, i16)) -> Option<usize> {
    let (mut lo, mut hi) = (0usize, run.len() / stride);
    while lo < hi {
        let mid = lo + (hi - lo) / 2;
        match key_at(run, stride, mid).cmp(&key) {
            core::cmp::Ordering::Less => lo = mid + 1,
            core::cmp::Ordering::Greater => hi = mid,
            core::cmp::Ordering::Equal => return Some(mid),
        }
    }
    None
}

#[inline]
fn run_contains(run: &[u8], key: (i16, i16)) -> bool {
    find(run, CELL_RECORD_LEN, key).is_some()
}

fn validate(bytes: &[u8]) -> Result<Layout, TableError> {
    let have = bytes.len();
    if have < PREAMBLE_LEN {
        return Err(TableError::Truncated {
            need: PREAMBLE_LEN,
            have,
        });
    }
    if bytes[OFF_MAGIC..OFF_MAGIC + 8] != MAGIC {
        return Err(TableError::BadMagic);
    }
    let truncated = TableError::Truncated {
        need: DIRECTORY_END,
        have,
    };
    let version = get_u32(bytes, OFF_VERSION).ok_or(truncated)?;
    if version != FORMAT_VERSION {
        return Err(TableError::UnsupportedVersion(version));
    }
    let marker = get_u32(bytes, OFF_ENDIAN).ok_or(truncated)?;
    if marker != ENDIAN_MARKER {
        return Err(TableError::BadEndianMarker(marker));
    }
    let recorded = get_u64(bytes, OFF_FILE_LEN).ok_or(truncated)?;
    if recorded != have as u64 {
        return Err(TableError::FileLength {
            recorded,
            actual: have,
        });
    }
    let count = get_u32(bytes, OFF_SECTION_COUNT).ok_or(truncated)?;
    if count as usize != SECTION_COUNT {
        return Err(TableError::SectionCount(count));
    }
    if get_u32(bytes, OFF_FLAGS).ok_or(truncated)? != 0 {
        return Err(TableError::Reserved);
    }
    if have < DIRECTORY_END {
        return Err(truncated);
    }

    // Directory: canonical layout, so alignment, order, overlap and gaps are
    // all one equality per entry.
    let mut sections = [(0usize, 0usize); SECTION_COUNT];
    let mut prev_end = DIRECTORY_END;
    for (s, &id) in section::ALL.iter().enumerate() {
        let e = PREAMBLE_LEN + s * DIR_ENTRY_LEN;
        let found = get_u32(bytes, e).ok_or(truncated)?;
        if found != id {
            return Err(TableError::Section {
                id,
                problem: SectionProblem::WrongId(found),
            });
        }
        if get_u32(bytes, e + 4).ok_or(truncated)? != 0 {
            return Err(TableError::Section {
                id,
                problem: SectionProblem::Reserved,
            });
        }
        let offset = get_u64(bytes, e + 8).ok_or(truncated)?;
        let len = get_u64(bytes, e + 16).ok_or(truncated)?;
        let expected = align_up(prev_end) as u64;
        if offset != expected {
            return Err(TableError::Section {
                id,
                problem: SectionProblem::Misplaced { offset, expected },
            });
        }
        let end = offset
            .checked_add(len)
            .filter(|&end| end <= have as u64)
            .ok_or(TableError::Section {
                id,
                problem: SectionProblem::OutOfBounds,
            })?;
        let (offset, end) = (offset as usize, end as usize);
        if bytes[prev_end..offset].iter().any(|&b| b != 0) {
            return Err(TableError::Section {
                id,
                problem: SectionProblem::Padding,
            });
        }
        sections[s] = (offset, end - offset);
        prev_end = end;
    }
    if align_up(prev_end) != have {
        return Err(TableError::FileLength {
            recorded,
            actual: have,
        });
    }
    if bytes[prev_end..].iter().any(|&b| b != 0) {
        return Err(TableError::Reserved);
    }
    let sec = |i: usize| {
        let (off, len) = sections[i];
        &bytes[off..off + len]
    };

    // Header.
    let h = sec(0);
    if h.len() != header::LEN {
        return Err(TableError::Section {
            id: section::HEADER,
            problem: SectionProblem::Length(h.len() as u64),
        });
    }
    let geometry = Geometry {
        rows: rd_u32(h, header::ROWS),
        cols: rd_u32(h, header::COLS),
        cell_size: rd_f64(h, header::CELL_SIZE),
        altitude: rd_f64(h, header::ALTITUDE),
        radius: rd_f64(h, header::RADIUS),
        guard_xy: rd_f64(h, header::GUARD_XY),
        guard_z: rd_f64(h, header::GUARD_Z),
        guard_v: rd_f64(h, header::GUARD_V),
        guard_att: rd_f64(h, header::GUARD_ATT),
        guard_psi: rd_f64(h, header::GUARD_PSI),
        z_min: rd_f64(h, header::Z_MIN),
        z_max: rd_f64(h, header::Z_MAX),
        settle_max: rd_f64(h, header::SETTLE_MAX),
    };
    geometry.validate().map_err(TableError::Header)?;
    let flight_count = rd_u32(h, header::FLIGHT_COUNT);
    let window_count = rd_u32(h, header::WINDOW_COUNT);
    let cell_count = rd_u32(h, header::CELL_COUNT);
    let union_count = rd_u32(h, header::UNION_COUNT);
    let stored_max_t_end = rd_f64(h, header::MAX_T_END);
    if flight_count as u64 != flight_count_for(geometry.rows, geometry.cols) {
        return Err(TableError::Header("flight count is not (2R-1)(2C-1)"));
    }
    let check_len = |i: usize, id: u32, count: u32, rec: usize| {
        let len = sections[i].1 as u64;
        if len != count as u64 * rec as u64 {
            Err(TableError::Section {
                id,
                problem: SectionProblem::Length(len),
            })
        } else {
            Ok(())
        }
    };
    check_len(1, section::FLIGHTS, flight_count, flight_rec::LEN)?;
    check_len(2, section::WINDOWS, window_count, window_rec::LEN)?;
    check_len(3, section::CELLS, cell_count, CELL_RECORD_LEN)?;
    check_len(4, section::UNION, union_count, union_rec::LEN)?;
    if !valid_name(sec(5)) {
        return Err(TableError::Name);
    }

    // Flights, windows, cells and unions, in their canonical order.
    let flights = sec(1);
    let windows = sec(2);
    let cells = sec(3);
    let unions = sec(4);
    let mut wcursor: u64 = 0;
    let mut ccursor: u64 = 0;
    let mut ucursor: u64 = 0;
    let mut max_t_end: f64 = 0.0;
    for i in 0..flight_count as usize {
        let index = i as u32;
        let ferr = |problem| TableError::Flight { index, problem };
        let rec = &flights[i * flight_rec::LEN..(i + 1) * flight_rec::LEN];
        let (edr, edc) = displacement_at(geometry.rows, geometry.cols, i).ok_or(ferr("index"))?;
        let (dr, dc) = (
            rd_i16(rec, flight_rec::DR) as i32,
            rd_i16(rec, flight_rec::DC) as i32,
        );
        if (dr, dc) != (edr, edc) {
            return Err(ferr("displacement does not match the record's index"));
        }
        let status = FlightStatus::from_code(rd_u32(rec, flight_rec::STATUS))
            .ok_or(ferr("unknown status"))?;
        let verified = status.is_verified();
        let duration = rd_f64(rec, flight_rec::DURATION);
        let t_end = rd_f64(rec, flight_rec::T_END);
        if !(duration.is_finite() && duration >= 0.0) {
            return Err(ferr("duration must be finite and >= 0"));
        }
        if !(t_end.is_finite() && t_end >= 0.0) {
            return Err(ferr("t_end must be finite and >= 0"));
        }
        if verified && t_end < duration {
            return Err(ferr("verified flight ends before its duration"));
        }
        let wfirst = rd_u32(rec, flight_rec::WINDOW_FIRST) as u64;
        let wcount = rd_u32(rec, flight_rec::WINDOW_COUNT) as u64;
        if wfirst != wcursor {
            return Err(ferr(
                "window range is not contiguous with the previous flight's",
            ));
        }
        wcursor += wcount;
        if wcursor > window_count as u64 {
            return Err(ferr("window range outside the window section"));
        }
        let ufirst = rd_u32(rec, flight_rec::UNION_FIRST) as u64;
        let ucount = rd_u32(rec, flight_rec::UNION_COUNT) as u64;
        if ufirst != ucursor {
            return Err(ferr(
                "union range is not contiguous with the previous flight's",
            ));
        }
        ucursor += ucount;
        if ucursor > union_count as u64 {
            return Err(ferr("union range outside the union section"));
        }
        let union = &unions[ufirst as usize * union_rec::LEN..ucursor as usize * union_rec::LEN];
        if !strictly_sorted(union, union_rec::LEN) {
            return Err(ferr("union cells not sorted and unique"));
        }
        let mut bbox = Bbox::default();
        if ucount > 0 {
            bbox = Bbox {
                dr_min: i32::MAX,
                dr_max: i32::MIN,
                dc_min: i32::MAX,
                dc_max: i32::MIN,
            };
        }
        for u in 0..ucount as usize {
            let (r, c) = key_at(union, union_rec::LEN, u);
            let (r, c) = (r as i32, c as i32);
            bbox.dr_min = bbox.dr_min.min(r);
            bbox.dr_max = bbox.dr_max.max(r);
            bbox.dc_min = bbox.dc_min.min(c);
            bbox.dc_max = bbox.dc_max.max(c);
            let first = rd_u32(union, u * union_rec::LEN + union_rec::FIRST_WINDOW) as u64;
            let last = rd_u32(union, u * union_rec::LEN + union_rec::LAST_WINDOW) as u64;
            if !(first <= last && last < wcount) {
                return Err(ferr(
                    "union cell's window span outside the flight's windows",
                ));
            }
        }
        let stored = Bbox {
            dr_min: rd_i16(rec, flight_rec::BBOX_DR_MIN) as i32,
            dr_max: rd_i16(rec, flight_rec::BBOX_DR_MAX) as i32,
            dc_min: rd_i16(rec, flight_rec::BBOX_DC_MIN) as i32,
            dc_max: rd_i16(rec, flight_rec::BBOX_DC_MAX) as i32,
        };
        if stored != bbox {
            return Err(ferr("bounding box is not the union's"));
        }
        if verified && (wcount == 0 || ucount == 0) {
            return Err(ferr("verified flight without footprint"));
        }
        // The cells of window j of this flight (after the loop below has
        // checked its range).
        let window_cells = |j: u64| {
            let at = (wfirst + j) as usize * window_rec::LEN;
            let w = &windows[at..at + window_rec::LEN];
            let first = rd_u32(w, window_rec::CELL_FIRST) as usize;
            let count = rd_u32(w, window_rec::CELL_COUNT) as usize;
            &cells[first * CELL_RECORD_LEN..(first + count) * CELL_RECORD_LEN]
        };
        let mut reach: f64 = 0.0;
        let mut prev_t0: f64 = 0.0;
        for j in 0..wcount as usize {
            let window = j as u32;
            let werr = |problem| TableError::Window {
                flight: index,
                window,
                problem,
            };
            let at = (wfirst as usize + j) * window_rec::LEN;
            let w = &windows[at..at + window_rec::LEN];
            let t0 = rd_f64(w, window_rec::T0);
            let t1 = rd_f64(w, window_rec::T1);
            if !(t0.is_finite() && t1.is_finite()) {
                return Err(werr("time not finite"));
            }
            if !(0.0 <= t0 && t0 <= t1 && t1 <= t_end) {
                return Err(werr("times must satisfy 0 <= t0 <= t1 <= t_end"));
            }
            if t0 < prev_t0 {
                return Err(werr("windows not sorted by t0"));
            }
            prev_t0 = t0;
            let cfirst = rd_u32(w, window_rec::CELL_FIRST) as u64;
            let ccount = rd_u32(w, window_rec::CELL_COUNT) as u64;
            if cfirst != ccursor {
                return Err(werr("cell range is not at the cell cursor"));
            }
            ccursor += ccount;
            if ccursor > cell_count as u64 {
                return Err(werr("cell range outside the cell pool"));
            }
            let run = &cells[cfirst as usize * CELL_RECORD_LEN..ccursor as usize * CELL_RECORD_LEN];
            if !strictly_sorted(run, CELL_RECORD_LEN) {
                return Err(werr("cells not sorted and unique"));
            }
            for k in 0..ccount as usize {
                let u = find(union, union_rec::LEN, key_at(run, CELL_RECORD_LEN, k))
                    .ok_or(werr("cell missing from the flight's union"))?;
                let first = rd_u32(union, u * union_rec::LEN + union_rec::FIRST_WINDOW);
                let last = rd_u32(union, u * union_rec::LEN + union_rec::LAST_WINDOW);
                if !(first <= window && window <= last) {
                    return Err(werr("cell's window lies outside its union span"));
                }
            }
            if verified {
                if ccount == 0 {
                    return Err(werr("verified flight has a window without cells"));
                }
                if j == 0 && t0 != 0.0 {
                    return Err(werr("verified footprint does not start at 0"));
                }
                if t0 > reach {
                    return Err(werr("gap in the verified footprint"));
                }
            }
            reach = reach.max(t1);
        }
        // Spans are exact: the first and last windows contain the cell (so
        // the union is exactly the union of the windows' cells).
        for u in 0..ucount as usize {
            let key = key_at(union, union_rec::LEN, u);
            let first = rd_u32(union, u * union_rec::LEN + union_rec::FIRST_WINDOW) as u64;
            let last = rd_u32(union, u * union_rec::LEN + union_rec::LAST_WINDOW) as u64;
            if !run_contains(window_cells(first), key) || !run_contains(window_cells(last), key) {
                return Err(ferr(
                    "union cell's span does not start and end at windows holding it",
                ));
            }
        }
        if verified {
            if reach != t_end {
                return Err(ferr("verified footprint does not reach t_end"));
            }
            max_t_end = max_t_end.max(t_end);
        }
    }
    if wcursor != window_count as u64 {
        return Err(TableError::Header(
            "window section has unreferenced windows",
        ));
    }
    if ccursor != cell_count as u64 {
        return Err(TableError::Header("cell pool has unreferenced cells"));
    }
    if ucursor != union_count as u64 {
        return Err(TableError::Header("union section has unreferenced records"));
    }
    if stored_max_t_end != max_t_end {
        return Err(TableError::Header(
            "max_t_end is not the largest verified t_end",
        ));
    }
    Ok(Layout {
        sections,
        geometry,
        flight_count,
        window_count,
        cell_count,
        union_count,
        max_t_end,
    })
}
