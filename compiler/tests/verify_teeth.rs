//! `shieldc verify` finds a tube that is too narrow, and forgives only the
//! simulation's own rounding (`verify::rounding_allowance`).

use forshield_runtime::table::Table;
use shieldc::{archive, build, compile, provenance, spec, verify};

fn check(bytes: &[u8], samples: usize) -> verify::VerifyReport {
    let t = Table::from_bytes(bytes).expect("table");
    let prov = provenance::decode(t.provenance_bytes()).expect("provenance");
    let arch = archive::decode(t.archive_bytes(), 1 << 31).expect("archive");
    verify::run(&t, &prov, &arch, samples, 1)
}

#[test]
fn a_narrowed_box_is_found_and_rounding_is_forgiven() {
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../scenarios/grid4x4.toml"
    ))
    .expect("spec")
    .replace("rows = 4", "rows = 1")
    .replace("cols = 4", "cols = 2");
    let spec = spec::parse_spec(&text, "row.toml", "row").expect("spec parses");
    let cfg = compile::CompileConfig::default();
    let (bytes, mut flights) = build::table_bytes(&spec, &cfg, &|| {}).expect("builds");
    let r = check(&bytes, 40);
    assert!(r.violations.is_empty(), "{:?}", r.violations);
    assert!(r.states_checked > 0);
    // The allowance is the rounding of n steps, nothing like a tube's width.
    assert!(verify::rounding_allowance(41_000, 10.0) < 2e-10);
    // Narrow flight (0, 1)'s z enclosure 1000-fold over its first second
    // (the archive keeps one hull per footprint window): the samples leave
    // it by far more than the allowance.
    let f = flights
        .iter_mut()
        .find(|f| f.d == [0, 1])
        .expect("flight (0, 1)");
    for s in f.steps.iter_mut().filter(|s| s.t1 <= 1.0) {
        let mid = 0.5 * (s.lo[2] + s.hi[2]);
        let half = 0.5 * (s.hi[2] - s.lo[2]);
        (s.lo[2], s.hi[2]) = (mid - 1e-3 * half, mid + 1e-3 * half);
    }
    let narrowed = build::encode_table(&spec, &cfg, &flights).expect("encodes");
    let r = check(&narrowed, 40);
    assert!(!r.violations.is_empty(), "a box narrowed 1000-fold passed");
    assert!(
        r.violations.iter().all(|v| v.contains("state[2]")),
        "{:?}",
        r.violations
    );
}
