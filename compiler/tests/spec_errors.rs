//! Input-file layer tests: every shipped scenario file loads with the expected
//! values, and every bad fixture in `tests/fixtures/bad_toml/` is rejected with
//! an error pointing at the right file, line, column and key.

use std::path::{Path, PathBuf};

use shieldc::spec::{
    load_scenario, load_spec, map_to_strings, parse_map_rows, parse_scenario, parse_spec,
    DroneSpec, GuardSpec, SpecError,
};

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn scenarios_dir() -> PathBuf {
    root().join("scenarios")
}

fn bad_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/bad_toml")
}

// ---------------------------------------------------------------------------
// Shipped files
// ---------------------------------------------------------------------------

#[test]
fn grid_specs_load_with_defaults_written_out() {
    for (stem, n) in [("grid4x4", 4), ("grid16x16", 16), ("grid32x32", 32)] {
        let s = load_spec(&scenarios_dir().join(format!("{stem}.toml")))
            .unwrap_or_else(|e| panic!("{stem}: {e}"));
        assert_eq!(s.name, stem);
        assert_eq!((s.grid.rows, s.grid.cols), (n, n));
        assert_eq!(s.grid.cell_size, 10.0);
        assert_eq!(s.grid.altitude, 10.0);
        assert_eq!(s.drone, DroneSpec::default());
        // The shipped grids use 5% of the MODEL.md guard (docs/SOUNDNESS.md).
        let g = &s.guard;
        assert_eq!(
            [g.xy, g.z, g.v, g.att, g.psi],
            [0.05, 0.025, 0.025, 0.005, 0.005]
        );
        assert_eq!(
            (s.safety.z_min, s.safety.z_max, s.safety.settle_max),
            (5.0, 15.0, 10.0)
        );
    }
    // The MODEL.md-guard counterparts: the same grids and drone, MODEL.md's
    // guard box.
    for (stem, n) in [
        ("grid4x4-thesis-guard", 4),
        ("grid16x16-thesis-guard", 16),
        ("grid32x32-thesis-guard", 32),
    ] {
        let t = load_spec(&scenarios_dir().join(format!("{stem}.toml")))
            .unwrap_or_else(|e| panic!("{stem}: {e}"));
        assert_eq!((t.grid.rows, t.grid.cols), (n, n), "{stem}");
        assert_eq!(t.drone, DroneSpec::default(), "{stem}");
        assert_eq!(t.guard, GuardSpec::default(), "{stem}");
    }
}

#[test]
fn defaults_match_model_md() {
    let d = DroneSpec::default();
    assert_eq!(
        [d.mass, d.radius, d.v_max, d.a_max, d.t_min, d.kp_z, d.kd_z, d.kp_xy, d.kd_xy, d.k_att],
        [1.5, 0.5, 4.0, 2.5, 2.0, 4.0, 4.0, 2.0, 3.0, 10.0]
    );
    let g = GuardSpec::default();
    assert_eq!([g.xy, g.z, g.v, g.att, g.psi], [1.0, 0.5, 0.5, 0.1, 0.1]);
}

#[test]
fn minimal_spec_takes_defaults_and_accepts_integers() {
    let text = "[grid]\nrows = 2\ncols = 3\ncell_size = 10\naltitude = 10\n\n[safety]\nz_min = 5\nz_max = 15\n";
    let s = parse_spec(text, "mini.toml", "mini").unwrap();
    assert_eq!(s.name, "mini");
    assert_eq!((s.grid.rows, s.grid.cols, s.grid.cell_size), (2, 3, 10.0));
    assert_eq!(s.drone, DroneSpec::default());
    assert_eq!(s.guard, GuardSpec::default());
    assert_eq!(s.safety.settle_max, 10.0);
    // round trip through serde_json (the table header embeds the spec)
    let j = serde_json::to_string(&s).unwrap();
    assert_eq!(
        serde_json::from_str::<shieldc::spec::ShieldSpec>(&j).unwrap(),
        s
    );
}

fn map(rows: &[&str]) -> Vec<u8> {
    parse_map_rows(rows).unwrap().2
}

