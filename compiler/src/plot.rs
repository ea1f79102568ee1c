//! `shieldc plot`: hand-written SVG pictures of one flight (tube and
//! footprint) and of a scenario (which goals are safe from where).
//!
//! Why hand-written: the pictures are simple (rectangles, lines, text), a
//! plotting crate would be the largest dependency of the compiler, and plain
//! SVG text is deterministic and diffable. All text is XML-escaped; sizes
//! are kept small by drawing the map once (`<defs>` + `<use>`) and the many
//! small markers as a few long `<path>`s.
//!
//! Coordinates (`flight.rs`): tube positions are metres relative to the
//! start cell's centre, x along the columns, y along the rows; row 0 is at
//! the top, so y grows downward on screen, exactly like SVG's own y.

use crate::archive::{self, ArchivedBox};
use crate::bench;
use crate::spec::Scenario;
use forshield_runtime::env::CellState;
use forshield_runtime::table::{FlightView, Geometry};
use forshield_runtime::{Obs, Phase, Scratch, Shield, Table, Tank};
use std::fmt::Write as _;

// ---------------------------------------------------------------------------
// Small helpers
// ---------------------------------------------------------------------------

/// XML-escapes text and attribute values.
pub fn escape(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for ch in s.chars() {
        match ch {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&#39;"),
            c if (c as u32) < 0x20 && c != '\n' && c != '\t' => out.push(' '),
            c => out.push(c),
        }
    }
    out
}

/// A coordinate with one decimal, without a trailing `.0`.
pub fn n(v: f64) -> String {
    let v = if v.is_finite() { v } else { 0.0 };
    let s = format!("{:.1}", v);
    let s = s.strip_suffix(".0").unwrap_or(&s).to_owned();
    if s == "-0" {
        "0".to_owned()
    } else {
        s
    }
}

/// Seconds or metres for labels: up to 3 significant decimals.
pub fn num(v: f64) -> String {
    if !v.is_finite() {
        return format!("{v}");
    }
    let s = if v.abs() >= 100.0 {
        format!("{v:.0}")
    } else if v.abs() >= 10.0 {
        format!("{v:.1}")
    } else if v.abs() >= 1.0 {
        format!("{v:.2}")
    } else {
        format!("{v:.3}")
    };
    if s.contains('.') {
        s.trim_end_matches('0').trim_end_matches('.').to_owned()
    } else {
        s
    }
}

pub fn svg_open(out: &mut String, w: f64, h: f64) {
    let _ = write!(
        out,
        "<svg xmlns=\"http://www.w3.org/2000/svg\" xmlns:xlink=\"http://www.w3.org/1999/xlink\" \
         width=\"{w}\" height=\"{h}\" viewBox=\"0 0 {w} {h}\" \
         font-family=\"DejaVu Sans, Helvetica, Arial, sans-serif\" font-size=\"12\">\n\
         <rect width=\"{w}\" height=\"{h}\" fill=\"#ffffff\"/>\n",
        w = n(w),
        h = n(h)
    );
}

pub fn text(out: &mut String, x: f64, y: f64, anchor: &str, size: f64, extra: &str, s: &str) {
    let _ = writeln!(
        out,
        "<text x=\"{}\" y=\"{}\" text-anchor=\"{anchor}\" font-size=\"{}\"{extra}>{}</text>",
        n(x),
        n(y),
        n(size),
        escape(s)
    );
}

/// A perceptually ordered ramp (viridis-like), `u` in `[0, 1]`.
pub fn ramp(u: f64) -> String {
    const STOPS: [(f64, [f64; 3]); 5] = [
        (0.00, [68.0, 1.0, 84.0]),
        (0.25, [59.0, 82.0, 139.0]),
        (0.50, [33.0, 145.0, 140.0]),
        (0.75, [94.0, 201.0, 98.0]),
        (1.00, [253.0, 231.0, 37.0]),
    ];
    let u = if u.is_finite() {
        u.clamp(0.0, 1.0)
    } else {
        0.0
    };
    let mut k = 0;
    while k + 2 < STOPS.len() && u > STOPS[k + 1].0 {
        k += 1;
    }
    let (a, ca) = STOPS[k];
    let (b, cb) = STOPS[k + 1];
    let f = ((u - a) / (b - a)).clamp(0.0, 1.0);
    let c: Vec<u8> = (0..3)
        .map(|i| (ca[i] + f * (cb[i] - ca[i])).round() as u8)
        .collect();
    format!("#{:02x}{:02x}{:02x}", c[0], c[1], c[2])
}

/// About `target` round tick values covering `[lo, hi]`.
pub fn ticks(lo: f64, hi: f64, target: usize) -> Vec<f64> {
    if !(lo.is_finite() && hi.is_finite()) || hi <= lo {
        return vec![lo];
    }
    let raw = (hi - lo) / target.max(1) as f64;
    let mag = 10f64.powf(raw.log10().floor());
    let step = [1.0, 2.0, 2.5, 5.0, 10.0]
        .iter()
        .map(|m| m * mag)
        .find(|s| *s >= raw)
        .unwrap_or(10.0 * mag);
    let first = (lo / step).ceil() as i64;
    let last = (hi / step + 1e-9).floor() as i64;
    (first..=last).map(|k| k as f64 * step).collect()
}

