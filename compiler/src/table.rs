//! The table writer: lays out compiled flights in the wire format of
//! `tables/FORMAT.md` and writes the file atomically under its content-hashed
//! name.
//!
//! Why it is built this way: the format (magic, version, section ids, field
//! offsets, record sizes) is owned by the runtime crate, whose constants this
//! writer uses, and the runtime's validating reader is the judge — every
//! encoded table is read back with `Table::from_bytes` before it is returned,
//! so the compiler can never emit a table the runtime refuses. The layout is
//! canonical (flights in displacement-index order, cells sorted, records
//! back to back, zero padding), so the same input gives the same bytes no
//! matter in which order the parallel reach engine delivered the flights.
//! Files are written to a temporary name in the target directory, fsynced,
//! renamed into place and the directory fsynced: a crash never leaves a
//! half-written table under the final name, and a mapped table is never
//! modified in place (the runtime's memory-map soundness rule).

use std::fs::{self, File, OpenOptions};
use std::io::{self, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

use forshield_runtime::hash::content_hash;
use forshield_runtime::table::{
    self as format, displacement_index, flight_count_for, flight_rec, header, section, valid_name,
    window_rec, Table, TableError, CELL_RECORD_LEN,
};

use crate::flight::{Flight, Status, Unverified};

/// The header values of a table (grid geometry and the spec values the
/// tubes depend on). The runtime's type, so reader and writer share it.
pub type TableGeometry = forshield_runtime::table::Geometry;

/// Why flights could not be encoded.
#[derive(Debug, thiserror::Error)]
pub enum EncodeError {
    #[error(
        "invalid table name {0:?}: use 1-64 characters of [A-Za-z0-9._-], not starting with '.'"
    )]
    Name(String),
    #[error("invalid geometry: {0}")]
    Geometry(&'static str),
    #[error("flight to ({0}, {1}) is outside the table's displacements")]
    Outside(i32, i32),
    #[error("two flights to ({0}, {1})")]
    Duplicate(i32, i32),
    #[error("no flight to ({0}, {1})")]
    Missing(i32, i32),
    #[error("flight to ({0}, {1}): cell offset ({2}, {3}) does not fit the format's i16")]
    CellRange(i32, i32, i32, i32),
    #[error("too many windows or cells for the format's u32 counts")]
    TooLarge,
    #[error("the encoded table was refused by the runtime: {0}")]
    Rejected(#[from] TableError),
}

/// The format's status code of a flight status.
pub fn status_code(status: Status) -> u32 {
    match status {
        Status::Verified => format::STATUS_VERIFIED,
        Status::Unverified(Unverified::NotSettled) => format::STATUS_NOT_SETTLED,
        Status::Unverified(Unverified::Altitude) => format::STATUS_ALTITUDE,
        Status::Unverified(Unverified::Diverged) => format::STATUS_DIVERGED,
    }
}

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

fn push_cell(pool: &mut Vec<u8>, c: (i16, i16)) {
    pool.extend_from_slice(&c.0.to_le_bytes());
    pool.extend_from_slice(&c.1.to_le_bytes());
}

/// Encodes a table; see [`try_encode`]. Panics if the input is inconsistent
/// (a missing or duplicate displacement, a footprint the runtime would
/// refuse); callers that want the error use [`try_encode`].
pub fn encode(
    name: &str,
    geometry: &TableGeometry,
    flights: &[Flight],
    provenance: &[u8],
    archive: &[u8],
) -> Vec<u8> {
    try_encode(name, geometry, flights, provenance, archive)
        .unwrap_or_else(|e| panic!("table::encode: {e}"))
}

/// Encodes one flight per displacement of the grid (any order; exactly one
/// each) into the table format, hash filled in. Window cells are sorted and
/// de-duplicated (they are sets); windows are kept in the given order, which
/// must be by time. The result is deterministic and is accepted by the
/// runtime's `Table::from_bytes` (checked before returning).
pub fn try_encode(
    name: &str,
    geometry: &TableGeometry,
    flights: &[Flight],
    provenance: &[u8],
    archive: &[u8],
) -> Result<Vec<u8>, EncodeError> {
    if !valid_name(name.as_bytes()) {
        return Err(EncodeError::Name(name.to_owned()));
    }
    geometry.validate().map_err(EncodeError::Geometry)?;
    let (rows, cols) = (geometry.rows, geometry.cols);
    let n = flight_count_for(rows, cols) as usize;
    let mut slots: Vec<Option<&Flight>> = vec![None; n];
    for f in flights {
        let (dr, dc) = (f.d[0], f.d[1]);
        let i = displacement_index(rows, cols, dr, dc).ok_or(EncodeError::Outside(dr, dc))?;
        if slots[i].replace(f).is_some() {
            return Err(EncodeError::Duplicate(dr, dc));
        }
    }

    let mut recs = vec![0u8; n * flight_rec::LEN];
    let mut windows: Vec<u8> = Vec::new();
    let mut pool: Vec<u8> = Vec::new();
    let mut window_count: u64 = 0;
    let mut cell_count: u64 = 0;
    let mut max_t_end: f64 = 0.0;
    for (i, slot) in slots.iter().enumerate() {
        let (edr, edc) = format::displacement_at(rows, cols, i).expect("index in range");
        let f = slot.ok_or(EncodeError::Missing(edr, edc))?;
        let to_i16 = |c: &[i32; 2]| match (i16::try_from(c[0]), i16::try_from(c[1])) {
            (Ok(r), Ok(k)) => Ok((r, k)),
            _ => Err(EncodeError::CellRange(edr, edc, c[0], c[1])),
        };
        let mut win_cells: Vec<Vec<(i16, i16)>> = Vec::with_capacity(f.windows.len());
        for w in &f.windows {
            let mut cells = w.cells.iter().map(to_i16).collect::<Result<Vec<_>, _>>()?;
            cells.sort_unstable();
            cells.dedup();
            win_cells.push(cells);
        }
        let mut union: Vec<(i16, i16)> = win_cells.iter().flatten().copied().collect();
        union.sort_unstable();
        union.dedup();

        let rec = &mut recs[i * flight_rec::LEN..(i + 1) * flight_rec::LEN];
        put_i16(rec, flight_rec::DR, edr as i16);
        put_i16(rec, flight_rec::DC, edc as i16);
        put_u32(rec, flight_rec::STATUS, status_code(f.status));
        put_f64(rec, flight_rec::DURATION, f.duration);
        put_f64(rec, flight_rec::T_END, f.t_end);
        let u32_of = |x: u64| u32::try_from(x).map_err(|_| EncodeError::TooLarge);
        put_u32(rec, flight_rec::WINDOW_FIRST, u32_of(window_count)?);
        put_u32(
            rec,
            flight_rec::WINDOW_COUNT,
            u32_of(f.windows.len() as u64)?,
        );
        put_u32(rec, flight_rec::UNION_FIRST, u32_of(cell_count)?);
        put_u32(rec, flight_rec::UNION_COUNT, u32_of(union.len() as u64)?);
        if let (Some(&first), Some(&last)) = (union.first(), union.last()) {
            put_i16(rec, flight_rec::BBOX_DR_MIN, first.0);
            put_i16(rec, flight_rec::BBOX_DR_MAX, last.0);
            put_i16(
                rec,
                flight_rec::BBOX_DC_MIN,
                union.iter().map(|c| c.1).min().unwrap_or(0),
            );
            put_i16(
                rec,
                flight_rec::BBOX_DC_MAX,
                union.iter().map(|c| c.1).max().unwrap_or(0),
            );
        }
        for &c in &union {
            push_cell(&mut pool, c);
        }
        cell_count += union.len() as u64;
        for (w, cells) in f.windows.iter().zip(&win_cells) {
            let mut wrec = [0u8; window_rec::LEN];
            put_f64(&mut wrec, window_rec::T0, w.t0);
            put_f64(&mut wrec, window_rec::T1, w.t1);
            put_u32(&mut wrec, window_rec::CELL_FIRST, u32_of(cell_count)?);
            put_u32(
                &mut wrec,
                window_rec::CELL_COUNT,
                u32_of(cells.len() as u64)?,
            );
            windows.extend_from_slice(&wrec);
            for &c in cells {
                push_cell(&mut pool, c);
            }
            cell_count += cells.len() as u64;
        }
        window_count += f.windows.len() as u64;
        if f.verified() && f.t_end > max_t_end {
            max_t_end = f.t_end;
        }
    }
    let window_count = u32::try_from(window_count).map_err(|_| EncodeError::TooLarge)?;
    let cell_count = u32::try_from(cell_count).map_err(|_| EncodeError::TooLarge)?;
    debug_assert_eq!(pool.len(), cell_count as usize * CELL_RECORD_LEN);

    let mut h = vec![0u8; header::LEN];
    put_u32(&mut h, header::ROWS, rows);
    put_u32(&mut h, header::COLS, cols);
    put_u32(&mut h, header::FLIGHT_COUNT, n as u32);
    put_u32(&mut h, header::WINDOW_COUNT, window_count);
    put_u32(&mut h, header::CELL_COUNT, cell_count);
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
        (section::NAME, name.as_bytes()),
        (section::PROVENANCE, provenance),
        (section::ARCHIVE, archive),
    ];
    let total: usize = format::DIRECTORY_END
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

    // The runtime is the judge.
    Table::from_bytes_verified(&out)?;
    Ok(out)
}

