//! Records a fingerprint of the sources that can change a table's bytes in
//! the binary, so that the provenance of every table (and hence the no-op
//! rebuild cache in `tables/.index/`) changes whenever that code changes,
//! not only when the crate version is bumped.

use std::path::{Path, PathBuf};

/// The compiler modules whose code can change a table's bytes (the CLI,
/// plots and benchmarks cannot).
const TABLE_SOURCES: &[&str] = &[
    "archive.rs",
    "build.rs",
    "compile.rs",
    "flight.rs",
    "footprint.rs",
    "interval.rs",
    "model.rs",
    "provenance.rs",
    "reach.rs",
    "scalar.rs",
    "spec.rs",
    "split.rs",
    "symmetry.rs",
    "table.rs",
];

fn main() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut files: Vec<PathBuf> = TABLE_SOURCES
        .iter()
        .map(|f| root.join("src").join(f))
        .collect();
    // The Taylor-model engine (all of src/tm, so that a new module there
    // cannot be missed) and the runtime's writer and format constants (all
    // of runtime/src).
    for dir in [root.join("src/tm"), root.join("../runtime/src")] {
        // A directory is scanned whole by cargo: added files count too.
        println!("cargo:rerun-if-changed={}", dir.display());
        if let Ok(rd) = std::fs::read_dir(dir) {
            for e in rd.flatten() {
                if e.path().extension().is_some_and(|x| x == "rs") {
                    files.push(e.path());
                }
            }
        }
    }
    files.sort();
    // FNV-1a, 64 bit: a fingerprint, not a security boundary.
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for f in &files {
        println!("cargo:rerun-if-changed={}", f.display());
        let rel = f
            .strip_prefix(root)
            .unwrap_or(f)
            .to_string_lossy()
            .replace('\\', "/");
        for b in rel.bytes().chain(std::fs::read(f).unwrap_or_default()) {
            h ^= b as u64;
            h = h.wrapping_mul(0x100_0000_01b3);
        }
    }
    println!("cargo:rustc-env=SHIELDC_SOURCE_HASH={h:016x}");
}
