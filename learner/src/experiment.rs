//! `forshield experiment`: scenarios x methods x seeds, then
//! `docs/RESULTS.md` with Table 6.1/6.2-style tables next to the thesis's
//! numbers and the mission time against the optimum.

use std::fmt::Write;
use std::path::PathBuf;

use crate::error::{Error, Result};
use crate::figures;
use crate::safety::Method;
use crate::train::{train_and_write, Config, RunResult, TrainOptions};
use crate::world::World;

pub struct Plan {
    pub scenarios: Vec<PathBuf>,
    pub methods: Vec<Method>,
    pub seeds: Vec<u64>,
    pub minutes: f64,
    pub config: Config,
    pub runs: PathBuf,
    pub report: PathBuf,
    pub table: Option<PathBuf>,
}

/// The thesis's Tables 6.1/6.2 (SCENARIOS.md): per scenario, Line / Sim / FSh
/// verification time, training time, total verifications, unsafe
/// verifications, unsafe trajectories. `None`: not run in the thesis.
type ThesisRow = [[Option<&'static str>; 3]; 5];
const THESIS: [ThesisRow; 5] = [
    [
        [Some("00:07:57"), Some("00:05:35"), Some("00:21:40")],
        [Some("01:16:16"), Some("00:54:43"), Some("02:09:41")],
        [Some("26431"), Some("18809"), Some("256")],
        [Some("4334"), Some("2851"), Some("132")],
        [Some("34"), Some("20"), Some("0")],
    ],
    [
        [Some("02:36:58"), Some("09:56:31"), Some("00:21:40")],
        [Some("15:42:58"), Some("15:29:51"), Some("05:05:29")],
        [Some("575934"), Some("487482"), Some("256")],
        [Some("52878"), Some("9301"), Some("132")],
        [Some("3560"), Some("361"), Some("0")],
    ],
    [
        [Some("01:45:39"), Some("01:42:50"), Some("00:21:16")],
        [Some("02:14:13"), Some("02:03:22"), Some("08:54:06")],
        [Some("68929"), Some("56071"), Some("256")],
        [Some("14343"), Some("10452"), Some("195")],
        [Some("2792"), Some("1136"), Some("0")],
    ],
    [
        [Some("03:40:38"), Some("03:02:17"), Some("00:07:16")],
        [Some("07:32:20"), Some("04:13:00"), Some("04:42:26")],
        [Some("244611"), Some("136335"), Some("256")],
        [Some("15682"), Some("11080"), Some("156")],
        [Some("4"), Some("397"), Some("0")],
    ],
    [
        [None, None, Some("00:12:44")],
        [None, None, Some("187:02:49")],
        [None, None, Some("256")],
        [None, None, Some("109")],
        [None, None, Some("0")],
    ],
];

fn hms(s: f64) -> String {
    let s = s.round() as u64;
    format!("{:02}:{:02}:{:02}", s / 3600, (s / 60) % 60, s % 60)
}

fn thesis_index(name: &str) -> Option<usize> {
    name.strip_prefix("scenario")
        .and_then(|n| n.parse::<usize>().ok())
        .filter(|n| (1..=5).contains(n))
        .map(|n| n - 1)
}

fn thesis_col(m: Method) -> Option<usize> {
    match m {
        Method::Line => Some(0),
        Method::Sim => Some(1),
        Method::Fsh => Some(2),
        Method::Peri | Method::Post | Method::None => None,
    }
}

pub fn run(plan: &Plan) -> Result<()> {
    let mut results: Vec<RunResult> = Vec::new();
    for sc in &plan.scenarios {
        let world = World::load(sc, plan.table.as_deref())?;
        for &m in &plan.methods {
            for &seed in &plan.seeds {
                let out = plan
                    .runs
                    .join(format!("{}-{}-seed{}", world.name, m.name(), seed));
                eprintln!(
                    "== {} {} seed {} ({} min) -> {}",
                    world.name,
                    m.name(),
                    seed,
                    plan.minutes,
                    out.display()
                );
                let opts = TrainOptions {
                    method: m,
                    seed,
                    config: plan.config,
                    minutes: plan.minutes,
                    progress: true,
                    ..TrainOptions::default()
                };
                let r = train_and_write(&world, &opts, &out)?;
                eprintln!(
                    "   mission {} optimum {} training {:.0} s unsafe trajectories {}",
                    r.mission_time.map_or("none".into(), |t| format!("{t:.2}")),
                    r.optimal_mission_time
                        .map_or("none".into(), |t| format!("{t:.2}")),
                    r.training_seconds,
                    r.unsafe_trajectories
                );
                results.push(r);
            }
        }
    }
    let text = report(plan, &results);
    if let Some(dir) = plan.report.parent() {
        std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    }
    std::fs::write(&plan.report, &text).map_err(|e| Error::io(&plan.report, e))?;
    eprintln!("wrote {}", plan.report.display());
    // Figures next to the report, then their links in it; a failure here
    // keeps the report as written.
    let scenarios: Vec<_> = plan
        .scenarios
        .iter()
        .filter_map(|p| shieldc::spec::load_scenario(p).ok())
        .collect();
    match figures::write_figures(&plan.report, &results, &scenarios) {
        Ok(figs) => {
            let text = figures::replace_section(&text, &figures::markdown_section(&figs));
            figures::write_atomic(&plan.report, text.as_bytes())?;
            eprintln!("wrote {} figures next to it", figs.len());
        }
        Err(e) => eprintln!("figures not written: {e}"),
    }
    Ok(())
}

/// The Markdown report of an experiment plan.
pub fn report(plan: &Plan, results: &[RunResult]) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "# Results\n");
    let _ = writeln!(
        s,
        "Generated by `forshield experiment` (config `{:?}`, budget {} min per run, seeds {:?}, methods {}).\n",
        plan.config,
        plan.minutes,
        plan.seeds,
        plan.methods.iter().map(|m| m.name()).collect::<Vec<_>>().join(", ")
    );
    s.push_str(&tables(results));
    s
}

