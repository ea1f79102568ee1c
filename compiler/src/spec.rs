//! The input-file layer of `shieldc`: shield specs and scenarios (TOML).
//!
//! The format is pinned by `spec/SCENARIOS.md`; this module reads it and
//! rejects every file that does not follow it, with a message of the form
//! `{file}:{line}:{col}: {key}: {message}`. Nothing is ever defaulted
//! silently: a key that is not part of the format is an error.
//!
//! # Shield spec (`shieldc build`, e.g. `scenarios/grid4x4.toml`)
//!
//! Top-level keys: the tables `[grid]`, `[drone]`, `[guard]`, `[safety]`,
//! nothing else. The spec's `name` is the file stem (`grid4x4`).
//!
//! | table | key | required | rule |
//! |---|---|---|---|
//! | `[grid]` (required) | `rows`, `cols` | yes | integer in `1..=256` |
//! | | `cell_size` | yes | finite number `> 0` (m) |
//! | | `altitude` | yes | finite number (m) |
//! | `[drone]` (optional) | `mass`, `v_max`, `a_max`, `t_min`, `kp_z`, `kd_z`, `kp_xy`, `kd_xy`, `k_att` | no (MODEL.md defaults) | finite number `> 0` |
//! | | `radius` | no (0.5) | finite number `>= 0` |
//! | `[guard]` (optional) | `xy`, `z`, `v`, `psi` | no (1.0, 0.5, 0.5, 0.1) | finite number `> 0` |
//! | | `att` | no (0.1) | finite number in `(0, pi/2)` |
//! | `[safety]` (required) | `z_min`, `z_max` | yes | finite numbers, `z_min < z_max` |
//! | | `settle_max` | no (**10.0 s**) | finite number `> 0` (s) |
//!
//! Cross-key rules:
//! * `z_min < z_max` (reported at `safety.z_max`);
//! * the altitude band contains the guard box of every goal:
//!   `z_min <= altitude - guard.z` (reported at `safety.z_min`) and
//!   `altitude + guard.z <= z_max` (reported at `safety.z_max`). Otherwise every
//!   flight would start partly outside the band and no goal could ever be safe.
//!
//! Why `guard.att < pi/2`: the Euler-rate map `W(phi, theta)` of MODEL.md has
//! `tan theta` and `1 / cos theta` and is singular at `|theta| = pi/2`; a guard box
//! reaching that far has no defined dynamics.
//! `guard.xy + radius < cell_size / 2` is deliberately *not* required.
//!
//! Wherever a float is expected an integer is accepted (`cell_size = 10`); where
//! an integer is expected a float is rejected (`rows = 4.0` is an error).
//! `nan` and `inf` are valid TOML but never a valid value here.
//!
//! # Scenario (learner, experiments, `shieldc query`, e.g. `scenarios/scenario1.toml`)
//!
//! | key | required | rule |
//! |---|---|---|
//! | `name` | yes | non-empty string |
//! | `shield` | yes | non-empty string: path of the shield spec, relative to the scenario file's directory; it is loaded and validated too (its errors name the shield file) |
//! | `start` | yes | `[row, col]`, two integers inside the grid, not on an obstacle (`#`) |
//! | `map` | yes | array of exactly `grid.rows` strings, each exactly `grid.cols` whitespace-separated tokens from `1 2 3 4 . x # W` |
//! | `[fire]` | yes | table with the keys below, nothing else |
//! | `fire.period` | yes | finite number `> 0` (s) |
//! | `fire.kernel` | yes | non-empty square matrix of non-negative integers, odd side `<= 15` |
//! | `fire.divisor` | yes | integer `>= 1` |
//! | `fire.unsafe` | no (`["obstacle"]`) | array of names among `obstacle`, `fire1`..`fire4`, `water`, `extinguished`, `unlit` |
//!
//! Extra rules: `4 * sum(kernel)` must fit in a `u32`, so that the environment
//! transition's weighted sum `v` (burn intensities are at most 4) can never
//! overflow. Obstacles are always unsafe (ENVIRONMENT.md lists them as their
//! own clause of U), so code 7 is always in [`FireSpec::unsafe_states`], which is
//! sorted and free of duplicates (repeated names are accepted).
//!
//! # Positions in errors
//!
//! Lines and columns are 1-based; columns count characters (Unicode scalar
//! values) from the start of the line. An error about a value points at the
//! value (for a bad map token: at the token inside the string, when the string
//! has no escapes); an unknown key points at the key; a missing key points at
//! the header of its table (`[grid]`), or at 1:1 for a top-level key. TOML
//! syntax errors use the position reported by the parser and the key `<syntax>`.

