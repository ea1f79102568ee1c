//! The pinned quadcopter closed loop of `MODEL.md`, written once over
//! [`Scalar`].
//!
//! The model is the single owner of the dynamics: the reach engine
//! (`reach`), the simulators used by `verify`, the learner's plant and its
//! Line/Sim baselines all call these functions. Constants are the IEEE
//! doubles nearest to the decimal literals of `MODEL.md` (`g = 9.81` is the
//! double `9.81`); the model *is* the computation with those doubles.
//!
//! A key fact the reach engine relies on: started on the reference (position,
//! velocity and attitude of `reference`), the closed loop follows it exactly,
//! because the feed-forward is the differential-flatness inverse (Mellinger &
//! Kumar, ICRA 2011) and every feedback term vanishes at zero error. So the
//! nominal trajectory of every flight is known in closed form and the reach
//! engine works on the deviation `e = x - x_ref(t)`, whose dynamics have the
//! equilibrium `e = 0` ([`deviation_field`]).

use crate::scalar::{Scalar, Shared};

/// Gravity (m/s²), MODEL.md.
pub const G: f64 = 9.81;
/// Peak |sigma'| and |sigma''| on [0, 1] (MODEL.md's T(d)).
pub const SIGMA1_PEAK: f64 = 35.0 / 16.0;
pub const SIGMA2_PEAK: f64 = 7.513188404399293;

/// Drone and controller parameters (MODEL.md table).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Params {
    pub mass: f64,
    pub v_max: f64,
    pub a_max: f64,
    pub t_min: f64,
    pub kp_z: f64,
    pub kd_z: f64,
    pub kp_xy: f64,
    pub kd_xy: f64,
    pub k_att: f64,
}

impl Default for Params {
    fn default() -> Self {
        Params {
            mass: 1.5,
            v_max: 4.0,
            a_max: 2.5,
            t_min: 2.0,
            kp_z: 4.0,
            kd_z: 4.0,
            kp_xy: 2.0,
            kd_xy: 3.0,
            k_att: 10.0,
        }
    }
}

impl Params {
    /// Reference duration `T(d)` for a flight of length `d` metres.
    pub fn duration(&self, d: f64) -> f64 {
        if d == 0.0 {
            return self.t_min;
        }
        let tv = SIGMA1_PEAK * d / self.v_max;
        let ta = (SIGMA2_PEAK * d / self.a_max).sqrt();
        self.t_min.max(tv).max(ta)
    }
}

/// One goal-to-goal leg: rest at `r0` to rest at `r1` in `duration` seconds.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Leg {
    pub r0: [f64; 3],
    pub r1: [f64; 3],
    pub duration: f64,
}

impl Leg {
    pub fn new(p: &Params, r0: [f64; 3], r1: [f64; 3]) -> Leg {
        let d =
            ((r1[0] - r0[0]).powi(2) + (r1[1] - r0[1]).powi(2) + (r1[2] - r0[2]).powi(2)).sqrt();
        Leg {
            r0,
            r1,
            duration: p.duration(d),
        }
    }
}

/// The reference and the feed-forward at one time (or over a time interval,
/// for `S = Iv`).
#[derive(Clone, Copy, Debug)]
pub struct RefPoint<S> {
    pub pos: [S; 3],
    pub vel: [S; 3],
    pub jerk: [S; 3],
    /// Everything else, which is all the deviation field reads.
    pub ff: FieldRef<S>,
}

/// The part of the reference that [`deviation_field`] reads: the
/// acceleration it subtracts and the feed-forward. Its own type so that
/// the reach engine lifts only these eleven values to Taylor models (or
/// to their derivatives) per step, not the reference's twenty: on models
/// each is 7 KB (a `Dual` of them 18 KB), and lifting, converting and
/// copying the unread nine was work for nothing.
#[derive(Clone, Copy, Debug)]
pub struct FieldRef<S> {
    pub acc: [S; 3],
    pub gamma_ff: S,
    pub phi_d: S,
    pub theta_d: S,
    pub dphi_d: S,
    pub dtheta_d: S,
    pub omega_ff: [S; 3],
}

