//! The table encoder (feature `std`): lays out flights in the wire format of
//! `tables/FORMAT.md`.
//!
//! Why it lives here: the reader and the byte layout must never drift apart,
//! so the one encoder sits next to the one decoder and uses the same
//! constants. The compiler's `shieldc::table::encode` converts its flights to
//! [`RawFlight`]s and calls [`encode`]; the runtime's tests and benches build
//! their synthetic tables with it too. The layout is canonical (flights in
//! displacement-index order, cells sorted and de-duplicated, union spans
//! computed here, records back to back, zero padding), so equal input gives
//! equal bytes whatever order the flights arrive in; and every encoded table
//! is read back with [`Table::from_bytes_verified`] before it is returned, so
//! the encoder cannot emit a table the reader refuses.

use std::vec;
use std::vec::Vec;

use crate::hash::content_hash;
use crate::table::{
    self as format, displacement_at, displacement_index, flight_count_for, flight_rec, header,
    section, union_rec, valid_name, window_rec, FlightStatus, Geometry, Table, TableError,
    CELL_RECORD_LEN,
};

/// One footprint window: cells `(dr, dc)` from the start cell that the disc
/// may overlap during `[t0, t1]` (any order; duplicates allowed).
#[derive(Clone, Debug, PartialEq)]
pub struct RawWindow {
    pub t0: f64,
    pub t1: f64,
    pub cells: Vec<(i16, i16)>,
}

/// One flight to displacement `d`, windows in time order.
#[derive(Clone, Debug, PartialEq)]
pub struct RawFlight {
    pub d: (i32, i32),
    pub status: FlightStatus,
    pub duration: f64,
    pub t_end: f64,
    pub windows: Vec<RawWindow>,
}

/// Why flights could not be encoded.
#[derive(Clone, Debug, PartialEq)]
pub enum WriteError {
    /// Not a valid table name (see [`valid_name`]).
    Name,
    /// The geometry is out of range.
    Geometry(&'static str),
    /// A flight's displacement is outside the grid's.
    Outside(i32, i32),
    /// Two flights to the same displacement.
    Duplicate(i32, i32),
    /// No flight to this displacement.
    Missing(i32, i32),
    /// More windows or cells than the format's `u32` counts hold.
    TooLarge,
    /// The encoded bytes were refused by the reader (a footprint that breaks
    /// the format's rules: unsorted windows, a gap, a non-finite time, ...).
    Rejected(TableError),
}

impl core::fmt::Display for WriteError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            WriteError::Name => write!(
                f,
                "invalid table name: use 1-64 characters of [A-Za-z0-9._-], not starting with '.'"
            ),
            WriteError::Geometry(p) => write!(f, "invalid geometry: {p}"),
            WriteError::Outside(r, c) => {
                write!(
                    f,
                    "flight to ({r}, {c}) is outside the table's displacements"
                )
            }
            WriteError::Duplicate(r, c) => write!(f, "two flights to ({r}, {c})"),
            WriteError::Missing(r, c) => write!(f, "no flight to ({r}, {c})"),
            WriteError::TooLarge => write!(f, "too many windows or cells for the format"),
            WriteError::Rejected(e) => write!(f, "the encoded table was refused: {e}"),
        }
    }
}

impl std::error::Error for WriteError {}

fn put_u32(b: &mut [u8], at: usize, v: u32) {
    b[at..at + 4].copy_from_slice(&v.to_le_bytes());
}
fn put_u64(b: &mut [u8], at: usize, v: u64) {
    b[at..at + 8].copy_from_slice(&v.to_le_bytes());
}
fn put_i16(b: &mut [u8], at: usize, v: i16) {
    b[at..at + 2].copy_from_slice(&v.to_le_bytes());
}
fn put_f64(b: &mut [u8], at: usize, v: f64) {
    b[at..at + 8].copy_from_slice(&v.to_le_bytes());
}

fn count_u32(x: usize) -> Result<u32, WriteError> {
    u32::try_from(x).map_err(|_| WriteError::TooLarge)
}

