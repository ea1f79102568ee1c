//! A scenario bound to its shield table: everything static an episode needs.
//!
//! The table bytes and the kernel are leaked to `'static` once per loaded
//! scenario, so that the runtime's borrowing `Table`/`EnvModel`/`Shield`
//! (which are `Copy`) can be stored and shared freely; a process loads a
//! handful of scenarios at most.

use std::path::{Path, PathBuf};

use forshield_runtime::env::{EnvModel, Tank};
use forshield_runtime::table::{Geometry, Table};
use forshield_runtime::Shield;
use shieldc::compile::{self, CompileConfig};
use shieldc::model::{Leg, Params};
use shieldc::spec::{Scenario, ShieldSpec};

use crate::error::{Error, Result};

/// Static data of one scenario on one table.
#[derive(Clone, Debug)]
pub struct World {
    pub name: String,
    pub rows: u32,
    pub cols: u32,
    pub start: (u32, u32),
    /// Initial grid, row-major cell codes.
    pub map: Vec<u8>,
    pub period: f64,
    pub model: EnvModel<'static>,
    pub table: Table<'static>,
    pub shield: Shield<'static, 'static>,
    pub params: Params,
    pub cell_size: f64,
    pub altitude: f64,
    pub radius: f64,
    /// `Grd` half-widths in state order (from the table's header).
    pub guard: [f64; 9],
    pub z_band: (f64, f64),
    pub settle_max: f64,
    /// `T(d)` per displacement, indexed by [`World::disp_index`].
    durations: Vec<f64>,
    /// The flight's `t_end` (verified) or `T(d) + settle_max`, same index.
    horizons: Vec<f64>,
}