#[test]
fn the_five_scenarios_load_with_the_table_values() {
    let m12 = map(&[". . . W", ". . # .", ". . . .", "4 . . ."]);
    let m34 = map(&[". . . W", ". . . #", ". . # #", ". . 4 ."]);
    let m5 = map(&[". . . W", ". . 4 #", ". . . #", ". . . #"]);
    let k_id = vec![0, 0, 0, 0, 1, 0, 0, 0, 0];
    let expected: [(&str, &Vec<u8>, Vec<u32>, u32); 5] = [
        ("scenario1", &m12, k_id.clone(), 1),
        ("scenario2", &m12, vec![0, 0, 0, 1, 4, 0, 0, 0, 0], 4),
        ("scenario3", &m34, k_id.clone(), 1),
        ("scenario4", &m34, vec![0, 0, 0, 0, 4, 1, 0, 0, 0], 4),
        ("scenario5", &m5, vec![0, 1, 0, 0, 4, 1, 0, 0, 0], 4),
    ];
    let grid = load_spec(&scenarios_dir().join("grid4x4.toml")).unwrap();
    for (name, m, kernel, divisor) in expected {
        let path = scenarios_dir().join(format!("{name}.toml"));
        let s = load_scenario(&path).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_eq!(s.name, name);
        assert_eq!(s.shield_path, scenarios_dir().join("grid4x4.toml"));
        assert_eq!(s.shield, grid);
        assert_eq!(s.start, [0, 0]);
        assert_eq!((s.rows, s.cols), (4, 4));
        assert_eq!(&s.map, m, "{name} map");
        assert_eq!(s.fire.period, 20.0);
        assert_eq!(s.fire.side, 3);
        assert_eq!(s.fire.kernel, kernel, "{name} kernel");
        assert_eq!(s.fire.divisor, divisor);
        assert_eq!(s.fire.unsafe_states, vec![7]);
        // water at (0, 3) in every scenario
        assert_eq!(s.map[3], 8);
    }
}

#[test]
fn scenario5_exact_map_codes() {
    let s = load_scenario(&scenarios_dir().join("scenario5.toml")).unwrap();
    #[rustfmt::skip]
    let want: Vec<u8> = vec![
        5, 5, 5, 8,
        5, 5, 4, 7,
        5, 5, 5, 7,
        5, 5, 5, 7,
    ];
    assert_eq!(s.map, want);
    assert_eq!(
        map_to_strings(4, 4, &s.map),
        vec![". . . W", ". . 4 #", ". . . #", ". . . #"]
    );
    assert_eq!(s.fire.kernel, vec![0, 1, 0, 0, 4, 1, 0, 0, 0]);
}

#[test]
fn map_helpers_round_trip_every_token() {
    let rows = ["1 2 3 4", ". x # W"];
    let (r, c, cells) = parse_map_rows(&rows).unwrap();
    assert_eq!((r, c), (2, 4));
    assert_eq!(cells, vec![1, 2, 3, 4, 5, 6, 7, 8]);
    assert_eq!(map_to_strings(r, c, &cells), rows);
    assert!(parse_map_rows(&[". .", ". . ."]).is_err());
    assert!(parse_map_rows(&[". F"]).is_err());
    assert!(parse_map_rows(&[]).is_err());
    assert!(parse_map_rows(&[""]).is_err());
}

#[test]
fn unsafe_list_always_keeps_obstacles_and_is_sorted() {
    let base = scenarios_dir();
    let text = r#"
name = "u"
shield = "grid4x4.toml"
start = [0, 0]
map = [". . . W", ". . # .", ". . . .", "4 . . ."]
[fire]
period = 20
kernel = [[1]]
divisor = 1
unsafe = ["water", "fire4", "fire4"]
"#;
    let s = parse_scenario(text, "u.toml", &base).unwrap();
    assert_eq!(s.fire.unsafe_states, vec![4, 7, 8]);
    assert_eq!(s.fire.side, 1);
    assert_eq!(s.fire.period, 20.0);
    let text = text.replace("unsafe = [\"water\", \"fire4\", \"fire4\"]\n", "");
    let s = parse_scenario(&text, "u.toml", &base).unwrap();
    assert_eq!(s.fire.unsafe_states, vec![7]);
}

// ---------------------------------------------------------------------------
// Bad files
// ---------------------------------------------------------------------------

