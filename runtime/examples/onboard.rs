//! An onboard planner loop on top of the runtime: the drone of the thesis's
//! Scenario 2 (4x4 grid, fire spreading rightward along the bottom row, an
//! obstacle on the direct path) fetches water and douses fire, asking the
//! shield for the safe-goal mask before every flight and checking the goal it
//! picks. All memory is fixed-size and on the stack; a counting global
//! allocator proves that the planning steps (shield queries, `En`, `AE`)
//! allocate nothing.
//!
//! ```text
//! cargo run --release -p forshield-runtime --example onboard [-- TABLE.shield]
//! ```
//!
//! By default the table is embedded in the binary with `include_bytes!`
//! (`examples/data/grid4x4.shield`, a copy of the output of
//! `shieldc build scenarios/grid4x4.toml`), 8-aligned by the same wrapper
//! regex-automata uses for its DFAs, and read in place with
//! `Table::from_bytes_verified` — no std, no allocation, no file system.
//! Given a path, it opens that table with `TableFile` (feature `std`: memory
//! map, validation and hash check) instead.

use std::alloc::{GlobalAlloc, Layout, System};
use std::process::ExitCode;
use std::sync::atomic::{AtomicUsize, Ordering};

use forshield_runtime::env::{self, CellState, EnvModel, Tank};
use forshield_runtime::{Obs, Phase, Reason, Scratch, Shield, Table, TableFile, Verdict};

/// Forces 8-byte alignment of the bytes it wraps, so an embedded table can
/// be read in place like a memory map.
#[repr(C, align(8))]
struct Aligned<B: ?Sized> {
    _align: [u64; 0],
    bytes: B,
}

/// The embedded table.
static TABLE: &Aligned<[u8]> = &Aligned {
    _align: [],
    bytes: *include_bytes!("data/grid4x4.shield"),
};

struct Counting;
static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

const ROWS: u32 = 4;
const COLS: u32 = 4;
const N: usize = (ROWS * COLS) as usize;
const PERIOD: f64 = 20.0;
const KERNEL: [u32; 9] = [0, 0, 0, 1, 4, 0, 0, 0, 0];
const DIVISOR: u32 = 4;
const MAP: [&str; 4] = [". . . W", ". . # .", ". . . .", "4 . . ."];
const MAX_FLIGHTS: usize = 60;

fn main() -> ExitCode {
    let file;
    let table = match std::env::args().nth(1) {
        Some(path) => match TableFile::open(&path) {
            Ok(f) => {
                file = f;
                file.table()
            }
            Err(e) => {
                eprintln!("{path}: {e}");
                return ExitCode::from(1);
            }
        },
        None => match Table::from_bytes_verified(&TABLE.bytes) {
            Ok(t) => t,
            Err(e) => {
                eprintln!("embedded table: {e}");
                return ExitCode::from(1);
            }
        },
    };
    match fly(table) {
        Ok(()) => ExitCode::SUCCESS,
        Err(msg) => {
            eprintln!("{msg}");
            ExitCode::from(1)
        }
    }
}

fn cell_of(i: usize) -> (u32, u32) {
    ((i / COLS as usize) as u32, (i % COLS as usize) as u32)
}

fn dist(a: (u32, u32), b: (u32, u32)) -> u32 {
    a.0.abs_diff(b.0) + a.1.abs_diff(b.1)
}