/// Fill colour of a cell state on maps.
pub fn state_fill(code: u8) -> &'static str {
    match CellState::from_code(code) {
        Some(CellState::Fire1) => "#ffe082",
        Some(CellState::Fire2) => "#ffb74d",
        Some(CellState::Fire3) => "#f4511e",
        Some(CellState::Fire4) => "#b71c1c",
        Some(CellState::Unlit) => "#f5f2e9",
        Some(CellState::Extinguished) => "#bdbdbd",
        Some(CellState::Obstacle) => "#263238",
        Some(CellState::Water) => "#3f88d8",
        None => "#ff00ff",
    }
}

// ---------------------------------------------------------------------------
// One flight
// ---------------------------------------------------------------------------

/// The tube boxes of flight `index` from the table's archive. The archive's
/// raw size is bounded by the table's own counts (one box per window), so a
/// hostile archive cannot make this allocate without bound.
pub fn archived_boxes(table: &Table<'_>, index: usize) -> Result<Vec<ArchivedBox>, String> {
    let mut all = archive::decode_table(table).map_err(|e| e.to_string())?;
    all.get_mut(index)
        .map(std::mem::take)
        .ok_or_else(|| "flight index out of range".to_owned())
}

/// [`flight_svg`] for displacement `d` of a table, with the boxes from its
/// archive (what `shieldc plot TABLE --flight DR,DC` draws).
pub fn flight_svg_of(table: &Table<'_>, d: (i32, i32)) -> Result<String, String> {
    let index = table.index_of(d.0, d.1).ok_or_else(|| {
        format!(
            "displacement ({}, {}) is not in the table (|dr| < {}, |dc| < {})",
            d.0,
            d.1,
            table.rows(),
            table.cols()
        )
    })?;
    let flight = table.flight_at(index).ok_or("flight index out of range")?;
    let boxes = archived_boxes(table, index)?;
    Ok(flight_svg(&table.geometry(), flight, &boxes))
}