/// One bad fixture: the error must be in `err_file`, at `line:col`, name `key`
/// and contain `msg` in its message. Files named `scen_*` are scenarios, the
/// others shield specs.
struct Case {
    file: &'static str,
    err_file: &'static str,
    line: usize,
    col: usize,
    key: &'static str,
    msg: &'static str,
}

#[rustfmt::skip]
const CASES: &[Case] = &[
    Case { file: "syntax_error.toml", err_file: "syntax_error.toml", line: 5, col: 13, key: "<syntax>", msg: "" },
    Case { file: "duplicate_key.toml", err_file: "duplicate_key.toml", line: 16, col: 1, key: "<syntax>", msg: "duplicate key" },
    Case { file: "unknown_top_level.toml", err_file: "unknown_top_level.toml", line: 32, col: 2, key: "drones", msg: "unknown key" },
    Case { file: "misspelt_drone_key.toml", err_file: "misspelt_drone_key.toml", line: 14, col: 1, key: "drone.kp_zz", msg: "unknown key in [drone]" },
    Case { file: "unknown_grid_key.toml", err_file: "unknown_grid_key.toml", line: 7, col: 1, key: "grid.altitud", msg: "unknown key in [grid]" },
    Case { file: "missing_grid.toml", err_file: "missing_grid.toml", line: 1, col: 1, key: "grid", msg: "missing required table [grid]" },
    Case { file: "missing_safety.toml", err_file: "missing_safety.toml", line: 1, col: 1, key: "safety", msg: "missing required table [safety]" },
    Case { file: "missing_rows.toml", err_file: "missing_rows.toml", line: 2, col: 1, key: "grid.rows", msg: "missing required key `rows`" },
    Case { file: "missing_z_min.toml", err_file: "missing_z_min.toml", line: 27, col: 1, key: "safety.z_min", msg: "missing required key `z_min`" },
    Case { file: "rows_zero.toml", err_file: "rows_zero.toml", line: 3, col: 8, key: "grid.rows", msg: "expected an integer in 1..=256, found 0" },
    Case { file: "rows_300.toml", err_file: "rows_300.toml", line: 3, col: 8, key: "grid.rows", msg: "expected an integer in 1..=256, found 300" },
    Case { file: "cols_float.toml", err_file: "cols_float.toml", line: 4, col: 8, key: "grid.cols", msg: "expected an integer in 1..=256, found 4.0" },
    Case { file: "negative_cell_size.toml", err_file: "negative_cell_size.toml", line: 5, col: 13, key: "grid.cell_size", msg: "expected a finite number > 0, found -10.0" },
    Case { file: "nan_gain.toml", err_file: "nan_gain.toml", line: 17, col: 9, key: "drone.kd_xy", msg: "expected a finite number > 0, found nan" },
    Case { file: "inf_altitude.toml", err_file: "inf_altitude.toml", line: 6, col: 12, key: "grid.altitude", msg: "expected a finite number, found +inf" },
    Case { file: "string_for_number.toml", err_file: "string_for_number.toml", line: 11, col: 9, key: "drone.v_max", msg: "expected a finite number > 0, found string \"4.0\"" },
    Case { file: "negative_gain.toml", err_file: "negative_gain.toml", line: 14, col: 8, key: "drone.kp_z", msg: "expected a finite number > 0, found -1.0" },
    Case { file: "negative_radius.toml", err_file: "negative_radius.toml", line: 10, col: 10, key: "drone.radius", msg: "expected a finite number >= 0, found -0.5" },
    Case { file: "drone_not_table.toml", err_file: "drone_not_table.toml", line: 2, col: 9, key: "drone", msg: "expected a table [drone], found 5" },
    Case { file: "guard_v_zero.toml", err_file: "guard_v_zero.toml", line: 23, col: 5, key: "guard.v", msg: "expected a finite number > 0, found 0" },
    Case { file: "guard_att_singular.toml", err_file: "guard_att_singular.toml", line: 24, col: 7, key: "guard.att", msg: "pi/2" },
    Case { file: "settle_max_negative.toml", err_file: "settle_max_negative.toml", line: 30, col: 14, key: "safety.settle_max", msg: "expected a finite number > 0, found -1" },
    Case { file: "zmin_ge_zmax.toml", err_file: "zmin_ge_zmax.toml", line: 29, col: 9, key: "safety.z_max", msg: "expected a number > safety.z_min = 15" },
    Case { file: "band_below_guard.toml", err_file: "band_below_guard.toml", line: 28, col: 9, key: "safety.z_min", msg: "the altitude band must contain the guard box" },
    Case { file: "band_above_guard.toml", err_file: "band_above_guard.toml", line: 29, col: 9, key: "safety.z_max", msg: "grid.altitude + guard.z = 10 + 0.5 = 10.5" },
    Case { file: "scen_unknown_key.toml", err_file: "scen_unknown_key.toml", line: 5, col: 1, key: "seed", msg: "unknown key in top level" },
    Case { file: "scen_missing_map.toml", err_file: "scen_missing_map.toml", line: 1, col: 1, key: "map", msg: "missing required key `map`" },
    Case { file: "scen_missing_fire.toml", err_file: "scen_missing_fire.toml", line: 1, col: 1, key: "fire", msg: "missing required table [fire]" },
    Case { file: "scen_map_wrong_rows.toml", err_file: "scen_map_wrong_rows.toml", line: 5, col: 7, key: "map", msg: "expected 4 rows" },
    Case { file: "scen_map_wrong_cols.toml", err_file: "scen_map_wrong_cols.toml", line: 7, col: 3, key: "map[1]", msg: "expected 4 space-separated cell tokens" },
    Case { file: "scen_bad_token.toml", err_file: "scen_bad_token.toml", line: 9, col: 8, key: "map[3]", msg: "found \"F\"" },
    Case { file: "scen_start_outside.toml", err_file: "scen_start_outside.toml", line: 4, col: 13, key: "start[1]", msg: "expected a column in 0..4" },
    Case { file: "scen_start_negative.toml", err_file: "scen_start_negative.toml", line: 4, col: 10, key: "start[0]", msg: "found -1" },
    Case { file: "scen_start_on_obstacle.toml", err_file: "scen_start_on_obstacle.toml", line: 4, col: 9, key: "start", msg: "not an obstacle" },
    Case { file: "scen_start_wrong_len.toml", err_file: "scen_start_wrong_len.toml", line: 4, col: 9, key: "start", msg: "expected [row, col]" },
    Case { file: "scen_even_kernel.toml", err_file: "scen_even_kernel.toml", line: 14, col: 10, key: "fire.kernel", msg: "odd side <= 15, found side 2" },
    Case { file: "scen_kernel_not_square.toml", err_file: "scen_kernel_not_square.toml", line: 14, col: 22, key: "fire.kernel[1]", msg: "kernel must be square" },
    Case { file: "scen_kernel_negative.toml", err_file: "scen_kernel_negative.toml", line: 14, col: 29, key: "fire.kernel[1][2]", msg: "expected a non-negative integer, found -1" },
    Case { file: "scen_divisor_zero.toml", err_file: "scen_divisor_zero.toml", line: 15, col: 11, key: "fire.divisor", msg: "expected a positive integer, found 0" },
    Case { file: "scen_period_zero.toml", err_file: "scen_period_zero.toml", line: 13, col: 10, key: "fire.period", msg: "expected a finite number > 0, found 0.0" },
    Case { file: "scen_unknown_unsafe.toml", err_file: "scen_unknown_unsafe.toml", line: 16, col: 23, key: "fire.unsafe[1]", msg: "found \"lava\"" },
    Case { file: "scen_unknown_fire_key.toml", err_file: "scen_unknown_fire_key.toml", line: 16, col: 1, key: "fire.divsor", msg: "unknown key in [fire]" },
    Case { file: "scen_missing_shield_file.toml", err_file: "scen_missing_shield_file.toml", line: 3, col: 10, key: "shield", msg: "cannot read shield spec" },
    Case { file: "scen_bad_shield.toml", err_file: "rows_zero.toml", line: 3, col: 8, key: "grid.rows", msg: "expected an integer in 1..=256" },
];