/// Where [`tables`] goes in a hand-written report.
pub const BEGIN: &str = "<!-- BEGIN GENERATED (forshield report) -->";
pub const END: &str = "<!-- END GENERATED -->";

/// Replaces the text between [`BEGIN`] and [`END`] (markers kept) with
/// `generated`; without markers, puts both with it before the Figures
/// section (which `figures` rewrites up to the next section), or at the end.
pub fn splice(text: &str, generated: &str) -> String {
    match (text.find(BEGIN), text.find(END)) {
        (Some(a), Some(b)) if a < b => {
            format!("{}{BEGIN}\n\n{generated}\n{}", &text[..a], &text[b..])
        }
        _ => {
            let block = format!("{BEGIN}\n\n{generated}\n{END}\n\n");
            match text.find("\n## Figures") {
                Some(i) => format!("{}{block}{}", &text[..i + 1], &text[i + 1..]),
                None => format!("{text}\n{block}"),
            }
        }
    }
}

/// Mean, min and max of a sample.
fn stats(xs: &[f64]) -> (f64, f64, f64) {
    let n = xs.len().max(1) as f64;
    let mean = xs.iter().sum::<f64>() / n;
    let min = xs.iter().copied().fold(f64::INFINITY, f64::min);
    let max = xs.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    (mean, min, max)
}

fn method_order(name: &str) -> usize {
    Method::ALL
        .iter()
        .position(|m| m.name() == name)
        .unwrap_or(usize::MAX)
}