impl<S: Copy> RefPoint<S> {
    pub fn map<T>(&self, f: impl Fn(S) -> T) -> RefPoint<T> {
        RefPoint {
            pos: self.pos.map(&f),
            vel: self.vel.map(&f),
            jerk: self.jerk.map(&f),
            ff: self.ff.map(f),
        }
    }
}

impl<S: Copy> FieldRef<S> {
    /// [`Self::map`] with each value by reference: on Taylor models (7 KB
    /// each) the by-value form copied every one into `f`.
    pub fn map_ref<T>(&self, f: impl Fn(&S) -> T) -> FieldRef<T> {
        FieldRef {
            acc: core::array::from_fn(|i| f(&self.acc[i])),
            gamma_ff: f(&self.gamma_ff),
            phi_d: f(&self.phi_d),
            theta_d: f(&self.theta_d),
            dphi_d: f(&self.dphi_d),
            dtheta_d: f(&self.dtheta_d),
            omega_ff: core::array::from_fn(|i| f(&self.omega_ff[i])),
        }
    }

    pub fn map<T>(&self, f: impl Fn(S) -> T) -> FieldRef<T> {
        FieldRef {
            acc: self.acc.map(&f),
            gamma_ff: f(self.gamma_ff),
            phi_d: f(self.phi_d),
            theta_d: f(self.theta_d),
            dphi_d: f(self.dphi_d),
            dtheta_d: f(self.dtheta_d),
            omega_ff: self.omega_ff.map(&f),
        }
    }
}

/// `sigma` and its first three derivatives at `u` (no clamping).
pub fn septic<S: Scalar>(u: S) -> [S; 4] {
    let c = S::cst;
    let s0 = u * u * u * u * (c(35.0) + u * (c(-84.0) + u * (c(70.0) + u * c(-20.0))));
    let s1 = u * u * u * (c(140.0) + u * (c(-420.0) + u * (c(420.0) + u * c(-140.0))));
    let s2 = u * u * (c(420.0) + u * (c(-1680.0) + u * (c(2100.0) + u * c(-840.0))));
    let s3 = u * (c(840.0) + u * (c(-5040.0) + u * (c(8400.0) + u * c(-4200.0))));
    [s0, s1, s2, s3]
}

/// Flatness feed-forward from the reference's acceleration and jerk.
///
/// Requires `Az = az + g > 0` (the drone is never commanded into free fall;
/// guaranteed when `a_max < g`), so `atan2(Ax, Az) = atan(Ax / Az)` and
/// `atan2(-Ay, rho) = atan(-Ay / rho)`.
pub fn feed_forward<S: Scalar>(
    p: &Params,
    pos: [S; 3],
    vel: [S; 3],
    acc: [S; 3],
    jerk: [S; 3],
) -> RefPoint<S> {
    let ax = acc[0];
    let ay = acc[1];
    let az = acc[2] + S::cst(G);
    let (jx, jy, jz) = (jerk[0], jerk[1], jerk[2]);
    let norm_a = (ax.sqr() + ay.sqr() + az.sqr()).sqrt();
    let rho2 = ax.sqr() + az.sqr();
    let rho = rho2.sqrt();
    let theta_d = (ax / az).atan();
    let phi_d = (-ay / rho).atan();
    let dtheta_d = (az * jx - ax * jz) / rho2;
    let drho = (ax * jx + az * jz) / rho;
    let dphi_d = (rho * (-jy) + ay * drho) / (ay.sqr() + rho2);
    let omega_ff = [dphi_d, phi_d.cos() * dtheta_d, -(phi_d.sin() * dtheta_d)];
    RefPoint {
        pos,
        vel,
        jerk,
        ff: FieldRef {
            acc,
            gamma_ff: norm_a.scale(p.mass),
            phi_d,
            theta_d,
            dphi_d,
            dtheta_d,
            omega_ff,
        },
    }
}

