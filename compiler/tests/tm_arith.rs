//! Taylor-model arithmetic: at random points of the domain `ξ ∈ [-1,1]^9`,
//! `τ ∈ [0,1]` and random values of the operands' remainders, the f64
//! result of each operation on the represented functions lies in the
//! result's enclosure (polynomial value + remainder, with a 1e-12 slack for
//! the f64 evaluation of the test itself).

#![allow(clippy::needless_range_loop)] // parallel arrays indexed by component

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use shieldc::interval::Iv;
use shieldc::model;
use shieldc::scalar::Dual;
use shieldc::scalar::Scalar;
use shieldc::tm::poly::{Tm, Tm2, TmN, KT, NC2, NM};

fn random_tm(rng: &mut ChaCha8Rng, c0: f64, scale: f64, rem: f64) -> Tm {
    let mut t = Tm::constant(c0);
    for m in 0..NM {
        for k in 0..=KT {
            if (m, k) == (0, 0) || rng.random_range(0.0..1.0) < 0.5 {
                continue;
            }
            let deg = shieldc::tm::poly::degree_of(m) as i32;
            let s = scale * 0.3f64.powi(deg + k as i32 - 1);
            t.set_coef(m, k, s * rng.random_range(-1.0..1.0));
        }
    }
    let a = rem * rng.random_range(0.0..1.0);
    let b = rem * rng.random_range(0.0..1.0);
    t.r = Iv::new(-a, b);
    t
}

fn point(rng: &mut ChaCha8Rng) -> ([f64; 9], f64) {
    let mut xi: [f64; 9] = core::array::from_fn(|_| rng.random_range(-1.0..=1.0));
    // Corners too.
    if rng.random_range(0.0..1.0) < 0.2 {
        xi = xi.map(|x| x.signum());
    }
    (xi, rng.random_range(0.0..=1.0))
}

/// A function enclosed by `t`: its polynomial plus a constant in `t.r`.
fn value(t: &Tm, xi: &[f64; 9], tau: f64, u: f64) -> f64 {
    t.eval(xi, tau) + t.r.lo + u * (t.r.hi - t.r.lo)
}

/// A random point of the domain and, for each model, the value at it of a
/// function it encloses (remainder drawn at random); also the first model's
/// remainder draw, for operations that need the same function again.
fn sample(rng: &mut ChaCha8Rng, ts: [&Tm; 3]) -> ([f64; 9], f64, [f64; 3], f64) {
    let (xi, tau) = point(rng);
    let u: [f64; 3] = core::array::from_fn(|_| rng.random_range(0.0..=1.0));
    let v = core::array::from_fn(|i| value(ts[i], &xi, tau, u[i]));
    (xi, tau, v, u[0])
}

fn check<const N: usize>(name: &str, res: &TmN<N>, xi: &[f64; 9], tau: f64, truth: f64) {
    let p = res.eval(xi, tau);
    let slack = 1e-12 * (1.0 + p.abs() + truth.abs());
    assert!(
        truth >= p + res.r.lo - slack && truth <= p + res.r.hi + slack,
        "{name}: {truth} not in {p} + {:?}",
        res.r
    );
}

/// The exact (f64) result of the named operation on values `a`, `b` and a
/// positive `p` of functions its operands enclose (the identity for the
/// changes of order or storage).
fn exact(name: &str, a: f64, b: f64, p: f64) -> f64 {
    match name {
        "trunc" | "narrow" => a,
        "add" => a + b,
        "sub" => a - b,
        "mul" | "mul2" => a * b,
        "div" => a / p,
        "recip" => 1.0 / p,
        "sin" => a.sin(),
        "cos" => a.cos(),
        "atan" => a.atan(),
        "sqrt" => p.sqrt(),
        "scale" => a * -3.7,
        _ => unreachable!("{name}"),
    }
}