fn load_bad(file: &str) -> SpecError {
    let path = bad_dir().join(file);
    let r = if file.starts_with("scen_") {
        load_scenario(&path).map(|_| ())
    } else {
        load_spec(&path).map(|_| ())
    };
    match r {
        Ok(()) => panic!("{file}: accepted, expected an error"),
        Err(e) => e,
    }
}

#[test]
fn every_bad_fixture_is_rejected_at_the_right_place() {
    let mut failures = Vec::new();
    for c in CASES {
        let e = load_bad(c.file);
        let shown = e.to_string();
        println!("{shown}");
        let ok = e.file().ends_with(c.err_file)
            && e.line() == Some(c.line)
            && e.column() == Some(c.col)
            && e.key() == Some(c.key)
            && e.message().contains(c.msg);
        if !ok {
            failures.push(format!(
                "{}: expected {}:{}:{}: {}: ...{}..., got {shown}",
                c.file, c.err_file, c.line, c.col, c.key, c.msg
            ));
        }
        // Display format: {file}:{line}:{col}: {key}: {message}
        let want = format!(
            "{}:{}:{}: {}: {}",
            e.file(),
            c.line,
            c.col,
            c.key,
            e.message()
        );
        if ok && shown != want {
            failures.push(format!("{}: displayed as {shown}, expected {want}", c.file));
        }
    }
    assert!(failures.is_empty(), "\n{}", failures.join("\n"));
}

