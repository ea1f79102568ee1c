//! Figures of the experiment report: hand-written SVG (the house style of
//! `shieldc plot`, see `compiler/src/plot.rs`).
//!
//! - [`learning_curve_svg`]: greedy mission time (thick, one dot per
//!   evaluation) and the running mean mission time of the training episodes
//!   (thin) against training seconds, one colour per (method, seed), the
//!   optimum dashed.
//! - [`plan_svg`]: the scenario's initial map, the start cell and a plan as
//!   numbered arrows from cell centre to cell centre.
//! - [`write_figures`] / [`regenerate`]: `figures/<scenario>-curve.svg` and
//!   `figures/<scenario>-plan.svg` next to the report, written atomically,
//!   and the report's "Figures" section linking them.

use std::collections::HashMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use shieldc::plot::{escape, n, num, ramp, state_fill, svg_open, text, ticks};
use shieldc::spec::Scenario;

use crate::error::{Error, Result};
use crate::train::RunResult;

// The SVG helpers (number formatting, text, ticks, colour ramp, cell
// colours) are the compiler's `plot` module's, so both sets of pictures share
// one set of conventions.

fn fmt_secs(t: Option<f64>) -> String {
    t.map_or("none".to_owned(), |t| format!("{t:.2} s"))
}

// ---------------------------------------------------------------------------
// Learning curves
// ---------------------------------------------------------------------------

/// The y axis is clamped to this multiple of the optimum.
const Y_CLAMP: f64 = 3.0;

fn method_rank(m: &str) -> usize {
    match m {
        "fsh" => 0,
        "line" => 1,
        "sim" => 2,
        "none" => 3,
        _ => 4,
    }
}

/// Colour of the `k`-th seed of a method: one hue per method, shades per seed.
fn run_color(method: &str, k: usize) -> &'static str {
    const FSH: [&str; 5] = ["#1f77b4", "#0b3d66", "#6baed6", "#08519c", "#4292c6"];
    const LINE: [&str; 5] = ["#ff7f0e", "#a63603", "#fdae6b", "#d94801", "#f16913"];
    const SIM: [&str; 5] = ["#2ca02c", "#00441b", "#74c476", "#238b45", "#41ab5d"];
    const NONE: [&str; 5] = ["#d62728", "#67000d", "#fb6a4a", "#a50f15", "#ef3b2c"];
    const OTHER: [&str; 5] = ["#9467bd", "#3f007d", "#bcbddc", "#6a51a3", "#807dba"];
    let p = match method {
        "fsh" => &FSH,
        "line" => &LINE,
        "sim" => &SIM,
        "none" => &NONE,
        _ => &OTHER,
    };
    p[k % p.len()]
}

/// Dash pattern of the `k`-th seed of a method (solid first).
fn run_dash(k: usize) -> &'static str {
    const DASH: [&str; 4] = [
        "",
        " stroke-dasharray=\"7 3\"",
        " stroke-dasharray=\"2 2\"",
        " stroke-dasharray=\"8 3 2 3\"",
    ];
    DASH[k % DASH.len()]
}