#[test]
fn operations_enclose_pointwise() {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    for trial in 0..300 {
        let (c1, c2, c3) = (
            rng.random_range(-2.0..2.0),
            rng.random_range(-2.0..2.0),
            rng.random_range(1.5..3.0),
        );
        let a = random_tm(&mut rng, c1, 0.3, 0.01);
        let b = random_tm(&mut rng, c2, 0.3, 0.01);
        let pos = random_tm(&mut rng, c3, 0.2, 0.01);
        let ops: Vec<(&str, Tm)> = vec![
            ("add", a + b),
            ("sub", a - b),
            ("mul", a * b),
            ("div", a / pos),
            ("sin", a.sin()),
            ("cos", a.cos()),
            ("sqrt", pos.sqrt()),
            ("atan", a.atan()),
            ("scale", a.scale(-3.7)),
            ("int", a.integrate_tau()),
        ];
        for _ in 0..40 {
            let (xi, tau, [va, vb, vp], ua) = sample(&mut rng, [&a, &b, &pos]);
            for (name, res) in &ops {
                let truth = match *name {
                    "int" => {
                        // ∫_0^τ of the function with a constant remainder value.
                        let n = 200;
                        let mut s = 0.0;
                        for k in 0..n {
                            let sig = tau * (k as f64 + 0.5) / n as f64;
                            s += value(&a, &xi, sig, ua);
                        }
                        // Midpoint rule error for a cubic in σ: tiny; allow it.
                        let s = s * tau / n as f64;
                        let r = res.eval(&xi, tau);
                        assert!(
                            s >= r + res.r.lo - 1e-5 && s <= r + res.r.hi + 1e-5,
                            "int trial {trial}"
                        );
                        continue;
                    }
                    _ => exact(name, va, vb, vp),
                };
                check(name, res, &xi, tau, truth);
            }
            // Range encloses values.
            assert!(a.range().lo <= va + 1e-12 && va <= a.range().hi + 1e-12);
        }
    }
}

/// Lower-order models (`Tm::truncated`) and operations mixing orders still
/// enclose: truncation moves the dropped terms into the remainder, and a
/// mixed operation works at the lower order.
#[test]
fn lower_orders_enclose_pointwise() {
    let mut rng = ChaCha8Rng::seed_from_u64(17);
    for _ in 0..150 {
        let (c1, c2) = (rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0));
        let a = random_tm(&mut rng, c1, 0.3, 0.01);
        let b = random_tm(&mut rng, c2, 0.3, 0.01);
        let pos = random_tm(&mut rng, 2.0, 0.2, 0.01);
        for d in 0..shieldc::tm::poly::DEG {
            let (at, bt) = (a.truncated(d), b.truncated(d));
            assert_eq!(at.d as usize, d);
            let ops: Vec<(&str, Tm)> = vec![
                ("trunc", at),
                ("mul", at * b),
                ("mul2", a * bt),
                ("add", a + bt),
                ("sin", at.sin()),
                ("cos", at.cos()),
                ("atan", at.atan()),
                ("sqrt", pos.truncated(d).sqrt()),
                ("div", a / pos.truncated(d)),
            ];
            for (_, t) in &ops {
                // Live coefficients only up to the order.
                for m in 0..NM {
                    if shieldc::tm::poly::degree_of(m) > t.d as usize {
                        assert!((0..=KT).all(|k| t.coef(m, k) == 0.0));
                    }
                }
            }
            for _ in 0..30 {
                let (xi, tau, [va, vb, vp], _) = sample(&mut rng, [&a, &b, &pos]);
                for (name, res) in &ops {
                    check(name, res, &xi, tau, exact(name, va, vb, vp));
                }
            }
        }
    }
}

/// Models in the compact storage of order ≤ 2 (`Tm2`, the Jacobian's):
/// narrowing keeps the functions, and every operation on them encloses.
#[test]
fn compact_storage_encloses_pointwise() {
    let mut rng = ChaCha8Rng::seed_from_u64(23);
    for _ in 0..150 {
        let (c1, c2) = (rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0));
        let a = random_tm(&mut rng, c1, 0.3, 0.01);
        let b = random_tm(&mut rng, c2, 0.3, 0.01);
        let pos = random_tm(&mut rng, 2.0, 0.2, 0.01);
        for d in [1, 2, 3] {
            let (an, bn, pn): (Tm2, Tm2, Tm2) = (a.narrow(d), b.narrow(d), pos.narrow(d));
            assert_eq!(an.d as usize, d.min(2));
            let ops: Vec<(&str, Tm2)> = vec![
                ("narrow", an),
                ("mul", an * bn),
                ("add", an + bn),
                ("sub", an - bn),
                ("sin", an.sin()),
                ("cos", an.cos()),
                ("atan", an.atan()),
                ("sqrt", pn.sqrt()),
                ("div", an / pn),
                ("recip", pn.recip()),
            ];
            for _ in 0..30 {
                let (xi, tau, [va, vb, vp], _) = sample(&mut rng, [&a, &b, &pos]);
                for (name, res) in &ops {
                    check(name, res, &xi, tau, exact(name, va, vb, vp));
                }
            }
        }
    }
}

