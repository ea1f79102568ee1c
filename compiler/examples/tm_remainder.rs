//! How pessimistic is one validated Taylor-model step? For d = (0, 1), the
//! full thesis guard and the first step [0, 0.02 s]: the remainder bound of
//! `tm::tm_step` per state component vs the largest sampled
//! |true deviation - p(xi, 1)| over 4,000 initial states (512 corners + random),
//! simulated with `model::simulate` (200 RK4 sub-steps). Used in docs/SOUNDNESS.md.
use shieldc::model;
use shieldc::tm::{self, Tm};
fn main() {
    let p = model::Params::default();
    let leg = model::Leg::new(&p, [0.0, 0.0, 10.0], [10.0, 0.0, 10.0]);
    let guard = [1.0, 1.0, 0.5, 0.5, 0.5, 0.5, 0.1, 0.1, 0.1];
    let (t0, h) = (0.0, 0.02);
    let rf = tm::reference_tm(&p, &leg, t0, h);
    let x0: [Tm; 9] = core::array::from_fn(|i| Tm::xi(i, 0.0, guard[i]));
    let x = tm::tm_step(&p, &rf, &x0, h).unwrap();
    let mut worst = [0.0f64; 9];
    let mut s = 12345u64;
    for n in 0..4000 {
        let xi: [f64; 9] = core::array::from_fn(|i| {
            if n < 512 {
                if n >> i & 1 == 1 {
                    1.0
                } else {
                    -1.0
                }
            } else {
                s ^= s << 13;
                s ^= s >> 7;
                s ^= s << 17;
                (s % 20001) as f64 / 10000.0 - 1.0
            }
        });
        let xr0 = model::reference_state(&model::reference(&p, &leg, t0));
        let st: [f64; 9] = core::array::from_fn(|i| xr0[i] + guard[i] * xi[i]);
        let e = model::simulate(&p, &leg, st, t0, t0 + h, 200, |_, _| {});
        let xr1 = model::reference_state(&model::reference(&p, &leg, t0 + h));
        for i in 0..9 {
            let d = (e[i] - xr1[i]) - x[i].eval(&xi, 1.0);
            worst[i] = worst[i].max(d.abs());
        }
    }
    for i in 0..9 {
        println!(
            "{i}: bound {:.3e}  sampled |true - p(xi,1)| {:.3e}  ratio {:.1}",
            x[i].r.mag(),
            worst[i],
            x[i].r.mag() / worst[i]
        );
    }
}