use std::borrow::Cow;
use std::ops::Range;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use toml::de::{DeTable, DeValue};
use toml::Spanned;

// ---------------------------------------------------------------------------
// Public data types
// ---------------------------------------------------------------------------

/// Everything the reachtubes depend on (what `shieldc build` reads).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ShieldSpec {
    /// File stem of the spec file, e.g. `grid4x4`.
    pub name: String,
    pub grid: GridSpec,
    pub drone: DroneSpec,
    pub guard: GuardSpec,
    pub safety: SafetySpec,
}

/// `[grid]`: all keys required.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct GridSpec {
    pub rows: u32,
    pub cols: u32,
    /// m
    pub cell_size: f64,
    /// m, cruise altitude of every goal
    pub altitude: f64,
}

/// Default disc radius (m), SCENARIOS.md.
pub const DEFAULT_RADIUS: f64 = 0.5;

/// `[drone]`: all keys optional, defaults of MODEL.md.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DroneSpec {
    pub mass: f64,
    pub radius: f64,
    pub v_max: f64,
    pub a_max: f64,
    pub t_min: f64,
    pub kp_z: f64,
    pub kd_z: f64,
    pub kp_xy: f64,
    pub kd_xy: f64,
    pub k_att: f64,
}

impl Default for DroneSpec {
    /// MODEL.md's table; the dynamics defaults have one owner, `model::Params`.
    fn default() -> Self {
        let p = crate::model::Params::default();
        DroneSpec {
            mass: p.mass,
            radius: DEFAULT_RADIUS,
            v_max: p.v_max,
            a_max: p.a_max,
            t_min: p.t_min,
            kp_z: p.kp_z,
            kd_z: p.kd_z,
            kp_xy: p.kp_xy,
            kd_xy: p.kd_xy,
            k_att: p.k_att,
        }
    }
}

/// `[guard]`: half-widths of `Grd(cell)`, all optional.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct GuardSpec {
    pub xy: f64,
    pub z: f64,
    pub v: f64,
    pub att: f64,
    pub psi: f64,
}

impl Default for GuardSpec {
    fn default() -> Self {
        GuardSpec {
            xy: 1.0,
            z: 0.5,
            v: 0.5,
            att: 0.1,
            psi: 0.1,
        }
    }
}

/// `[safety]`: `z_min`, `z_max` required; `settle_max` defaults to
/// [`DEFAULT_SETTLE_MAX`] (10 s).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SafetySpec {
    pub z_min: f64,
    pub z_max: f64,
    /// s allowed after T(d) for the reach set to enter Grd(goal)
    pub settle_max: f64,
}

/// Default of `safety.settle_max`, in seconds.
pub const DEFAULT_SETTLE_MAX: f64 = 10.0;

/// A scenario: a map on a shield spec's grid plus the fire dynamics.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Scenario {
    pub name: String,
    /// The shield spec's path, resolved relative to the scenario file's directory.
    pub shield_path: PathBuf,
    pub shield: ShieldSpec,
    /// `[row, col]` of the drone at the start.
    pub start: [u32; 2],
    /// Row-major cell codes `1..=8` (ENVIRONMENT.md).
    pub map: Vec<u8>,
    pub rows: u32,
    pub cols: u32,
    pub fire: FireSpec,
}

/// `[fire]` of a scenario.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FireSpec {
    /// s between environment transitions
    pub period: f64,
    /// Row-major `side × side` influence matrix.
    pub kernel: Vec<u32>,
    pub side: u32,
    pub divisor: u32,
    /// Cell codes the drone must not overfly; sorted, deduplicated, always contains 7.
    pub unsafe_states: Vec<u8>,
}

/// Cell codes of ENVIRONMENT.md.
pub const CELL_UNLIT: u8 = 5;
pub const CELL_EXTINGUISHED: u8 = 6;
pub const CELL_OBSTACLE: u8 = 7;
pub const CELL_WATER: u8 = 8;

/// Largest accepted `rows` / `cols`.
pub const MAX_GRID_SIDE: u32 = 256;
/// Largest accepted kernel side.
pub const MAX_KERNEL_SIDE: u32 = 15;

// ---------------------------------------------------------------------------
// Errors
// ---------------------------------------------------------------------------

/// An input-file error. Display: `{file}:{line}:{col}: {key}: {message}`.
#[derive(Debug, thiserror::Error)]
pub enum SpecError {
    /// A located error: syntax (key `<syntax>`), unknown/missing key, bad value.
    #[error("{file}:{line}:{col}: {key}: {message}")]
    Invalid {
        file: String,
        /// 1-based
        line: usize,
        /// 1-based, in characters
        col: usize,
        /// Key path, e.g. `drone.kp_z`, `map[2]`, `fire.kernel[0][1]`, `<syntax>`.
        key: String,
        message: String,
    },
    /// The file could not be read.
    #[error("{}: cannot read file: {source}", path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
}