/// The quotient rule computes one reciprocal for all partial derivatives
/// of Taylor models: the same models, bit for bit, as dividing each.
#[test]
fn dual_quotient_shares_the_reciprocal() {
    let mut rng = ChaCha8Rng::seed_from_u64(29);
    for _ in 0..20 {
        let mut num = Dual::var(random_tm(&mut rng, 0.4, 0.3, 0.01), 0);
        let mut den = Dual::var(random_tm(&mut rng, 2.0, 0.2, 0.01), 1);
        for j in 2..9 {
            num.d[j] = random_tm(&mut rng, 0.1, 0.1, 0.001);
            den.d[j] = random_tm(&mut rng, -0.1, 0.1, 0.001);
        }
        // Every partial is live.
        (num.nz, den.nz) = (0x1ff, 0x1ff);
        let q = num / den;
        let v = num.v / den.v;
        assert_eq!(q.v.c, v.c);
        assert_eq!((q.v.r.lo, q.v.r.hi), (v.r.lo, v.r.hi));
        for j in 0..9 {
            let dj = (num.d[j] - v * den.d[j]) / den.v;
            assert_eq!(q.d[j].c, dj.c, "partial {j}");
            assert_eq!((q.d[j].r.lo, q.d[j].r.hi), (dj.r.lo, dj.r.hi));
        }
    }
}

/// The Jacobian of the deviation field on compact models (what `tm` bounds
/// the error propagation with) encloses the f64 Jacobian at sampled states.
#[test]
fn field_jacobian_on_compact_models_encloses() {
    let p = model::Params::default();
    let leg = model::Leg::new(&p, [0.0, 0.0, 10.0], [30.0, -20.0, 10.0]);
    let guard = [1.0, 1.0, 0.5, 0.5, 0.5, 0.5, 0.1, 0.1, 0.1];
    let mut rng = ChaCha8Rng::seed_from_u64(31);
    for &(t0, h) in &[(0.0, 0.02), (3.0, 0.02), (leg.duration + 1.0, 0.05)] {
        let rf = shieldc::tm::reference_tm(&p, &leg, t0, h);
        let rd = rf.ff.map(|t| Dual::konst(t.narrow::<NC2>(2)));
        let xd: [Dual<Tm2>; 9] =
            core::array::from_fn(|i| Dual::var(Tm::xi(i, 0.0, guard[i]).narrow::<NC2>(2), i));
        let jac = model::deviation_field(&p, &rd, &xd);
        for _ in 0..300 {
            let (xi, tau) = point(&mut rng);
            let rff = model::reference(&p, &leg, t0 + h * tau).map(Dual::konst);
            let e: [Dual<f64>; 9] = core::array::from_fn(|i| Dual::var(guard[i] * xi[i], i));
            let je = model::deviation_field(&p, &rff.ff, &e);
            for i in 0..9 {
                for j in 0..9 {
                    check("jacobian", &jac[i].d[j], &xi, tau, je[i].d[j]);
                }
            }
        }
    }
}

/// The whole deviation field on Taylor models encloses the f64 field at
/// sampled initial states and times of a step, for a moving reference.
#[test]
fn deviation_field_encloses() {
    let p = model::Params::default();
    let leg = model::Leg::new(&p, [0.0, 0.0, 10.0], [30.0, -20.0, 10.0]);
    let guard = [1.0, 1.0, 0.5, 0.5, 0.5, 0.5, 0.1, 0.1, 0.1];
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    for &(t0, h) in &[
        (0.0, 0.02),
        (3.0, 0.02),
        (leg.duration - 0.02, 0.02),
        (leg.duration + 1.0, 0.05),
    ] {
        let rf = shieldc::tm::reference_tm(&p, &leg, t0, h);
        let x: [Tm; 9] = core::array::from_fn(|i| Tm::xi(i, 0.0, guard[i]));
        let f = model::deviation_field(&p, &rf.ff, &x);
        for _ in 0..2000 {
            let (xi, tau) = point(&mut rng);
            let t = t0 + h * tau;
            let rff = model::reference(&p, &leg, t);
            let e: [f64; 9] = core::array::from_fn(|i| guard[i] * xi[i]);
            let fe = model::deviation_field(&p, &rff.ff, &e);
            for i in 0..9 {
                check("field", &f[i], &xi, tau, fe[i]);
            }
        }
    }
}