/// The file name of a table: `<name>-<first 16 hex digits of its hash>.shield`.
pub fn file_name(table: &Table<'_>) -> String {
    let hex = table.hash_hex16();
    format!("{}-{}.shield", table.name(), String::from_utf8_lossy(&hex))
}

static TEMP_COUNTER: AtomicU64 = AtomicU64::new(0);

/// Writes `bytes` (an encoded table named `name`) to
/// `dir/<name>-<16 hex>.shield` atomically: a temporary file in `dir`,
/// fsync, rename, fsync of `dir`. Returns the final path and whether an
/// identical file already existed (then nothing is written). An existing file
/// of that name with different bytes (a damaged copy) is replaced, again by
/// rename, so readers that have it mapped keep the old inode intact. `dir` is
/// created if missing. Refuses (`InvalidData`/`InvalidInput`) bytes that are
/// not a valid, hash-correct table named `name`.
pub fn write_atomic(dir: &Path, name: &str, bytes: &[u8]) -> io::Result<(PathBuf, bool)> {
    if !valid_name(name.as_bytes()) {
        return Err(io::Error::new(
            io::ErrorKind::InvalidInput,
            format!("invalid table name {name:?}"),
        ));
    }
    let table = Table::from_bytes_verified(bytes)
        .map_err(|e| io::Error::new(io::ErrorKind::InvalidData, e))?;
    if table.name() != name {
        return Err(io::Error::new(
            io::ErrorKind::InvalidInput,
            format!("table is named {:?}, not {name:?}", table.name()),
        ));
    }
    let file = file_name(&table);
    fs::create_dir_all(dir)?;
    let final_path = dir.join(&file);
    match fs::read(&final_path) {
        Ok(existing) if existing == bytes => return Ok((final_path, true)),
        Ok(_) => {}
        Err(e) if e.kind() == io::ErrorKind::NotFound => {}
        Err(e) => return Err(e),
    }
    let tmp = dir.join(format!(
        ".{file}.{}.{}.tmp",
        std::process::id(),
        TEMP_COUNTER.fetch_add(1, Ordering::Relaxed)
    ));
    let result = (|| {
        let mut f = OpenOptions::new().write(true).create_new(true).open(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        drop(f);
        fs::rename(&tmp, &final_path)?;
        sync_dir(dir)
    })();
    if let Err(e) = result {
        let _ = fs::remove_file(&tmp);
        return Err(e);
    }
    Ok((final_path, false))
}

#[cfg(unix)]
fn sync_dir(dir: &Path) -> io::Result<()> {
    File::open(dir)?.sync_all()
}

#[cfg(not(unix))]
fn sync_dir(_dir: &Path) -> io::Result<()> {
    Ok(())
}