/// Greedy mission time (thick, a dot per evaluation; gaps where the greedy
/// planner did not extinguish) and running mean mission time (thin) against
/// training seconds, one line per (method, seed), the optimum dashed.
pub fn learning_curve_svg(scenario: &str, runs: &[&RunResult]) -> String {
    let mut runs: Vec<&RunResult> = runs.to_vec();
    runs.sort_by(|a, b| {
        (method_rank(&a.method), &a.method, a.seed).cmp(&(
            method_rank(&b.method),
            &b.method,
            b.seed,
        ))
    });
    // Index of each run among its method's runs (its shade).
    let mut per_method: HashMap<&str, usize> = HashMap::new();
    let shade: Vec<usize> = runs
        .iter()
        .map(|r| {
            let k = per_method.entry(r.method.as_str()).or_insert(0);
            *k += 1;
            *k - 1
        })
        .collect();

    let optimum = runs
        .iter()
        .find_map(|r| r.optimal_mission_time)
        .filter(|t| t.is_finite() && *t > 0.0);
    let values = || {
        runs.iter().flat_map(|r| {
            r.curve
                .iter()
                .flat_map(|c| [c.greedy_mission_time, c.mean_mission_time])
                .flatten()
                .filter(|v| v.is_finite())
        })
    };
    let data_max = values().fold(f64::NEG_INFINITY, f64::max);
    let data_min = values().fold(f64::INFINITY, f64::min);
    let (y_top, clamp_note) = match optimum {
        Some(opt) => {
            let cap = Y_CLAMP * opt;
            let want = if data_max.is_finite() {
                (data_max * 1.05).max(opt * 1.2)
            } else {
                opt * 1.2
            };
            if want > cap {
                (
                    cap,
                    Some(format!(
                        "y axis clamped to {}\u{d7} the optimum ({} s): parts of curves above it leave the top.",
                        num(Y_CLAMP),
                        num(cap)
                    )),
                )
            } else {
                (want, None)
            }
        }
        None if data_max.is_finite() => {
            let cap = Y_CLAMP * data_min.max(1e-9);
            if data_max * 1.05 > cap {
                (
                    cap,
                    Some(format!(
                        "no optimum known; y axis clamped to {}\u{d7} the smallest mission time ({} s).",
                        num(Y_CLAMP),
                        num(cap)
                    )),
                )
            } else {
                (data_max * 1.05, None)
            }
        }
        None => (1.0, None),
    };
    let x_max = runs
        .iter()
        .flat_map(|r| r.curve.iter().map(|c| c.seconds))
        .chain(runs.iter().map(|r| r.training_seconds))
        .filter(|v| v.is_finite())
        .fold(0.0f64, f64::max);
    let x_max = if x_max > 0.0 { x_max * 1.02 } else { 1.0 };

    let (ml, mt, pw, ph): (f64, f64, f64, f64) = (72.0, 70.0, 600.0, 340.0);
    let legend_x = ml + pw + 28.0;
    let legend_w = 250.0;
    let width = legend_x + legend_w;
    let legend_rows = runs.len() as f64 + 5.0;
    let notes_y = mt + ph + 52.0;
    let height = (notes_y + 40.0).max(mt + 16.0 * legend_rows + 20.0);
    let sx = |x: f64| ml + x / x_max * pw;
    let sy = |y: f64| mt + ph - y / y_top * ph;

    let mut out = String::with_capacity(32 * 1024);
    svg_open(&mut out, width, height);
    text(
        &mut out,
        ml,
        22.0,
        "start",
        15.0,
        " font-weight=\"bold\"",
        &format!("{scenario}: learning curves"),
    );
    text(
        &mut out,
        ml,
        40.0,
        "start",
        11.0,
        " fill=\"#555\"",
        "greedy planner's mission time (thick; dots: isolated and last evaluations) and running mean mission time",
    );
    text(
        &mut out,
        ml,
        54.0,
        "start",
        11.0,
        " fill=\"#555\"",
        &format!(
            "of the training episodes (thin), against training wall-clock time; optimum {}",
            fmt_secs(optimum)
        ),
    );

    // Plot area, grid and ticks.
    let _ = writeln!(
        out,
        "<defs><clipPath id=\"plot-area\"><rect x=\"{}\" y=\"{}\" width=\"{}\" height=\"{}\"/></clipPath></defs>",
        n(ml),
        n(mt),
        n(pw),
        n(ph)
    );
    out.push_str("<g stroke=\"#e6e6e6\" stroke-width=\"1\">\n");
    let xt = ticks(0.0, x_max, 8);
    let yt = ticks(0.0, y_top, 6);
    for &v in &xt {
        let _ = writeln!(
            out,
            "<line x1=\"{0}\" y1=\"{1}\" x2=\"{0}\" y2=\"{2}\"/>",
            n(sx(v)),
            n(mt),
            n(mt + ph)
        );
    }
    for &v in &yt {
        let _ = writeln!(
            out,
            "<line x1=\"{1}\" y1=\"{0}\" x2=\"{2}\" y2=\"{0}\"/>",
            n(sy(v)),
            n(ml),
            n(ml + pw)
        );
    }
    out.push_str("</g>\n");
    let _ = writeln!(
        out,
        "<rect x=\"{}\" y=\"{}\" width=\"{}\" height=\"{}\" fill=\"none\" stroke=\"#555\" stroke-width=\"1\"/>",
        n(ml),
        n(mt),
        n(pw),
        n(ph)
    );
    out.push_str("<g fill=\"#333\">\n");
    for &v in &xt {
        let _ = writeln!(
            out,
            "<line x1=\"{0}\" y1=\"{1}\" x2=\"{0}\" y2=\"{2}\" stroke=\"#555\"/>",
            n(sx(v)),
            n(mt + ph),
            n(mt + ph + 4.0)
        );
        text(&mut out, sx(v), mt + ph + 16.0, "middle", 10.0, "", &num(v));
    }
    for &v in &yt {
        let _ = writeln!(
            out,
            "<line x1=\"{0}\" y1=\"{1}\" x2=\"{2}\" y2=\"{1}\" stroke=\"#555\"/>",
            n(ml - 4.0),
            n(sy(v)),
            n(ml)
        );
        text(&mut out, ml - 6.0, sy(v) + 3.5, "end", 10.0, "", &num(v));
    }
    out.push_str("</g>\n");
    text(
        &mut out,
        ml + pw / 2.0,
        mt + ph + 34.0,
        "middle",
        11.0,
        "",
        "training time (s)",
    );
    let _ = writeln!(
        out,
        "<text x=\"{0}\" y=\"{1}\" text-anchor=\"middle\" font-size=\"11\" transform=\"rotate(-90 {0} {1})\">mission time (s)</text>",
        n(ml - 46.0),
        n(mt + ph / 2.0)
    );

    // The optimum.
    if let Some(opt) = optimum {
        let _ = writeln!(
            out,
            "<line x1=\"{}\" y1=\"{2}\" x2=\"{}\" y2=\"{2}\" stroke=\"#111\" stroke-width=\"1.2\" stroke-dasharray=\"6 4\"/>",
            n(ml),
            n(ml + pw),
            n(sy(opt))
        );
        text(
            &mut out,
            ml + pw - 4.0,
            sy(opt) + 13.0,
            "end",
            10.0,
            " fill=\"#111\" stroke=\"#ffffff\" stroke-width=\"3\" paint-order=\"stroke\"",
            &format!("optimum {}", fmt_secs(Some(opt))),
        );
    }

    // The curves, clipped to the plot area.
    out.push_str("<g clip-path=\"url(#plot-area)\" fill=\"none\" stroke-linejoin=\"round\">\n");
    for (k, r) in runs.iter().enumerate() {
        let color = run_color(&r.method, shade[k]);
        let dash = run_dash(shade[k]);
        let path_of = |get: &dyn Fn(&crate::train::CurvePoint) -> Option<f64>| {
            let mut d = String::new();
            let mut pen_down = false;
            for c in &r.curve {
                match get(c).filter(|v| v.is_finite()) {
                    Some(v) if c.seconds.is_finite() => {
                        let _ = write!(
                            d,
                            "{}{} {}",
                            if pen_down { "L" } else { "M" },
                            n(sx(c.seconds)),
                            n(sy(v))
                        );
                        pen_down = true;
                    }
                    _ => pen_down = false,
                }
            }
            d
        };
        let mean = path_of(&|c| c.mean_mission_time);
        let greedy = path_of(&|c| c.greedy_mission_time);
        let _ = writeln!(
            out,
            "<g><title>{} seed {}</title>",
            escape(&r.method),
            r.seed
        );
        if !mean.is_empty() {
            let _ = writeln!(
                out,
                "<path d=\"{mean}\" stroke=\"{color}\" stroke-width=\"1\" stroke-opacity=\"0.7\"/>"
            );
        }
        if !greedy.is_empty() {
            let _ = writeln!(
                out,
                "<path d=\"{greedy}\" stroke=\"{color}\" stroke-width=\"2.4\"{dash}/>"
            );
        }
        // Dots: greedy evaluations without a valid neighbour (they would
        // otherwise be invisible) and the run's last evaluation.
        let mut dots = String::new();
        let valid = |k: usize| {
            r.curve
                .get(k)
                .and_then(|c| c.greedy_mission_time)
                .is_some_and(|v| v.is_finite())
        };
        let last = r.curve.len().saturating_sub(1);
        for (k, c) in r.curve.iter().enumerate() {
            let neighbour = (k > 0 && valid(k - 1)) || valid(k + 1);
            if valid(k) && (!neighbour || k == last) {
                let v = c.greedy_mission_time.unwrap_or(0.0);
                let _ = write!(dots, "M{} {}h0", n(sx(c.seconds)), n(sy(v)));
            }
        }
        if !dots.is_empty() {
            let _ = writeln!(
                out,
                "<path d=\"{dots}\" stroke=\"{color}\" stroke-width=\"5\" stroke-linecap=\"round\"/>"
            );
        }
        out.push_str("</g>\n");
    }
    out.push_str("</g>\n");
    if runs.is_empty() {
        text(
            &mut out,
            ml + pw / 2.0,
            mt + ph / 2.0,
            "middle",
            13.0,
            " fill=\"#777\"",
            "no runs",
        );
    }

    // Legend.
    let mut ly = mt + 10.0;
    text(
        &mut out,
        legend_x,
        ly,
        "start",
        11.0,
        " font-weight=\"bold\"",
        "method, seed: final greedy mission",
    );
    ly += 18.0;
    for (k, r) in runs.iter().enumerate() {
        let color = run_color(&r.method, shade[k]);
        let _ = writeln!(
            out,
            "<line x1=\"{0}\" y1=\"{1}\" x2=\"{2}\" y2=\"{1}\" stroke=\"{color}\" stroke-width=\"2.4\"{3}/>",
            n(legend_x),
            n(ly - 4.0),
            n(legend_x + 24.0),
            run_dash(shade[k])
        );
        let outcome = match r.mission_time {
            Some(t) => format!("{t:.2} s"),
            None => "not extinguished".to_owned(),
        };
        text(
            &mut out,
            legend_x + 30.0,
            ly,
            "start",
            11.0,
            "",
            &format!("{} seed {}: {outcome}", r.method, r.seed),
        );
        ly += 16.0;
    }
    ly += 8.0;
    let key = |out: &mut String, ly: f64, attrs: &str, label: &str| {
        let _ = writeln!(
            out,
            "<line x1=\"{0}\" y1=\"{1}\" x2=\"{2}\" y2=\"{1}\"{attrs}/>",
            n(legend_x),
            n(ly - 4.0),
            n(legend_x + 24.0)
        );
        text(out, legend_x + 30.0, ly, "start", 11.0, "", label);
    };
    key(
        &mut out,
        ly,
        " stroke=\"#555\" stroke-width=\"2.4\"",
        "greedy planner",
    );
    ly += 16.0;
    key(
        &mut out,
        ly,
        " stroke=\"#555\" stroke-width=\"1\" stroke-opacity=\"0.7\"",
        "running mean of training episodes",
    );
    ly += 16.0;
    key(
        &mut out,
        ly,
        " stroke=\"#111\" stroke-width=\"1.2\" stroke-dasharray=\"6 4\"",
        "optimum (exact planner)",
    );

    // Notes.
    text(
        &mut out,
        ml,
        notes_y,
        "start",
        10.5,
        " fill=\"#555\"",
        "gaps: the greedy planner (or, thin, every recent training episode) did not extinguish the fires at that point.",
    );
    if let Some(note) = clamp_note {
        text(
            &mut out,
            ml,
            notes_y + 15.0,
            "start",
            10.5,
            " fill=\"#555\"",
            &note,
        );
    }
    out.push_str("</svg>\n");
    out
}

