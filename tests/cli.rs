//! End-to-end tests of the `shieldc` command line: exit codes, messages,
//! atomic/no-op builds, determinism across thread counts, refusal of
//! corrupted tables, and the JSON contracts of SHIELD.md.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn shieldc() -> Command {
    Command::new(env!("CARGO_BIN_EXE_shieldc"))
}

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn run(args: &[&str]) -> Output {
    shieldc().args(args).output().expect("shieldc runs")
}

fn tmpdir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("forshield-cli-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}
fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// A small spec (3×3) with the shipped guard, for fast builds.
fn small_spec(dir: &Path) -> PathBuf {
    let text = std::fs::read_to_string(root().join("scenarios/grid4x4.toml"))
        .unwrap()
        .replace("rows = 4", "rows = 3")
        .replace("cols = 4", "cols = 3");
    let p = dir.join("grid3x3.toml");
    std::fs::write(&p, text).unwrap();
    p
}

fn build_json(spec: &Path, out: &Path, extra: &[&str]) -> serde_json::Value {
    let mut args = vec![
        "build",
        spec.to_str().unwrap(),
        "--out-dir",
        out.to_str().unwrap(),
        "--json",
    ];
    args.extend_from_slice(extra);
    let o = run(&args);
    assert!(o.status.success(), "build failed: {}", stderr(&o));
    serde_json::from_str(stdout(&o).trim()).unwrap()
}

#[test]
fn build_is_deterministic_atomic_and_a_noop_when_built() {
    let dir = tmpdir("build");
    let spec = small_spec(&dir);
    let (a, b) = (dir.join("a"), dir.join("b"));
    let ja = build_json(&spec, &a, &["--threads", "1"]);
    let jb = build_json(&spec, &b, &["--threads", "2"]);
    assert_eq!(ja["flights"], 25);
    assert_eq!(ja["verified"], 25);
    assert_eq!(ja["hash"], jb["hash"], "hash depends on the thread count");
    let pa = PathBuf::from(ja["path"].as_str().unwrap());
    let pb = PathBuf::from(jb["path"].as_str().unwrap());
    assert_eq!(std::fs::read(&pa).unwrap(), std::fs::read(&pb).unwrap());
    // Named by content: <name>-<first 16 hex>.shield.
    let hash = ja["hash"].as_str().unwrap();
    assert_eq!(
        pa.file_name().unwrap().to_str().unwrap(),
        format!("grid3x3-{}.shield", &hash[..16])
    );
    // No temporary files left behind.
    let names: Vec<String> = std::fs::read_dir(&a)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert!(
        names
            .iter()
            .all(|n| n.ends_with(".shield") || n == ".index"),
        "{names:?}"
    );
    // Rebuild: same path, nothing recomputed; the human form's last line is the path.
    let o = run(&[
        "build",
        spec.to_str().unwrap(),
        "--out-dir",
        a.to_str().unwrap(),
    ]);
    assert!(o.status.success());
    let out = stdout(&o);
    assert!(out.contains("already built"), "{out}");
    assert_eq!(PathBuf::from(out.lines().last().unwrap()), pa);
}

#[test]
fn bad_spec_files_exit_2_with_position_and_write_nothing() {
    let bad = root().join("compiler/tests/fixtures/bad_toml");
    let out = tmpdir("bad");
    let mut n = 0;
    for e in std::fs::read_dir(&bad).unwrap() {
        let p = e.unwrap().path();
        let name = p.file_name().unwrap().to_string_lossy().into_owned();
        if name.starts_with("scen_") {
            // Scenario files go through `query`.
            let o = run(&["query", p.to_str().unwrap(), "--cell", "0,0", "--all"]);
            assert_eq!(o.status.code(), Some(2), "{name}: {}", stderr(&o));
            let msg = stderr(&o);
            assert!(msg.contains(".toml:"), "{name}: {msg}");
        } else {
            let o = run(&[
                "build",
                p.to_str().unwrap(),
                "--out-dir",
                out.to_str().unwrap(),
            ]);
            assert_eq!(o.status.code(), Some(2), "{name}: {}", stderr(&o));
            let msg = stderr(&o);
            // file:line:col: key: message
            let after = msg
                .split(&format!("{name}:"))
                .nth(1)
                .unwrap_or_else(|| panic!("{name}: {msg}"));
            let mut parts = after.splitn(3, ':');
            let line: usize = parts
                .next()
                .unwrap()
                .trim()
                .parse()
                .unwrap_or_else(|_| panic!("{name}: {msg}"));
            let col: usize = parts
                .next()
                .unwrap()
                .trim()
                .parse()
                .unwrap_or_else(|_| panic!("{name}: {msg}"));
            assert!(line >= 1 && col >= 1);
            n += 1;
        }
    }
    assert!(n >= 15, "only {n} bad shield specs");
    assert_eq!(
        std::fs::read_dir(&out).unwrap().count(),
        0,
        "a failed build wrote something"
    );
    // A missing file is bad input too.
    let o = run(&[
        "build",
        "/nonexistent/spec.toml",
        "--out-dir",
        out.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(2));
}

#[test]
fn corrupted_tables_are_refused_with_exit_1() {
    let dir = tmpdir("corrupt");
    let spec = small_spec(&dir);
    let j = build_json(&spec, &dir.join("t"), &[]);
    let path = PathBuf::from(j["path"].as_str().unwrap());
    let bytes = std::fs::read(&path).unwrap();
    // One flipped bit deep inside, and a truncation.
    let mut flipped = bytes.clone();
    let mid = flipped.len() / 2;
    flipped[mid] ^= 0x10;
    let f1 = dir.join("flipped.shield");
    std::fs::write(&f1, &flipped).unwrap();
    let f2 = dir.join("short.shield");
    std::fs::write(&f2, &bytes[..bytes.len() - 3]).unwrap();
    for f in [&f1, &f2] {
        for cmd in ["inspect", "verify"] {
            let o = run(&[cmd, f.to_str().unwrap()]);
            assert_eq!(
                o.status.code(),
                Some(1),
                "{cmd} {}: {}",
                f.display(),
                stdout(&o)
            );
            assert!(stderr(&o).contains("invalid table"), "{}", stderr(&o));
        }
    }
    // The intact table passes inspect and verify.
    let o = run(&["verify", path.to_str().unwrap(), "--samples", "40"]);
    assert!(o.status.success(), "{}{}", stdout(&o), stderr(&o));
}

#[test]
fn inspect_and_query_json_contracts() {
    let dir = tmpdir("json");
    let spec = small_spec(&dir);
    let j = build_json(&spec, &dir.join("t"), &[]);
    let path = j["path"].as_str().unwrap().to_owned();
    let o = run(&["inspect", &path, "--json"]);
    assert!(o.status.success());
    let v: serde_json::Value = serde_json::from_str(&stdout(&o)).unwrap();
    assert_eq!(v["format_version"], 1);
    assert_eq!(v["hash"], j["hash"]);
    assert_eq!(v["name"], "grid3x3");
    assert_eq!(v["grid"]["rows"], 3);
    assert_eq!(v["grid"]["cell_size"], 10.0);
    assert_eq!(v["spec"]["guard"]["xy"], 0.05);
    let flights = v["flights"].as_array().unwrap();
    assert_eq!(flights.len(), 25);
    for f in flights {
        assert!(f["verified"].as_bool().unwrap());
        assert!(f["t_end"].as_f64().unwrap() >= f["duration"].as_f64().unwrap());
        let w = f["windows"].as_array().unwrap();
        assert_eq!(w[0]["t0"], 0.0);
        assert_eq!(w.last().unwrap()["t1"], f["t_end"]);
        assert!(w.iter().all(|w| !w["cells"].as_array().unwrap().is_empty()));
    }
    // A 3×3 scenario on that table: obstacle in the middle.
    let sc = dir.join("mini.toml");
    std::fs::write(
        &sc,
        "name = \"mini\"\nshield = \"grid3x3.toml\"\nstart = [0, 0]\nmap = [\". . W\", \". # .\", \"4 . .\"]\n\n[fire]\nperiod = 20.0\nkernel = [[0, 0, 0], [0, 1, 0], [0, 0, 0]]\ndivisor = 1\n",
    )
    .unwrap();
    let o = run(&[
        "query",
        sc.to_str().unwrap(),
        "--cell",
        "0,0",
        "--phase",
        "0",
        "--all",
        "--table",
        &path,
        "--json",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_str(&stdout(&o)).unwrap();
    let a = v.as_array().unwrap();
    assert_eq!(a.len(), 9);
    let get = |r: u64, c: u64| {
        a.iter()
            .find(|x| x["goal"][0] == r && x["goal"][1] == c)
            .unwrap()
    };
    assert_eq!(get(0, 1)["safe"], true);
    assert_eq!(get(1, 1)["safe"], false); // the obstacle itself
    assert_eq!(get(2, 2)["safe"], false); // diagonal through the obstacle
    assert!(get(2, 2)["reason"].as_str().unwrap().contains("obstacle"));
    // Bad phase / goal are bad input.
    let o = run(&[
        "query",
        sc.to_str().unwrap(),
        "--cell",
        "0,0",
        "--phase",
        "20",
        "--goal",
        "0,1",
        "--table",
        &path,
    ]);
    assert_eq!(o.status.code(), Some(2));
    let o = run(&[
        "query",
        sc.to_str().unwrap(),
        "--cell",
        "0,0",
        "--goal",
        "3,0",
        "--table",
        &path,
    ]);
    assert_eq!(o.status.code(), Some(2));
    // Every command has --help.
    for cmd in [
        "build",
        "inspect",
        "query",
        "verify",
        "plot",
        "bench",
        "bench-reach",
    ] {
        let o = run(&[cmd, "--help"]);
        assert!(o.status.success() && stdout(&o).contains("Usage"), "{cmd}");
    }
}