/// Top view of one flight (grid around it, footprint cells shaded by the
/// time they are first overlapped, the tube's x/y boxes, the reference path)
/// and, below it, the tube's x/y/z half-widths against time.
pub fn flight_svg(geom: &Geometry, flight: FlightView<'_>, boxes: &[ArchivedBox]) -> String {
    let l = if geom.cell_size.is_finite() && geom.cell_size > 0.0 {
        geom.cell_size
    } else {
        1.0
    };
    let (dr, dc) = flight.d();
    let t_end = flight.t_end();
    let status = flight.status();

    // Per union cell: first and last time overlapped.
    let union: Vec<(i32, i32)> = flight.union_cells().iter().collect();
    let mut first = vec![f64::INFINITY; union.len()];
    let mut last = vec![f64::NEG_INFINITY; union.len()];
    for w in flight.windows() {
        for c in w.cells().iter() {
            if let Ok(k) = union.binary_search(&c) {
                first[k] = first[k].min(w.t0());
                last[k] = last[k].max(w.t1());
            }
        }
    }

    // Cell range shown: the footprint, start and goal, one cell of margin.
    let (mut r0, mut r1, mut c0, mut c1) = (dr.min(0), dr.max(0), dc.min(0), dc.max(0));
    for &(r, c) in &union {
        r0 = r0.min(r);
        r1 = r1.max(r);
        c0 = c0.min(c);
        c1 = c1.max(c);
    }
    let (r0, r1, c0, c1) = (r0 - 1, r1 + 1, c0 - 1, c1 + 1);
    let (nr, nc) = ((r1 - r0 + 1) as f64, (c1 - c0 + 1) as f64);
    let px = (600.0 / nc).min(440.0 / nr).clamp(6.0, 90.0); // pixels per cell
    let s = px / l; // pixels per metre

    let (ml, mt) = (70.0, 72.0); // left / top margin of the map panel
    let map_w = nc * px;
    let map_h = nr * px;
    let legend_w = 120.0;
    let width = (ml + map_w + 20.0 + legend_w).max(640.0);
    let plot_top = mt + map_h + 60.0;
    let plot_h = 200.0;
    let height = plot_top + plot_h + 60.0;

    // Metres (relative to the start centre) to screen.
    let x_m0 = (c0 as f64 - 0.5) * l;
    let y_m0 = (r0 as f64 - 0.5) * l;
    let sx = |x: f64| ml + (x - x_m0) * s;
    let sy = |y: f64| mt + (y - y_m0) * s;

    let mut out = String::with_capacity(16 * 1024);
    svg_open(&mut out, width, height);
    let verdict = if status.is_verified() {
        "verified".to_owned()
    } else {
        format!("UNVERIFIED ({})", status.name())
    };
    text(
        &mut out,
        ml,
        22.0,
        "start",
        15.0,
        " font-weight=\"bold\"",
        &format!(
            "flight d = ({dr}, {dc})  \u{b7}  T(d) = {:.2} s  \u{b7}  t* = {:.2} s  \u{b7}  {verdict}",
            flight.duration(),
            t_end
        ),
    );
    text(
        &mut out,
        ml,
        40.0,
        "start",
        11.0,
        " fill=\"#555\"",
        &format!(
            "top view; cell {} m, disc radius {} m; {} footprint windows over {} cells,",
            num(l),
            num(geom.radius),
            flight.window_count(),
            union.len()
        ),
    );
    text(
        &mut out,
        ml,
        54.0,
        "start",
        11.0,
        " fill=\"#555\"",
        "each cell coloured by the first time the drone's disc may overlap it",
    );

    // Grid cells.
    out.push_str("<g fill=\"#fafafa\" stroke=\"#d0d0d0\" stroke-width=\"1\">\n");
    for r in r0..=r1 {
        for c in c0..=c1 {
            let _ = writeln!(
                out,
                "<rect x=\"{}\" y=\"{}\" width=\"{}\" height=\"{}\"/>",
                n(ml + (c - c0) as f64 * px),
                n(mt + (r - r0) as f64 * px),
                n(px),
                n(px)
            );
        }
    }
    out.push_str("</g>\n");

    // Footprint cells, shaded by first-overlap time.
    let t_scale = if t_end > 0.0 { t_end } else { 1.0 };
    out.push_str("<g stroke=\"#ffffff\" stroke-width=\"0.5\" fill-opacity=\"0.8\">\n");
    for (k, &(r, c)) in union.iter().enumerate() {
        let (t_a, t_b) = if first[k].is_finite() {
            (first[k], last[k])
        } else {
            (0.0, 0.0)
        };
        let _ = writeln!(
            out,
            "<rect class=\"fp\" x=\"{}\" y=\"{}\" width=\"{}\" height=\"{}\" fill=\"{}\"><title>cell ({r}, {c}): {} s to {} s</title></rect>",
            n(ml + (c - c0) as f64 * px),
            n(mt + (r - r0) as f64 * px),
            n(px),
            n(px),
            ramp(t_a / t_scale),
            num(t_a),
            num(t_b)
        );
    }
    out.push_str("</g>\n");

    // Start and goal cells.
    let cell_outline = |out: &mut String, r: i32, c: i32, color: &str, dash: &str| {
        let _ = writeln!(
            out,
            "<rect x=\"{}\" y=\"{}\" width=\"{}\" height=\"{}\" fill=\"none\" stroke=\"{color}\" stroke-width=\"3\"{dash}/>",
            n(ml + (c - c0) as f64 * px + 1.5),
            n(mt + (r - r0) as f64 * px + 1.5),
            n(px - 3.0),
            n(px - 3.0)
        );
    };
    cell_outline(&mut out, 0, 0, "#1565c0", "");
    cell_outline(&mut out, dr, dc, "#c62828", " stroke-dasharray=\"6 3\"");
    let label_size = (px * 0.3).clamp(9.0, 16.0);
    for (r, c, t, color) in [(0, 0, "S", "#1565c0"), (dr, dc, "G", "#c62828")] {
        if (r, c) == (0, 0) && t == "G" && (dr, dc) == (0, 0) {
            continue;
        }
        text(
            &mut out,
            ml + (c - c0) as f64 * px + 5.0,
            mt + (r - r0) as f64 * px + 4.0 + label_size,
            "start",
            label_size,
            &format!(" font-weight=\"bold\" fill=\"{color}\""),
            t,
        );
    }

    // Reference path: the straight segment from the start centre to the goal centre.
    let _ = writeln!(
        out,
        "<line x1=\"{}\" y1=\"{}\" x2=\"{}\" y2=\"{}\" stroke=\"#111\" stroke-width=\"1.2\" stroke-dasharray=\"5 4\"/>",
        n(sx(0.0)),
        n(sy(0.0)),
        n(sx(dc as f64 * l)),
        n(sy(dr as f64 * l))
    );
    for (x, y) in [(0.0, 0.0), (dc as f64 * l, dr as f64 * l)] {
        let _ = writeln!(
            out,
            "<circle cx=\"{}\" cy=\"{}\" r=\"3\" fill=\"#111\"/>",
            n(sx(x)),
            n(sy(y))
        );
    }

    // Tube boxes (x/y projection), at least half a pixel wide to stay visible.
    out.push_str("<g fill=\"#d81b60\" fill-opacity=\"0.15\" stroke=\"#d81b60\" stroke-opacity=\"0.7\" stroke-width=\"0.6\">\n");
    for b in boxes {
        let (x0, x1, y0, y1) = (b.lo[0], b.hi[0], b.lo[1], b.hi[1]);
        if !(x0.is_finite() && x1.is_finite() && y0.is_finite() && y1.is_finite()) {
            continue;
        }
        let w = ((x1 - x0) * s).max(0.5);
        let h = ((y1 - y0) * s).max(0.5);
        let _ = writeln!(
            out,
            "<rect x=\"{}\" y=\"{}\" width=\"{}\" height=\"{}\"/>",
            n(sx((x0 + x1) / 2.0) - w / 2.0),
            n(sy((y0 + y1) / 2.0) - h / 2.0),
            n(w),
            n(h)
        );
    }
    out.push_str("</g>\n");

    // Axes of the map (metres from the start cell's centre).
    let _ = writeln!(
        out,
        "<rect x=\"{}\" y=\"{}\" width=\"{}\" height=\"{}\" fill=\"none\" stroke=\"#555\" stroke-width=\"1\"/>",
        n(ml),
        n(mt),
        n(map_w),
        n(map_h)
    );
    let x_m1 = x_m0 + nc * l;
    let y_m1 = y_m0 + nr * l;
    out.push_str("<g fill=\"#333\">\n");
    for v in ticks(x_m0, x_m1, ((map_w / 70.0) as usize).max(2)) {
        let x = sx(v);
        let _ = writeln!(
            out,
            "<line x1=\"{0}\" y1=\"{1}\" x2=\"{0}\" y2=\"{2}\" stroke=\"#555\"/>",
            n(x),
            n(mt + map_h),
            n(mt + map_h + 4.0)
        );
        text(&mut out, x, mt + map_h + 16.0, "middle", 10.0, "", &num(v));
    }
    for v in ticks(y_m0, y_m1, ((map_h / 50.0) as usize).max(2)) {
        let y = sy(v);
        let _ = writeln!(
            out,
            "<line x1=\"{0}\" y1=\"{1}\" x2=\"{2}\" y2=\"{1}\" stroke=\"#555\"/>",
            n(ml - 4.0),
            n(y),
            n(ml)
        );
        text(&mut out, ml - 6.0, y + 3.5, "end", 10.0, "", &num(v));
    }
    out.push_str("</g>\n");
    text(
        &mut out,
        ml + map_w / 2.0,
        mt + map_h + 32.0,
        "middle",
        11.0,
        "",
        "x (m) from the start cell's centre, along the columns",
    );
    let _ = writeln!(
        out,
        "<text x=\"{0}\" y=\"{1}\" text-anchor=\"middle\" font-size=\"11\" transform=\"rotate(-90 {0} {1})\">y (m), along the rows (row 0 at the top)</text>",
        n(ml - 44.0),
        n(mt + map_h / 2.0)
    );

    // Legend: time ramp and symbols.
    let lx = ml + map_w + 20.0;
    let ly = mt;
    text(
        &mut out,
        lx,
        ly + 10.0,
        "start",
        11.0,
        " font-weight=\"bold\"",
        "first overlap (s)",
    );
    let steps = 10;
    let bar_h = 140.0;
    for k in 0..steps {
        let _ = writeln!(
            out,
            "<rect x=\"{}\" y=\"{}\" width=\"16\" height=\"{}\" fill=\"{}\"/>",
            n(lx),
            n(ly + 18.0 + k as f64 * bar_h / steps as f64),
            n(bar_h / steps as f64 + 0.5),
            ramp(k as f64 / (steps - 1) as f64)
        );
    }
    text(&mut out, lx + 22.0, ly + 28.0, "start", 10.0, "", "0");
    text(
        &mut out,
        lx + 22.0,
        ly + 18.0 + bar_h,
        "start",
        10.0,
        "",
        &format!("{} (t*)", num(t_end)),
    );
    let sym_y = ly + bar_h + 40.0;
    let _ = writeln!(out, "<rect x=\"{}\" y=\"{}\" width=\"16\" height=\"10\" fill=\"#d81b60\" fill-opacity=\"0.25\" stroke=\"#d81b60\"/>", n(lx), n(sym_y - 9.0));
    text(
        &mut out,
        lx + 22.0,
        sym_y,
        "start",
        10.0,
        "",
        "tube x/y box",
    );
    let _ = writeln!(out, "<line x1=\"{0}\" y1=\"{1}\" x2=\"{2}\" y2=\"{1}\" stroke=\"#111\" stroke-width=\"1.5\" stroke-dasharray=\"5 4\"/>", n(lx), n(sym_y + 14.0), n(lx + 16.0));
    text(
        &mut out,
        lx + 22.0,
        sym_y + 18.0,
        "start",
        10.0,
        "",
        "reference path",
    );
    let _ = writeln!(out, "<rect x=\"{}\" y=\"{}\" width=\"14\" height=\"10\" fill=\"none\" stroke=\"#1565c0\" stroke-width=\"2\"/>", n(lx + 1.0), n(sym_y + 27.0));
    text(
        &mut out,
        lx + 22.0,
        sym_y + 36.0,
        "start",
        10.0,
        "",
        "start cell (S)",
    );
    let _ = writeln!(out, "<rect x=\"{}\" y=\"{}\" width=\"14\" height=\"10\" fill=\"none\" stroke=\"#c62828\" stroke-width=\"2\" stroke-dasharray=\"4 2\"/>", n(lx + 1.0), n(sym_y + 45.0));
    text(
        &mut out,
        lx + 22.0,
        sym_y + 54.0,
        "start",
        10.0,
        "",
        "goal cell (G)",
    );

    half_width_panel(
        &mut out,
        geom,
        &flight,
        boxes,
        ml,
        plot_top,
        width - ml - 150.0,
        plot_h,
    );
    out.push_str("</svg>\n");
    out
}

