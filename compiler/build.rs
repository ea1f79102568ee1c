//! Records a fingerprint of the sources that can change a table's bytes in
//! the binary, so that the provenance of every table (and hence the no-op
//! rebuild cache in `tables/.index/`) changes whenever that code changes,
//! not only when the crate version is bumped.

use std::path::{Path, PathBuf};

/// The compiler modules whose code cannot change a table's bytes (the
/// CLI, plots, benchmarks and read-only tools). Every other module of
/// `src/` is fingerprinted, so a new one counts unless it is listed here
/// (a list of the modules that *do* count once missed `opening.rs`).
const NOT_TABLE_SOURCES: &[&str] = &[
    "bench.rs",
    "bench_reach.rs",
    "inspect.rs",
    "main.rs",
    "plot.rs",
    "query.rs",
    "verify.rs",
];

fn main() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut files: Vec<PathBuf> = Vec::new();
    // The compiler's modules but the excluded, the Taylor-model engine
    // (all of src/tm) and the runtime's writer and format constants (all
    // of runtime/src).
    for dir in [
        root.join("src"),
        root.join("src/tm"),
        root.join("../runtime/src"),
    ] {
        // A directory is scanned whole by cargo: added files count too.
        println!("cargo:rerun-if-changed={}", dir.display());
        if let Ok(rd) = std::fs::read_dir(&dir) {
            for e in rd.flatten() {
                let p = e.path();
                let name = p.file_name().and_then(|n| n.to_str()).unwrap_or("");
                let excluded = dir == root.join("src") && NOT_TABLE_SOURCES.contains(&name);
                if p.extension().is_some_and(|x| x == "rs") && !excluded {
                    files.push(p);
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
