//! Feasibility probe: runs the Taylor-model engine on one flight of a spec
//! (default: the thesis guard) and prints, every 0.5 s, the polynomial part's
//! deviation range and the error zonotope's hull, in guard units.
//! Usage: tm_probe [dr dc] [spec.toml] [fraction]
use shieldc::tm::{self, TmConfig};
fn main() {
    let a: Vec<String> = std::env::args().collect();
    let dr: i32 = a.get(1).and_then(|s| s.parse().ok()).unwrap_or(0);
    let dc: i32 = a.get(2).and_then(|s| s.parse().ok()).unwrap_or(0);
    let path = a
        .get(3)
        .cloned()
        .filter(|s| !s.is_empty())
        .unwrap_or_else(|| {
            format!(
                "{}/../scenarios/grid4x4-thesis-guard.toml",
                env!("CARGO_MANIFEST_DIR")
            )
        });
    let frac: f64 = a.get(4).and_then(|s| s.parse().ok()).unwrap_or(1.0);
    let spec = shieldc::spec::load_spec(std::path::Path::new(&path)).expect("spec");
    let mut prob = shieldc::compile::flight_problem(&spec, [dr, dc]);
    let g = prob.guard;
    prob.guard = g.map(|x| x * frac);
    // SCALES="s0,...,s8": per-component guard scales (overrides fraction).
    if let Ok(v) = std::env::var("SCALES") {
        let sc: Vec<f64> = v.split(',').map(|x| x.parse().unwrap()).collect();
        prob.guard = core::array::from_fn(|i| g[i] * sc[i]);
    }
    let t0 = std::time::Instant::now();
    let mut next = 0.0;
    let mut cfg = TmConfig::default();
    if let Ok(v) = std::env::var("AFF") {
        cfg.affine_errors = v == "1";
    }
    if let Ok(v) = std::env::var("TMJ") {
        cfg.tm_jacobian = v == "1";
    }
    if let Ok(v) = std::env::var("GENS") {
        cfg.max_generators = v.parse().unwrap();
    }
    if let Ok(v) = std::env::var("JORD") {
        cfg.jacobian_order = v.parse().unwrap();
    }
    if let Ok(v) = std::env::var("STEP") {
        cfg.step = v.parse().unwrap();
    }
    let tube = tm::tube_observed(&prob, &cfg, &mut |t, d, z| {
        if t + 1e-9 >= next {
            next += std::env::var("EVERY")
                .ok()
                .and_then(|s| s.parse().ok())
                .unwrap_or(0.5);
            let f = |v: Vec<f64>| {
                v.iter()
                    .map(|x| format!("{:8.3e}", x))
                    .collect::<Vec<_>>()
                    .join(" ")
            };
            println!(
                "t={:6.2} dev/g {}",
                t,
                f((0..9).map(|i| d[i].mag() / prob.guard[i]).collect())
            );
            println!(
                "         zon/g {}",
                f((0..9).map(|i| z[i] / prob.guard[i]).collect())
            );
        }
    });
    println!(
        "{:?} t*={} steps={} max_hw_xy={:.3} time={:.2}s",
        tube.status,
        tube.t_end,
        tube.steps.len(),
        tube.max_half_width_xy,
        t0.elapsed().as_secs_f64()
    );
}