/// The validated step encloses f64 simulations from sampled initial
/// states, whatever estimate of the field's Jacobian guides its first
/// candidate remainder (none, zero, the engine's kind, far too large); so
/// does the next step as the engine takes it, its guess the flow
/// continued (order-2 application, cubic rows from the continuation) and
/// its first candidate the remainder that validated the step before, from
/// a start that the hint fits and from one it is far too small for; and
/// so does a next step half or 1.5 times as long, from the flow rescaled.
#[test]
fn tm_step_encloses_simulation() {
    type M9 = nalgebra::SMatrix<f64, 9, 9>;
    let p = model::Params::default();
    let leg = model::Leg::new(&p, [0.0, 0.0, 10.0], [10.0, 10.0, 10.0]);
    let guard = [1.0, 1.0, 0.5, 0.5, 0.5, 0.5, 0.1, 0.1, 0.1];
    let (t0, h) = (1.0, 0.02);
    let rf = shieldc::tm::reference_tm(&p, &leg, t0, h);
    let x0: [Tm; 9] = core::array::from_fn(|i| Tm::xi(i, 0.0, guard[i]));
    let x = shieldc::tm::tm_step(&p, &rf, &x0, h).expect("step validates");
    let guides = [M9::zeros(), M9::from_element(0.05), M9::from_element(2.0)];
    for (g, hj) in guides.iter().enumerate() {
        let xg = shieldc::tm::tm_step_guided(&p, &rf.ff, &x0, h, Some(hj), None, None)
            .expect("step validates");
        step_encloses(&p, &leg, &guard, t0, h, &xg.flow, 10 + g as u64);
    }
    step_encloses(&p, &leg, &guard, t0, h, &x, 3);
    // The next step from the first one's end (its polynomial part: the
    // engine moves the remainder into its error zonotope).
    let first = shieldc::tm::tm_step_guided(&p, &rf.ff, &x0, h, Some(&guides[1]), None, None)
        .expect("step validates");
    let p1: [Tm; 9] = core::array::from_fn(|i| {
        let mut q = first.flow[i].at_tau_one();
        q.r = Iv::point(0.0);
        q
    });
    let rf1 = shieldc::tm::reference_tm(&p, &leg, t0 + h, h);
    let tiny = [Iv::sym(1e-15); 9];
    for (k, hint) in [first.w, tiny].iter().enumerate() {
        let next = shieldc::tm::tm_step_guided(
            &p,
            &rf1.ff,
            &p1,
            h,
            Some(&guides[1]),
            Some(hint),
            Some((&first.flow, 1.0)),
        )
        .expect("the next step validates");
        steps_from(&p, &leg, t0 + h, h, &p1, &next.flow, 20 + k as u64);
    }
    // A next step half or 1.5 times as long, its guess the flow rescaled
    // in τ (`P(ξ, 1 + r τ)`), no hint: as the engine takes it around a
    // halving. (Twice as long, 0.04 s, does not validate here even from
    // a cold start: the engine's accuracy control would refuse it.)
    for (k, r) in [0.5, 1.5].iter().enumerate() {
        let hr = h * r;
        let rf_r = shieldc::tm::reference_tm(&p, &leg, t0 + h, hr);
        let next = shieldc::tm::tm_step_guided(
            &p,
            &rf_r.ff,
            &p1,
            hr,
            Some(&guides[1]),
            None,
            Some((&first.flow, *r)),
        )
        .expect("the rescaled step validates");
        steps_from(&p, &leg, t0 + h, hr, &p1, &next.flow, 30 + k as u64);
    }
}

/// [`steps_from`] from the guard box's point `guard ⊙ ξ` at `t0`.
fn step_encloses(
    p: &model::Params,
    leg: &model::Leg,
    guard: &[f64; 9],
    t0: f64,
    h: f64,
    x: &[Tm; 9],
    seed: u64,
) {
    let start = |xi: &[f64; 9]| core::array::from_fn(|i| guard[i] * xi[i]);
    encloses_from("step", p, leg, t0, h, &start, x, seed);
}

