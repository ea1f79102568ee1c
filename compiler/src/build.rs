//! `shieldc build`: spec → flights → table bytes → `tables/<name>-<hash16>.shield`.
//!
//! Rebuilds are no-ops: the table's name depends on its content hash, which
//! is only known after compiling, so the build also records
//! `tables/.index/<blake3 of the provenance>` → file name. The provenance is
//! the spec after defaults, the compiler version and the tuning, i.e.
//! everything the bytes depend on; if that record names an existing table
//! whose hash checks, nothing is recomputed.

use crate::archive;
use crate::compile::{self, CompileConfig};
use crate::flight::Flight;
use crate::provenance::{self, Provenance};
use crate::spec::ShieldSpec;
use crate::table::{self, EncodeError, TableGeometry};
use forshield_runtime::table::Table;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Compiler version recorded in every table: the crate version plus a
/// fingerprint of the compiler's and runtime's sources (`build.rs`), so a
/// changed engine never reuses a cached table.
pub const COMPILER_VERSION: &str = concat!(
    "shieldc ",
    env!("CARGO_PKG_VERSION"),
    "+src.",
    env!("SHIELDC_SOURCE_HASH")
);

#[derive(Debug, thiserror::Error)]
pub enum BuildError {
    #[error(transparent)]
    Encode(#[from] EncodeError),
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
}

/// What a build produced.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Built {
    pub path: PathBuf,
    pub hash: String,
    pub flights: usize,
    pub verified: usize,
    pub seconds: f64,
    pub bytes: usize,
    /// The table already existed: nothing was computed or written.
    pub existed: bool,
}

pub fn geometry(spec: &ShieldSpec) -> TableGeometry {
    TableGeometry {
        rows: spec.grid.rows,
        cols: spec.grid.cols,
        cell_size: spec.grid.cell_size,
        altitude: spec.grid.altitude,
        radius: spec.drone.radius,
        guard_xy: spec.guard.xy,
        guard_z: spec.guard.z,
        guard_v: spec.guard.v,
        guard_att: spec.guard.att,
        guard_psi: spec.guard.psi,
        z_min: spec.safety.z_min,
        z_max: spec.safety.z_max,
        settle_max: spec.safety.settle_max,
    }
}

pub fn provenance_of(spec: &ShieldSpec, cfg: &CompileConfig) -> Provenance {
    Provenance {
        spec: spec.clone(),
        compiler: COMPILER_VERSION.to_owned(),
        config: *cfg,
    }
}

/// Encodes already-compiled flights into table bytes.
pub fn encode_table(
    spec: &ShieldSpec,
    cfg: &CompileConfig,
    flights: &[Flight],
) -> Result<Vec<u8>, EncodeError> {
    let prov = provenance::encode(&provenance_of(spec, cfg));
    let arch = archive::encode(flights);
    table::try_encode(&spec.name, &geometry(spec), flights, &prov, &arch)
}

/// Compiles a spec into table bytes in memory (no files). `progress` is
/// called once per finished flight.
pub fn table_bytes(
    spec: &ShieldSpec,
    cfg: &CompileConfig,
    progress: &(dyn Fn() + Sync),
) -> Result<(Vec<u8>, Vec<Flight>), EncodeError> {
    let flights = compile::compile_flights(spec, cfg, progress);
    let bytes = encode_table(spec, cfg, &flights)?;
    Ok((bytes, flights))
}

fn index_path(out_dir: &Path, spec: &ShieldSpec, cfg: &CompileConfig) -> PathBuf {
    let key = blake3::hash(&provenance::encode(&provenance_of(spec, cfg)));
    out_dir.join(".index").join(key.to_hex().as_str())
}