// ---------------------------------------------------------------------------
// A plan on the map
// ---------------------------------------------------------------------------

/// At most this many arrows are drawn (the rest is summarized in a note).
const MAX_ARROWS: usize = 60;
/// Runs of at least this many consecutive "stay" goals (the goal is the
/// drone's cell) are drawn as one loop labelled with the step range.
const COLLAPSE_RUN: usize = 3;
/// Bulge levels tried per arrow (alternating sides).
const BEND_SLOTS: usize = 12;

/// One drawn arrow: steps `first..=last` (1-based) all fly `from -> to`.
struct Arrow {
    from: [u32; 2],
    to: [u32; 2],
    first: usize,
    last: usize,
}

fn arrows_of(start: [u32; 2], plan: &[[u32; 2]]) -> Vec<Arrow> {
    let mut arrows: Vec<Arrow> = Vec::new();
    let mut at = start;
    let mut k = 0;
    while k < plan.len() {
        let to = plan[k];
        let mut e = k + 1;
        if to == at {
            while e < plan.len() && plan[e] == at {
                e += 1;
            }
            if e - k < COLLAPSE_RUN {
                e = k + 1;
            }
        }
        arrows.push(Arrow {
            from: at,
            to,
            first: k + 1,
            last: e,
        });
        at = to;
        k = e;
    }
    arrows
}

type P = (f64, f64);

fn add(a: P, b: P) -> P {
    (a.0 + b.0, a.1 + b.1)
}
fn sub(a: P, b: P) -> P {
    (a.0 - b.0, a.1 - b.1)
}
fn mul(a: P, s: f64) -> P {
    (a.0 * s, a.1 * s)
}
fn unit(a: P) -> P {
    let l = (a.0 * a.0 + a.1 * a.1).sqrt();
    if l > 1e-12 {
        (a.0 / l, a.1 / l)
    } else {
        (1.0, 0.0)
    }
}
fn dist(a: P, b: P) -> f64 {
    let d = sub(a, b);
    (d.0 * d.0 + d.1 * d.1).sqrt()
}
fn dir(angle_deg: f64) -> P {
    let a = angle_deg.to_radians();
    (a.cos(), a.sin())
}

/// Half the width of a step label's box.
fn label_half_width(label: &str, font: f64, r: f64) -> f64 {
    (label.chars().count() as f64 * font * 0.32 + 3.0).max(r)
}

/// A point of the cubic Bézier `p` at `t`.
fn cubic(p: [P; 4], t: f64) -> P {
    let u = 1.0 - t;
    let w = [u * u * u, 3.0 * u * u * t, 3.0 * u * t * t, t * t * t];
    (0..4).fold((0.0, 0.0), |acc, i| add(acc, mul(p[i], w[i])))
}