/// [`encloses_from`] from the start `p1(ξ)` (a polynomial in `ξ`) at `t0`.
fn steps_from(
    p: &model::Params,
    leg: &model::Leg,
    t0: f64,
    h: f64,
    p1: &[Tm; 9],
    x: &[Tm; 9],
    seed: u64,
) {
    let start = |xi: &[f64; 9]| core::array::from_fn(|i| p1[i].eval(xi, 0.0));
    encloses_from("next step", p, leg, t0, h, &start, x, seed);
}

/// The step `x` over `[t0, t0 + h]` holds RK4 flights from the deviations
/// `start(ξ)` at `t0`, for 300 sampled `ξ`, at 101 instants each.
#[allow(clippy::too_many_arguments)]
fn encloses_from(
    name: &str,
    p: &model::Params,
    leg: &model::Leg,
    t0: f64,
    h: f64,
    start: &dyn Fn(&[f64; 9]) -> [f64; 9],
    x: &[Tm; 9],
    seed: u64,
) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    for _ in 0..300 {
        let (xi, _) = point(&mut rng);
        let xr0 = model::reference_state(&model::reference(p, leg, t0));
        let e0 = start(&xi);
        let mut s: [f64; 9] = core::array::from_fn(|i| xr0[i] + e0[i]);
        let n = 100;
        let dt = h / n as f64;
        for k in 0..=n {
            let t = t0 + k as f64 * dt;
            let xr = model::reference_state(&model::reference(p, leg, t));
            let tau = k as f64 / n as f64;
            for i in 0..9 {
                check(name, &x[i], &xi, tau, s[i] - xr[i]);
            }
            if k < n {
                s = model::simulate(p, leg, s, t, t + dt, 1, |_, _| {});
            }
        }
    }
}

/// `AffM` products and `propagate` enclose, for sampled `ξ` and sampled
/// members of the operands, the exact (f64) products.
#[test]
fn affine_matrices_enclose() {
    use nalgebra::SMatrix;
    use shieldc::tm::affine::{propagate, AGen, AffM};
    type M = SMatrix<f64, 9, 9>;
    let mut rng = ChaCha8Rng::seed_from_u64(21);
    let mut rnd_m =
        |rng: &mut ChaCha8Rng, s: f64| M::from_fn(|_, _| s * rng.random_range(-1.0..1.0));
    for _ in 0..50 {
        let mk = |rng: &mut ChaCha8Rng, rnd_m: &mut dyn FnMut(&mut ChaCha8Rng, f64) -> M| AffM {
            a0: rnd_m(rng, 1.0),
            ai: core::array::from_fn(|_| rnd_m(rng, 0.1)),
            r: rnd_m(rng, 0.01).abs(),
        };
        let a = mk(&mut rng, &mut rnd_m);
        let b = mk(&mut rng, &mut rnd_m);
        let c = a.mul(&b);
        let d = a.add_scaled(0.37, &b);
        let gens: Vec<AGen> = (0..5)
            .map(|_| AGen {
                g: core::array::from_fn(|_| rng.random_range(-1.0..1.0)),
                gx: rnd_m(&mut rng, 0.2),
            })
            .collect();
        let (pg, res) = propagate(&gens, &a);
        for _ in 0..20 {
            let xi: [f64; 9] = core::array::from_fn(|_| rng.random_range(-1.0..=1.0));
            let eval = |m: &AffM| {
                let mut s = m.a0;
                for i in 0..9 {
                    s += m.ai[i] * xi[i];
                }
                s
            };
            // Members: value at ξ plus a perturbation within r.
            let pa = eval(&a) + M::from_fn(|i, j| a.r[(i, j)] * rng.random_range(-1.0..=1.0));
            let pb = eval(&b) + M::from_fn(|i, j| b.r[(i, j)] * rng.random_range(-1.0..=1.0));
            for (name, m, truth) in [("mul", &c, pa * pb), ("add", &d, pa + pb * 0.37)] {
                let v = eval(m);
                for i in 0..9 {
                    for j in 0..9 {
                        let e = (truth[(i, j)] - v[(i, j)]).abs();
                        assert!(
                            e <= m.r[(i, j)] + 1e-12,
                            "{name} ({i},{j}): {e} > {}",
                            m.r[(i, j)]
                        );
                    }
                }
            }
            // propagate: pa (g + G ξ) = new_g + new_G ξ + (residual, summed).
            let xv = nalgebra::SVector::<f64, 9>::from_column_slice(&xi);
            let mut err = [0.0f64; 9];
            for (g0, g1) in gens.iter().zip(pg.iter()) {
                let z = nalgebra::SVector::<f64, 9>::from_column_slice(&g0.g) + g0.gx * xv;
                let truth = pa * z;
                let v = nalgebra::SVector::<f64, 9>::from_column_slice(&g1.g) + g1.gx * xv;
                for i in 0..9 {
                    err[i] += (truth[i] - v[i]).abs();
                }
            }
            for i in 0..9 {
                assert!(
                    err[i] <= res[i] + 1e-12,
                    "propagate {i}: {} > {}",
                    err[i],
                    res[i]
                );
            }
        }
    }
}

