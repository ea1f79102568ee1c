//! The true difference `δ = e_d − e_h` between a flight and the hover
//! started from the same initial states (512 corners of `Grd(origin)` and
//! 88 uniform samples, RK4 at 2,000 steps per second), at a few times:
//! its largest component, the size of its least-squares affine fit in the
//! initial state and the largest residual of that fit (all in guard
//! units), and the hover's own largest deviation. What `delta` bounds,
//! measured (docs/SOUNDNESS.md, "Why the shared middle fails").
//! Usage: true_difference SPEC.toml dr dc
use shieldc::model::{reference, reference_state, simulate};
fn main() {
    let a: Vec<String> = std::env::args().collect();
    let spec = shieldc::spec::load_spec(std::path::Path::new(&a[1])).unwrap();
    let d = [a[2].parse().unwrap(), a[3].parse().unwrap()];
    let prob = shieldc::compile::flight_problem(&spec, d);
    let hov = shieldc::compile::flight_problem(&spec, [0, 0]);
    let p = &prob.params;
    let g = prob.guard;
    let times = [0.5, 1.0, 1.5, 2.0, 2.5, 3.0, 3.5];
    let mut rng = 12345u64;
    let mut rnd = || {
        rng ^= rng << 13;
        rng ^= rng >> 7;
        rng ^= rng << 17;
        (rng >> 11) as f64 / (1u64 << 53) as f64
    };
    let ns = 600;
    let mut xs = Vec::new();
    let mut ds: Vec<Vec<[f64; 9]>> = vec![Vec::new(); times.len()];
    let mut es: Vec<Vec<[f64; 9]>> = vec![Vec::new(); times.len()];
    for s in 0..ns {
        let u: [f64; 9] = core::array::from_fn(|i| {
            if s < 512 {
                if (s >> i) & 1 == 1 {
                    1.0
                } else {
                    -1.0
                }
            } else {
                2.0 * rnd() - 1.0
            }
        });
        let x0r = reference_state(&reference(p, &prob.leg, 0.0));
        let x0: [f64; 9] = core::array::from_fn(|i| x0r[i] + u[i] * g[i]);
        let mut t0 = 0.0;
        let (mut xd, mut xh) = (x0, x0);
        for (j, &t) in times.iter().enumerate() {
            let n = ((t - t0) * 2000.0) as usize;
            xd = simulate(p, &prob.leg, xd, t0, t, n, |_, _| {});
            xh = simulate(p, &hov.leg, xh, t0, t, n, |_, _| {});
            let rd = reference_state(&reference(p, &prob.leg, t));
            let rh = reference_state(&reference(p, &hov.leg, t));
            ds[j].push(core::array::from_fn(|i| {
                ((xd[i] - rd[i]) - (xh[i] - rh[i])) / g[i]
            }));
            es[j].push(core::array::from_fn(|i| (xh[i] - rh[i]) / g[i]));
            t0 = t;
        }
        xs.push(u);
    }
    // Least squares affine fit per component.
    for (j, &t) in times.iter().enumerate() {
        let mut amax = 0.0f64;
        let mut rmax = 0.0f64;
        let mut emax = 0.0f64;
        for c in 0..9 {
            let m =
                nalgebra::DMatrix::from_fn(ns, 10, |r, k| if k == 0 { 1.0 } else { xs[r][k - 1] });
            let y = nalgebra::DVector::from_fn(ns, |r, _| ds[j][r][c]);
            let sol = m.clone().svd(true, true).solve(&y, 1e-12).unwrap();
            let fit = &m * &sol;
            let res = (&y - fit).amax();
            let aff = sol.iter().map(|x| x.abs()).sum::<f64>();
            amax = amax.max(aff);
            rmax = rmax.max(res);
            emax = emax.max(es[j].iter().map(|e| e[c].abs()).fold(0.0, f64::max));
        }
        let dm = ds[j]
            .iter()
            .flat_map(|v| v.iter())
            .map(|x| x.abs())
            .fold(0.0, f64::max);
        println!(
            "t={t:.1} |δ|max {dm:.4} affine-mag {amax:.4} nonaffine {rmax:.4} |e_h| {emax:.3}"
        );
    }
}