fn fly(table: Table<'_>) -> Result<(), String> {
    if (table.rows(), table.cols()) != (ROWS, COLS) {
        return Err(format!(
            "table {} is for {}x{}, this planner flies the 4x4 scenario",
            table.name(),
            table.rows(),
            table.cols()
        ));
    }
    let model = EnvModel::new(&KERNEL, 3, DIVISOR, PERIOD, env::UNSAFE_OBSTACLE)
        .map_err(|e| e.to_string())?;
    let shield = Shield::new(table, model);
    let mut scratch_mem = Aligned {
        _align: [],
        bytes: [0u8; 4096],
    };
    if shield.scratch_len() > scratch_mem.bytes.len() {
        return Err(format!("scratch of {} bytes needed", shield.scratch_len()));
    }
    let mut grid = [0u8; N];
    for (r, row) in MAP.iter().enumerate() {
        env::parse_map_row(row, &mut grid[r * COLS as usize..(r + 1) * COLS as usize])
            .map_err(|e| e.to_string())?;
    }
    let mut next = [0u8; N];
    let mut mask = [false; N];
    let mut cell = (0u32, 0u32);
    let mut tank = Tank::Empty;
    let mut time = 0.0f64;
    let mut transitions = 0u32;
    let mut allocations = 0usize;
    println!(
        "table {} ({} flights), scenario 2, period {PERIOD} s",
        table.name(),
        table.flight_count()
    );

    for step in 0..MAX_FLIGHTS {
        if !grid
            .iter()
            .any(|&c| CellState::from_code(c).is_some_and(|s| s.is_fire()))
        {
            println!("all fires out at t = {time:.2} s after {step} flights");
            println!("allocations in the planning steps: {allocations}");
            return if allocations == 0 {
                Ok(())
            } else {
                Err("the planning steps allocated".into())
            };
        }
        let before = ALLOCATIONS.load(Ordering::Relaxed);
        // ---- planning step: no allocation from here ... ----
        let phase = Phase::Known(
            (time - transitions as f64 * PERIOD).clamp(0.0, PERIOD * (1.0 - f64::EPSILON)),
        );
        let obs = Obs { cell, tank, phase };
        let mut scratch = Scratch::new(&mut scratch_mem.bytes);
        let n_safe = shield
            .safe_goals(&grid, ROWS, COLS, obs, &mut mask, &mut scratch)
            .map_err(|e| e.to_string())?;
        // Target: water when empty, the strongest fire when full.
        let target = (0..N)
            .filter(|&i| match tank {
                Tank::Empty => grid[i] == env::WATER,
                Tank::Full => grid[i] <= env::FIRE4,
            })
            .max_by_key(|&i| {
                (
                    if tank == Tank::Full { grid[i] } else { 0 },
                    std::cmp::Reverse(dist(cell, cell_of(i))),
                )
            })
            .map(cell_of)
            .ok_or("no target")?;
        let direct = shield
            .check(&grid, ROWS, COLS, obs, target, &mut scratch)
            .map_err(|e| e.to_string())?;
        // The goal: the target if safe, else the safe cell closest to it.
        let goal = (0..N)
            .filter(|&i| mask[i] && cell_of(i) != cell)
            .min_by_key(|&i| dist(cell_of(i), target))
            .map(cell_of)
            .ok_or("no safe goal")?;
        let verdict = shield
            .check(&grid, ROWS, COLS, obs, goal, &mut scratch)
            .map_err(|e| e.to_string())?;
        let d = (goal.0 as i32 - cell.0 as i32, goal.1 as i32 - cell.1 as i32);
        let duration = table.flight(d.0, d.1).ok_or("no flight")?.duration();
        // Fly: every transition at n * P <= arrival happens before AE.
        time += duration;
        while (transitions + 1) as f64 * PERIOD <= time {
            env::en(&model, ROWS, COLS, &grid, &mut next).map_err(|e| e.to_string())?;
            grid = next;
            transitions += 1;
        }
        let before_tank = tank;
        tank = env::ae(&mut grid, COLS, goal, tank);
        // ---- ... to here ----
        allocations += ALLOCATIONS.load(Ordering::Relaxed) - before;

        if verdict != Verdict::Safe {
            return Err(format!("the planner picked an unsafe goal: {verdict:?}"));
        }
        let why = match direct {
            Verdict::Safe => String::from("direct"),
            Verdict::Unsafe(Reason::Cell { cell: c, state, .. }) => {
                format!("detour: {} at {:?}", state.name(), c)
            }
            Verdict::Unsafe(r) => format!("detour: {r}"),
        };
        println!(
            "t {:6.2} s  {:?} -> {:?} ({:.2} s, {n_safe} safe goals, {why}), tank {:?} -> {:?}",
            time - duration,
            cell,
            goal,
            duration,
            before_tank,
            tank
        );
        cell = goal;
    }
    Err(format!("fires still burning after {MAX_FLIGHTS} flights"))
}
