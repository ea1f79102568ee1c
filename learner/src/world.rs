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

/// The table header a spec compiles to (one owner: `shieldc::build`).
pub fn spec_geometry(spec: &ShieldSpec) -> Geometry {
    shieldc::build::geometry(spec)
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
        let mask = shieldc::query::unsafe_mask(&scenario.fire).map_err(Error::Input)?;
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

/// The table of the scenario's spec: the one `shieldc build` left in a
/// `tables/` directory for this spec and compiler (found through the
/// build's index, hash-checked), or else a fresh `shieldc build` into the
/// workspace's `tables/` — the same atomic, content-named output.
pub fn find_or_build_table(scenario: &Scenario, scenario_path: &Path) -> Result<Vec<u8>> {
    let cfg = CompileConfig::default();
    let dirs = table_dirs(scenario_path);
    for dir in &dirs {
        if let Some(b) = shieldc::build::existing(dir, &scenario.shield, &cfg) {
            return read_table(&b.path);
        }
    }
    let dir = &dirs[0];
    eprintln!(
        "no table for {} in {}: building it (as `shieldc build`)",
        scenario.shield.name,
        dir.display()
    );
    let built = shieldc::build::build(&scenario.shield, &cfg, dir, &|| {})
        .map_err(|e| Error::Other(format!("building the table: {e}")))?;
    read_table(&built.path)
}