/// The scenario's initial map, its start cell, and `plan` (goal cells in
/// order) as numbered arrows from cell centre to cell centre. Repeated trips
/// between the same two cells bend further out each time; goals equal to the
/// drone's cell ("stay") are small loops, runs of them one loop labelled with
/// the step range.
pub fn plan_svg(scenario: &Scenario, plan: &[[u32; 2]], title: &str) -> String {
    let (rows, cols) = (scenario.rows.max(1), scenario.cols.max(1));
    let (rows_f, cols_f) = (rows as f64, cols as f64);
    let px = (560.0 / cols_f).min(560.0 / rows_f).clamp(8.0, 140.0);
    let (ml, mt) = (64.0, 112.0);
    let map_w = cols_f * px;
    let map_h = rows_f * px;
    // Wide enough for the title (15 px bold: about 9 px a character).
    let width = (ml + map_w + 40.0)
        .max(760.0)
        .max(ml + 9.2 * title.chars().count() as f64 + 20.0);
    let legend_y = mt + map_h + 40.0;
    let height = legend_y + 66.0;
    let centre = |c: [u32; 2]| (ml + (c[1] as f64 + 0.5) * px, mt + (c[0] as f64 + 0.5) * px);

    let all = arrows_of(scenario.start, plan);
    let shown = all.len().min(MAX_ARROWS);
    let arrows = &all[..shown];
    let collapsed = all.iter().any(|a| a.last > a.first);

    let mut out = String::with_capacity(32 * 1024);
    svg_open(&mut out, width, height);
    text(
        &mut out,
        ml,
        22.0,
        "start",
        15.0,
        " font-weight=\"bold\"",
        title,
    );
    text(
        &mut out,
        ml,
        40.0,
        "start",
        11.0,
        " fill=\"#555\"",
        &format!(
            "scenario {}: initial map, start cell ({}, {}); {} goals, drawn from cell centre to cell centre",
            scenario.name,
            scenario.start[0],
            scenario.start[1],
            plan.len()
        ),
    );
    let mut sub2 = "numbered and coloured in order; repeated trips bend further out".to_owned();
    if collapsed {
        sub2.push_str("; \"a\u{2013}b\": goals a to b all stay on the same cell");
    }
    text(&mut out, ml, 54.0, "start", 11.0, " fill=\"#555\"", &sub2);
    if shown < all.len() {
        text(
            &mut out,
            ml,
            68.0,
            "start",
            11.0,
            " fill=\"#b71c1c\"",
            &format!(
                "only goals 1\u{2013}{} of {} are drawn",
                arrows[shown - 1].last,
                plan.len()
            ),
        );
    }

    // The map.
    out.push_str("<g>\n");
    for r in 0..rows {
        for c in 0..cols {
            let code = scenario
                .map
                .get((r * cols + c) as usize)
                .copied()
                .unwrap_or(0);
            let _ = writeln!(
                out,
                "<rect x=\"{}\" y=\"{}\" width=\"{}\" height=\"{}\" fill=\"{}\"/>",
                n(ml + c as f64 * px),
                n(mt + r as f64 * px),
                n(px),
                n(px),
                state_fill(code)
            );
        }
    }
    let mut d = String::new();
    for r in 1..rows {
        let _ = write!(d, "M{} {}h{}", n(ml), n(mt + r as f64 * px), n(map_w));
    }
    for c in 1..cols {
        let _ = write!(d, "M{} {}v{}", n(ml + c as f64 * px), n(mt), n(map_h));
    }
    if !d.is_empty() {
        let _ = writeln!(
            out,
            "<path d=\"{d}\" stroke=\"#ffffff\" stroke-width=\"1\"/>"
        );
    }
    let _ = writeln!(
        out,
        "<rect x=\"{}\" y=\"{}\" width=\"{}\" height=\"{}\" fill=\"none\" stroke=\"#777\" stroke-width=\"1\"/>",
        n(ml),
        n(mt),
        n(map_w),
        n(map_h)
    );
    out.push_str("</g>\n");
    // Row and column indices.
    let idx_every = ((18.0 / px).ceil() as u32).max(1);
    out.push_str("<g fill=\"#555\">\n");
    for c in (0..cols).step_by(idx_every as usize) {
        text(
            &mut out,
            ml + (c as f64 + 0.5) * px,
            mt - 24.0,
            "middle",
            10.0,
            "",
            &c.to_string(),
        );
    }
    for r in (0..rows).step_by(idx_every as usize) {
        text(
            &mut out,
            ml - 24.0,
            mt + (r as f64 + 0.5) * px + 3.5,
            "end",
            10.0,
            "",
            &r.to_string(),
        );
    }
    out.push_str("</g>\n");

    // The start cell.
    let sw = (px * 0.05).clamp(1.5, 4.0);
    let s0 = centre(scenario.start);
    let _ = writeln!(
        out,
        "<rect x=\"{}\" y=\"{}\" width=\"{}\" height=\"{}\" fill=\"none\" stroke=\"#0d47a1\" stroke-width=\"{}\"/>",
        n(ml + scenario.start[1] as f64 * px + sw / 2.0),
        n(mt + scenario.start[0] as f64 * px + sw / 2.0),
        n(px - sw),
        n(px - sw),
        n(sw)
    );
    let s_size = (px * 0.2).clamp(8.0, 16.0);
    text(
        &mut out,
        ml + scenario.start[1] as f64 * px + sw + 3.0,
        mt + scenario.start[0] as f64 * px + sw + s_size,
        "start",
        s_size,
        " font-weight=\"bold\" fill=\"#0d47a1\"",
        "S",
    );
    let _ = writeln!(
        out,
        "<circle cx=\"{}\" cy=\"{}\" r=\"{}\" fill=\"#0d47a1\" stroke=\"#ffffff\" stroke-width=\"1\"/>",
        n(s0.0),
        n(s0.1),
        n((px * 0.04).clamp(2.0, 5.0))
    );

    // The arrows: geometry first, labels placed afterwards on top.
    let stroke = (px * 0.022).clamp(1.0, 2.6);
    let head = (px * 0.09).clamp(5.0, 11.0);
    let label_r = if px >= 40.0 { 8.5 } else { 6.5 };
    let label_font = if px >= 40.0 { 10.0 } else { 8.0 };
    let mut drawn: Vec<P> = Vec::new(); // sample points of the arrows so far
    let margin = (0.12 * px).min(14.0);
    let inside = |p: P| {
        p.0 >= ml - margin
            && p.0 <= ml + map_w + margin
            && p.1 >= mt - margin
            && p.1 <= mt + map_h + margin
    };
    let mut loop_count: HashMap<[u32; 2], usize> = HashMap::new();
    let mut loop_out: Vec<P> = Vec::new(); // outward direction of each loop
    let mut labels: Vec<(Vec<P>, String, String)> = Vec::new(); // (candidates, text, colour)
    out.push_str("<g fill=\"none\" stroke-linecap=\"round\">\n");
    for (i, a) in arrows.iter().enumerate() {
        let color = ramp(if shown > 1 {
            0.82 * i as f64 / (shown - 1) as f64
        } else {
            0.0
        });
        let (p0, p1) = (centre(a.from), centre(a.to));
        let (curve, tip_dir): ([P; 4], P) = if a.from == a.to {
            // A loop out of the cell's centre, rotated per occurrence.
            let j = loop_count.entry(a.to).or_insert(0);
            let theta = -60.0 + 72.0 * (*j % 5) as f64;
            *j += 1;
            let reach = 0.5 * px;
            let q0 = add(p0, mul(dir(theta - 30.0), 0.07 * px));
            let q3 = add(p0, mul(dir(theta + 30.0), 0.07 * px));
            let c1 = add(p0, mul(dir(theta - 38.0), reach));
            let c2 = add(p0, mul(dir(theta + 38.0), reach));
            loop_out.push(dir(theta));
            ([q0, c1, c2, q3], unit(sub(q3, c2)))
        } else {
            // A quadratic bend to one side of the canonical direction of the
            // pair: the first of +1, -1, +2, -2, ... bulge levels whose curve
            // keeps clear of the arrows already drawn (repeated trips and
            // collinear trips bend further out), else the least crowded one.
            let key = if a.from <= a.to {
                (a.from, a.to)
            } else {
                (a.to, a.from)
            };
            let (k0, k1) = (centre(key.0), centre(key.1));
            let along = unit(sub(k1, k0));
            let normal = (-along.1, along.0);
            let make = |slot: usize| -> ([P; 4], P) {
                let level = (slot / 2 + 1) as f64;
                let side = if slot % 2 == 0 { 1.0 } else { -1.0 };
                let bulge = side * level * 0.12 * px;
                let ctrl = add(mul(add(p0, p1), 0.5), mul(normal, 2.0 * bulge));
                // Pull both ends off the centres so that arrows meeting at
                // a cell stay apart.
                let q0 = add(p0, mul(unit(sub(ctrl, p0)), 0.08 * px));
                let q2 = add(p1, mul(unit(sub(ctrl, p1)), 0.12 * px));
                // Quadratic as cubic.
                let c1 = add(q0, mul(sub(ctrl, q0), 2.0 / 3.0));
                let c2 = add(q2, mul(sub(ctrl, q2), 2.0 / 3.0));
                ([q0, c1, c2, q2], unit(sub(q2, ctrl)))
            };
            let crowding = |c: &[P; 4]| {
                (1..=9)
                    .map(|k| cubic(*c, 0.1 * k as f64))
                    .filter(|&p| !inside(p) || drawn.iter().any(|&q| dist(p, q) < 0.06 * px))
                    .count()
            };
            let mut best: Option<(usize, ([P; 4], P))> = None;
            for slot in 0..BEND_SLOTS {
                let cand = make(slot);
                let c = crowding(&cand.0);
                if best.as_ref().is_none_or(|(b, _)| c < *b) {
                    best = Some((c, cand));
                }
                if c <= 2 {
                    break;
                }
            }
            best.map_or_else(|| make(0), |(_, c)| c)
        };
        drawn.extend((0..=24).map(|k| cubic(curve, k as f64 / 24.0)));
        // Shorten the drawn curve at the tip so the stroke ends under the head.
        let tip = curve[3];
        let base = sub(tip, mul(tip_dir, head));
        let path = format!(
            "M{} {}C{} {} {} {} {} {}",
            n(curve[0].0),
            n(curve[0].1),
            n(curve[1].0),
            n(curve[1].1),
            n(curve[2].0),
            n(curve[2].1),
            n(base.0),
            n(base.1)
        );
        let normal = (-tip_dir.1, tip_dir.0);
        let h1 = add(base, mul(normal, head * 0.45));
        let h2 = sub(base, mul(normal, head * 0.45));
        let head_d = format!(
            "M{} {}L{} {}L{} {}Z",
            n(tip.0),
            n(tip.1),
            n(h1.0),
            n(h1.1),
            n(h2.0),
            n(h2.1)
        );
        let steps = if a.last > a.first {
            format!("goals {}\u{2013}{}", a.first, a.last)
        } else {
            format!("goal {}", a.first)
        };
        let _ = writeln!(
            out,
            "<g><title>{steps}: ({}, {}) \u{2192} ({}, {})</title>\n\
             <path d=\"{path}\" stroke=\"#ffffff\" stroke-width=\"{}\" stroke-opacity=\"0.85\"/>\n\
             <path d=\"{path}\" stroke=\"{color}\" stroke-width=\"{}\"/>\n\
             <path d=\"{head_d}\" fill=\"{color}\" stroke=\"#ffffff\" stroke-width=\"0.8\" stroke-linejoin=\"round\"/>\n</g>",
            a.from[0],
            a.from[1],
            a.to[0],
            a.to[1],
            n(stroke + 2.5),
            n(stroke)
        );
        let label = if a.last > a.first {
            format!("{}\u{2013}{}", a.first, a.last)
        } else {
            a.first.to_string()
        };
        let cands: Vec<P> = if a.from == a.to {
            // Just outside the loop's apex (the label would hide a small
            // loop), else along it.
            let out_dir = loop_out.last().copied().unwrap_or((1.0, 0.0));
            let apex = cubic(curve, 0.5);
            let half_w = label_half_width(&label, label_font, label_r);
            let reach = half_w * out_dir.0.abs() + label_r * out_dir.1.abs() + 3.0;
            [reach, reach + label_r, reach + 2.0 * label_r]
                .iter()
                .map(|&d| add(apex, mul(out_dir, d)))
                .chain([0.35, 0.65].iter().map(|&t| cubic(curve, t)))
                .collect()
        } else {
            [0.5, 0.4, 0.6, 0.3, 0.7, 0.22, 0.78]
                .iter()
                .map(|&t| cubic(curve, t))
                .collect()
        };
        labels.push((cands, label, color));
    }
    out.push_str("</g>\n");

    // Labels: the first candidate point clear of the labels already placed,
    // else the one farthest from them.
    let mut placed: Vec<(P, f64)> = Vec::new();
    out.push_str("<g>\n");
    for (cands, label, color) in &labels {
        let half_w = label_half_width(label, label_font, label_r);
        let clearance = |p: P| {
            placed
                .iter()
                .map(|&(q, w)| dist(p, q) - (w + half_w).max(2.0 * label_r))
                .fold(f64::INFINITY, f64::min)
        };
        let p = cands
            .iter()
            .copied()
            .find(|&p| clearance(p) >= 1.0)
            .unwrap_or_else(|| {
                cands
                    .iter()
                    .copied()
                    .max_by(|a, b| clearance(*a).total_cmp(&clearance(*b)))
                    .unwrap_or((0.0, 0.0))
            });
        placed.push((p, half_w));
        let _ = writeln!(
            out,
            "<rect x=\"{}\" y=\"{}\" width=\"{}\" height=\"{}\" rx=\"{}\" fill=\"#ffffff\" fill-opacity=\"0.92\" stroke=\"{color}\" stroke-width=\"1.3\"/>",
            n(p.0 - half_w),
            n(p.1 - label_r),
            n(2.0 * half_w),
            n(2.0 * label_r),
            n(label_r)
        );
        let _ = writeln!(
            out,
            "<text class=\"step\" x=\"{}\" y=\"{}\" text-anchor=\"middle\" font-size=\"{}\" font-weight=\"bold\" fill=\"#222\">{}</text>",
            n(p.0),
            n(p.1 + label_font * 0.36),
            n(label_font),
            escape(label)
        );
    }
    out.push_str("</g>\n");

    // Legend: cell states, start, order.
    let mut lx = ml;
    let ly = legend_y;
    for (code, label) in [
        (5u8, "unlit"),
        (1, "fire 1"),
        (2, "fire 2"),
        (3, "fire 3"),
        (4, "fire 4"),
        (6, "extinguished"),
        (7, "obstacle"),
        (8, "water"),
    ] {
        let _ = writeln!(
            out,
            "<rect x=\"{}\" y=\"{}\" width=\"14\" height=\"14\" fill=\"{}\" stroke=\"#777\" stroke-width=\"0.5\"/>",
            n(lx),
            n(ly - 11.0),
            state_fill(code)
        );
        text(&mut out, lx + 19.0, ly, "start", 11.0, "", label);
        lx += 30.0 + 7.0 * label.chars().count() as f64;
    }
    let ly2 = ly + 26.0;
    let mut lx = ml;
    let _ = writeln!(
        out,
        "<rect x=\"{}\" y=\"{}\" width=\"14\" height=\"14\" fill=\"none\" stroke=\"#0d47a1\" stroke-width=\"2\"/>",
        n(lx),
        n(ly2 - 11.0)
    );
    text(&mut out, lx + 19.0, ly2, "start", 11.0, "", "S: start cell");
    lx += 110.0;
    let steps = 6;
    for k in 0..steps {
        let _ = writeln!(
            out,
            "<rect x=\"{}\" y=\"{}\" width=\"12\" height=\"8\" fill=\"{}\"/>",
            n(lx + 12.0 * k as f64),
            n(ly2 - 8.0),
            ramp(0.82 * k as f64 / (steps - 1) as f64)
        );
    }
    text(
        &mut out,
        lx + 12.0 * steps as f64 + 6.0,
        ly2,
        "start",
        11.0,
        "",
        &format!(
            "arrow colour: goal 1 \u{2192} goal {}",
            arrows.last().map_or(0, |a| a.last)
        ),
    );
    out.push_str("</svg>\n");
    out
}