impl SpecError {
    /// 1-based line of the offending value, key or table (None for I/O errors).
    pub fn line(&self) -> Option<usize> {
        match self {
            SpecError::Invalid { line, .. } => Some(*line),
            SpecError::Io { .. } => None,
        }
    }

    /// 1-based column (in characters) of the offending value, key or table.
    pub fn column(&self) -> Option<usize> {
        match self {
            SpecError::Invalid { col, .. } => Some(*col),
            SpecError::Io { .. } => None,
        }
    }

    /// Key path, e.g. `drone.kp_z` (`<syntax>` for TOML syntax errors).
    pub fn key(&self) -> Option<&str> {
        match self {
            SpecError::Invalid { key, .. } => Some(key),
            SpecError::Io { .. } => None,
        }
    }

    /// The file the error is in.
    pub fn file(&self) -> String {
        match self {
            SpecError::Invalid { file, .. } => file.clone(),
            SpecError::Io { path, .. } => path.display().to_string(),
        }
    }

    /// What was expected (without the position prefix).
    pub fn message(&self) -> String {
        match self {
            SpecError::Invalid { message, .. } => message.clone(),
            SpecError::Io { source, .. } => format!("cannot read file: {source}"),
        }
    }
}

// ---------------------------------------------------------------------------
// Public entry points
// ---------------------------------------------------------------------------