/// The table a previous build of the same spec left in `out_dir`, if it is
/// still there and intact.
pub fn existing(out_dir: &Path, spec: &ShieldSpec, cfg: &CompileConfig) -> Option<Built> {
    let name = std::fs::read_to_string(index_path(out_dir, spec, cfg)).ok()?;
    let name = name.trim();
    if name.contains('/') || name.contains('\\') || name.is_empty() {
        return None;
    }
    let path = out_dir.join(name);
    let bytes = std::fs::read(&path).ok()?;
    let t = Table::from_bytes_verified(&bytes).ok()?;
    let verified = t.flights().filter(|f| f.verified()).count();
    Some(Built {
        path,
        hash: hex(&t.stored_hash()),
        flights: t.flight_count(),
        verified,
        seconds: 0.0,
        bytes: bytes.len(),
        existed: true,
    })
}

/// Records `file_name` at `idx`, atomically ([`write_file_atomic`]).
fn write_index(idx: &Path, file_name: &str) -> std::io::Result<()> {
    write_file_atomic(idx, file_name.as_bytes())
}

/// Writes a small file atomically: through a temporary file of this
/// writer's own (process and count) and a rename, so that readers never
/// see a part of it and concurrent writers of one path (builds of one
/// spec record the same index entry) never rename each other's file away.
pub fn write_file_atomic(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    use std::sync::atomic::{AtomicU64, Ordering};
    static COUNT: AtomicU64 = AtomicU64::new(0);
    let name = path
        .file_name()
        .map_or_else(Default::default, |n| n.to_string_lossy());
    let tmp = path.with_file_name(format!(
        ".{name}.{}.{}.tmp",
        std::process::id(),
        COUNT.fetch_add(1, Ordering::Relaxed)
    ));
    let result = std::fs::write(&tmp, bytes).and_then(|()| std::fs::rename(&tmp, path));
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}

pub fn hex(h: &[u8; 32]) -> String {
    h.iter().map(|b| format!("{b:02x}")).collect()
}

/// Builds the table for `spec` into `out_dir` (created if missing).
pub fn build(
    spec: &ShieldSpec,
    cfg: &CompileConfig,
    out_dir: &Path,
    progress: &(dyn Fn() + Sync),
) -> Result<Built, BuildError> {
    let start = Instant::now();
    if let Some(b) = existing(out_dir, spec, cfg) {
        return Ok(Built {
            seconds: start.elapsed().as_secs_f64(),
            ..b
        });
    }
    let io = |path: &Path| {
        let path = path.to_path_buf();
        move |source| BuildError::Io { path, source }
    };
    std::fs::create_dir_all(out_dir).map_err(io(out_dir))?;
    let (bytes, flights) = table_bytes(spec, cfg, progress)?;
    let (path, existed) = table::write_atomic(out_dir, &spec.name, &bytes).map_err(io(out_dir))?;
    let idx = index_path(out_dir, spec, cfg);
    let idx_dir = idx.parent().expect("index has a parent");
    std::fs::create_dir_all(idx_dir).map_err(io(idx_dir))?;
    let file_name = path
        .file_name()
        .expect("table file name")
        .to_string_lossy()
        .into_owned();
    write_index(&idx, &file_name).map_err(io(&idx))?;
    let t = Table::from_bytes(&bytes).map_err(EncodeError::from)?;
    Ok(Built {
        path,
        hash: hex(&t.stored_hash()),
        flights: flights.len(),
        verified: flights.iter().filter(|f| f.verified()).count(),
        seconds: start.elapsed().as_secs_f64(),
        bytes: bytes.len(),
        existed,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Concurrent builds of one spec (cargo runs test binaries side by
    /// side) record the same index entry at the same time: every record
    /// succeeds and the entry is whole.
    #[test]
    fn concurrent_index_records_all_succeed() {
        let dir = std::env::temp_dir().join(format!("shieldc-index-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let idx = dir.join("0123abcd");
        let name = "grid4x4-0123456789abcdef.shield";
        std::thread::scope(|s| {
            for _ in 0..8 {
                s.spawn(|| {
                    for _ in 0..300 {
                        write_index(&idx, name).unwrap();
                    }
                });
            }
        });
        assert_eq!(std::fs::read_to_string(&idx).unwrap(), name);
        // No temporary file is left behind.
        let left: Vec<_> = std::fs::read_dir(&dir).unwrap().flatten().collect();
        assert_eq!(left.len(), 1, "{left:?}");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