/// The table geometry a shield spec asks for.
pub fn spec_geometry(spec: &ShieldSpec) -> Geometry {
    Geometry {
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

impl World {
    /// Binds a scenario to table bytes (validated and hash-checked here).
    pub fn new(scenario: &Scenario, table_bytes: Vec<u8>) -> Result<World> {
        let bytes: &'static [u8] = Box::leak(table_bytes.into_boxed_slice());
        let table = Table::from_bytes_verified(bytes).map_err(|e| Error::Table {
            path: PathBuf::from("<in memory>"),
            msg: e.to_string(),
        })?;
        Self::with_table(scenario, table)
    }

    /// Binds a scenario to an already validated table.
    pub fn with_table(scenario: &Scenario, table: Table<'static>) -> Result<World> {
        let g = table.geometry();
        if (g.rows, g.cols) != (scenario.rows, scenario.cols) {
            return Err(Error::Input(format!(
                "table is for a {}x{} grid, scenario {} is {}x{}",
                g.rows, g.cols, scenario.name, scenario.rows, scenario.cols
            )));
        }
        let kernel: &'static [u32] = Box::leak(scenario.fire.kernel.clone().into_boxed_slice());
        let mut mask = 0u16;
        for &c in &scenario.fire.unsafe_states {
            mask |= 1 << c;
        }
        let model = EnvModel::new(
            kernel,
            scenario.fire.side,
            scenario.fire.divisor,
            scenario.fire.period,
            mask,
        )?;
        let params = compile::params(&scenario.shield);
        let mut durations = Vec::new();
        let mut horizons = Vec::new();
        let (rows, cols) = (scenario.rows as i32, scenario.cols as i32);
        for dr in -(rows - 1)..rows {
            for dc in -(cols - 1)..cols {
                let t = leg_duration(&params, g.cell_size, (dr, dc));
                let f = table
                    .flight(dr, dc)
                    .ok_or_else(|| Error::Other(format!("table lacks ({dr}, {dc})")))?;
                if (f.duration() - t).abs() > 1e-9 * t.max(1.0) {
                    return Err(Error::Input(format!(
                        "table's T({dr},{dc}) = {} differs from the scenario's drone model ({t})",
                        f.duration()
                    )));
                }
                durations.push(f.duration());
                horizons.push(if f.verified() {
                    f.t_end()
                } else {
                    t + g.settle_max
                });
            }
        }
        Ok(World {
            name: scenario.name.clone(),
            rows: scenario.rows,
            cols: scenario.cols,
            start: (scenario.start[0], scenario.start[1]),
            map: scenario.map.clone(),
            period: scenario.fire.period,
            model,
            table,
            shield: Shield::new(table, model),
            params,
            cell_size: g.cell_size,
            altitude: g.altitude,
            radius: g.radius,
            guard: [
                g.guard_xy,
                g.guard_xy,
                g.guard_z,
                g.guard_v,
                g.guard_v,
                g.guard_v,
                g.guard_att,
                g.guard_att,
                g.guard_psi,
            ],
            z_band: (g.z_min, g.z_max),
            settle_max: g.settle_max,
            durations,
            horizons,
        })
    }

    /// Loads a scenario file and its table: `table` if given, else a table
    /// of the scenario's spec found in a `tables/` directory, else one
    /// compiled in-process (cached, see [`find_or_build_table`]).
    pub fn load(path: &Path, table: Option<&Path>) -> Result<World> {
        let scenario = shieldc::spec::load_scenario(path)?;
        let bytes = match table {
            Some(p) => read_table(p)?,
            None => find_or_build_table(&scenario, path)?,
        };
        World::new(&scenario, bytes)
    }

    pub fn cells(&self) -> usize {
        (self.rows * self.cols) as usize
    }

    pub fn cell_of(&self, index: usize) -> (u32, u32) {
        (
            (index / self.cols as usize) as u32,
            (index % self.cols as usize) as u32,
        )
    }

    pub fn index_of(&self, cell: (u32, u32)) -> usize {
        cell.0 as usize * self.cols as usize + cell.1 as usize
    }

    pub fn disp_index(&self, from: (u32, u32), to: (u32, u32)) -> usize {
        let dr = to.0 as i64 - from.0 as i64 + self.rows as i64 - 1;
        let dc = to.1 as i64 - from.1 as i64 + self.cols as i64 - 1;
        (dr * (2 * self.cols as i64 - 1) + dc) as usize
    }

    /// `T(d)`: what mission time advances by for the flight `from -> to`.
    pub fn duration(&self, from: (u32, u32), to: (u32, u32)) -> f64 {
        self.durations[self.disp_index(from, to)]
    }

    /// How long the flight's actual trajectory is checked for: the tube's
    /// `t*` when verified, else `T(d) + settle_max`.
    pub fn horizon(&self, from: (u32, u32), to: (u32, u32)) -> f64 {
        self.horizons[self.disp_index(from, to)]
    }

    /// Centre of a cell (x east = columns, y = rows), at cruise altitude.
    pub fn centre(&self, cell: (u32, u32)) -> [f64; 3] {
        [
            (cell.1 as f64 + 0.5) * self.cell_size,
            (cell.0 as f64 + 0.5) * self.cell_size,
            self.altitude,
        ]
    }

    pub fn leg(&self, from: (u32, u32), to: (u32, u32)) -> Leg {
        let mut leg = Leg::new(&self.params, self.centre(from), self.centre(to));
        leg.duration = self.duration(from, to);
        leg
    }

    /// Scratch bytes a shield query needs.
    pub fn scratch_len(&self) -> usize {
        self.shield.scratch_len()
    }

    /// Whether any cell is burning.
    pub fn has_fire(grid: &[u8]) -> bool {
        grid.iter().any(|&c| (1..=4).contains(&c))
    }

    /// The initial tank (SCENARIOS.md: Empty).
    pub fn start_tank(&self) -> Tank {
        Tank::Empty
    }
}

/// `T(|d| L)` exactly as the compiler computes it (through `Leg::new`).
pub fn leg_duration(params: &Params, cell_size: f64, d: (i32, i32)) -> f64 {
    Leg::new(
        params,
        [0.0, 0.0, 0.0],
        [d.1 as f64 * cell_size, d.0 as f64 * cell_size, 0.0],
    )
    .duration
}

fn read_table(path: &Path) -> Result<Vec<u8>> {
    let bytes = std::fs::read(path).map_err(|e| Error::Table {
        path: path.to_owned(),
        msg: format!("cannot read: {e}"),
    })?;
    Table::from_bytes_verified(&bytes).map_err(|e| Error::Table {
        path: path.to_owned(),
        msg: e.to_string(),
    })?;
    Ok(bytes)
}

/// Directories searched for a prebuilt table: `tables/` next to the
/// scenario's directory (the workspace layout), then `./tables`.
fn table_dirs(scenario_path: &Path) -> Vec<PathBuf> {
    let mut dirs = Vec::new();
    if let Some(parent) = scenario_path.parent().and_then(|p| p.parent()) {
        dirs.push(parent.join("tables"));
    }
    dirs.push(PathBuf::from("tables"));
    dirs
}

/// A table of the scenario's spec: the newest valid `<spec name>-*.shield`
/// whose geometry matches the spec in a `tables/` directory; otherwise one
/// compiled in-process with the compiler's default configuration and cached
/// in the system's temporary directory (keyed by the spec), so that repeated
/// runs do not recompile.
pub fn find_or_build_table(scenario: &Scenario, scenario_path: &Path) -> Result<Vec<u8>> {
    let want = spec_geometry(&scenario.shield);
    let name = &scenario.shield.name;
    let mut best: Option<(std::time::SystemTime, Vec<u8>)> = None;
    for dir in table_dirs(scenario_path) {
        let Ok(entries) = std::fs::read_dir(&dir) else {
            continue;
        };
        for e in entries.flatten() {
            let fname = e.file_name().to_string_lossy().into_owned();
            if !(fname.starts_with(&format!("{name}-")) && fname.ends_with(".shield")) {
                continue;
            }
            let Ok(bytes) = std::fs::read(e.path()) else {
                continue;
            };
            let ok = matches!(Table::from_bytes_verified(&bytes), Ok(t) if t.geometry() == want && t.name() == name);
            if !ok {
                continue;
            }
            let mtime = e
                .metadata()
                .and_then(|m| m.modified())
                .unwrap_or(std::time::UNIX_EPOCH);
            if best.as_ref().is_none_or(|(t, _)| mtime > *t) {
                best = Some((mtime, bytes));
            }
        }
    }
    if let Some((_, bytes)) = best {
        return Ok(bytes);
    }
    let spec_json =
        serde_json::to_vec(&scenario.shield).map_err(|e| Error::Other(e.to_string()))?;
    let key = fnv_hex(&spec_json);
    let cache = std::env::temp_dir().join("forshield-learner-tables");
    let cached = cache.join(format!("{name}-{key}.shield"));
    if let Ok(bytes) = read_table(&cached) {
        return Ok(bytes);
    }
    eprintln!("no table for {name} in tables/: compiling it in-process (this may take a while)");
    let bytes = build_table(&scenario.shield, &spec_json)?;
    let _ = std::fs::create_dir_all(&cache);
    let tmp = cache.join(format!(".{name}-{key}.{}.tmp", std::process::id()));
    if std::fs::write(&tmp, &bytes).is_ok() {
        let _ = std::fs::rename(&tmp, &cached);
    }
    Ok(bytes)
}

/// Compiles a spec's table in-process (`compile_flights` + `table::encode`).
pub fn build_table(spec: &ShieldSpec, provenance: &[u8]) -> Result<Vec<u8>> {
    let flights = compile::compile_flights(spec, &CompileConfig::default(), &|| {});
    shieldc::table::try_encode(&spec.name, &spec_geometry(spec), &flights, provenance, b"")
        .map_err(|e| Error::Other(format!("encoding the table: {e}")))
}

fn fnv_hex(bytes: &[u8]) -> String {
    // A short, stable key; not a security boundary.
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for &b in bytes {
        h ^= b as u64;
        h = h.wrapping_mul(0x100_0000_01b3);
    }
    format!("{h:016x}")
}