/// The reference at time `t` (f64).
pub fn reference(p: &Params, leg: &Leg, t: f64) -> RefPoint<f64> {
    let big_t = leg.duration;
    let u = (t / big_t).clamp(0.0, 1.0);
    let [s0, s1, s2, s3] = septic(u);
    let mut pos = [0.0; 3];
    let mut vel = [0.0; 3];
    let mut acc = [0.0; 3];
    let mut jerk = [0.0; 3];
    for i in 0..3 {
        let dl = leg.r1[i] - leg.r0[i];
        pos[i] = leg.r0[i] + dl * s0;
        vel[i] = dl * s1 / big_t;
        acc[i] = dl * s2 / (big_t * big_t);
        jerk[i] = dl * s3 / (big_t * big_t * big_t);
    }
    feed_forward(p, pos, vel, acc, jerk)
}

/// Sines and cosines of the attitude, computed once and shared by the
/// controller and the plant (the reach engine evaluates them on dual
/// intervals, where each costs a full gradient). Each is a factor of
/// several products, so each is [`Shared`]: a Taylor model is scanned
/// once for all of them.
pub struct Trig<S: Scalar> {
    pub sphi: Shared<S>,
    pub cphi: Shared<S>,
    pub sth: Shared<S>,
    pub cth: Shared<S>,
    pub spsi: Shared<S>,
    pub cpsi: Shared<S>,
}

impl<S: Scalar> Trig<S> {
    pub fn of(att: &[S; 3]) -> Trig<S> {
        let (sphi, cphi) = att[0].sin_cos();
        let (sth, cth) = att[1].sin_cos();
        let (spsi, cpsi) = att[2].sin_cos();
        Trig {
            sphi: Shared::new(sphi),
            cphi: Shared::new(cphi),
            sth: Shared::new(sth),
            cth: Shared::new(cth),
            spsi: Shared::new(spsi),
            cpsi: Shared::new(cpsi),
        }
    }
}

/// The thrust axis `b3 = R e3` of the attitude `tr`, [`Shared`]: a
/// factor of the thrust's inner product and of the acceleration.
///
/// The controller and the plant are written as functions of one result
/// each, which the vector field calls in turn: on Taylor models (7 KB
/// each) returning them as tuples copied every one of them twice (into
/// the tuple and out of it), 14% of the engine's copies (callgrind,
/// session 24).
#[inline]
pub fn thrust_axis<S: Scalar>(tr: &Trig<S>) -> [Shared<S>; 3] {
    // Products cost most on Taylor models (the reach engine evaluates this
    // on them three ways per step): each is written once, and the factors
    // of several products are `Shared` (scanned once, never copied).
    let cphi_sth = Shared::new(tr.cphi.mul(&tr.sth));
    [
        Shared::new(cphi_sth.mul(&tr.cpsi) + tr.sphi.mul(&tr.spsi)),
        Shared::new(cphi_sth.mul(&tr.spsi) - tr.sphi.mul(&tr.cpsi)),
        Shared::new(tr.cphi.mul(&tr.cth)),
    ]
}

/// The commanded collective thrust `gamma`, given [`thrust_axis`].
///
/// `d_r = r - r_d`, `d_v = r' - r_d'` (actual minus desired: the
/// deviation, which the reach engine holds, so that it is not negated
/// into new models per evaluation). MODEL.md's errors are `e_r = −d_r`,
/// `e_v = −d_v`; each enters through a scaling, and `e · k = d · (−k)`
/// exactly (IEEE rounding is symmetric in sign, and so is the outward
/// rounding of the remainders), so the values are those of the
/// desired-minus-actual form bit for bit.
#[inline]
pub fn thrust<S: Scalar>(
    p: &Params,
    rf: &FieldRef<S>,
    d_r: &[S; 3],
    d_v: &[S; 3],
    b3: &[Shared<S>; 3],
) -> S {
    // MODEL.md's `kp_z <b3, e_r> + kd_z <b3, e_v>` as one inner product
    // (it is linear in its second argument).
    let e_z: [S; 3] = core::array::from_fn(|i| d_r[i].scale(-p.kp_z) + d_v[i].scale(-p.kd_z));
    let dot = b3[0].mul_by(&e_z[0]) + b3[1].mul_by(&e_z[1]) + b3[2].mul_by(&e_z[2]);
    rf.gamma_ff + dot.scale(p.mass)
}