#[test]
fn fixture_table_covers_the_directory() {
    let mut on_disk: Vec<String> = std::fs::read_dir(bad_dir())
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".toml"))
        .collect();
    on_disk.sort();
    let mut listed: Vec<String> = CASES.iter().map(|c| c.file.to_string()).collect();
    listed.sort();
    assert_eq!(on_disk, listed);
    assert!(CASES.len() >= 15);
}

#[test]
fn example_message_format() {
    let text = "[grid]\nrows = 4\ncols = 4\ncell_size = 10.0\naltitude = 10.0\n\n[drone]\nmass = 1.5\nradius = 0.5\nv_max = 4.0\na_max = 2.5\nkp_z = -1.0\n\n[safety]\nz_min = 5.0\nz_max = 15.0\n";
    let e = parse_spec(text, "grid4x4.toml", "grid4x4").unwrap_err();
    assert_eq!(
        e.to_string(),
        "grid4x4.toml:12:8: drone.kp_z: expected a finite number > 0, found -1.0"
    );
}

#[test]
fn io_errors_carry_the_path_and_no_position() {
    let p = bad_dir().join("does_not_exist.toml");
    let e = load_spec(&p).unwrap_err();
    assert!(matches!(e, SpecError::Io { .. }));
    assert_eq!(e.line(), None);
    assert_eq!(e.column(), None);
    assert_eq!(e.key(), None);
    assert!(e.to_string().contains("does_not_exist.toml"));
    let e = load_scenario(&p).unwrap_err();
    assert!(matches!(e, SpecError::Io { .. }));
}

#[test]
fn columns_count_characters_not_bytes() {
    // a non-ASCII comment before the bad value on the same line is impossible in
    // TOML, so put multibyte text in a string earlier on the line
    let text = "[grid]\nrows = 4\ncols = 4\ncell_size = 10.0\naltitude = 10.0\n[safety]\nz_min = 5.0\nz_max = 15.0\n[drone]\nmass = { \"é\" = 1 }\n";
    let e = parse_spec(text, "f.toml", "f").unwrap_err();
    assert_eq!((e.line(), e.column()), (Some(10), Some(8)));
    assert_eq!(e.key(), Some("drone.mass"));
}

#[test]
fn syntax_errors_and_map_token_positions_in_strings() {
    let e = parse_spec("[grid\nrows = 4\n", "s.toml", "s").unwrap_err();
    assert_eq!(e.key(), Some("<syntax>"));
    assert_eq!(e.line(), Some(1));
    // token inside a literal string with leading spaces
    let text = "name = \"t\"\nshield = \"grid4x4.toml\"\nstart = [0, 0]\nmap = [\n'. . . W', '.  . # ?', '. . . .', '4 . . .']\n[fire]\nperiod = 1\nkernel = [[1]]\ndivisor = 1\n";
    let e = parse_scenario(text, "t.toml", &scenarios_dir()).unwrap_err();
    assert_eq!(e.key(), Some("map[1]"));
    assert_eq!((e.line(), e.column()), (Some(5), Some(20)));
}