// ---------------------------------------------------------------------------
// Files and the report's section
// ---------------------------------------------------------------------------

/// One written figure: its path relative to the report's directory and its
/// alt text.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Figure {
    pub link: String,
    pub alt: String,
}

/// Writes `bytes` to `path` through a temporary file in the same directory
/// and a rename, so readers never see a half-written file.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let name = path
        .file_name()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "out".to_owned());
    let tmp = path.with_file_name(format!(".{name}.tmp{}", std::process::id()));
    std::fs::write(&tmp, bytes).map_err(|e| Error::io(&tmp, e))?;
    std::fs::rename(&tmp, path).map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        Error::io(path, e)
    })
}

/// A scenario name as a file-name stem.
fn file_stem(name: &str) -> String {
    let s: String = name
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' || c == '_' || c == '.' {
                c
            } else {
                '_'
            }
        })
        .collect();
    if s.is_empty() || s.starts_with('.') {
        format!("_{s}")
    } else {
        s
    }
}

/// Text for Markdown alt text: no brackets, no newlines.
fn alt_text(s: &str) -> String {
    s.chars()
        .map(|c| match c {
            '[' | ']' | '\n' | '\r' => ' ',
            c => c,
        })
        .collect()
}

/// The run whose plan is drawn: the best `fsh` run (shortest greedy mission
/// time; ties: earliest to reach it, then lowest seed), else the best run.
pub fn best_run<'a>(runs: &[&'a RunResult]) -> Option<&'a RunResult> {
    let better = |a: &&'a RunResult, b: &&'a RunResult| {
        let key = |r: &RunResult| {
            (
                r.mission_time
                    .filter(|t| t.is_finite())
                    .unwrap_or(f64::INFINITY),
                r.seconds_to_best.unwrap_or(f64::INFINITY),
                r.seed as f64,
            )
        };
        let (ka, kb) = (key(a), key(b));
        ka.0.total_cmp(&kb.0)
            .then(ka.1.total_cmp(&kb.1))
            .then(ka.2.total_cmp(&kb.2))
    };
    runs.iter()
        .copied()
        .filter(|r| r.method == "fsh")
        .min_by(better)
        .or_else(|| runs.iter().copied().min_by(better))
}