/// The commanded body rates `omega` (deviations as for [`thrust`]; `att`
/// the actual `(phi, theta, psi)`).
#[inline]
pub fn rates_command<S: Scalar>(
    p: &Params,
    rf: &FieldRef<S>,
    d_r: &[S; 3],
    d_v: &[S; 3],
    att: &[S; 3],
) -> [S; 3] {
    let g = S::cst(G);
    let phi_c = rf.phi_d - (d_r[1].scale(-p.kp_xy) + d_v[1].scale(-p.kd_xy)) / &g;
    let theta_c = rf.theta_d + (d_r[0].scale(-p.kp_xy) + d_v[0].scale(-p.kd_xy)) / &g;
    [
        rf.omega_ff[0] + (phi_c - &att[0]).scale(p.k_att),
        rf.omega_ff[1] + (theta_c - &att[1]).scale(p.k_att),
        rf.omega_ff[2] + (-att[2]).scale(p.k_att),
    ]
}

/// Commanded inputs of the closed loop: `(gamma, omega)`, and `b3`
/// ([`thrust_axis`], [`thrust`], [`rates_command`]); `tr` is `att`'s
/// [`Trig`].
pub fn controller<S: Scalar>(
    p: &Params,
    rf: &FieldRef<S>,
    d_r: &[S; 3],
    d_v: &[S; 3],
    att: &[S; 3],
    tr: &Trig<S>,
) -> (S, [S; 3], [Shared<S>; 3]) {
    let b3 = thrust_axis(tr);
    let gamma = thrust(p, rf, d_r, d_v, &b3);
    (gamma, rates_command(p, rf, d_r, d_v, att), b3)
}

/// The open loop's acceleration `r''` under the thrust `gamma` along `b3`.
#[inline]
pub fn acceleration<S: Scalar>(p: &Params, gamma: &S, b3: &[Shared<S>; 3]) -> [S; 3] {
    let g_over_m = Shared::new(*gamma / S::cst(p.mass));
    [
        g_over_m.mul(&b3[0]),
        g_over_m.mul(&b3[1]),
        g_over_m.mul(&b3[2]) - S::cst(G),
    ]
}

/// The open loop's attitude rates `[phi', theta', psi']` under the body
/// rates `omega`.
#[inline]
pub fn attitude_rates<S: Scalar>(tr: &Trig<S>, omega: &[S; 3]) -> [S; 3] {
    // `W omega` with its common factor: rows 1 and 3 of `W` are `tan theta`
    // and `1 / cos theta` times `[0, sin phi, cos phi]`, so one quotient
    // serves both (and no `tan theta` is formed).
    let (omega1, omega2) = (Shared::new(omega[1]), Shared::new(omega[2]));
    let w = (tr.sphi.mul(&omega1) + tr.cphi.mul(&omega2)) / tr.cth.v();
    [
        omega[0] + tr.sth.mul_by(&w),
        tr.cphi.mul(&omega1) - tr.sphi.mul(&omega2),
        w,
    ]
}

/// Open-loop dynamics given the inputs: `(r'', [phi', theta', psi'])`
/// ([`acceleration`], [`attitude_rates`]).
pub fn plant<S: Scalar>(
    p: &Params,
    tr: &Trig<S>,
    gamma: &S,
    omega: [S; 3],
    b3: &[Shared<S>; 3],
) -> ([S; 3], [S; 3]) {
    (acceleration(p, gamma, b3), attitude_rates(tr, &omega))
}

/// The closed-loop vector field at absolute state `x` with reference `rf`.
pub fn closed_loop<S: Scalar>(p: &Params, rf: &RefPoint<S>, x: &[S; 9]) -> [S; 9] {
    let d_r = [x[0] - rf.pos[0], x[1] - rf.pos[1], x[2] - rf.pos[2]];
    let d_v = [x[3] - rf.vel[0], x[4] - rf.vel[1], x[5] - rf.vel[2]];
    let att = [x[6], x[7], x[8]];
    let tr = Trig::of(&att);
    let (gamma, omega, b3) = controller(p, &rf.ff, &d_r, &d_v, &att, &tr);
    let (acc, rates) = plant(p, &tr, &gamma, omega, &b3);
    [
        x[3], x[4], x[5], acc[0], acc[1], acc[2], rates[0], rates[1], rates[2],
    ]
}

