//! Measures the Taylor-model engine on every displacement of a spec, with the
//! spec's guard scaled by each given fraction: verified or not, t*, steps,
//! time per tube, and tightness (largest x/y deviation half-width of the
//! tube at step ends vs the largest sampled |x - x_ref|, |y - y_ref| of 600
//! simulated flights from the scaled guard: 512 corners + 88 random; RK4
//! h = 2e-3, over [0, t*]).
//!
//! Usage: tm_guard SPEC.toml FRACTION... [--reach] [--no-sample]
//! `--reach` also times `reach::tube` on the same problems.
use rand::{Rng, SeedableRng};
use shieldc::compile::{displacements, flight_problem};
use shieldc::flight::Status;
use shieldc::model;
use shieldc::tm::{self, TmConfig};
use std::time::Instant;

fn sampled_dev_xy(prob: &shieldc::reach::FlightProblem, t_end: f64, alt: f64) -> f64 {
    let p = prob.params;
    let leg = prob.leg;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
    let h = 2e-3;
    let n = (t_end / h).ceil() as usize;
    let refs: Vec<_> = (0..=2 * n)
        .map(|k| model::reference(&p, &leg, k as f64 * h / 2.0))
        .collect();
    let mut worst = 0.0f64;
    for s in 0..600 {
        let mut x: [f64; 9] = core::array::from_fn(|i| {
            let u = if s < 512 {
                if s >> i & 1 == 1 {
                    1.0
                } else {
                    -1.0
                }
            } else {
                rng.random_range(-1.0..=1.0)
            };
            (if i == 2 { alt } else { 0.0 }) + prob.guard[i] * u
        });
        for k in 0..n {
            let f = |r: &model::RefPoint<f64>, x: &[f64; 9]| model::closed_loop(&p, r, x);
            let add = |x: &[f64; 9], d: &[f64; 9], c: f64| -> [f64; 9] {
                core::array::from_fn(|i| x[i] + c * d[i])
            };
            let k1 = f(&refs[2 * k], &x);
            let k2 = f(&refs[2 * k + 1], &add(&x, &k1, h / 2.0));
            let k3 = f(&refs[2 * k + 1], &add(&x, &k2, h / 2.0));
            let k4 = f(&refs[2 * k + 2], &add(&x, &k3, h));
            x = core::array::from_fn(|i| {
                x[i] + h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
            });
            let r = &refs[2 * k + 2];
            worst = worst
                .max((x[0] - r.pos[0]).abs())
                .max((x[1] - r.pos[1]).abs());
        }
    }
    worst
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let path = &args[0];
    let with_reach = args.iter().any(|a| a == "--reach");
    let sample = !args.iter().any(|a| a == "--no-sample");
    let fracs: Vec<f64> = args[1..].iter().filter_map(|a| a.parse().ok()).collect();
    let spec = shieldc::spec::load_spec(std::path::Path::new(path)).expect("spec");
    let cfg = TmConfig::default();
    for &frac in &fracs {
        println!("# {path} guard x {frac}");
        println!("d        T(d)    tm_status            t*       steps  tm_time_s  tube_hw_xy  sampled_xy  reach_status  reach_time_s");
        let (mut nver, mut ttot, mut rtot) = (0, 0.0, 0.0);
        for d in displacements(spec.grid.rows, spec.grid.cols) {
            let mut prob = flight_problem(&spec, d);
            prob.guard = prob.guard.map(|g| g * frac);
            let t0 = Instant::now();
            let tube = tm::tube(&prob, &cfg);
            let dt = t0.elapsed().as_secs_f64();
            ttot += dt;
            let ver = tube.status == Status::Verified;
            nver += ver as usize;
            let sd = if sample && ver {
                format!(
                    "{:.4}",
                    sampled_dev_xy(&prob, tube.t_end, spec.grid.altitude)
                )
            } else {
                "-".into()
            };
            let (rs, rt) = if with_reach {
                let t0 = Instant::now();
                let rtube = shieldc::reach::tube(&prob, &shieldc::reach::ReachConfig::default());
                let rt = t0.elapsed().as_secs_f64();
                rtot += rt;
                (format!("{:?}", rtube.status), format!("{rt:.3}"))
            } else {
                ("-".into(), "-".into())
            };
            println!(
                "{:<8} {:6.3}  {:<20} {:7.3}  {:5}  {:9.3}  {:10.4}  {:>10}  {:<12}  {}",
                format!("{},{}", d[0], d[1]),
                prob.leg.duration,
                format!("{:?}", tube.status),
                tube.t_end,
                tube.steps.len(),
                dt,
                tube.max_half_width_xy,
                sd,
                rs,
                rt
            );
        }
        println!("# verified {nver}/49, tm total {ttot:.1} s, reach total {rtot:.1} s\n");
    }
}
