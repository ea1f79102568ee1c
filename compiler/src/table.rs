//! The table writer: turns compiled flights into the wire format of
//! `tables/FORMAT.md` and writes the file atomically under its content-hashed
//! name.
//!
//! Why it is built this way: the format (constants and byte layout) has one
//! owner, the runtime crate, whose `writer::encode` lays out the bytes next to
//! the reader that judges them (every encoded table is read back with
//! `Table::from_bytes_verified` before it is returned, so the compiler can
//! never emit a table the runtime refuses). This module only converts
//! [`Flight`]s (whose cells are `i32`) into the runtime's raw flights. The
//! layout is canonical (flights in displacement-index order, cells sorted,
//! records back to back, zero padding), so the same input gives the same
//! bytes whatever order the parallel reach engine delivered the flights in.
//! Files are written to a temporary name in the target directory, fsynced,
//! renamed into place and the directory fsynced: a crash never leaves a
//! half-written table under the final name, and a mapped table is never
//! modified in place (the runtime's memory-map soundness rule).

use std::fs::{self, File, OpenOptions};
use std::io::{self, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

use forshield_runtime::table::{valid_name, FlightStatus, Table, TableError};
use forshield_runtime::writer::{self, RawFlight, RawWindow, WriteError};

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

/// The runtime's status of a flight status.
pub fn flight_status(status: Status) -> FlightStatus {
    match status {
        Status::Verified => FlightStatus::Verified,
        Status::Unverified(Unverified::NotSettled) => FlightStatus::NotSettled,
        Status::Unverified(Unverified::Altitude) => FlightStatus::Altitude,
        Status::Unverified(Unverified::Diverged) => FlightStatus::Diverged,
    }
}

/// The format's status code of a flight status.
pub fn status_code(status: Status) -> u32 {
    flight_status(status).code()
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
/// must be by time. The tube steps are not part of the table (they go to the
/// archive). The result is deterministic and is accepted by the runtime's
/// `Table::from_bytes_verified`.
pub fn try_encode(
    name: &str,
    geometry: &TableGeometry,
    flights: &[Flight],
    provenance: &[u8],
    archive: &[u8],
) -> Result<Vec<u8>, EncodeError> {
    let raw = flights
        .iter()
        .map(|f| {
            let (dr, dc) = (f.d[0], f.d[1]);
            let windows = f
                .windows
                .iter()
                .map(|w| {
                    let cells = w
                        .cells
                        .iter()
                        .map(|c| match (i16::try_from(c[0]), i16::try_from(c[1])) {
                            (Ok(r), Ok(k)) => Ok((r, k)),
                            _ => Err(EncodeError::CellRange(dr, dc, c[0], c[1])),
                        })
                        .collect::<Result<Vec<_>, _>>()?;
                    Ok(RawWindow {
                        t0: w.t0,
                        t1: w.t1,
                        cells,
                    })
                })
                .collect::<Result<Vec<_>, EncodeError>>()?;
            Ok(RawFlight {
                d: (dr, dc),
                status: flight_status(f.status),
                duration: f.duration,
                t_end: f.t_end,
                windows,
            })
        })
        .collect::<Result<Vec<_>, EncodeError>>()?;
    writer::encode(name, geometry, &raw, provenance, archive).map_err(|e| match e {
        WriteError::Name => EncodeError::Name(name.to_owned()),
        WriteError::Geometry(p) => EncodeError::Geometry(p),
        WriteError::Outside(r, c) => EncodeError::Outside(r, c),
        WriteError::Duplicate(r, c) => EncodeError::Duplicate(r, c),
        WriteError::Missing(r, c) => EncodeError::Missing(r, c),
        WriteError::TooLarge => EncodeError::TooLarge,
        WriteError::Rejected(e) => EncodeError::Rejected(e),
    })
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