/// Per-run table, then per (scenario, method) aggregates (mean, and
/// [min, max] over seeds when there are several) next to the thesis's
/// Table 6.1/6.2 numbers.
pub fn tables(results: &[RunResult]) -> String {
    let mut results: Vec<&RunResult> = results.iter().collect();
    results.sort_by(|a, b| {
        (a.scenario.as_str(), method_order(&a.method), a.seed).cmp(&(
            b.scenario.as_str(),
            method_order(&b.method),
            b.seed,
        ))
    });
    let mut s = String::new();
    let _ = writeln!(
        s,
        "Counting: a *verification* is one (state, goal) safety decision — a single check, or one \
entry of a safe-goal mask (`fsh`, `peri` with the default config); `post` counts the sound \
checks of its greedy plans' goals. The thesis's FSh counts its 256 offline reach computations \
instead; our table holds one flight per displacement and is built offline, see `shieldc`. \
*Unsafe trajectories*: executed goals whose actual flight, simulated from a random state of \
Grd(cell), entered U (during training and evaluation). *Plan unsafe goals*: goals of the final \
greedy plan that the sound shield refuses. Training time is until the greedy planner reached \
the optimum (early stop) or the budget ran out.\n"
    );
    let _ = writeln!(s, "### Runs\n");
    let _ = writeln!(s, "| scenario | method | seed | greedy mission time (s) | optimum (s) | gap | training (s) | to best (s) | verification (s) | tubes computed (s) | plan unsafe goals | episodes |");
    let _ = writeln!(s, "|---|---|---|---|---|---|---|---|---|---|---|---|");
    for r in &results {
        let tubes = if r.method == "peri" {
            format!(
                "{} ({:.2}){}",
                r.tube_computations,
                r.tube_seconds,
                if r.peri_cache {
                    ", cached"
                } else {
                    ", per query"
                }
            )
        } else {
            "–".into()
        };
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {} | {} | {:.0} | {} | {:.2} | {} | {} | {} |",
            r.scenario,
            r.method,
            r.seed,
            r.mission_time
                .map_or("not extinguished".into(), |t| format!("{t:.2}")),
            r.optimal_mission_time
                .map_or("none".into(), |t| format!("{t:.2}")),
            r.gap.map_or("–".into(), |g| format!("{:+.1}%", g * 100.0)),
            r.training_seconds,
            r.seconds_to_best.map_or("–".into(), |t| format!("{t:.0}")),
            r.verification_seconds,
            tubes,
            r.greedy_unsafe_goals,
            r.episodes
        );
    }
    let _ = writeln!(
        s,
        "\n### Table 6.1/6.2 style (ours: mean [min, max] over seeds; thesis in parentheses)\n"
    );
    let _ = writeln!(s, "| scenario | method | seeds | extinguished | gap to optimum | verification time | training time | total verifications | unsafe verifications | unsafe trajectories |");
    let _ = writeln!(s, "|---|---|---|---|---|---|---|---|---|---|");
    let mut keys: Vec<(&str, &str)> = results
        .iter()
        .map(|r| (r.scenario.as_str(), r.method.as_str()))
        .collect();
    keys.dedup();
    for (name, method) in keys {
        let rs: Vec<&&RunResult> = results
            .iter()
            .filter(|r| r.scenario == name && r.method == method)
            .collect();
        let k = rs.len();
        let col = |f: &dyn Fn(&RunResult) -> f64| -> Vec<f64> { rs.iter().map(|r| f(r)).collect() };
        let fmt = |xs: &[f64], show: &dyn Fn(f64) -> String| -> String {
            let (mean, lo, hi) = stats(xs);
            if k > 1 && hi > lo {
                format!("{} [{}, {}]", show(mean), show(lo), show(hi))
            } else {
                show(mean)
            }
        };
        let m = Method::ALL.iter().copied().find(|m| m.name() == method);
        let th = |row: usize| -> String {
            match (thesis_index(name), m.and_then(thesis_col)) {
                (Some(i), Some(j)) => format!(" ({})", THESIS[i][row][j].unwrap_or("–")),
                _ => String::new(),
            }
        };
        let done = rs.iter().filter(|r| r.mission_time.is_some()).count();
        let gaps: Vec<f64> = rs.iter().filter_map(|r| r.gap).collect();
        let gap = if gaps.is_empty() {
            "–".into()
        } else {
            let (mean, lo, hi) = stats(&gaps);
            if gaps.len() > 1 && hi > lo {
                format!(
                    "{:+.1}% [{:+.1}%, {:+.1}%]",
                    mean * 100.0,
                    lo * 100.0,
                    hi * 100.0
                )
            } else {
                format!("{:+.1}%", mean * 100.0)
            }
        };
        let int = |x: f64| format!("{x:.0}");
        let _ = writeln!(
            s,
            "| {name} | {method} | {k} | {done}/{k} | {gap} | {}{} | {}{} | {}{} | {}{} | {}{} |",
            fmt(&col(&|r| r.verification_seconds), &hms_frac),
            th(0),
            fmt(&col(&|r| r.training_seconds), &hms_frac),
            th(1),
            fmt(&col(&|r| r.total_verifications as f64), &int),
            th(2),
            fmt(&col(&|r| r.unsafe_verifications as f64), &int),
            th(3),
            fmt(&col(&|r| r.unsafe_trajectories as f64), &int),
            th(4)
        );
    }
    let sound: Vec<&&RunResult> = results
        .iter()
        .filter(|r| r.method == "fsh" || r.method == "peri")
        .collect();
    let _ = writeln!(
        s,
        "\nUnsafe trajectories over all {} `fsh`/`peri` runs: {}; goals of their final greedy plans the shield refuses: {}.",
        sound.len(),
        sound.iter().map(|r| r.unsafe_trajectories).sum::<u64>(),
        sound.iter().map(|r| r.greedy_unsafe_goals).sum::<u64>()
    );
    s
}

/// `hh:mm:ss`, with tenths of a second below a minute.
fn hms_frac(s: f64) -> String {
    if s < 60.0 {
        format!("{s:.1} s")
    } else {
        hms(s)
    }
}

/// `forshield report`: the tables of existing runs spliced into `report`
/// (between [`BEGIN`] and [`END`]), then its Figures section regenerated.
pub fn write_report(
    runs: &[PathBuf],
    report: &std::path::Path,
    scenarios_dir: &std::path::Path,
) -> Result<usize> {
    let results = figures::load_results(runs)?;
    if results.is_empty() {
        return Err(Error::Input("no result.json under the given runs".into()));
    }
    let old = std::fs::read_to_string(report).unwrap_or_default();
    let text = splice(&old, &tables(&results));
    figures::write_atomic(report, text.as_bytes())?;
    figures::regenerate(runs, report, scenarios_dir)?;
    Ok(results.len())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn splice_replaces_between_markers_and_keeps_figures_last() {
        let text = "# R\n\nprose\n\n## Figures\n\n![a](figures/a.svg)\n";
        let once = splice(text, "T1\n");
        assert!(once.find("T1").unwrap() < once.find("## Figures").unwrap());
        assert!(once.contains("prose"));
        let twice = splice(&once, "T2\n");
        assert!(!twice.contains("T1") && twice.contains("T2"));
        assert_eq!(twice.matches(BEGIN).count(), 1);
        assert_eq!(twice.matches(END).count(), 1);
        let figs = figures::replace_section(&twice, "## Figures\n\nnew\n");
        assert!(figs.contains("T2") && figs.contains("new") && !figs.contains("a.svg"));
    }

    #[test]
    fn stats_are_mean_min_max() {
        assert_eq!(stats(&[1.0, 2.0, 6.0]), (3.0, 1.0, 6.0));
    }
}