/// `Guess` (the polynomial parts alone, for the Picard iterates whose
/// remainders are discarded) computes exactly the coefficients `Tm` does:
/// so the iterates, and every tube, are the same bit for bit as with the
/// full arithmetic. On the model's field along a flight and on random
/// models through every operation.
#[test]
fn guesses_are_the_models_polynomials() {
    use shieldc::tm::poly::Guess;
    // (Where the full arithmetic gives up, an unbounded model, the guess
    // is whatever: the step fails in its validation then.)
    let mut compared = 0;
    let mut same = |name: &str, g: &Guess<{ shieldc::tm::poly::NC }>, t: &Tm| {
        if !t.r.is_finite() {
            return;
        }
        compared += 1;
        assert_eq!(g.0.d, t.d, "{name}: order");
        assert_eq!(g.0.r.lo, 0.0);
        assert_eq!(g.0.r.hi, 0.0);
        for (i, (a, b)) in g.0.c.iter().zip(&t.c).enumerate() {
            assert!(
                a.to_bits() == b.to_bits() || (*a == 0.0 && *b == 0.0),
                "{name}: coefficient {i}: {a} vs {b}"
            );
        }
    };
    let p = model::Params::default();
    let leg = model::Leg::new(&p, [0.0, 0.0, 10.0], [30.0, -20.0, 10.0]);
    let guard = [1.0, 1.0, 0.5, 0.5, 0.5, 0.5, 0.1, 0.1, 0.1];
    for &(t0, h) in &[(0.0, 0.02), (3.0, 0.02), (leg.duration + 1.0, 0.05)] {
        let rf = shieldc::tm::reference_tm(&p, &leg, t0, h);
        let x: [Tm; 9] = core::array::from_fn(|i| Tm::xi(i, 0.0, guard[i]));
        let f = model::deviation_field(&p, &rf.ff, &x);
        let g =
            model::deviation_field(&p, &rf.ff.map(|t| Guess::of(&t)), &x.map(|t| Guess::of(&t)));
        for i in 0..9 {
            same("field", &g[i], &f[i]);
        }
    }
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    for _ in 0..20 {
        let (ca, cb) = (rng.random_range(0.5..2.0), rng.random_range(-1.0..1.0));
        let a = random_tm(&mut rng, ca, 0.04, 1e-6);
        let b = random_tm(&mut rng, cb, 0.3, 1e-6);
        let (ga, gb) = (Guess::of(&a), Guess::of(&b));
        same("add", &(ga + gb), &(a + b));
        same("sub", &(ga - gb), &(a - b));
        same("mul", &(ga * gb), &(a * b));
        same("div", &(gb / ga), &(b / a));
        same("sin", &gb.sin(), &b.sin());
        same("cos", &gb.cos(), &b.cos());
        same("sqrt", &ga.sqrt(), &a.sqrt());
        same("atan", &gb.atan(), &b.atan());
        same("scale", &ga.scale(0.37), &a.scale(0.37));
        let a2 = a.truncated(2);
        same("orders", &(Guess::of(&a2) * gb), &(a2 * b));
    }
    assert_eq!(compared, 9 * 3 + 20 * 10, "every result compared");
}

