//! What one `peri` verification costs with and without the per-run tube
//! cache, against `fsh`'s table lookup, on random states of a scenario:
//!
//! ```sh
//! cargo run --release -p forshield-learner --example peri_cost -- scenarios/scenario1.toml 200
//! ```
//!
//! Single-threaded. Prints seconds per verification for each, and checks
//! that all three agree.

use std::path::PathBuf;
use std::time::Instant;

use forshield_learner::env::State;
use forshield_learner::safety::{Checker, Method, Shared};
use forshield_learner::World;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn main() {
    let mut args = std::env::args().skip(1);
    let path = PathBuf::from(
        args.next()
            .unwrap_or_else(|| "scenarios/scenario1.toml".into()),
    );
    let n: usize = args.next().and_then(|s| s.parse().ok()).unwrap_or(200);
    let w = World::load(&path, None).expect("scenario loads");
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let cases: Vec<(State, (u32, u32))> = (0..n)
        .map(|_| {
            let mut s = State::initial(&w);
            for _ in 0..rng.random_range(0..6) {
                let g = w.cell_of(rng.random_range(0..w.cells()));
                s.step(&w, g);
            }
            let g = w.cell_of(rng.random_range(0..w.cells()));
            (s, g)
        })
        .collect();
    let mut run = |method: Method, cache: bool| {
        let shared = Shared::new(&w, method, cache).expect("shared state");
        let mut c = Checker::with_shared(&w, method, &shared);
        let t0 = Instant::now();
        let v: Vec<bool> = cases
            .iter()
            .map(|(s, g)| c.verify(&w, s, *g, &mut rng))
            .collect();
        (v, t0.elapsed().as_secs_f64(), c.counters)
    };
    let (fsh, tf, _) = run(Method::Fsh, false);
    let (cached, tc, cc) = run(Method::Peri, true);
    let (fresh, tu, cu) = run(Method::Peri, false);
    assert_eq!(fsh, cached, "peri (cached) disagrees with fsh");
    assert_eq!(fsh, fresh, "peri (per query) disagrees with fsh");
    let k = n as f64;
    println!(
        "{}: {n} random (state, goal) verifications, {} unsafe",
        w.name,
        fsh.iter().filter(|&&s| !s).count()
    );
    println!("fsh (table):        {:.3e} s per verification", tf / k);
    println!(
        "peri, cached:       {:.3e} s per verification ({} tubes computed in {:.2} s)",
        tc / k,
        cc.tube_computations,
        cc.tube_seconds
    );
    println!(
        "peri, per query:    {:.3e} s per verification ({} tubes computed in {:.2} s)",
        tu / k,
        cu.tube_computations,
        cu.tube_seconds
    );
}