/// The second panel: x/y/z half-widths of the tube boxes against time.
#[allow(clippy::too_many_arguments)]
fn half_width_panel(
    out: &mut String,
    geom: &Geometry,
    flight: &FlightView<'_>,
    boxes: &[ArchivedBox],
    x: f64,
    y: f64,
    w: f64,
    h: f64,
) {
    text(
        out,
        x,
        y - 14.0,
        "start",
        13.0,
        " font-weight=\"bold\"",
        "tube half-widths vs time",
    );
    let finite: Vec<&ArchivedBox> = boxes
        .iter()
        .filter(|b| {
            b.t0.is_finite()
                && b.t1.is_finite()
                && (0..3).all(|i| b.lo[i].is_finite() && b.hi[i].is_finite())
        })
        .collect();
    let _ = writeln!(
        out,
        "<rect x=\"{}\" y=\"{}\" width=\"{}\" height=\"{}\" fill=\"none\" stroke=\"#555\"/>",
        n(x),
        n(y),
        n(w),
        n(h)
    );
    if finite.is_empty() {
        text(
            out,
            x + w / 2.0,
            y + h / 2.0,
            "middle",
            12.0,
            " fill=\"#777\"",
            "no tube boxes in the archive",
        );
        return;
    }
    let t_max = finite
        .iter()
        .map(|b| b.t1)
        .fold(flight.t_end().max(flight.duration()), f64::max)
        .max(1e-9);
    let hw = |b: &ArchivedBox, i: usize| (b.hi[i] - b.lo[i]) / 2.0;
    let mut v_max = finite
        .iter()
        .map(|b| hw(b, 0).max(hw(b, 1)).max(hw(b, 2)))
        .fold(0.0, f64::max);
    for g in [geom.guard_xy, geom.guard_z] {
        if g.is_finite() && g <= v_max * 3.0 {
            v_max = v_max.max(g);
        }
    }
    let v_max = if v_max > 0.0 { v_max * 1.08 } else { 1.0 };
    let px = |t: f64| x + t / t_max * w;
    let py = |v: f64| y + h - v / v_max * h;

    // Grid lines and ticks.
    out.push_str("<g stroke=\"#e6e6e6\">\n");
    let tt = ticks(0.0, t_max, 8);
    let vt = ticks(0.0, v_max, 5);
    for &t in &tt {
        let _ = writeln!(
            out,
            "<line x1=\"{0}\" y1=\"{1}\" x2=\"{0}\" y2=\"{2}\"/>",
            n(px(t)),
            n(y),
            n(y + h)
        );
    }
    for &v in &vt {
        let _ = writeln!(
            out,
            "<line x1=\"{0}\" y1=\"{1}\" x2=\"{2}\" y2=\"{1}\"/>",
            n(x),
            n(py(v)),
            n(x + w)
        );
    }
    out.push_str("</g>\n");
    for &t in &tt {
        text(out, px(t), y + h + 14.0, "middle", 10.0, "", &num(t));
    }
    for &v in &vt {
        text(out, x - 6.0, py(v) + 3.5, "end", 10.0, "", &num(v));
    }
    text(
        out,
        x + w / 2.0,
        y + h + 30.0,
        "middle",
        11.0,
        "",
        "time since the start of the flight (s)",
    );
    let _ = writeln!(
        out,
        "<text x=\"{0}\" y=\"{1}\" text-anchor=\"middle\" font-size=\"11\" transform=\"rotate(-90 {0} {1})\">half-width (m)</text>",
        n(x - 48.0),
        n(y + h / 2.0)
    );

    // T(d) and t*.
    for (t, label, dash, anchor, dy) in [
        (flight.duration(), "T(d)", "4 3", "end", 12.0),
        (flight.t_end(), "t*", "1 2", "end", 26.0),
    ] {
        if t.is_finite() && t >= 0.0 && t <= t_max {
            let _ = writeln!(
                out,
                "<line x1=\"{0}\" y1=\"{1}\" x2=\"{0}\" y2=\"{2}\" stroke=\"#444\" stroke-dasharray=\"{dash}\"/>",
                n(px(t)),
                n(y),
                n(y + h)
            );
            text(
                out,
                px(t) - 3.0,
                y + dy,
                anchor,
                10.0,
                " fill=\"#444\"",
                label,
            );
        }
    }
    // Guard half-widths (the target box Grd), when on scale.
    for (g, label, color) in [
        (geom.guard_xy, "guard xy", "#1f77b4"),
        (geom.guard_z, "guard z", "#2ca02c"),
    ] {
        if g.is_finite() && g > 0.0 && g <= v_max {
            let _ = writeln!(
                out,
                "<line x1=\"{0}\" y1=\"{1}\" x2=\"{2}\" y2=\"{1}\" stroke=\"{color}\" stroke-opacity=\"0.6\" stroke-dasharray=\"2 3\"/>",
                n(x),
                n(py(g)),
                n(x + w)
            );
            text(
                out,
                x + w - 4.0,
                py(g) - 3.0,
                "end",
                9.0,
                &format!(" fill=\"{color}\""),
                label,
            );
        }
    }

    // Step curves, one per axis.
    let series = [
        (0usize, "x", "#1f77b4", ""),
        (1, "y", "#ff7f0e", " stroke-dasharray=\"6 2\""),
        (2, "z", "#2ca02c", ""),
    ];
    for (i, _, color, dash) in series {
        let mut d = String::new();
        for (k, b) in finite.iter().enumerate() {
            let v = py(hw(b, i));
            let _ = write!(
                d,
                "{}{} {}H{}",
                if k == 0 { "M" } else { "L" },
                n(px(b.t0)),
                n(v),
                n(px(b.t1))
            );
        }
        let _ = writeln!(
            out,
            "<path d=\"{d}\" fill=\"none\" stroke=\"{color}\" stroke-width=\"1.6\"{dash}/>"
        );
    }
    // Legend of the panel.
    let lx = x + w + 14.0;
    for (k, (_, name, color, dash)) in series.iter().enumerate() {
        let ly = y + 12.0 + k as f64 * 16.0;
        let _ = writeln!(
            out,
            "<line x1=\"{0}\" y1=\"{1}\" x2=\"{2}\" y2=\"{1}\" stroke=\"{color}\" stroke-width=\"2\"{dash}/>",
            n(lx),
            n(ly - 4.0),
            n(lx + 18.0)
        );
        text(
            out,
            lx + 24.0,
            ly,
            "start",
            10.0,
            "",
            &format!("{name} half-width"),
        );
    }
}

