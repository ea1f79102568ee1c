//! `shieldc` command line: a thin layer over the `shieldc` library.
//!
//! Exit codes (SHIELD.md): 0 success, 2 bad input (with a message naming
//! file, line, column, key and expectation for spec files), 1 any other
//! failure — including a table that fails its format or hash check, which is
//! never answered from.

use clap::{Parser, Subcommand};
use forshield_runtime::{Obs, Phase, TableFile, Tank};
use indicatif::{ProgressBar, ProgressStyle};
use shieldc::compile::{CompileConfig, Engine};
use shieldc::{archive, bench_reach, build, inspect, provenance, query, spec, verify};
use std::path::{Path, PathBuf};
use std::process::ExitCode;

/// `println!` that ends the process quietly when stdout is a closed pipe
/// (`shieldc inspect T --json | head`), instead of panicking.
macro_rules! say {
    ($($t:tt)*) => {{
        use std::io::Write as _;
        if let Err(e) = writeln!(std::io::stdout(), $($t)*) {
            if e.kind() == std::io::ErrorKind::BrokenPipe {
                std::process::exit(0);
            }
        }
    }};
}

/// `print!` with the same pipe handling.
macro_rules! say_raw {
    ($($t:tt)*) => {{
        use std::io::Write as _;
        if let Err(e) = write!(std::io::stdout(), $($t)*) {
            if e.kind() == std::io::ErrorKind::BrokenPipe {
                std::process::exit(0);
            }
        }
    }};
}

#[derive(Parser)]
#[command(
    name = "shieldc",
    version,
    about = "FoRShield compiler: sound reachtubes of the pinned quadcopter, compiled into a content-hashed safety table."
)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Compile a shield spec into tables/<name>-<hash16>.shield (a no-op if it exists).
    Build {
        /// Shield spec (TOML; see SCENARIOS.md).
        spec: PathBuf,
        /// Output directory (default: the workspace's tables/).
        #[arg(long)]
        out_dir: Option<PathBuf>,
        /// Print {"path", "hash", "flights", "verified", "seconds"} instead.
        #[arg(long)]
        json: bool,
        /// Worker threads (default: all cores). The output does not depend on it.
        #[arg(long)]
        threads: Option<usize>,
        /// Step of the Lohner engine in seconds (tuning; soundness does not depend on it).
        #[arg(long)]
        step: Option<f64>,
        /// Reach engine: lohner (fast, small guard boxes), taylor (slow, up to
        /// 60% of MODEL.md's guard) or auto (lohner, then taylor for the
        /// flights lohner cannot verify). Recorded in the table's provenance.
        #[arg(long, value_enum, default_value_t = Engine::Auto)]
        engine: Engine,
        /// Let the Taylor-model engine cut the initial box of a flight it
        /// cannot verify into up to this many pieces (1: never). Needed for
        /// guards above 60% of MODEL.md's, and slow: MODEL.md's own guard
        /// takes 64 pieces per flight and more (about 3 seconds for the
        /// 4×4 table on 2 cores). Recorded in the table's provenance.
        #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..=100_000))]
        max_pieces: u32,
    },
    /// Show what a table holds (read from the file).
    Inspect {
        table: PathBuf,
        /// The JSON document of SHIELD.md.
        #[arg(long)]
        json: bool,
    },
    /// Ask the runtime whether goals are safe on a scenario's map.
    Query {
        /// Scenario (TOML).
        scenario: PathBuf,
        /// Drone cell "R,C".
        #[arg(long, value_parser = parse_cell)]
        cell: (u32, u32),
        /// Tank state.
        #[arg(long, default_value = "empty", value_parser = ["empty", "full"])]
        tank: String,
        /// Seconds since the last environment transition, or "unknown".
        #[arg(long, default_value = "unknown")]
        phase: String,
        /// Goal cell "R,C".
        #[arg(long, value_parser = parse_cell, conflicts_with = "all", required_unless_present = "all")]
        goal: Option<(u32, u32)>,
        /// Answer every goal.
        #[arg(long)]
        all: bool,
        /// Table (default: the one built from the scenario's shield spec).
        #[arg(long)]
        table: Option<PathBuf>,
        #[arg(long)]
        json: bool,
    },
    /// Monte Carlo check of the table's tubes against simulated flights.
    ///
    /// Each sampled state is compared with its tube box grown by the
    /// simulation's own rounding, n·ε·(|x|+1) after n RK4 steps (about
    /// 1e-10 m on an 80 s flight): late in long flights the tube is
    /// narrower than that. Samples that needed the allowance are counted.
    Verify {
        table: PathBuf,
        /// Initial states per flight (≥ 512 includes all guard-box corners).
        #[arg(long, default_value_t = 200)]
        samples: usize,
        #[arg(long, default_value_t = 1)]
        seed: u64,
        #[arg(long)]
        json: bool,
    },
    /// SVG of one flight's tube and footprint, or of a scenario's safe goals.
    Plot {
        table: PathBuf,
        /// Displacement "DR,DC".
        #[arg(long, value_parser = parse_disp, conflicts_with = "scenario", required_unless_present = "scenario")]
        flight: Option<(i32, i32)>,
        /// Scenario whose safe goals to draw.
        #[arg(long)]
        scenario: Option<PathBuf>,
        /// Output SVG file.
        #[arg(short = 'o', long)]
        out: PathBuf,
    },
    /// Latency of the runtime's check and safe_goals on a scenario's map.
    Bench {
        table: PathBuf,
        scenario: PathBuf,
        #[arg(long, default_value_t = 200_000)]
        queries: usize,
        #[arg(long, default_value_t = 1)]
        seed: u64,
        #[arg(long)]
        json: bool,
    },
    /// Speed and tightness of the reach engine on a spec (no files written).
    BenchReach {
        spec: PathBuf,
        #[arg(long, default_value_t = 5)]
        runs: usize,
        /// Sampled flights per displacement for the tightness ratio (0: skip).
        #[arg(long, default_value_t = 1000)]
        samples: usize,
        /// Time only this many displacements (deterministic sample incl. the
        /// longest) and extrapolate, instead of whole-spec runs.
        #[arg(long)]
        subset: Option<usize>,
        /// Reach engine (as for `build`).
        #[arg(long, value_enum, default_value_t = Engine::Auto)]
        engine: Engine,
        /// Subdivide flights the engine cannot verify (as for `build`).
        #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..=100_000))]
        max_pieces: u32,
        #[arg(long)]
        json: bool,
    },
}

