//! `shieldc plot` and `shieldc bench` on a small real table: a 3×3 grid with
//! the guard of `scenarios/grid4x4.toml`, compiled in-process once.

use forshield_runtime::{Obs, Phase, Scratch, Shield, Table, Tank};
use shieldc::build;
use shieldc::compile::CompileConfig;
use shieldc::flight::{Flight, Status, Window};
use shieldc::spec::{parse_scenario, parse_spec, Scenario};
use shieldc::{archive, bench, plot};
use std::collections::BTreeSet;
use std::path::PathBuf;
use std::sync::OnceLock;

fn spec_text(rows: u32, cols: u32) -> String {
    format!(
        "[grid]\nrows = {rows}\ncols = {cols}\ncell_size = 10.0\naltitude = 10.0\n\n\
         [drone]\nradius = 0.5\n\n\
         [guard]\nxy = 0.05\nz = 0.025\nv = 0.025\natt = 0.005\npsi = 0.005\n\n\
         [safety]\nz_min = 5.0\nz_max = 15.0\nsettle_max = 10.0\n"
    )
}

struct Fixture {
    bytes: Vec<u8>,
    flights: Vec<Flight>,
    dir: PathBuf,
}

fn fixture() -> &'static Fixture {
    static F: OnceLock<Fixture> = OnceLock::new();
    F.get_or_init(|| {
        let spec =
            parse_spec(&spec_text(3, 3), "grid3x3.toml", "grid3x3").expect("3x3 spec parses");
        let (bytes, flights) =
            build::table_bytes(&spec, &CompileConfig::default(), &|| {}).expect("table builds");
        let dir = std::env::temp_dir().join(format!("shieldc-plot-bench-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join("grid3x3.toml"), spec_text(3, 3)).unwrap();
        std::fs::write(dir.join("grid4x4.toml"), spec_text(4, 4)).unwrap();
        Fixture {
            bytes,
            flights,
            dir,
        }
    })
}

/// With `SHIELDC_PLOT_DIR` set, the pictures are also written there (to look at).
fn dump(name: &str, svg: &str) {
    if let Some(dir) = std::env::var_os("SHIELDC_PLOT_DIR") {
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(PathBuf::from(dir).join(name), svg).unwrap();
    }
}

fn table() -> Table<'static> {
    Table::from_bytes_verified(&fixture().bytes).expect("table validates")
}

/// A 3×3 scenario (obstacle in the middle, a spreading fire bottom left).
fn scenario(kernel: &str, divisor: u32, unsafe_list: &str) -> Scenario {
    let text = format!(
        "name = \"mini3\"\nshield = \"grid3x3.toml\"\nstart = [0, 0]\n\
         map = [\". . W\", \". # .\", \"3 . .\"]\n\n\
         [fire]\nperiod = 20.0\nkernel = {kernel}\ndivisor = {divisor}\nunsafe = {unsafe_list}\n"
    );
    parse_scenario(&text, "mini3.toml", &fixture().dir).expect("scenario parses")
}

/// Tags balance (a tiny check of well-formedness: no attribute holds `>`).
fn assert_balanced(svg: &str) {
    let mut stack: Vec<&str> = Vec::new();
    let mut rest = svg;
    while let Some(i) = rest.find('<') {
        let j = rest[i..].find('>').expect("unterminated tag") + i;
        let tag = &rest[i + 1..j];
        rest = &rest[j + 1..];
        if tag.starts_with('?') || tag.starts_with('!') || tag.ends_with('/') {
            continue;
        }
        if let Some(name) = tag.strip_prefix('/') {
            assert_eq!(stack.pop(), Some(name), "mismatched </{name}>");
        } else {
            stack.push(tag.split_whitespace().next().expect("tag name"));
        }
    }
    assert!(stack.is_empty(), "unclosed tags {stack:?}");
    // Text outside tags never holds a raw `&` that is not an entity.
    for (k, _) in svg.match_indices('&') {
        let ent = &svg[k..(k + 6).min(svg.len())];
        assert!(
            ["&amp;", "&lt;", "&gt;", "&quot;", "&#39;"]
                .iter()
                .any(|e| ent.starts_with(e)),
            "raw & at {k}"
        );
    }
}