/// Title of a plan figure.
pub fn plan_title(r: &RunResult) -> String {
    format!(
        "{}: greedy plan of {} seed {} \u{b7} {} (optimum {})",
        r.scenario,
        r.method,
        r.seed,
        r.mission_time
            .map_or("fires not extinguished".to_owned(), |t| format!(
                "mission {t:.2} s"
            )),
        fmt_secs(r.optimal_mission_time)
    )
}

/// Scenario names in order of first appearance.
fn scenario_names(results: &[RunResult]) -> Vec<&str> {
    let mut names: Vec<&str> = Vec::new();
    for r in results {
        if !names.contains(&r.scenario.as_str()) {
            names.push(&r.scenario);
        }
    }
    names
}

/// Writes `<dir of report>/figures/<scenario>-curve.svg` for every scenario
/// of `results`, and `<scenario>-plan.svg` for those found in `scenarios`
/// (by name). Returns the figures written, in report order.
pub fn write_figures(
    report: &Path,
    results: &[RunResult],
    scenarios: &[Scenario],
) -> Result<Vec<Figure>> {
    let base = report.parent().unwrap_or_else(|| Path::new(""));
    let dir = base.join("figures");
    std::fs::create_dir_all(&dir).map_err(|e| Error::io(&dir, e))?;
    let mut figs = Vec::new();
    for name in scenario_names(results) {
        let runs: Vec<&RunResult> = results.iter().filter(|r| r.scenario == name).collect();
        let stem = file_stem(name);
        let file = format!("{stem}-curve.svg");
        write_atomic(&dir.join(&file), learning_curve_svg(name, &runs).as_bytes())?;
        figs.push(Figure {
            link: format!("figures/{file}"),
            alt: alt_text(&format!("{name} learning curves")),
        });
        let (Some(best), Some(sc)) = (best_run(&runs), scenarios.iter().find(|s| s.name == name))
        else {
            if best_run(&runs).is_some() {
                eprintln!("figures: no scenario file for {name}; no plan figure");
            }
            continue;
        };
        let file = format!("{stem}-plan.svg");
        write_atomic(
            &dir.join(&file),
            plan_svg(sc, &best.greedy_plan, &plan_title(best)).as_bytes(),
        )?;
        figs.push(Figure {
            link: format!("figures/{file}"),
            alt: alt_text(&format!("{name} plan ({} seed {})", best.method, best.seed)),
        });
    }
    Ok(figs)
}