/// A failure and its exit code.
enum Fail {
    /// Exit 2.
    Input(String),
    /// Exit 1.
    Other(String),
}

fn parse_cell(s: &str) -> Result<(u32, u32), String> {
    let (a, b) = s
        .split_once(',')
        .ok_or_else(|| format!("expected R,C, found {s:?}"))?;
    Ok((
        a.trim().parse().map_err(|_| format!("bad row {a:?}"))?,
        b.trim().parse().map_err(|_| format!("bad column {b:?}"))?,
    ))
}

fn parse_disp(s: &str) -> Result<(i32, i32), String> {
    let (a, b) = s
        .split_once(',')
        .ok_or_else(|| format!("expected DR,DC, found {s:?}"))?;
    Ok((
        a.trim()
            .parse()
            .map_err(|_| format!("bad row offset {a:?}"))?,
        b.trim()
            .parse()
            .map_err(|_| format!("bad column offset {b:?}"))?,
    ))
}

fn default_tables_dir() -> PathBuf {
    let d = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("..")
        .join("tables");
    d.canonicalize().unwrap_or(d)
}

fn open_table(path: &Path) -> Result<TableFile, Fail> {
    TableFile::open(path).map_err(|e| Fail::Other(format!("{}: {e}", path.display())))
}

/// glibc's allocator gives freed memory back to the kernel as soon as the
/// top of a thread's heap exceeds a threshold it adapts on the fly, and
/// the Taylor-model engine frees and allocates blocks of a few hundred
/// kilobytes every step (a set's error generators), so those pages were
/// faulted in again and again: measured on the 4×4 build at MODEL.md's
/// guard, 148,000 minor page faults and a third of a second of system
/// time; with these fixed thresholds 65,000 and an eighth. (mimalloc as
/// the global allocator, tried instead, saved nothing and doubled the
/// peak memory.) Only the allocator's parameters change: nothing it
/// returns, so the tubes are the same bits.
#[cfg(all(target_os = "linux", target_env = "gnu"))]
fn keep_freed_memory() {
    // SAFETY: `mallopt` only sets parameters of the allocator, and this
    // runs first in `main`, before any other thread exists.
    unsafe {
        libc::mallopt(libc::M_MMAP_THRESHOLD, 32 << 20);
        libc::mallopt(libc::M_TRIM_THRESHOLD, 1 << 30);
        libc::mallopt(libc::M_TOP_PAD, 64 << 20);
    }
}

#[cfg(not(all(target_os = "linux", target_env = "gnu")))]
fn keep_freed_memory() {}

fn main() -> ExitCode {
    keep_freed_memory();
    let cli = Cli::parse();
    match run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(Fail::Input(m)) => {
            eprintln!("error: {m}");
            ExitCode::from(2)
        }
        Err(Fail::Other(m)) => {
            eprintln!("error: {m}");
            ExitCode::from(1)
        }
    }
}

fn load_spec(path: &Path) -> Result<spec::ShieldSpec, Fail> {
    spec::load_spec(path).map_err(|e| Fail::Input(e.to_string()))
}