// ---------------------------------------------------------------------------
// A scenario: which goals are safe from where
// ---------------------------------------------------------------------------

/// Grids up to this many cells get a dot / cross per goal; larger ones get
/// runs of green (safe) and red (unsafe) bars, to keep the file small.
const MARKER_CELLS: u32 = 144;
/// Cell colours of safe / unsafe goals on big grids.
const SAFE_FILL: &str = "#81c784";
const UNSAFE_FILL: &str = "#e57373";

/// Small multiples: one mini-map per start cell (arranged like the map),
/// each marking which goals are safe from that start cell with tank Empty and
/// an unknown phase, by the runtime's `safe_goals` on the scenario's initial
/// map.
pub fn scenario_svg(table: &Table<'_>, scenario: &Scenario) -> Result<String, String> {
    bench::check_dims(table, scenario)?;
    let model = bench::scenario_model(scenario)?;
    let shield = Shield::new(*table, model);
    let (rows, cols) = (scenario.rows, scenario.cols);
    let rc = (rows * cols) as usize;
    let grid = &scenario.map;
    let mut scratch = vec![0u8; shield.scratch_len()];

    // All masks first (errors before any output).
    let mut masks = vec![false; rc * rc];
    let mut total_safe = 0usize;
    for s in 0..rc {
        let obs = Obs {
            cell: ((s / cols as usize) as u32, (s % cols as usize) as u32),
            tank: Tank::Empty,
            phase: Phase::Unknown,
        };
        total_safe += shield
            .safe_goals(
                grid,
                rows,
                cols,
                obs,
                &mut masks[s * rc..(s + 1) * rc],
                &mut Scratch::new(&mut scratch),
            )
            .map_err(|e| format!("safe_goals from ({}, {}): {e}", obs.cell.0, obs.cell.1))?;
    }

    let (rows_f, cols_f) = (rows as f64, cols as f64);
    // Pixels per cell of a mini-map: about 1400 px across in total.
    let cp = (1400.0 / (cols_f * (cols_f + 1.0)))
        .floor()
        .clamp(2.0, 26.0);
    let mini_w = cols_f * cp;
    let mini_h = rows_f * cp;
    let gap = (cp * 1.2).max(8.0);
    let label_h = if mini_w >= 36.0 { 16.0 } else { 0.0 };
    let (ml, mt) = (20.0, 66.0);
    let grid_w = cols_f * (mini_w + gap) - gap;
    let grid_h = rows_f * (mini_h + gap + label_h) - gap;
    let legend_h = 70.0;
    let width = (ml * 2.0 + grid_w).max(760.0);
    let height = mt + grid_h + 24.0 + legend_h;

    let mut out = String::with_capacity(64 * 1024 + rc * rc * 16);
    svg_open(&mut out, width, height);
    text(
        &mut out,
        ml,
        22.0,
        "start",
        15.0,
        " font-weight=\"bold\"",
        &format!(
            "scenario {}: which goals are safe from where",
            scenario.name
        ),
    );
    text(
        &mut out,
        ml,
        40.0,
        "start",
        11.0,
        " fill=\"#555\"",
        "one map per start cell (outlined), arranged like the map: the initial map, tank empty, phase unknown",
    );
    let unsafe_names: Vec<&str> = scenario
        .fire
        .unsafe_states
        .iter()
        .filter_map(|&c| CellState::from_code(c).map(|s| s.name()))
        .collect();
    text(
        &mut out,
        ml,
        54.0,
        "start",
        11.0,
        " fill=\"#555\"",
        &format!(
            "{} of {} (start, goal) pairs safe; table {} ({}); unsafe states: {}; fire period {} s",
            total_safe,
            rc * rc,
            table.name(),
            String::from_utf8_lossy(&table.hash_hex16()),
            unsafe_names.join(", "),
            num(scenario.fire.period)
        ),
    );

    // The map, drawn once. With markers it is the whole map under the
    // markers; without (big grids) the mask colours whole cells and the map
    // draws its non-UNLIT cells as inset squares on top of it.
    let markers = rows * cols <= MARKER_CELLS;
    let stroke_w = if markers && cp >= 8.0 { 0.5 } else { 0.0 };
    let inset = if markers { 0.0 } else { (cp * 0.2).floor() };
    out.push_str("<defs>\n<g id=\"m\">\n");
    for r in 0..rows as usize {
        for c in 0..cols as usize {
            let code = grid[r * cols as usize + c];
            if !markers && code == CellState::Unlit.code() {
                continue;
            }
            let _ = writeln!(
                out,
                "<rect x=\"{}\" y=\"{}\" width=\"{}\" height=\"{}\" fill=\"{}\"/>",
                n(c as f64 * cp + inset),
                n(r as f64 * cp + inset),
                n(cp - 2.0 * inset),
                n(cp - 2.0 * inset),
                state_fill(code)
            );
        }
    }
    if stroke_w > 0.0 {
        let mut d = String::new();
        for r in 1..rows {
            let _ = write!(d, "M0 {}H{}", n(r as f64 * cp), n(mini_w));
        }
        for c in 1..cols {
            let _ = write!(d, "M{} 0V{}", n(c as f64 * cp), n(mini_h));
        }
        let _ = writeln!(
            out,
            "<path d=\"{d}\" stroke=\"#ffffff\" stroke-width=\"{stroke_w}\"/>"
        );
    }
    let _ = writeln!(
        out,
        "<rect width=\"{}\" height=\"{}\" fill=\"none\" stroke=\"#777\" stroke-width=\"0.8\"/>",
        n(mini_w),
        n(mini_h)
    );
    out.push_str("</g>\n</defs>\n");

    let dot_w = cp * 0.42;
    let arm = cp * 0.2;
    let cross_w = (cp * 0.11).max(1.0);
    for s in 0..rc {
        let (sr, sc) = (s / cols as usize, s % cols as usize);
        let ox = ml + sc as f64 * (mini_w + gap);
        let oy = mt + sr as f64 * (mini_h + gap + label_h) + label_h;
        let mask = &masks[s * rc..(s + 1) * rc];
        let k = mask.iter().filter(|&&b| b).count();
        let _ = writeln!(out, "<g transform=\"translate({},{})\">", n(ox), n(oy));
        if label_h > 0.0 {
            let label = if mini_w >= 110.0 {
                format!("from ({sr}, {sc}): {k} safe")
            } else if mini_w >= 84.0 {
                format!("({sr}, {sc}): {k} safe")
            } else if mini_w >= 56.0 {
                format!("({sr}, {sc}): {k}")
            } else {
                format!("{sr},{sc}")
            };
            text(&mut out, 0.0, -6.0, "start", 10.0, " fill=\"#333\"", &label);
        }
        let _ = writeln!(
            out,
            "<title>start ({sr}, {sc}): {k} of {rc} goals safe</title>"
        );
        if markers {
            let _ = writeln!(out, "<use href=\"#m\" xlink:href=\"#m\"/>");
            let (mut safe_d, mut unsafe_d) = (String::new(), String::new());
            for (g, &ok) in mask.iter().enumerate() {
                let (gr, gc) = ((g / cols as usize) as f64, (g % cols as usize) as f64);
                let (cx, cy) = ((gc + 0.5) * cp, (gr + 0.5) * cp);
                if ok {
                    let _ = write!(safe_d, "M{} {}h0", n(cx), n(cy));
                } else {
                    let _ = write!(
                        unsafe_d,
                        "M{} {}l{} {}m0 {}l{} {}",
                        n(cx - arm),
                        n(cy - arm),
                        n(2.0 * arm),
                        n(2.0 * arm),
                        n(-2.0 * arm),
                        n(-2.0 * arm),
                        n(2.0 * arm)
                    );
                }
            }
            // A white halo under each marker keeps it readable on any cell colour.
            if !safe_d.is_empty() {
                let _ = writeln!(
                    out,
                    "<path d=\"{safe_d}\" stroke=\"#ffffff\" stroke-width=\"{}\" stroke-linecap=\"round\"/>\n<path d=\"{safe_d}\" stroke=\"#1b9e3a\" stroke-width=\"{}\" stroke-linecap=\"round\"/>",
                    n(dot_w + 2.0),
                    n(dot_w)
                );
            }
            if !unsafe_d.is_empty() {
                let _ = writeln!(
                    out,
                    "<path d=\"{unsafe_d}\" stroke=\"#ffffff\" stroke-width=\"{}\" stroke-linecap=\"round\"/>\n<path d=\"{unsafe_d}\" stroke=\"#d32f2f\" stroke-width=\"{}\" stroke-linecap=\"round\"/>",
                    n(cross_w + 2.0),
                    n(cross_w)
                );
            }
        } else {
            // Runs per row: one horizontal bar of the cell's height per run.
            let (mut safe_d, mut unsafe_d) = (String::new(), String::new());
            for r in 0..rows as usize {
                let row = &mask[r * cols as usize..(r + 1) * cols as usize];
                let mut c = 0;
                while c < row.len() {
                    let v = row[c];
                    let mut e = c + 1;
                    while e < row.len() && row[e] == v {
                        e += 1;
                    }
                    let d = if v { &mut safe_d } else { &mut unsafe_d };
                    let _ = write!(
                        d,
                        "M{} {}h{}",
                        n(c as f64 * cp),
                        n((r as f64 + 0.5) * cp),
                        n((e - c) as f64 * cp)
                    );
                    c = e;
                }
            }
            for (d, color) in [(safe_d, SAFE_FILL), (unsafe_d, UNSAFE_FILL)] {
                if !d.is_empty() {
                    let _ = writeln!(
                        out,
                        "<path d=\"{d}\" stroke=\"{color}\" stroke-width=\"{}\"/>",
                        n(cp)
                    );
                }
            }
            let _ = writeln!(out, "<use href=\"#m\" xlink:href=\"#m\"/>");
        }
        // The start cell.
        let sw = (cp * 0.12).clamp(1.0, 3.0);
        let _ = writeln!(
            out,
            "<rect x=\"{}\" y=\"{}\" width=\"{}\" height=\"{}\" fill=\"none\" stroke=\"#0d47a1\" stroke-width=\"{}\"/>",
            n(sc as f64 * cp + sw / 2.0),
            n(sr as f64 * cp + sw / 2.0),
            n(cp - sw),
            n(cp - sw),
            n(sw)
        );
        // The scenario's own start cell: its mini-map is framed.
        if [sr as u32, sc as u32] == scenario.start {
            let _ = writeln!(
                out,
                "<rect x=\"-2.5\" y=\"-2.5\" width=\"{}\" height=\"{}\" fill=\"none\" stroke=\"#0d47a1\" stroke-width=\"1.5\" stroke-dasharray=\"5 3\"/>",
                n(mini_w + 5.0),
                n(mini_h + 5.0)
            );
        }
        out.push_str("</g>\n");
    }

    // Legend.
    let ly = mt + grid_h + 30.0;
    let mut lx = ml;
    let swatch = |out: &mut String, lx: &mut f64, ly: f64, fill: &str, label: &str| {
        let _ = writeln!(
            out,
            "<rect x=\"{}\" y=\"{}\" width=\"14\" height=\"14\" fill=\"{fill}\" stroke=\"#777\" stroke-width=\"0.5\"/>",
            n(*lx),
            n(ly - 11.0)
        );
        text(out, *lx + 19.0, ly, "start", 11.0, "", label);
        *lx += 30.0 + 7.0 * label.chars().count() as f64;
    };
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
        swatch(&mut out, &mut lx, ly, state_fill(code), label);
    }
    let ly2 = ly + 26.0;
    let mut lx = ml;
    if markers {
        let _ = writeln!(
            out,
            "<path d=\"M{} {}h0\" stroke=\"#1b9e3a\" stroke-width=\"9\" stroke-linecap=\"round\"/>",
            n(lx + 7.0),
            n(ly2 - 4.0)
        );
        text(&mut out, lx + 19.0, ly2, "start", 11.0, "", "safe goal");
        lx += 90.0;
        let _ = writeln!(
            out,
            "<path d=\"M{} {}l10 10m0 -10l-10 10\" stroke=\"#d32f2f\" stroke-width=\"2.2\" stroke-linecap=\"round\"/>",
            n(lx + 2.0),
            n(ly2 - 9.0)
        );
        text(&mut out, lx + 19.0, ly2, "start", 11.0, "", "unsafe goal");
        lx += 100.0;
    } else {
        swatch(&mut out, &mut lx, ly2, SAFE_FILL, "safe goal (cell colour)");
        swatch(
            &mut out,
            &mut lx,
            ly2,
            UNSAFE_FILL,
            "unsafe goal (cell colour)",
        );
    }
    let _ = writeln!(
        out,
        "<rect x=\"{}\" y=\"{}\" width=\"14\" height=\"14\" fill=\"none\" stroke=\"#0d47a1\" stroke-width=\"2\"/>",
        n(lx),
        n(ly2 - 11.0)
    );
    text(
        &mut out,
        lx + 19.0,
        ly2,
        "start",
        11.0,
        "",
        "start cell of that map",
    );
    lx += 170.0;
    let _ = writeln!(
        out,
        "<rect x=\"{}\" y=\"{}\" width=\"18\" height=\"14\" fill=\"none\" stroke=\"#0d47a1\" stroke-width=\"2\" stroke-dasharray=\"5 3\"/>",
        n(lx),
        n(ly2 - 11.0)
    );
    text(
        &mut out,
        lx + 23.0,
        ly2,
        "start",
        11.0,
        "",
        "the scenario's start",
    );
    out.push_str("</svg>\n");
    Ok(out)
}
