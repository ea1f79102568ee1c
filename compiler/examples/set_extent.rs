//! How far the true reach set of one flight extends: simulate the 512
//! corners of a spec's guard box plus uniform samples (model::simulate, RK4
//! at 1 ms), print the largest |deviation| from the reference per state
//! component (in guard units) at a few times, and the largest x/y
//! deviation over the whole flight (m) — the denominator of the tightness
//! ratio for a tube's largest x/y half-width.
//! Usage: set_extent SPEC.toml dr dc [samples]
use rand::SeedableRng;
use shieldc::compile;
use shieldc::model;

fn main() {
    let a: Vec<String> = std::env::args().collect();
    let spec = shieldc::spec::load_spec(std::path::Path::new(&a[1])).expect("spec");
    let d = [a[2].parse().unwrap(), a[3].parse().unwrap()];
    let n: usize = a.get(4).and_then(|s| s.parse().ok()).unwrap_or(1000);
    let prob = compile::flight_problem(&spec, d);
    let (p, leg, g) = (prob.params, prob.leg, prob.guard);
    let t_end = leg.duration;
    let times = [0.25, 0.5, 1.0, 1.5, 2.0, 2.5, 3.0, 4.0, 5.0];
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
    let mut at = vec![[0.0f64; 9]; times.len()];
    let mut xy: f64 = 0.0;
    for k in 0..n {
        let x0 = compile::guard_sample(&g, spec.grid.altitude, k, &mut rng);
        let steps = (t_end / 1e-3).ceil() as usize;
        model::simulate(&p, &leg, x0, 0.0, t_end, steps, |t, x| {
            let r = model::reference_state(&model::reference(&p, &leg, t));
            xy = xy.max((x[0] - r[0]).abs()).max((x[1] - r[1]).abs());
            for (j, &ts) in times.iter().enumerate() {
                if (t - ts).abs() < 5e-4 {
                    for i in 0..9 {
                        at[j][i] = at[j][i].max((x[i] - r[i]).abs() / g[i]);
                    }
                }
            }
        });
    }
    for (j, &ts) in times.iter().enumerate().filter(|(_, &t)| t <= t_end) {
        let row: Vec<String> = at[j].iter().map(|v| format!("{v:6.3}")).collect();
        println!("t={ts:4.2} {}", row.join(" "));
    }
    println!("largest x/y deviation over [0, T]: {xy:.4} m ({n} samples)");
}