/// Reads and validates a shield spec; its name is the file stem.
pub fn load_spec(path: &Path) -> Result<ShieldSpec, SpecError> {
    let text = std::fs::read_to_string(path).map_err(|source| SpecError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    parse_spec(&text, &path.display().to_string(), &file_stem(path))
}

/// Parses and validates a shield spec. `file` is used in error messages,
/// `name` becomes [`ShieldSpec::name`].
pub fn parse_spec(text: &str, file: &str, name: &str) -> Result<ShieldSpec, SpecError> {
    let ctx = Ctx { file, text };
    let root = ctx.parse_root()?;
    let root = View::root(&ctx, root.get_ref());
    spec_from_root(&root, name)
}

/// Reads and validates a scenario and the shield spec it names.
pub fn load_scenario(path: &Path) -> Result<Scenario, SpecError> {
    let text = std::fs::read_to_string(path).map_err(|source| SpecError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let base = path.parent().unwrap_or_else(|| Path::new(""));
    parse_scenario(&text, &path.display().to_string(), base)
}

/// Parses and validates a scenario. `file` is used in error messages; the
/// `shield` path is resolved against `base_dir` and loaded with [`load_spec`].
pub fn parse_scenario(text: &str, file: &str, base_dir: &Path) -> Result<Scenario, SpecError> {
    let ctx = Ctx { file, text };
    let root_s = ctx.parse_root()?;
    let root = View::root(&ctx, root_s.get_ref());
    root.check_keys(&["name", "shield", "start", "map", "fire"])?;

    let name_v = root.req("name")?;
    let name = ctx.string(name_v, "name")?;
    if name.is_empty() {
        return Err(ctx.err(
            name_v.span(),
            "name",
            "expected a non-empty string, found \"\"",
        ));
    }

    let shield_v = root.req("shield")?;
    let shield_rel = ctx.string(shield_v, "shield")?;
    if shield_rel.is_empty() {
        return Err(ctx.err(
            shield_v.span(),
            "shield",
            "expected a non-empty path to a shield spec, found \"\"",
        ));
    }
    let shield_path = base_dir.join(shield_rel);
    let shield = match load_spec(&shield_path) {
        Ok(s) => s,
        Err(SpecError::Io { path, source }) => {
            return Err(ctx.err(
                shield_v.span(),
                "shield",
                format!("cannot read shield spec {}: {source}", path.display()),
            ))
        }
        Err(e) => return Err(e),
    };
    let rows = shield.grid.rows;
    let cols = shield.grid.cols;
    let spec_desc = format!("{shield_rel} has rows = {rows}, cols = {cols}");

    // map
    let map_v = root.req("map")?;
    let map_arr = ctx.array(map_v, "map", "an array of strings")?;
    if map_arr.len() != rows as usize {
        return Err(ctx.err(
            map_v.span(),
            "map",
            format!(
                "expected {rows} rows (the shield spec {spec_desc}), found {}",
                map_arr.len()
            ),
        ));
    }
    let mut map = Vec::with_capacity((rows * cols) as usize);
    for (i, row_v) in map_arr.iter().enumerate() {
        let key = format!("map[{i}]");
        let s = ctx.string(row_v, &key)?;
        let toks = tokens(s);
        for &(off, tok) in &toks {
            match token_code(tok) {
                Some(c) => map.push(c),
                None => {
                    let span = ctx.span_in_string(row_v, s, off);
                    return Err(ctx.err(
                        span,
                        &key,
                        format!("expected a cell token (1 2 3 4 . x # W), found {:?}", tok),
                    ));
                }
            }
        }
        if toks.len() != cols as usize {
            return Err(ctx.err(
                row_v.span(),
                &key,
                format!(
                    "expected {cols} space-separated cell tokens (the shield spec {spec_desc}), found {}",
                    toks.len()
                ),
            ));
        }
    }

    // start
    let start_v = root.req("start")?;
    let start_arr = ctx.array(start_v, "start", "[row, col]")?;
    if start_arr.len() != 2 {
        return Err(ctx.err(
            start_v.span(),
            "start",
            format!(
                "expected [row, col] (2 integers), found an array of length {}",
                start_arr.len()
            ),
        ));
    }
    let srow = ctx.uint(
        &start_arr[0],
        "start[0]",
        0,
        u32::MAX as u64,
        "an integer row",
    )? as u32;
    let scol = ctx.uint(
        &start_arr[1],
        "start[1]",
        0,
        u32::MAX as u64,
        "an integer column",
    )? as u32;
    if srow >= rows {
        return Err(ctx.err(
            start_arr[0].span(),
            "start[0]",
            format!("expected a row in 0..{rows} (inside the grid), found {srow}"),
        ));
    }
    if scol >= cols {
        return Err(ctx.err(
            start_arr[1].span(),
            "start[1]",
            format!("expected a column in 0..{cols} (inside the grid), found {scol}"),
        ));
    }
    if map[(srow * cols + scol) as usize] == CELL_OBSTACLE {
        return Err(ctx.err(
            start_v.span(),
            "start",
            format!("expected a start cell that is not an obstacle, found '#' at ({srow}, {scol})"),
        ));
    }

    // fire
    let fire = root.table_req("fire")?;
    fire.check_keys(&["period", "kernel", "divisor", "unsafe"])?;
    let (period, _) = fire.f64_req("period", &POSITIVE)?;

    let kernel_v = fire.req("kernel")?;
    let kernel_rows = ctx.array(
        kernel_v,
        "fire.kernel",
        "a square matrix of non-negative integers",
    )?;
    let side = kernel_rows.len();
    if side == 0 {
        return Err(ctx.err(
            kernel_v.span(),
            "fire.kernel",
            "expected a non-empty odd square matrix, found []",
        ));
    }
    let mut kernel = Vec::with_capacity(side * side);
    for (i, row_v) in kernel_rows.iter().enumerate() {
        let key = format!("fire.kernel[{i}]");
        let row = ctx.array(row_v, &key, "an array of non-negative integers")?;
        if row.len() != side {
            return Err(ctx.err(
                row_v.span(),
                &key,
                format!(
                    "expected {side} entries (the kernel must be square, it has {side} rows), found {}",
                    row.len()
                ),
            ));
        }
        for (j, e) in row.iter().enumerate() {
            let k = ctx.uint(
                e,
                &format!("{key}[{j}]"),
                0,
                u32::MAX as u64,
                "a non-negative integer",
            )?;
            kernel.push(k as u32);
        }
    }
    if side % 2 == 0 || side > MAX_KERNEL_SIDE as usize {
        return Err(ctx.err(
            kernel_v.span(),
            "fire.kernel",
            format!("expected a square matrix of odd side <= {MAX_KERNEL_SIDE}, found side {side}"),
        ));
    }
    let sum: u64 = kernel.iter().map(|&k| k as u64).sum();
    if sum * 4 > u32::MAX as u64 {
        return Err(ctx.err(
            kernel_v.span(),
            "fire.kernel",
            format!(
                "expected 4 * sum(kernel) <= {} (the weighted sum must fit in a u32), found sum {sum}",
                u32::MAX
            ),
        ));
    }

    let divisor_v = fire.req("divisor")?;
    let divisor = ctx.uint(
        divisor_v,
        "fire.divisor",
        1,
        u32::MAX as u64,
        "a positive integer",
    )? as u32;

    let mut unsafe_states = vec![CELL_OBSTACLE];
    if let Some(u) = fire.get("unsafe") {
        let arr = ctx.array(u, "fire.unsafe", "an array of state names")?;
        for (i, e) in arr.iter().enumerate() {
            let key = format!("fire.unsafe[{i}]");
            let s = ctx.string(e, &key)?;
            match unsafe_state_code(s) {
                Some(c) => unsafe_states.push(c),
                None => {
                    return Err(ctx.err(
                        e.span(),
                        &key,
                        format!(
                            "expected one of \"obstacle\", \"fire1\", \"fire2\", \"fire3\", \"fire4\", \"water\", \"extinguished\", \"unlit\", found {:?}",
                            s
                        ),
                    ))
                }
            }
        }
    }
    unsafe_states.sort_unstable();
    unsafe_states.dedup();

    Ok(Scenario {
        name: name.to_string(),
        shield_path,
        shield,
        start: [srow, scol],
        map,
        rows,
        cols,
        fire: FireSpec {
            period,
            kernel,
            side: side as u32,
            divisor,
            unsafe_states,
        },
    })
}

/// Parses map rows (each a string of whitespace-separated cell tokens, top row
/// first) into `(rows, cols, row-major codes)`. All rows must have the same,
/// non-zero number of tokens.
pub fn parse_map_rows(rows: &[&str]) -> Result<(u32, u32, Vec<u8>), String> {
    if rows.is_empty() {
        return Err("map has no rows".to_string());
    }
    let mut cols = None;
    let mut out = Vec::new();
    for (i, row) in rows.iter().enumerate() {
        let toks = tokens(row);
        if toks.is_empty() {
            return Err(format!("map row {i} is empty"));
        }
        for (_, t) in &toks {
            match token_code(t) {
                Some(c) => out.push(c),
                None => {
                    return Err(format!(
                        "map row {i}: bad cell token {t:?} (expected one of 1 2 3 4 . x # W)"
                    ))
                }
            }
        }
        match cols {
            None => cols = Some(toks.len()),
            Some(c) if c != toks.len() => {
                return Err(format!(
                    "map row {i} has {} tokens, row 0 has {c}",
                    toks.len()
                ))
            }
            _ => {}
        }
    }
    let cols = cols.unwrap_or(0);
    if rows.len() > u32::MAX as usize || cols > u32::MAX as usize {
        return Err("map too large".to_string());
    }
    Ok((rows.len() as u32, cols as u32, out))
}

/// Renders row-major cell codes as map rows (tokens joined by single spaces).
/// Codes outside `1..=8` render as `?`.
///
/// # Panics
/// If `cells.len() != rows * cols`.
pub fn map_to_strings(rows: u32, cols: u32, cells: &[u8]) -> Vec<String> {
    assert_eq!(
        cells.len(),
        rows as usize * cols as usize,
        "map_to_strings: {} cells for a {rows}x{cols} grid",
        cells.len()
    );
    if cols == 0 {
        return vec![String::new(); rows as usize];
    }
    cells
        .chunks(cols as usize)
        .map(|row| {
            row.iter()
                .map(|&c| cell_token(c).unwrap_or('?').to_string())
                .collect::<Vec<_>>()
                .join(" ")
        })
        .collect()
}

/// Cell code of a map token (`"1"`..`"4"`, `"."`, `"x"`, `"#"`, `"W"`).
pub fn token_code(tok: &str) -> Option<u8> {
    match tok {
        "1" => Some(1),
        "2" => Some(2),
        "3" => Some(3),
        "4" => Some(4),
        "." => Some(CELL_UNLIT),
        "x" => Some(CELL_EXTINGUISHED),
        "#" => Some(CELL_OBSTACLE),
        "W" => Some(CELL_WATER),
        _ => None,
    }
}

/// Map token of a cell code.
pub fn cell_token(code: u8) -> Option<char> {
    match code {
        1..=4 => Some((b'0' + code) as char),
        CELL_UNLIT => Some('.'),
        CELL_EXTINGUISHED => Some('x'),
        CELL_OBSTACLE => Some('#'),
        CELL_WATER => Some('W'),
        _ => None,
    }
}

/// Cell code of a `fire.unsafe` state name.
pub fn unsafe_state_code(name: &str) -> Option<u8> {
    match name {
        "fire1" => Some(1),
        "fire2" => Some(2),
        "fire3" => Some(3),
        "fire4" => Some(4),
        "unlit" => Some(CELL_UNLIT),
        "extinguished" => Some(CELL_EXTINGUISHED),
        "obstacle" => Some(CELL_OBSTACLE),
        "water" => Some(CELL_WATER),
        _ => None,
    }
}

// ---------------------------------------------------------------------------
// Shield spec
// ---------------------------------------------------------------------------

struct Rule {
    ok: fn(f64) -> bool,
    expected: &'static str,
}

const POSITIVE: Rule = Rule {
    ok: |x| x.is_finite() && x > 0.0,
    expected: "a finite number > 0",
};
const NON_NEGATIVE: Rule = Rule {
    ok: |x| x.is_finite() && x >= 0.0,
    expected: "a finite number >= 0",
};
const FINITE: Rule = Rule {
    ok: f64::is_finite,
    expected: "a finite number",
};
const ATTITUDE: Rule = Rule {
    ok: |x| x.is_finite() && x > 0.0 && x < std::f64::consts::FRAC_PI_2,
    expected: "a finite number in (0, pi/2) (the Euler-rate map is singular at pi/2)",
};

fn spec_from_root(root: &View<'_, '_>, name: &str) -> Result<ShieldSpec, SpecError> {
    root.check_keys(&["grid", "drone", "guard", "safety"])?;
    let ctx = root.ctx;

    let g = root.table_req("grid")?;
    g.check_keys(&["rows", "cols", "cell_size", "altitude"])?;
    let rows = ctx.uint(
        g.req("rows")?,
        "grid.rows",
        1,
        MAX_GRID_SIDE as u64,
        "an integer in 1..=256",
    )? as u32;
    let cols = ctx.uint(
        g.req("cols")?,
        "grid.cols",
        1,
        MAX_GRID_SIDE as u64,
        "an integer in 1..=256",
    )? as u32;
    let (cell_size, _) = g.f64_req("cell_size", &POSITIVE)?;
    let (altitude, _) = g.f64_req("altitude", &FINITE)?;
    let grid = GridSpec {
        rows,
        cols,
        cell_size,
        altitude,
    };

    let d0 = DroneSpec::default();
    let drone = match root.table_opt("drone")? {
        None => d0,
        Some(t) => {
            t.check_keys(&[
                "mass", "radius", "v_max", "a_max", "t_min", "kp_z", "kd_z", "kp_xy", "kd_xy",
                "k_att",
            ])?;
            DroneSpec {
                mass: t.f64_opt("mass", d0.mass, &POSITIVE)?,
                radius: t.f64_opt("radius", d0.radius, &NON_NEGATIVE)?,
                v_max: t.f64_opt("v_max", d0.v_max, &POSITIVE)?,
                a_max: t.f64_opt("a_max", d0.a_max, &POSITIVE)?,
                t_min: t.f64_opt("t_min", d0.t_min, &POSITIVE)?,
                kp_z: t.f64_opt("kp_z", d0.kp_z, &POSITIVE)?,
                kd_z: t.f64_opt("kd_z", d0.kd_z, &POSITIVE)?,
                kp_xy: t.f64_opt("kp_xy", d0.kp_xy, &POSITIVE)?,
                kd_xy: t.f64_opt("kd_xy", d0.kd_xy, &POSITIVE)?,
                k_att: t.f64_opt("k_att", d0.k_att, &POSITIVE)?,
            }
        }
    };

    let g0 = GuardSpec::default();
    let guard = match root.table_opt("guard")? {
        None => g0,
        Some(t) => {
            t.check_keys(&["xy", "z", "v", "att", "psi"])?;
            GuardSpec {
                xy: t.f64_opt("xy", g0.xy, &POSITIVE)?,
                z: t.f64_opt("z", g0.z, &POSITIVE)?,
                v: t.f64_opt("v", g0.v, &POSITIVE)?,
                att: t.f64_opt("att", g0.att, &ATTITUDE)?,
                psi: t.f64_opt("psi", g0.psi, &POSITIVE)?,
            }
        }
    };

    let s = root.table_req("safety")?;
    s.check_keys(&["z_min", "z_max", "settle_max"])?;
    let (z_min, z_min_span) = s.f64_req("z_min", &FINITE)?;
    let (z_max, z_max_span) = s.f64_req("z_max", &FINITE)?;
    let settle_max = s.f64_opt("settle_max", DEFAULT_SETTLE_MAX, &POSITIVE)?;

    if z_min >= z_max {
        return Err(ctx.err(
            z_max_span.clone(),
            "safety.z_max",
            format!(
                "expected a number > safety.z_min = {z_min}, found {}",
                ctx.slice(z_max_span.clone())
            ),
        ));
    }
    let lo = altitude - guard.z;
    let hi = altitude + guard.z;
    if z_min > lo {
        return Err(ctx.err(
            z_min_span.clone(),
            "safety.z_min",
            format!(
                "expected a number <= grid.altitude - guard.z = {altitude} - {} = {lo} (the altitude band must contain the guard box), found {}",
                guard.z,
                ctx.slice(z_min_span)
            ),
        ));
    }
    if hi > z_max {
        return Err(ctx.err(
            z_max_span.clone(),
            "safety.z_max",
            format!(
                "expected a number >= grid.altitude + guard.z = {altitude} + {} = {hi} (the altitude band must contain the guard box), found {}",
                guard.z,
                ctx.slice(z_max_span)
            ),
        ));
    }

    Ok(ShieldSpec {
        name: name.to_string(),
        grid,
        drone,
        guard,
        safety: SafetySpec {
            z_min,
            z_max,
            settle_max,
        },
    })
}

// ---------------------------------------------------------------------------
// Spanned-TOML helpers
// ---------------------------------------------------------------------------

fn file_stem(path: &Path) -> String {
    path.file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default()
}

/// Whitespace-separated tokens with their byte offsets.
fn tokens(s: &str) -> Vec<(usize, &str)> {
    let mut out = Vec::new();
    let mut start = None;
    for (i, ch) in s.char_indices() {
        if ch.is_whitespace() {
            if let Some(st) = start.take() {
                out.push((st, &s[st..i]));
            }
        } else if start.is_none() {
            start = Some(i);
        }
    }
    if let Some(st) = start {
        out.push((st, &s[st..]));
    }
    out
}

type Val<'i> = Spanned<DeValue<'i>>;

struct Ctx<'a> {
    file: &'a str,
    text: &'a str,
}

impl<'a> Ctx<'a> {
    fn parse_root(&self) -> Result<Spanned<DeTable<'a>>, SpecError> {
        DeTable::parse(self.text).map_err(|e| {
            let span = e.span().unwrap_or(0..0);
            self.err(span, "<syntax>", e.message().to_string())
        })
    }

    /// 1-based (line, column) of a byte offset; columns count characters.
    fn line_col(&self, offset: usize) -> (usize, usize) {
        let mut off = offset.min(self.text.len());
        while !self.text.is_char_boundary(off) {
            off -= 1;
        }
        let before = &self.text[..off];
        let line = before.matches('\n').count() + 1;
        let line_start = before.rfind('\n').map(|i| i + 1).unwrap_or(0);
        let col = before[line_start..].chars().count() + 1;
        (line, col)
    }

    fn err(&self, span: Range<usize>, key: &str, message: impl Into<String>) -> SpecError {
        let (line, col) = self.line_col(span.start);
        SpecError::Invalid {
            file: self.file.to_string(),
            line,
            col,
            key: key.to_string(),
            message: message.into(),
        }
    }

    fn slice(&self, span: Range<usize>) -> Cow<'a, str> {
        let s = self.text.get(span).unwrap_or("").trim();
        if s.chars().count() > 40 {
            Cow::Owned(format!("{}...", s.chars().take(40).collect::<String>()))
        } else {
            Cow::Borrowed(s)
        }
    }

    /// Human description of a value for "found ..." messages.
    fn found(&self, v: &Val<'_>) -> String {
        match v.get_ref() {
            DeValue::String(_) => format!("string {}", self.slice(v.span())),
            DeValue::Integer(_) | DeValue::Float(_) => self.slice(v.span()).into_owned(),
            DeValue::Boolean(b) => format!("boolean {b}"),
            DeValue::Datetime(_) => format!("datetime {}", self.slice(v.span())),
            DeValue::Array(_) => "an array".to_string(),
            DeValue::Table(_) => "a table".to_string(),
        }
    }

    fn number(&self, v: &Val<'_>, key: &str, rule: &Rule) -> Result<f64, SpecError> {
        let x = match v.get_ref() {
            DeValue::Integer(i) => i64::from_str_radix(i.as_str(), i.radix())
                .ok()
                .map(|n| n as f64),
            DeValue::Float(f) => f.as_str().parse::<f64>().ok(),
            _ => None,
        };
        match x {
            Some(x) if (rule.ok)(x) => Ok(x),
            _ => Err(self.err(
                v.span(),
                key,
                format!("expected {}, found {}", rule.expected, self.found(v)),
            )),
        }
    }

    fn uint(
        &self,
        v: &Val<'_>,
        key: &str,
        min: u64,
        max: u64,
        expected: &str,
    ) -> Result<u64, SpecError> {
        let n = match v.get_ref() {
            DeValue::Integer(i) => i128::from_str_radix(i.as_str(), i.radix()).ok(),
            _ => None,
        };
        match n {
            Some(n) if n >= min as i128 && n <= max as i128 => Ok(n as u64),
            _ => Err(self.err(
                v.span(),
                key,
                format!("expected {expected}, found {}", self.found(v)),
            )),
        }
    }

    fn string<'v>(&self, v: &'v Val<'_>, key: &str) -> Result<&'v str, SpecError> {
        match v.get_ref() {
            DeValue::String(s) => Ok(s.as_ref()),
            _ => Err(self.err(
                v.span(),
                key,
                format!("expected a string, found {}", self.found(v)),
            )),
        }
    }

    fn array<'v, 'i>(
        &self,
        v: &'v Val<'i>,
        key: &str,
        expected: &str,
    ) -> Result<&'v [Val<'i>], SpecError> {
        match v.get_ref() {
            DeValue::Array(a) => Ok(a),
            _ => Err(self.err(
                v.span(),
                key,
                format!("expected {expected}, found {}", self.found(v)),
            )),
        }
    }

    /// Span of the token at byte offset `off` of the decoded string `s`, when the
    /// source spelling of the string is `s` between single-character quotes
    /// (no escapes, not multi-line); otherwise the span of the whole string.
    fn span_in_string(&self, v: &Val<'_>, s: &str, off: usize) -> Range<usize> {
        let span = v.span();
        let raw = self.text.get(span.clone()).unwrap_or("");
        if raw.len() == s.len() + 2 && &raw[1..raw.len() - 1] == s {
            let p = span.start + 1 + off;
            p..p + 1
        } else {
            span
        }
    }
}