/// The same vector field in deviation coordinates `e = x - x_ref(t)`, where
/// `x_ref = (r_d, r_d', phi_d, theta_d, 0)`: returns `e'`. Zero at `e = 0`
/// (exactly, in real arithmetic). The reach engine's only entry point.
pub fn deviation_field<S: Scalar>(p: &Params, rf: &FieldRef<S>, e: &[S; 9]) -> [S; 9] {
    let att = [rf.phi_d + &e[6], rf.theta_d + &e[7], e[8]];
    let tr = Trig::of(&att);
    let (d_r, rest) = e.split_first_chunk::<3>().expect("9 = 3 + 6");
    let d_v = rest.first_chunk::<3>().expect("6 ≥ 3");
    // (`controller` and `plant` piece by piece: see [`thrust_axis`].)
    let b3 = thrust_axis(&tr);
    let gamma = thrust(p, rf, d_r, d_v, &b3);
    let omega = rates_command(p, rf, d_r, d_v, &att);
    let mut acc = acceleration(p, &gamma, &b3);
    let mut rates = attitude_rates(&tr, &omega);
    for (a, r) in acc.iter_mut().zip(&rf.acc) {
        *a -= r;
    }
    rates[0] -= &rf.dphi_d;
    rates[1] -= &rf.dtheta_d;
    let [a0, a1, a2] = acc;
    let [r0, r1, r2] = rates;
    [e[3], e[4], e[5], a0, a1, a2, r0, r1, r2]
}

/// The reference state `x_ref(t)`, in any scalar (f64 for simulation,
/// intervals for a step's tube box).
pub fn reference_state<S: Scalar>(rf: &RefPoint<S>) -> [S; 9] {
    [
        rf.pos[0],
        rf.pos[1],
        rf.pos[2],
        rf.vel[0],
        rf.vel[1],
        rf.vel[2],
        rf.ff.phi_d,
        rf.ff.theta_d,
        S::cst(0.0),
    ]
}

/// The closed-loop vector field in f64 at time `t` (simulation).
pub fn rhs(p: &Params, leg: &Leg, t: f64, x: &[f64; 9]) -> [f64; 9] {
    let rf = reference(p, leg, t);
    closed_loop(p, &rf, x)
}

/// Commanded `(gamma, omega)` at time `t` and state `x` (f64).
pub fn inputs(p: &Params, leg: &Leg, t: f64, x: &[f64; 9]) -> (f64, [f64; 3]) {
    let rf = reference(p, leg, t);
    let d_r = [x[0] - rf.pos[0], x[1] - rf.pos[1], x[2] - rf.pos[2]];
    let d_v = [x[3] - rf.vel[0], x[4] - rf.vel[1], x[5] - rf.vel[2]];
    let att = [x[6], x[7], x[8]];
    let (gamma, omega, _) = controller(p, &rf.ff, &d_r, &d_v, &att, &Trig::of(&att));
    (gamma, omega)
}

/// Classical RK4 over `[t0, t1]` with `n` steps (f64). Used by `verify`,
/// the learner's plant and the Sim baseline; the soundness tests use their
/// own independent integrator.
pub fn simulate(
    p: &Params,
    leg: &Leg,
    x0: [f64; 9],
    t0: f64,
    t1: f64,
    n: usize,
    mut obs: impl FnMut(f64, &[f64; 9]),
) -> [f64; 9] {
    let h = (t1 - t0) / n as f64;
    let mut x = x0;
    obs(t0, &x);
    for k in 0..n {
        let t = t0 + k as f64 * h;
        let k1 = rhs(p, leg, t, &x);
        let k2 = rhs(p, leg, t + 0.5 * h, &add(&x, &k1, 0.5 * h));
        let k3 = rhs(p, leg, t + 0.5 * h, &add(&x, &k2, 0.5 * h));
        let k4 = rhs(p, leg, t + h, &add(&x, &k3, h));
        for i in 0..9 {
            x[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
        }
        obs(t0 + (k + 1) as f64 * h, &x);
    }
    x
}

fn add(x: &[f64; 9], k: &[f64; 9], h: f64) -> [f64; 9] {
    let mut y = *x;
    for i in 0..9 {
        y[i] += h * k[i];
    }
    y
}