/// The report's "Figures" section (empty for no figures).
pub fn markdown_section(figs: &[Figure]) -> String {
    if figs.is_empty() {
        return String::new();
    }
    let mut s = String::from(
        "## Figures\n\nPer scenario: the learning curves of all its runs (greedy mission time against \
training seconds, one line per method and seed) and the greedy plan of its best `fsh` run \
(else of its best run) on the initial map.\n\n",
    );
    for f in figs {
        let _ = writeln!(s, "![{}]({})\n", f.alt, f.link);
    }
    s
}

/// `text` with its `## Figures` section (up to the next `## ` heading)
/// replaced by `section`, or `section` appended.
pub fn replace_section(text: &str, section: &str) -> String {
    let lines: Vec<&str> = text.split_inclusive('\n').collect();
    let start = lines.iter().position(|l| l.trim_end() == "## Figures");
    match start {
        Some(a) => {
            let b = lines[a + 1..]
                .iter()
                .position(|l| l.starts_with("## "))
                .map_or(lines.len(), |k| a + 1 + k);
            let mut s: String = lines[..a].concat();
            s.push_str(section);
            if b < lines.len() && !section.is_empty() && !section.ends_with("\n\n") {
                s.push('\n');
            }
            s.push_str(&lines[b..].concat());
            s
        }
        None if section.is_empty() => text.to_owned(),
        None => {
            let mut s = text.to_owned();
            if !s.is_empty() && !s.ends_with("\n\n") {
                s.push_str(if s.ends_with('\n') { "\n" } else { "\n\n" });
            }
            s.push_str(section);
            s
        }
    }
}

/// The `result.json`s under the given directories: `DIR/result.json` and
/// `DIR/*/result.json`, sorted by path. Unreadable ones are reported and
/// skipped.
pub fn load_results(dirs: &[PathBuf]) -> Result<Vec<RunResult>> {
    let mut files: Vec<PathBuf> = Vec::new();
    for dir in dirs {
        let own = dir.join("result.json");
        if own.is_file() {
            files.push(own);
        }
        let entries = std::fs::read_dir(dir).map_err(|e| Error::io(dir, e))?;
        let mut sub: Vec<PathBuf> = entries
            .filter_map(|e| e.ok())
            .map(|e| e.path().join("result.json"))
            .filter(|p| p.is_file())
            .collect();
        sub.sort();
        files.extend(sub);
    }
    let mut out = Vec::new();
    for f in files {
        let parsed = std::fs::read_to_string(&f)
            .map_err(|e| e.to_string())
            .and_then(|s| serde_json::from_str::<RunResult>(&s).map_err(|e| e.to_string()));
        match parsed {
            Ok(r) => out.push(r),
            Err(e) => eprintln!("figures: skipping {}: {e}", f.display()),
        }
    }
    Ok(out)
}

/// The scenario named `name`: `dir/<name>.toml`, else any `dir/*.toml`
/// whose `name` matches.
pub fn find_scenario(dir: &Path, name: &str) -> Option<Scenario> {
    let direct = dir.join(format!("{}.toml", file_stem(name)));
    if let Ok(s) = shieldc::spec::load_scenario(&direct) {
        if s.name == name {
            return Some(s);
        }
    }
    let mut paths: Vec<PathBuf> = std::fs::read_dir(dir)
        .ok()?
        .filter_map(|e| e.ok())
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|x| x == "toml"))
        .collect();
    paths.sort();
    paths
        .iter()
        .filter_map(|p| shieldc::spec::load_scenario(p).ok())
        .find(|s| s.name == name)
}