fn load_scenario(path: &Path) -> Result<spec::Scenario, Fail> {
    spec::load_scenario(path).map_err(|e| Fail::Input(e.to_string()))
}

fn run(cli: Cli) -> Result<(), Fail> {
    match cli.cmd {
        Cmd::Build {
            spec,
            out_dir,
            json,
            threads,
            step,
            engine,
            max_pieces,
        } => {
            let s = load_spec(&spec)?;
            let mut cfg = CompileConfig {
                engine,
                ..CompileConfig::default()
            };
            cfg.split.max_pieces = max_pieces as usize;
            if let Some(h) = step {
                if !(h.is_finite() && h > 0.0 && h <= 0.1) {
                    return Err(Fail::Input(format!(
                        "--step: expected a number in (0, 0.1], found {h}"
                    )));
                }
                cfg.reach.step = h;
            }
            if let Some(n) = threads {
                rayon::ThreadPoolBuilder::new()
                    .num_threads(n.max(1))
                    .build_global()
                    .map_err(|e| Fail::Other(e.to_string()))?;
            }
            let out_dir = out_dir.unwrap_or_else(default_tables_dir);
            let n = shieldc::compile::displacements(s.grid.rows, s.grid.cols).len() as u64;
            let bar = if json {
                ProgressBar::hidden()
            } else {
                ProgressBar::new(n)
            };
            bar.set_style(
                ProgressStyle::with_template(
                    "{spinner} {msg} [{bar:40}] {pos}/{len} flights, {elapsed} (eta {eta})",
                )
                .unwrap()
                .progress_chars("=> "),
            );
            bar.set_message(format!("compiling {}", s.name));
            let b = build::build(&s, &cfg, &out_dir, &|| bar.inc(1))
                .map_err(|e| Fail::Other(e.to_string()))?;
            bar.finish_and_clear();
            if json {
                say!(
                    "{}",
                    serde_json::json!({"path": b.path, "hash": b.hash, "flights": b.flights, "verified": b.verified, "seconds": b.seconds})
                );
            } else {
                say!(
                    "{}: {} flights, {} verified, {:.3} s, {} bytes{}",
                    s.name,
                    b.flights,
                    b.verified,
                    b.seconds,
                    b.bytes,
                    if b.existed { " (already built)" } else { "" }
                );
                say!("{}", b.path.display());
                if b.verified < b.flights && cfg.split.max_pieces == 1 && engine != Engine::Lohner {
                    eprintln!(
                        "note: {} flights are unverified (the shield refuses them); \
                         `--max-pieces 1000` lets the Taylor-model engine subdivide their \
                         initial box (MODEL.md's guard: 49/49 on 4x4, about 30 min on 2 cores)",
                        b.flights - b.verified
                    );
                }
            }
            Ok(())
        }
        Cmd::Inspect { table, json } => {
            let f = open_table(&table)?;
            let t = f.table();
            if json {
                let v = inspect::to_json(&t).map_err(Fail::Other)?;
                say!(
                    "{}",
                    serde_json::to_string(&v).map_err(|e| Fail::Other(e.to_string()))?
                );
            } else {
                say_raw!("{}", inspect::summary(&t, f.bytes().len()));
            }
            Ok(())
        }
        Cmd::Query {
            scenario,
            cell,
            tank,
            phase,
            goal,
            all,
            table,
            json,
        } => {
            let sc = load_scenario(&scenario)?;
            let table_path = match table {
                Some(p) => p,
                None => {
                    let cfg = CompileConfig::default();
                    build::existing(&default_tables_dir(), &sc.shield, &cfg)
                        .map(|b| b.path)
                        .ok_or_else(|| {
                            Fail::Other(format!(
                                "no table built for {}; run `shieldc build {}` or pass --table",
                                sc.shield.name,
                                sc.shield_path.display()
                            ))
                        })?
                }
            };
            let f = open_table(&table_path)?;
            let t = f.table();
            let phase = if phase == "unknown" {
                Phase::Unknown
            } else {
                let p: f64 = phase.parse().map_err(|_| {
                    Fail::Input(format!(
                        "--phase: expected seconds or \"unknown\", found {phase:?}"
                    ))
                })?;
                if !(p.is_finite() && p >= 0.0 && p < sc.fire.period) {
                    return Err(Fail::Input(format!(
                        "--phase: expected a value in [0, {}), found {p}",
                        sc.fire.period
                    )));
                }
                Phase::Known(p)
            };
            if cell.0 >= sc.rows || cell.1 >= sc.cols {
                return Err(Fail::Input(format!(
                    "--cell {},{} is outside the {}×{} grid",
                    cell.0, cell.1, sc.rows, sc.cols
                )));
            }
            let tank = if tank == "full" {
                Tank::Full
            } else {
                Tank::Empty
            };
            let obs = Obs { cell, tank, phase };
            let goals: Vec<(u32, u32)> = if all {
                (0..sc.rows)
                    .flat_map(|r| (0..sc.cols).map(move |c| (r, c)))
                    .collect()
            } else {
                let g = goal.expect("clap requires --goal or --all");
                if g.0 >= sc.rows || g.1 >= sc.cols {
                    return Err(Fail::Input(format!(
                        "--goal {},{} is outside the {}×{} grid",
                        g.0, g.1, sc.rows, sc.cols
                    )));
                }
                vec![g]
            };
            let answers = query::answer(&t, &sc, obs, &goals).map_err(Fail::Other)?;
            if json {
                let v: Vec<_> = answers
                    .iter()
                    .map(|(g, v)| query::verdict_json(*g, v))
                    .collect();
                let out = if all {
                    serde_json::json!(v)
                } else {
                    v[0].clone()
                };
                say!("{out}");
            } else {
                for (g, v) in &answers {
                    say!(
                        "({}, {}) -> ({}, {}): {}",
                        cell.0,
                        cell.1,
                        g.0,
                        g.1,
                        query::reason_text(v)
                    );
                }
            }
            Ok(())
        }
        Cmd::Verify {
            table,
            samples,
            seed,
            json,
        } => {
            let f = open_table(&table)?;
            let t = f.table();
            let prov =
                provenance::decode(t.provenance_bytes()).map_err(|e| Fail::Other(e.to_string()))?;
            let arch = archive::decode(t.archive_bytes(), 1 << 31)
                .map_err(|e| Fail::Other(e.to_string()))?;
            if arch.len() != t.flight_count() {
                return Err(Fail::Other(
                    "tube archive does not match the flights".into(),
                ));
            }
            let r = verify::run(&t, &prov, &arch, samples, seed);
            if json {
                say!("{}", serde_json::to_string(&r).unwrap());
            } else {
                say!(
                    "{} verified flights × {} samples: {} simulated states checked, {} violations",
                    r.flights_checked,
                    r.samples,
                    r.states_checked,
                    r.violations.len()
                );
                if r.within_rounding > 0 {
                    say!(
                        "  {} sampled flights left a box by no more than the simulation's own rounding (largest {:.2e}; `shieldc verify --help`)",
                        r.within_rounding,
                        r.largest_rounding_excess
                    );
                }
                for v in &r.violations {
                    say!("  {v}");
                }
            }
            if r.violations.is_empty() {
                Ok(())
            } else {
                Err(Fail::Other("sampled flights escaped the tube".into()))
            }
        }
        Cmd::Plot {
            table,
            flight,
            scenario,
            out,
        } => {
            let f = open_table(&table)?;
            let t = f.table();
            let svg = if let Some((dr, dc)) = flight {
                let fv = t.flight(dr, dc).ok_or_else(|| {
                    Fail::Input(format!(
                        "--flight {dr},{dc}: no such displacement in the table"
                    ))
                })?;
                let arch = archive::decode(t.archive_bytes(), 1 << 31)
                    .map_err(|e| Fail::Other(e.to_string()))?;
                let boxes = arch
                    .get(fv.index() as usize)
                    .ok_or_else(|| Fail::Other("tube archive does not match the flights".into()))?;
                shieldc::plot::flight_svg(&t.geometry(), fv, boxes)
            } else {
                let sc = load_scenario(scenario.as_deref().expect("clap requires one"))?;
                shieldc::plot::scenario_svg(&t, &sc).map_err(Fail::Other)?
            };
            shieldc::build::write_file_atomic(&out, svg.as_bytes())
                .map_err(|e| Fail::Other(format!("{}: {e}", out.display())))?;
            say!("{}", out.display());
            Ok(())
        }
        Cmd::Bench {
            table,
            scenario,
            queries,
            seed,
            json,
        } => {
            let f = open_table(&table)?;
            let sc = load_scenario(&scenario)?;
            let r = shieldc::bench::try_run(&f.table(), &sc, queries, seed).map_err(Fail::Input)?;
            if json {
                say!("{}", serde_json::to_string(&r).unwrap());
            } else {
                say_raw!("{}", shieldc::bench::format_report(&r));
            }
            Ok(())
        }
        Cmd::BenchReach {
            spec,
            runs,
            samples,
            subset,
            engine,
            max_pieces,
            json,
        } => {
            let s = load_spec(&spec)?;
            let mut cfg = CompileConfig {
                engine,
                ..CompileConfig::default()
            };
            cfg.split.max_pieces = max_pieces.max(1) as usize;
            let r = bench_reach::run(&s, &cfg, runs, (samples > 0).then_some(samples), subset);
            if json {
                say!("{}", serde_json::to_string(&r).unwrap());
            } else {
                say_raw!("{}", bench_reach::format(&r));
            }
            Ok(())
        }
    }
}
