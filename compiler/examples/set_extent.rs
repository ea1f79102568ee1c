use shieldc::model::{self, Leg, Params};
fn main() {
    let p = Params::default();
    let leg = Leg::new(&p, [0.0, 0.0, 10.0], [10.0, 0.0, 10.0]);
    let g = [1.0, 1.0, 0.5, 0.5, 0.5, 0.5, 0.1, 0.1, 0.1];
    let times = [0.25, 0.5, 1.0, 1.5, 2.0, 3.0, 4.0, 5.0];
    let mut mx = vec![[0.0f64; 9]; times.len()];
    for k in 0..512usize {
        let mut x = model::reference_state(&model::reference(&p, &leg, 0.0));
        for i in 0..9 {
            x[i] += g[i] * if k >> i & 1 == 1 { 1.0 } else { -1.0 };
        }
        let mut t = 0.0;
        for (j, &ts) in times.iter().enumerate() {
            let n = ((ts - t) / 1e-3f64).round() as usize;
            x = model::simulate(&p, &leg, x, t, ts, n, |_, _| {});
            t = ts;
            let xr = model::reference_state(&model::reference(&p, &leg, ts));
            for i in 0..9 {
                mx[j][i] = mx[j][i].max((x[i] - xr[i]).abs() / g[i]);
            }
        }
    }
    for (j, &ts) in times.iter().enumerate() {
        println!(
            "t={ts:4.2} {}",
            mx[j]
                .iter()
                .map(|v| format!("{v:6.3}"))
                .collect::<Vec<_>>()
                .join(" ")
        );
    }
}
