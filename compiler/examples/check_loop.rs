//! A plain loop of random `check` queries on one table and scenario, for
//! profilers (`valgrind --tool=callgrind`, `perf record`): no batching, no
//! histograms, nothing but the query. `N` sets the number of queries.
//!
//! `cargo run --release -p shieldc --example check_loop -- TABLE SCENARIO`

use forshield_runtime::env::Tank;
use forshield_runtime::file::TableFile;
use forshield_runtime::shield::{Obs, Phase, Scratch, Shield};
use rand::{Rng, SeedableRng};
use std::path::Path;
fn main() {
    let a: Vec<String> = std::env::args().collect();
    let tf = TableFile::open(&a[1]).unwrap();
    let sc = shieldc::spec::load_scenario(Path::new(&a[2])).unwrap();
    let model = shieldc::bench::scenario_model(&sc).unwrap();
    let sh = Shield::new(tf.table(), model);
    let mut buf = vec![0u8; sh.scratch_len()];
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    let n: usize = std::env::var("N")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(2_000_000);
    let t = std::time::Instant::now();
    let mut safe = 0;
    for _ in 0..n {
        let phase = if rng.random_bool(0.25) {
            Phase::Unknown
        } else {
            Phase::Known(rng.random_range(0.0..model.period()))
        };
        let o = Obs {
            cell: (rng.random_range(0..sc.rows), rng.random_range(0..sc.cols)),
            tank: Tank::Full,
            phase,
        };
        let g = (rng.random_range(0..sc.rows), rng.random_range(0..sc.cols));
        let v = sh
            .check(&sc.map, sc.rows, sc.cols, o, g, &mut Scratch::new(&mut buf))
            .unwrap();
        safe += v.is_safe() as usize;
    }
    println!(
        "{} ns/check, {safe} safe",
        t.elapsed().as_nanos() as f64 / n as f64
    );
}