/// A table with its path (for key names) and the span of its header (for
/// errors about missing keys).
struct View<'c, 't> {
    ctx: &'c Ctx<'c>,
    table: &'t DeTable<'t>,
    span: Range<usize>,
    path: String,
}

impl<'c, 't> View<'c, 't> {
    fn root(ctx: &'c Ctx<'c>, table: &'t DeTable<'t>) -> Self {
        View {
            ctx,
            table,
            span: 0..0,
            path: String::new(),
        }
    }

    fn key_path(&self, key: &str) -> String {
        if self.path.is_empty() {
            key.to_string()
        } else {
            format!("{}.{key}", self.path)
        }
    }

    /// Rejects keys not in `allowed`; reports the first such key in file order.
    fn check_keys(&self, allowed: &[&str]) -> Result<(), SpecError> {
        let mut unknown: Vec<&Spanned<Cow<'_, str>>> = self
            .table
            .iter()
            .map(|(k, _)| k)
            .filter(|k| !allowed.contains(&k.get_ref().as_ref()))
            .collect();
        unknown.sort_by_key(|k| k.span().start);
        if let Some(k) = unknown.first() {
            let what = if self.path.is_empty() {
                "top level".to_string()
            } else {
                format!("[{}]", self.path)
            };
            return Err(self.ctx.err(
                k.span(),
                &self.key_path(k.get_ref()),
                format!(
                    "unknown key in {what}; expected one of: {}",
                    allowed.join(", ")
                ),
            ));
        }
        Ok(())
    }