/// Encodes one flight per displacement of the grid (any order, exactly one
/// each), hash filled in. Deterministic; the result passes
/// [`Table::from_bytes_verified`].
pub fn encode(
    name: &str,
    geometry: &Geometry,
    flights: &[RawFlight],
    provenance: &[u8],
    archive: &[u8],
) -> Result<Vec<u8>, WriteError> {
    if !valid_name(name.as_bytes()) {
        return Err(WriteError::Name);
    }
    geometry.validate().map_err(WriteError::Geometry)?;
    let (rows, cols) = (geometry.rows, geometry.cols);
    let n = flight_count_for(rows, cols) as usize;
    let mut slots: Vec<Option<&RawFlight>> = vec![None; n];
    for f in flights {
        let (dr, dc) = f.d;
        let i = displacement_index(rows, cols, dr, dc).ok_or(WriteError::Outside(dr, dc))?;
        if slots[i].replace(f).is_some() {
            return Err(WriteError::Duplicate(dr, dc));
        }
    }

    let mut recs = vec![0u8; n * flight_rec::LEN];
    let mut windows: Vec<u8> = Vec::new();
    let mut pool: Vec<u8> = Vec::new();
    let mut unions: Vec<u8> = Vec::new();
    let (mut window_count, mut cell_count, mut union_count) = (0usize, 0usize, 0usize);
    let mut max_t_end: f64 = 0.0;
    for (i, slot) in slots.iter().enumerate() {
        let (edr, edc) = displacement_at(rows, cols, i).ok_or(WriteError::TooLarge)?;
        let f = slot.ok_or(WriteError::Missing(edr, edc))?;
        let win_cells: Vec<Vec<(i16, i16)>> = f
            .windows
            .iter()
            .map(|w| {
                let mut c = w.cells.clone();
                c.sort_unstable();
                c.dedup();
                c
            })
            .collect();
        // Union with window spans: (cell, first window, last window).
        let mut occurrences: Vec<((i16, i16), u32)> = Vec::new();
        for (j, cells) in win_cells.iter().enumerate() {
            let j = count_u32(j)?;
            occurrences.extend(cells.iter().map(|&c| (c, j)));
        }
        occurrences.sort_unstable();
        let mut union: Vec<((i16, i16), u32, u32)> = Vec::new();
        for (c, j) in occurrences {
            match union.last_mut() {
                Some(last) if last.0 == c => last.2 = j,
                _ => union.push((c, j, j)),
            }
        }

        let rec = &mut recs[i * flight_rec::LEN..(i + 1) * flight_rec::LEN];
        put_i16(rec, flight_rec::DR, edr as i16);
        put_i16(rec, flight_rec::DC, edc as i16);
        put_u32(rec, flight_rec::STATUS, f.status.code());
        put_f64(rec, flight_rec::DURATION, f.duration);
        put_f64(rec, flight_rec::T_END, f.t_end);
        put_u32(rec, flight_rec::WINDOW_FIRST, count_u32(window_count)?);
        put_u32(rec, flight_rec::WINDOW_COUNT, count_u32(f.windows.len())?);
        put_u32(rec, flight_rec::UNION_FIRST, count_u32(union_count)?);
        put_u32(rec, flight_rec::UNION_COUNT, count_u32(union.len())?);
        if let (Some(first), Some(last)) = (union.first(), union.last()) {
            put_i16(rec, flight_rec::BBOX_DR_MIN, first.0 .0);
            put_i16(rec, flight_rec::BBOX_DR_MAX, last.0 .0);
            put_i16(
                rec,
                flight_rec::BBOX_DC_MIN,
                union.iter().map(|u| u.0 .1).min().unwrap_or(0),
            );
            put_i16(
                rec,
                flight_rec::BBOX_DC_MAX,
                union.iter().map(|u| u.0 .1).max().unwrap_or(0),
            );
        }
        for &((dr, dc), first, last) in &union {
            let mut u = [0u8; union_rec::LEN];
            put_i16(&mut u, union_rec::DR, dr);
            put_i16(&mut u, union_rec::DC, dc);
            put_u32(&mut u, union_rec::FIRST_WINDOW, first);
            put_u32(&mut u, union_rec::LAST_WINDOW, last);
            unions.extend_from_slice(&u);
        }
        union_count += union.len();
        for (w, cells) in f.windows.iter().zip(&win_cells) {
            let mut wrec = [0u8; window_rec::LEN];
            put_f64(&mut wrec, window_rec::T0, w.t0);
            put_f64(&mut wrec, window_rec::T1, w.t1);
            put_u32(&mut wrec, window_rec::CELL_FIRST, count_u32(cell_count)?);
            put_u32(&mut wrec, window_rec::CELL_COUNT, count_u32(cells.len())?);
            windows.extend_from_slice(&wrec);
            for &(dr, dc) in cells {
                pool.extend_from_slice(&dr.to_le_bytes());
                pool.extend_from_slice(&dc.to_le_bytes());
            }
            cell_count += cells.len();
        }
        window_count += f.windows.len();
        if f.status.is_verified() && f.t_end > max_t_end {
            max_t_end = f.t_end;
        }
    }
    debug_assert_eq!(pool.len(), cell_count * CELL_RECORD_LEN);

    let mut h = vec![0u8; header::LEN];
    put_u32(&mut h, header::ROWS, rows);
    put_u32(&mut h, header::COLS, cols);
    put_u32(&mut h, header::FLIGHT_COUNT, count_u32(n)?);
    put_u32(&mut h, header::WINDOW_COUNT, count_u32(window_count)?);
    put_u32(&mut h, header::CELL_COUNT, count_u32(cell_count)?);
    put_u32(&mut h, header::UNION_COUNT, count_u32(union_count)?);
    put_f64(&mut h, header::CELL_SIZE, geometry.cell_size);
    put_f64(&mut h, header::ALTITUDE, geometry.altitude);
    put_f64(&mut h, header::RADIUS, geometry.radius);
    put_f64(&mut h, header::GUARD_XY, geometry.guard_xy);
    put_f64(&mut h, header::GUARD_Z, geometry.guard_z);
    put_f64(&mut h, header::GUARD_V, geometry.guard_v);
    put_f64(&mut h, header::GUARD_ATT, geometry.guard_att);
    put_f64(&mut h, header::GUARD_PSI, geometry.guard_psi);
    put_f64(&mut h, header::Z_MIN, geometry.z_min);
    put_f64(&mut h, header::Z_MAX, geometry.z_max);
    put_f64(&mut h, header::SETTLE_MAX, geometry.settle_max);
    put_f64(&mut h, header::MAX_T_END, max_t_end);

    let sections: [(u32, &[u8]); format::SECTION_COUNT] = [
        (section::HEADER, &h),
        (section::FLIGHTS, &recs),
        (section::WINDOWS, &windows),
        (section::CELLS, &pool),
        (section::UNION, &unions),
        (section::NAME, name.as_bytes()),
        (section::PROVENANCE, provenance),
        (section::ARCHIVE, archive),
    ];
    let total = format::DIRECTORY_END
        + sections
            .iter()
            .map(|(_, s)| format::align_up(s.len()))
            .sum::<usize>();
    let mut out = Vec::with_capacity(total);
    out.resize(format::DIRECTORY_END, 0);
    out[format::OFF_MAGIC..format::OFF_MAGIC + 8].copy_from_slice(&format::MAGIC);
    put_u32(&mut out, format::OFF_VERSION, format::FORMAT_VERSION);
    put_u32(&mut out, format::OFF_ENDIAN, format::ENDIAN_MARKER);
    put_u32(
        &mut out,
        format::OFF_SECTION_COUNT,
        format::SECTION_COUNT as u32,
    );
    put_u32(&mut out, format::OFF_FLAGS, 0);
    for (s, (id, bytes)) in sections.iter().enumerate() {
        let offset = format::align_up(out.len());
        out.resize(offset, 0);
        let e = format::PREAMBLE_LEN + s * format::DIR_ENTRY_LEN;
        put_u32(&mut out, e, *id);
        put_u64(&mut out, e + 8, offset as u64);
        put_u64(&mut out, e + 16, bytes.len() as u64);
        out.extend_from_slice(bytes);
    }
    let len = format::align_up(out.len());
    out.resize(len, 0);
    put_u64(&mut out, format::OFF_FILE_LEN, len as u64);
    let hash = content_hash(&out);
    out[format::HASH_OFFSET..format::HASH_OFFSET + format::HASH_LEN].copy_from_slice(&hash);

    // The reader is the judge.
    Table::from_bytes_verified(&out).map_err(WriteError::Rejected)?;
    Ok(out)
}
