//! The model against `golden/model.json` (copied into tests/fixtures):
//! vector field and controller outputs to 1e-9 relative, closed-loop
//! trajectories to 1e-6 absolute, feed-forward alone reproducing the
//! reference.

use serde_json::Value;
use shieldc::model::{self, Leg, Params};

fn golden() -> Value {
    serde_json::from_str(include_str!("fixtures/model.json")).unwrap()
}

fn arr<const N: usize>(v: &Value) -> [f64; N] {
    let a = v.as_array().unwrap();
    assert_eq!(a.len(), N);
    core::array::from_fn(|i| a[i].as_f64().unwrap())
}

fn params(g: &Value) -> Params {
    let p = &g["params"];
    let f = |k: &str| p[k].as_f64().unwrap();
    assert_eq!(g["gravity"].as_f64().unwrap(), model::G);
    Params {
        mass: f("mass"),
        v_max: f("v_max"),
        a_max: f("a_max"),
        t_min: f("t_min"),
        kp_z: f("kp_z"),
        kd_z: f("kd_z"),
        kp_xy: f("kp_xy"),
        kd_xy: f("kd_xy"),
        k_att: f("k_att"),
    }
}

fn close_rel(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol * b.abs().max(1.0)
}

#[test]
fn durations() {
    let g = golden();
    let p = params(&g);
    for c in g["durations"].as_array().unwrap() {
        let d = c["distance"].as_f64().unwrap();
        let t = c["T"].as_f64().unwrap();
        assert!(
            close_rel(p.duration(d), t, 1e-12),
            "T({d}) = {} != {t}",
            p.duration(d)
        );
    }
}

#[test]
fn vector_field_and_controller() {
    let g = golden();
    let p = params(&g);
    let cases = g["vector_field"].as_array().unwrap();
    assert!(cases.len() >= 20);
    for c in cases {
        let leg = Leg::new(&p, arr(&c["r0"]), arr(&c["r1"]));
        assert!(close_rel(leg.duration, c["T"].as_f64().unwrap(), 1e-12));
        let t = c["t"].as_f64().unwrap();
        let x: [f64; 9] = arr(&c["x"]);
        let rf = model::reference(&p, &leg, t);
        let r = &c["reference"];
        for (name, got) in [
            ("pos", rf.pos),
            ("vel", rf.vel),
            ("acc", rf.ff.acc),
            ("jerk", rf.jerk),
        ] {
            let want: [f64; 3] = arr(&r[name]);
            for i in 0..3 {
                assert!(
                    close_rel(got[i], want[i], 1e-9),
                    "{name}[{i}] at t={t}: {} vs {}",
                    got[i],
                    want[i]
                );
            }
        }
        let (gamma, omega) = model::inputs(&p, &leg, t, &x);
        assert!(
            close_rel(gamma, c["thrust"].as_f64().unwrap(), 1e-9),
            "thrust at t={t}"
        );
        let want: [f64; 3] = arr(&c["body_rates"]);
        for i in 0..3 {
            assert!(
                close_rel(omega[i], want[i], 1e-9),
                "omega[{i}] at t={t}: {} vs {}",
                omega[i],
                want[i]
            );
        }
        let xdot = model::rhs(&p, &leg, t, &x);
        let want: [f64; 9] = arr(&c["xdot"]);
        for i in 0..9 {
            assert!(
                close_rel(xdot[i], want[i], 1e-9),
                "xdot[{i}] at t={t}: {} vs {}",
                xdot[i],
                want[i]
            );
        }
    }
}

#[test]
fn closed_loop_trajectories() {
    let g = golden();
    let p = params(&g);
    for c in g["trajectories"].as_array().unwrap() {
        let leg = Leg::new(&p, arr(&c["r0"]), arr(&c["r1"]));
        let x0: [f64; 9] = arr(&c["x0"]);
        let samples = c["samples"].as_array().unwrap();
        let mut x = x0;
        let mut t = 0.0;
        for s in samples {
            let ts = s["t"].as_f64().unwrap();
            let n = ((ts - t) / 1e-3).round() as usize;
            if n > 0 {
                x = model::simulate(&p, &leg, x, t, ts, n, |_, _| {});
            }
            t = ts;
            let want: [f64; 9] = arr(&s["x"]);
            for i in 0..9 {
                assert!(
                    (x[i] - want[i]).abs() <= 1e-6,
                    "x[{i}] at t={ts}: {} vs {}",
                    x[i],
                    want[i]
                );
            }
        }
    }
}

#[test]
fn feed_forward_reproduces_reference() {
    let p = Params::default();
    for r1 in [
        [10.0, 0.0, 10.0],
        [30.0, 30.0, 10.0],
        [-20.0, 10.0, 10.0],
        [0.0, -70.0, 10.0],
    ] {
        let leg = Leg::new(&p, [0.0, 0.0, 10.0], r1);
        let x0 = model::reference_state(&model::reference(&p, &leg, 0.0));
        let n = (leg.duration / 1e-3).ceil() as usize;
        let x = model::simulate(&p, &leg, x0, 0.0, leg.duration, n, |t, x| {
            // Stays on the reference the whole way.
            let xr = model::reference_state(&model::reference(&p, &leg, t));
            for i in 0..3 {
                assert!((x[i] - xr[i]).abs() < 1e-6);
            }
        });
        for i in 0..3 {
            assert!(
                (x[i] - r1[i]).abs() <= 1e-6,
                "end {i}: {} vs {}",
                x[i],
                r1[i]
            );
        }
    }
}