#[test]
fn flight_svg_draws_footprint_tube_and_panels() {
    let t = table();
    // Every flight of the table, verified or not (the picture says which).
    for (index, compiled) in fixture().flights.iter().enumerate() {
        let flight = t.flight_at(index).unwrap();
        let d = flight.d();
        assert_eq!([d.0, d.1], compiled.d);
        let boxes = plot::archived_boxes(&t, index).unwrap();
        assert_eq!(boxes, archive::window_boxes(compiled));
        assert_eq!(boxes.len(), flight.window_count() as usize);

        let svg = plot::flight_svg(&t.geometry(), flight, &boxes);
        assert!(svg.starts_with("<svg"));
        assert!(svg.trim_end().ends_with("</svg>"));
        assert_balanced(&svg);
        // One footprint rect per distinct cell of the compiled windows.
        let cells: BTreeSet<[i32; 2]> = compiled
            .windows
            .iter()
            .flat_map(|w| w.cells.iter().copied())
            .collect();
        assert_eq!(
            svg.matches("class=\"fp\"").count(),
            cells.len(),
            "flight {d:?}"
        );
        let verdict = if compiled.verified() {
            "verified"
        } else {
            "UNVERIFIED ("
        };
        let title = format!("d = ({}, {})", d.0, d.1);
        for needle in [
            title.as_str(),
            "T(d) =",
            "t* =",
            verdict,
            "x (m)",
            "y (m)",
            "time since the start",
            "half-width (m)",
        ] {
            assert!(svg.contains(needle), "flight {d:?}: missing {needle:?}");
        }
        // One path per axis in the half-width panel.
        assert_eq!(
            svg.matches("stroke-width=\"1.6\"").count(),
            3,
            "flight {d:?}"
        );
        assert!(svg.len() < 200_000, "flight svg is {} bytes", svg.len());
        if d == (2, -1) {
            dump("flight_2_-1.svg", &svg);
        }
        // The table-level helper draws the same picture.
        assert_eq!(plot::flight_svg_of(&t, d).unwrap(), svg);
    }
    assert!(plot::flight_svg_of(&t, (3, 0)).is_err());

    // Without archive boxes it still draws, and says so.
    let bare = plot::flight_svg(&t.geometry(), t.flight(2, -1).unwrap(), &[]);
    assert_balanced(&bare);
    assert!(bare.contains("no tube boxes"));
}

#[test]
fn escape_covers_markup() {
    assert_eq!(plot::escape("a<b>&\"c'"), "a&lt;b&gt;&amp;&quot;c&#39;");
}

#[test]
fn scenario_svg_marks_every_start_and_goal() {
    let t = table();
    let sc = scenario(
        "[[0, 0, 0], [1, 4, 0], [0, 0, 0]]",
        4,
        "[\"obstacle\", \"fire4\"]",
    );
    let svg = plot::scenario_svg(&t, &sc).unwrap();
    assert!(svg.starts_with("<svg"));
    assert!(svg.trim_end().ends_with("</svg>"));
    assert_balanced(&svg);
    assert_eq!(
        svg.matches("<g id=\"m\">").count(),
        1,
        "the map is drawn once"
    );
    assert_eq!(svg.matches("<use ").count(), 9);

    // Every start cell's title carries the runtime's count.
    let model = bench::scenario_model(&sc).unwrap();
    let shield = Shield::new(t, model);
    let mut scratch = vec![0u8; shield.scratch_len()];
    let mut mask = [false; 9];
    let mut total = 0;
    for r in 0..3u32 {
        for c in 0..3u32 {
            let obs = Obs {
                cell: (r, c),
                tank: Tank::Empty,
                phase: Phase::Unknown,
            };
            let k = shield
                .safe_goals(
                    &sc.map,
                    3,
                    3,
                    obs,
                    &mut mask,
                    &mut Scratch::new(&mut scratch),
                )
                .unwrap();
            total += k;
            let title = format!("<title>start ({r}, {c}): {k} of 9 goals safe</title>");
            assert!(svg.contains(&title), "missing {title}");
        }
    }
    assert!(
        total > 0 && total < 81,
        "a mix of safe and unsafe pairs: {total}"
    );
    assert!(svg.contains(&format!("{total} of 81 (start, goal) pairs safe")));
    for needle in [
        "safe goal",
        "unsafe goal",
        "obstacle",
        "water",
        "fire 4",
        "phase unknown",
        "tank empty",
    ] {
        assert!(svg.contains(needle), "missing {needle:?}");
    }
    assert!(svg.len() < 100_000, "scenario svg is {} bytes", svg.len());
    dump("scenario_mini3.svg", &svg);
}

#[test]
fn scenario_svg_refuses_another_grid() {
    let text = "name = \"four\"\nshield = \"grid4x4.toml\"\nstart = [0, 0]\n\
                map = [\". . . .\", \". . . .\", \". . . .\", \". . . .\"]\n\n\
                [fire]\nperiod = 20.0\nkernel = [[1]]\ndivisor = 1\n";
    let sc = parse_scenario(text, "four.toml", &fixture().dir).unwrap();
    let e = plot::scenario_svg(&table(), &sc).unwrap_err();
    assert!(e.contains("3x3") && e.contains("4x4"), "{e}");
    assert!(bench::try_run(&table(), &sc, 64, 1).is_err());
}

