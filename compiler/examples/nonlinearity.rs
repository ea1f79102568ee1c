//! How nonlinear is the closed loop over the MODEL.md guard box? For the
//! flight to d = (0, 1): sample corners of the guard, simulate, and compare the
//! deviation from the reference with its linear part (central differences)
//! and with its odd part (which removes the quadratic terms). Printed per
//! time: max |deviation|, max |linearisation residual|, max |cubic residual|
//! per state component. Used in docs/SOUNDNESS.md.
use shieldc::model::{self, Leg, Params};
fn main() {
    let p = Params::default();
    let dc: f64 = std::env::args()
        .nth(1)
        .map(|s| s.parse().unwrap())
        .unwrap_or(1.0);
    let leg = Leg::new(&p, [0.0, 0.0, 10.0], [dc * 10.0, 0.0, 10.0]);
    let g = [1.0, 1.0, 0.5, 0.5, 0.5, 0.5, 0.1, 0.1, 0.1];
    let times = [0.25, 0.5, 1.0, 2.0, 3.0, 4.0, 5.0];
    let h: f64 = 1e-3;
    let dev = |e0: [f64; 9]| -> Vec<[f64; 9]> {
        let x0r = model::reference_state(&model::reference(&p, &leg, 0.0));
        let mut x0 = x0r;
        for i in 0..9 {
            x0[i] += e0[i];
        }
        let mut out = vec![];
        let mut x = x0;
        let mut t: f64 = 0.0;
        for &ts in &times {
            let n = ((ts - t) / h).round() as usize;
            x = model::simulate(&p, &leg, x, t, ts, n, |_, _| {});
            t = ts;
            let xr = model::reference_state(&model::reference(&p, &leg, ts));
            out.push(core::array::from_fn(|i| x[i] - xr[i]));
        }
        out
    };
    let mut rng = 12345u64;
    let mut rnd = || {
        rng ^= rng << 13;
        rng ^= rng >> 7;
        rng ^= rng << 17;
        (rng % 2) as f64 * 2.0 - 1.0
    };
    let mut worst_lin = vec![[0.0f64; 9]; times.len()];
    let mut worst_cub = vec![[0.0f64; 9]; times.len()];
    let mut worst_dev = vec![[0.0f64; 9]; times.len()];
    for _ in 0..60 {
        let e0: [f64; 9] = core::array::from_fn(|i| g[i] * rnd());
        let eps = 1e-4;
        let ep = dev(e0.map(|x| x * eps));
        let em = dev(e0.map(|x| -x * eps));
        let a = dev(e0);
        let b = dev(e0.map(|x| -x));
        for k in 0..times.len() {
            for i in 0..9 {
                let lin = (ep[k][i] - em[k][i]) / (2.0 * eps);
                let odd = (a[k][i] - b[k][i]) / 2.0;
                worst_lin[k][i] = f64::max(worst_lin[k][i], (a[k][i] - lin).abs());
                worst_cub[k][i] = f64::max(worst_cub[k][i], (odd - lin).abs());
                worst_dev[k][i] = f64::max(worst_dev[k][i], a[k][i].abs());
            }
        }
    }
    for k in 0..times.len() {
        let f = |v: &[f64; 9]| {
            v.iter()
                .map(|x| format!("{:.4}", x))
                .collect::<Vec<_>>()
                .join(" ")
        };
        println!(
            "t={} dev  {}\n      lin-resid {}\n      cubic     {}",
            times[k],
            f(&worst_dev[k]),
            f(&worst_lin[k]),
            f(&worst_cub[k])
        );
    }
}