/// `forshield figures`: figures for the runs already in `runs` directories,
/// next to `report`; the report's Figures section is updated when the report
/// exists (otherwise the section is returned for the caller to show).
/// Returns the figures and whether the report was updated.
pub fn regenerate(
    runs: &[PathBuf],
    report: &Path,
    scenarios_dir: &Path,
) -> Result<(Vec<Figure>, bool)> {
    let results = load_results(runs)?;
    if results.is_empty() {
        return Err(Error::Input(format!(
            "no result.json under {}",
            runs.iter()
                .map(|p| p.display().to_string())
                .collect::<Vec<_>>()
                .join(", ")
        )));
    }
    let scenarios: Vec<Scenario> = scenario_names(&results)
        .into_iter()
        .filter_map(|name| find_scenario(scenarios_dir, name))
        .collect();
    let figs = write_figures(report, &results, &scenarios)?;
    if report.is_file() {
        let text = std::fs::read_to_string(report).map_err(|e| Error::io(report, e))?;
        let new = replace_section(&text, &markdown_section(&figs));
        if new != text {
            write_atomic(report, new.as_bytes())?;
        }
        Ok((figs, true))
    } else {
        Ok((figs, false))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::safety::Method;
    use crate::train::{Config, CurvePoint, Hyper};

    fn scenario1() -> Scenario {
        let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/scenario1.toml");
        shieldc::spec::load_scenario(&p).expect("scenario1 loads")
    }

    fn run(method: &str, seed: u64, greedy: &[Option<f64>]) -> RunResult {
        let curve = greedy
            .iter()
            .enumerate()
            .map(|(k, &g)| CurvePoint {
                seconds: k as f64 * 1.5,
                updates: 25 * k as u64,
                episodes: 10 * k as u64,
                mean_return: -1.0,
                mean_mission_time: Some(900.0 - 60.0 * k as f64),
                greedy_mission_time: g,
            })
            .collect();
        RunResult {
            scenario: "scenario1".into(),
            method: method.into(),
            seed,
            config: Config::Default,
            mission_time: greedy.last().copied().flatten(),
            optimal_mission_time: Some(214.0),
            gap: None,
            training_seconds: greedy.len() as f64 * 1.5,
            seconds_to_best: None,
            verification_seconds: 0.0,
            total_verifications: 0,
            unsafe_verifications: 0,
            unsafe_trajectories: 0,
            executed_goals: 0,
            rejected_proposals: 0,
            mask_queries: 0,
            trajectory_seconds: 0.0,
            tube_computations: 0,
            tube_seconds: 0.0,
            peri_cache: false,
            greedy_unsafe_goals: 0,
            post_rounds: 0,
            post_cached_pairs: 0,
            post_seconds_to_clean: None,
            episodes: 0,
            updates: 0,
            greedy_plan: vec![[0, 3], [0, 1], [3, 0], [0, 1], [0, 3], [0, 1], [3, 0]],
            greedy_unsafe_trajectories: 0,
            table_hash: String::new(),
            hyper: Hyper::for_config(Config::Default, Method::Fsh),
            curve,
        }
    }

    fn well_formed(svg: &str) {
        assert!(svg.starts_with("<svg"), "{}", &svg[..svg.len().min(80)]);
        assert!(svg.ends_with("</svg>\n") || svg.ends_with("</svg>"));
        assert_eq!(svg.matches("<svg").count(), 1);
        let opens = svg.matches("<g>").count() + svg.matches("<g ").count();
        assert_eq!(opens, svg.matches("</g>").count(), "balanced <g>");
        assert_eq!(
            svg.matches("<text").count(),
            svg.matches("</text>").count(),
            "balanced <text>"
        );
        assert!(!svg.contains("NaN") && !svg.contains("inf"));
        // No element repeats an attribute (XML forbids it).
        for tag in svg.split('<').skip(1) {
            let tag = &tag[..tag.find('>').unwrap_or(tag.len())];
            let mut names: Vec<&str> = Vec::new();
            let mut rest = tag;
            while let Some(eq) = rest.find("=\"") {
                let name = rest[..eq].rsplit(' ').next().unwrap_or("");
                assert!(!names.contains(&name), "attribute {name} twice in <{tag}>");
                names.push(name);
                let after = &rest[eq + 2..];
                rest = &after[after.find('"').map_or(after.len(), |k| k + 1)..];
            }
        }
    }

    fn step_labels(svg: &str) -> Vec<String> {
        svg.split("<text class=\"step\"")
            .skip(1)
            .map(|s| {
                let a = s.find('>').unwrap() + 1;
                let b = s.find("</text>").unwrap();
                s[a..b].to_owned()
            })
            .collect()
    }

    #[test]
    fn learning_curve_is_svg() {
        let a = run(
            "fsh",
            0,
            &[None, Some(400.0), None, Some(250.0), Some(214.0)],
        );
        let b = run("line", 1, &[None, None, None]);
        let c = run("fsh", 1, &[]);
        let svg = learning_curve_svg("scenario1", &[&a, &b, &c]);
        well_formed(&svg);
        assert!(svg.contains("optimum 214.00 s"));
        assert!(svg.contains("line seed 1: not extinguished"));
        assert!(svg.contains("clamped")); // the means start at 900 s > 3 x 214 s
                                          // A gap: the greedy path of run a restarts after the null.
        assert!(svg.matches("stroke-width=\"2.4\"/>").count() >= 1);
        well_formed(&learning_curve_svg("empty", &[]));
    }

    #[test]
    fn plan_is_svg_with_one_label_per_step() {
        let sc = scenario1();
        let plan = run("fsh", 0, &[]).greedy_plan;
        let svg = plan_svg(&sc, &plan, "scenario1 <plan> & more");
        well_formed(&svg);
        assert!(svg.contains("scenario1 &lt;plan&gt; &amp; more"));
        let labels = step_labels(&svg);
        let want: Vec<String> = (1..=plan.len()).map(|k| k.to_string()).collect();
        assert_eq!(labels, want);
        // Every cell of the map is drawn.
        assert!(svg.matches("<rect").count() >= (sc.rows * sc.cols) as usize);
    }

    #[test]
    fn plan_collapses_stays_and_caps_arrows() {
        let sc = scenario1();
        let mut plan = vec![[2u32, 0u32]; 150];
        plan.insert(1, [2, 1]);
        plan.insert(2, [2, 0]);
        let svg = plan_svg(&sc, &plan, "stays");
        well_formed(&svg);
        // 1: to (2,0); 2: to (2,1); 3: back; 4..=152: stays, one loop.
        let labels = step_labels(&svg);
        assert_eq!(labels, vec!["1", "2", "3", "4\u{2013}152"]);
        let zigzag: Vec<[u32; 2]> = (0..200)
            .map(|k| if k % 2 == 0 { [0, 3] } else { [3, 0] })
            .collect();
        let svg = plan_svg(&sc, &zigzag, "zigzag");
        well_formed(&svg);
        assert_eq!(step_labels(&svg).len(), MAX_ARROWS);
        assert!(svg.contains("only goals 1\u{2013}60 of 200 are drawn"));
        well_formed(&plan_svg(&sc, &[], "empty"));
    }

    #[test]
    fn best_run_prefers_fsh() {
        let a = run("line", 0, &[Some(214.0)]);
        let b = run("fsh", 0, &[Some(300.0)]);
        let c = run("fsh", 1, &[Some(250.0)]);
        assert_eq!(best_run(&[&a, &b, &c]).map(|r| r.seed), Some(1));
        let d = run("sim", 2, &[None]);
        assert_eq!(best_run(&[&d, &a]).map(|r| r.method.as_str()), Some("line"));
        assert!(best_run(&[]).is_none());
    }

    #[test]
    fn figures_section_is_replaced_in_place() {
        let figs = vec![Figure {
            link: "figures/s-curve.svg".into(),
            alt: "s learning curves".into(),
        }];
        let sec = markdown_section(&figs);
        assert!(sec.contains("![s learning curves](figures/s-curve.svg)"));
        let once = replace_section("# R\n\ntext\n", &sec);
        assert!(once.starts_with("# R\n\ntext\n\n## Figures"));
        assert_eq!(replace_section(&once, &sec), once);
        let mid = "# R\n\n## Figures\n\nold\n\n## Later\n\nx\n";
        let new = replace_section(mid, &sec);
        assert!(!new.contains("old"));
        assert!(new.contains("## Later\n\nx\n"));
        assert_eq!(new.matches("## Figures").count(), 1);
    }
}