/// The partials a `Dual` marks as structurally zero are exactly zero: the
/// model's field and Jacobian on sparse duals (what the engine uses) equal
/// those with every partial live, at sampled states along a flight, and
/// the sparsity is real (the rotation does not depend on the position).
#[test]
fn sparse_partials_skip_only_zeros() {
    let p = model::Params::default();
    let leg = model::Leg::new(&p, [0.0, 0.0, 10.0], [30.0, -20.0, 10.0]);
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let mut skipped = 0;
    for _ in 0..200 {
        let t = rng.random_range(0.0..leg.duration + 2.0);
        let rf = model::reference(&p, &leg, t);
        let e: [f64; 9] =
            core::array::from_fn(|i| rng.random_range(-0.5..0.5) * if i < 6 { 1.0 } else { 0.2 });
        let sparse = model::deviation_field(
            &p,
            &rf.ff.map(Dual::konst),
            &core::array::from_fn(|i| Dual::var(e[i], i)),
        );
        let live = |mut d: Dual<f64>| {
            d.nz = 0x1ff;
            d
        };
        let dense = model::deviation_field(
            &p,
            &rf.ff.map(|x| live(Dual::konst(x))),
            &core::array::from_fn(|i| live(Dual::var(e[i], i))),
        );
        for i in 0..9 {
            assert_eq!(sparse[i].v, dense[i].v);
            for j in 0..9 {
                assert_eq!(sparse[i].d[j], dense[i].d[j], "∂F_{i}/∂e_{j} at t = {t}");
                if sparse[i].nz >> j & 1 == 0 {
                    assert_eq!(sparse[i].d[j], 0.0);
                    skipped += 1;
                }
            }
        }
    }
    // (34 of the 81 entries of the Jacobian are structurally zero.)
    assert!(skipped >= 200 * 30, "only {skipped} partials skipped");
}

/// A flow continued over the next step (`TmN::continued`, the next step's
/// first guess) is the polynomial at `1 + τ`, with its `τ`-free part the
/// new start's: `start(ξ) + P(ξ, 1 + τ) − P(ξ, 1)`.
#[test]
fn a_continued_flow_is_the_polynomial_shifted_in_tau() {
    let mut rng = ChaCha8Rng::seed_from_u64(41);
    for _ in 0..20 {
        let p = random_tm(&mut rng, 0.3, 0.5, 0.0);
        let mut start = random_tm(&mut rng, -0.2, 0.5, 0.0);
        // A start has no power of τ (a step's end).
        for m in 0..NM {
            for k in 1..=KT {
                start.set_coef(m, k, 0.0);
            }
        }
        let c = p.continued_by(&start, 1.0);
        for _ in 0..50 {
            let (xi, tau) = point(&mut rng);
            let want = start.eval(&xi, 0.0) + p.eval(&xi, 1.0 + tau) - p.eval(&xi, 1.0);
            let got = c.eval(&xi, tau);
            assert!(
                (got - want).abs() <= 1e-12 * (1.0 + want.abs()),
                "{got} against {want}"
            );
        }
        // Its τ-free part is the start's, exactly.
        for m in 0..NM {
            assert_eq!(c.coef(m, 0), start.coef(m, 0));
        }
    }
}

/// A model folded in `τ` (`TmN::tau_folded`, the error propagation's
/// Jacobian inputs) encloses the model's functions at every `τ`, has no
/// power of `τ` left, and its remainder is the exact deviation for a single
/// term at a corner (2% less and the term at `τ = 1` escapes).
#[test]
fn a_model_folded_in_tau_encloses_it_at_every_tau() {
    let mut rng = ChaCha8Rng::seed_from_u64(43);
    for _ in 0..40 {
        let t = random_tm(&mut rng, 0.4, 0.6, 1e-3);
        let f = t.tau_folded();
        for m in 0..NM {
            for k in 1..=KT {
                assert_eq!(f.coef(m, k), 0.0);
            }
        }
        for _ in 0..200 {
            let (xi, tau) = point(&mut rng);
            let u = rng.random_range(0.0..=1.0);
            // The folded model's polynomial does not depend on τ.
            check("tau_folded", &f, &xi, 0.0, value(&t, &xi, tau, u));
        }
    }
    for k in 1..=KT {
        let m = 3; // ξ_2
        let mut t = Tm::constant(0.0);
        t.set_coef(m, k, 0.8);
        let f = t.tau_folded();
        let exact = 0.8 * (1.0 - 0.5f64.powi(k as i32));
        assert!(
            f.r.hi >= exact && f.r.hi <= exact * (1.0 + 1e-9),
            "{:?}",
            f.r
        );
        let xi = [0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0];
        let at_one = t.eval(&xi, 1.0);
        assert!(at_one > f.eval(&xi, 0.0) + 0.98 * f.r.hi);
    }
}
