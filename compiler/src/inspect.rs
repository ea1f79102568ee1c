//! `shieldc inspect`: what a table holds, read from the file (never
//! recomputed). The JSON form is the contract of SHIELD.md.

use crate::build::hex;
use crate::provenance;
use forshield_runtime::table::Table;
use serde_json::{json, Value};

/// The JSON document of SHIELD.md's `inspect --json`.
pub fn to_json(t: &Table<'_>) -> Result<Value, String> {
    let g = t.geometry();
    let spec = provenance::decode(t.provenance_bytes()).map_err(|e| e.to_string())?;
    let flights: Vec<Value> = t
        .flights()
        .map(|f| {
            let (dr, dc) = f.d();
            let windows: Vec<Value> = f
                .windows()
                .map(|w| {
                    let cells: Vec<[i32; 2]> = w.cells().iter().map(|(a, b)| [a, b]).collect();
                    json!({"t0": w.t0(), "t1": w.t1(), "cells": cells})
                })
                .collect();
            json!({
                "d": [dr, dc],
                "verified": f.verified(),
                "status": f.status().name(),
                "duration": f.duration(),
                "t_end": f.t_end(),
                "windows": windows,
            })
        })
        .collect();
    Ok(json!({
        "format_version": t.format_version(),
        "hash": hex(&t.stored_hash()),
        "name": t.name(),
        "grid": {"rows": g.rows, "cols": g.cols, "cell_size": g.cell_size, "altitude": g.altitude},
        "spec": serde_json::to_value(&spec.spec).map_err(|e| e.to_string())?,
        "compiler": spec.compiler,
        "flights": flights,
    }))
}

/// The human summary.
pub fn summary(t: &Table<'_>, file_len: usize) -> String {
    use std::fmt::Write;
    let g = t.geometry();
    let mut s = String::new();
    let prov = provenance::decode(t.provenance_bytes());
    let verified = t.flights().filter(|f| f.verified()).count();
    let _ = writeln!(s, "table      {}", t.name());
    let _ = writeln!(s, "format     v{}", t.format_version());
    let _ = writeln!(s, "hash       {}", hex(&t.stored_hash()));
    let _ = writeln!(
        s,
        "size       {file_len} bytes ({} in the tube archive)",
        t.archive_bytes().len()
    );
    if let Ok(p) = &prov {
        let _ = writeln!(s, "compiler   {}", p.compiler);
    }
    let _ = writeln!(
        s,
        "grid       {}×{} cells of {} m at {} m altitude, disc radius {} m",
        g.rows, g.cols, g.cell_size, g.altitude, g.radius
    );
    let _ = writeln!(
        s,
        "guard      xy ±{} m, z ±{} m, v ±{} m/s, att ±{} rad, psi ±{} rad",
        g.guard_xy, g.guard_z, g.guard_v, g.guard_att, g.guard_psi
    );
    let _ = writeln!(
        s,
        "band       z in [{}, {}] m, settle_max {} s",
        g.z_min, g.z_max, g.settle_max
    );
    let _ = writeln!(
        s,
        "flights    {} ({verified} verified), {} windows, {} cell records, max t* {:.3} s",
        t.flight_count(),
        t.window_count(),
        t.cell_count(),
        t.max_t_end()
    );
    for f in t.flights().filter(|f| !f.verified()) {
        let (dr, dc) = f.d();
        let _ = writeln!(s, "  unverified ({dr:+}, {dc:+}): {}", f.status().name());
    }
    s
}