    fn get(&self, key: &str) -> Option<&'t Val<'t>> {
        self.table.get(key)
    }

    fn req(&self, key: &str) -> Result<&'t Val<'t>, SpecError> {
        self.get(key).ok_or_else(|| {
            let what = if self.path.is_empty() {
                "at top level".to_string()
            } else {
                format!("in [{}]", self.path)
            };
            self.ctx.err(
                self.span.clone(),
                &self.key_path(key),
                format!("missing required key `{key}` {what}"),
            )
        })
    }

    fn sub(&self, key: &str, v: &'t Val<'t>) -> Result<View<'c, 't>, SpecError> {
        match v.get_ref() {
            DeValue::Table(t) => Ok(View {
                ctx: self.ctx,
                table: t,
                span: v.span(),
                path: self.key_path(key),
            }),
            _ => Err(self.ctx.err(
                v.span(),
                &self.key_path(key),
                format!(
                    "expected a table [{}], found {}",
                    self.key_path(key),
                    self.ctx.found(v)
                ),
            )),
        }
    }

    fn table_opt(&self, key: &str) -> Result<Option<View<'c, 't>>, SpecError> {
        match self.get(key) {
            None => Ok(None),
            Some(v) => self.sub(key, v).map(Some),
        }
    }

    fn table_req(&self, key: &str) -> Result<View<'c, 't>, SpecError> {
        match self.get(key) {
            None => Err(self.ctx.err(
                self.span.clone(),
                &self.key_path(key),
                format!("missing required table [{}]", self.key_path(key)),
            )),
            Some(v) => self.sub(key, v),
        }
    }

    fn f64_req(&self, key: &str, rule: &Rule) -> Result<(f64, Range<usize>), SpecError> {
        let v = self.req(key)?;
        Ok((self.ctx.number(v, &self.key_path(key), rule)?, v.span()))
    }

    fn f64_opt(&self, key: &str, default: f64, rule: &Rule) -> Result<f64, SpecError> {
        match self.get(key) {
            None => Ok(default),
            Some(v) => self.ctx.number(v, &self.key_path(key), rule),
        }
    }
}