#[test]
fn bench_reports_ordered_finite_percentiles() {
    let t = table();
    let sc = scenario("[[0, 0, 0], [1, 4, 0], [0, 0, 0]]", 4, "[\"obstacle\"]");
    let r = bench::run(&t, &sc, 3000, 7);
    assert_eq!(r.queries % bench::BATCH, 0);
    assert!(r.queries >= 3000);
    assert_eq!(r.table_bytes, fixture().bytes.len());
    assert_eq!(
        r.scratch_bytes,
        Shield::new(t, bench::scenario_model(&sc).unwrap()).scratch_len()
    );
    for p in [r.check_ns, r.mask_ns, r.floor_ns] {
        assert!(
            p.p50.is_finite() && p.p99.is_finite() && p.p999.is_finite(),
            "{p:?}"
        );
        assert!(p.p50 > 0.0 && p.p50 <= p.p99 && p.p99 <= p.p999, "{p:?}");
    }
    assert!(r.ratio_check_to_floor.is_finite() && r.ratio_check_to_floor > 0.0);
    assert!((0.0..=1.0).contains(&r.safe_fraction));
    assert!(r.mean_safe_goals >= 0.0 && r.mean_safe_goals <= 9.0);

    let json = serde_json::to_value(&r).unwrap();
    for k in ["check_ns", "mask_ns", "floor_ns"] {
        for p in ["p50", "p99", "p999"] {
            assert!(json[k][p].is_f64(), "{k}.{p}");
        }
    }
    let human = bench::format_report(&r);
    assert!(human.contains("check") && human.contains("safe_goals") && human.contains("floor"));
    println!("{human}");
}

/// A synthetic table (straight-line footprints, one cell column per
/// 0.5 s window): fast to make for big grids, where a real build is slow.
fn synthetic_table(rows: u32, cols: u32) -> Vec<u8> {
    let flights: Vec<Flight> = shieldc::compile::displacements(rows, cols)
        .into_iter()
        .map(|d| {
            let dist = ((d[0] * d[0] + d[1] * d[1]) as f64).sqrt();
            let t_end = (2.0 + 1.5 * dist).ceil();
            let k = (2.0 * t_end) as usize;
            let windows = (0..k)
                .map(|j| {
                    let s = (j as f64 + 0.5) / k as f64;
                    let (r, c) = (
                        (s * d[0] as f64).round() as i32,
                        (s * d[1] as f64).round() as i32,
                    );
                    Window {
                        t0: j as f64 * 0.5,
                        t1: (j + 1) as f64 * 0.5,
                        cells: vec![[r, c], [r, c + 1]],
                    }
                })
                .collect();
            Flight {
                d,
                duration: t_end - 1.0,
                status: Status::Verified,
                t_end,
                steps: Vec::new(),
                windows,
            }
        })
        .collect();
    let spec = parse_spec(&spec_text(rows, cols), "big.toml", "big").unwrap();
    shieldc::table::try_encode(
        "big",
        &build::geometry(&spec),
        &flights,
        b"",
        &archive::encode(&flights),
    )
    .unwrap()
}

#[test]
fn scenario_svg_stays_small_on_big_grids() {
    for side in [16u32, 32] {
        let bytes = synthetic_table(side, side);
        let t = Table::from_bytes_verified(&bytes).unwrap();
        std::fs::write(
            fixture().dir.join(format!("grid{side}.toml")),
            spec_text(side, side),
        )
        .unwrap();
        let rows: Vec<String> = (0..side)
            .map(|r| {
                let row: Vec<&str> = (0..side)
                    .map(|c| match (r * 7 + c * 13) % 41 {
                        0 => "#",
                        1 => "4",
                        2 => "2",
                        3 => "W",
                        4 => "x",
                        _ => ".",
                    })
                    .collect();
                format!("\"{}\"", row.join(" "))
            })
            .collect();
        let text = format!(
            "name = \"big{side}\"\nshield = \"grid{side}.toml\"\nstart = [1, 1]\nmap = [{}]\n\n\
             [fire]\nperiod = 20.0\nkernel = [[0, 1, 0], [1, 4, 1], [0, 1, 0]]\ndivisor = 4\nunsafe = [\"obstacle\", \"fire4\"]\n",
            rows.join(", ")
        );
        let sc = parse_scenario(&text, "big.toml", &fixture().dir).unwrap();
        let svg = plot::scenario_svg(&t, &sc).unwrap();
        assert_balanced(&svg);
        assert_eq!(svg.matches("<use ").count(), (side * side) as usize);
        assert!(svg.len() < 4_000_000, "{side}x{side}: {} bytes", svg.len());
        dump(&format!("scenario_big{side}.svg"), &svg);
        println!("{side}x{side} scenario svg: {} bytes", svg.len());

        // The flight picture of a synthetic flight (no tube steps: no boxes).
        let f = plot::flight_svg_of(&t, (side as i32 - 1, 2 - side as i32)).unwrap();
        assert_balanced(&f);
        assert!(f.len() < 200_000);
    }
}
