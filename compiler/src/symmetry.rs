//! The closed loop's two mirror symmetries, used so that only one tube per
//! quadrant class of displacements is computed.
//!
//! # The theorem
//!
//! Let `Sx` negate the state components `(x, vx, theta, psi)` and `Sy` the
//! components `(y, vy, phi, psi)`. Let `leg_x` be a leg whose displacement
//! has its x component negated (and `leg_y` its y component). Then, for the
//! closed loop `f` of `MODEL.md` (feed-forward, feedback and ZYX-Euler plant,
//! with yaw reference 0),
//!
//! ```text
//! f_{leg_x}(t, Sx x) = Sx f_leg(t, x)      and      f_{leg_y}(t, Sy x) = Sy f_leg(t, x).
//! ```
//!
//! *Proof sketch* (every line checked against `model.rs`): negating the
//! reference's x component negates its x velocity, acceleration and jerk
//! exactly. In `feed_forward`, `theta_d = atan(ax/az)`, `dtheta_d` and
//! `omega_ff[1..3]` are odd in `(ax, jx)`, and `rho`, `phi_d`, `dphi_d`,
//! `omega_ff[0]` and `gamma_ff` are even. In `controller`, with `theta` and
//! `psi` negated, `b3 = (cφ sθ cψ + sφ sψ, cφ sθ sψ − sφ cψ, cφ cθ)` has its
//! first component negated and the others unchanged, so `b3·e_r`, `b3·e_v`
//! and `gamma` are unchanged, `theta_c` and `omega[1..3]` are negated and
//! `phi_c`, `omega[0]` are unchanged. In `plant`, `r''` has its x component
//! negated, and with `tan theta` odd the Euler rates `(phi', theta', psi')`
//! are (even, odd, odd). The y mirror is the same check with the roles of
//! `(ax, theta)` and `(ay, phi)` exchanged: `phi_d`, `dphi_d`,
//! `omega_ff[0]`, `omega_ff[2]`, `phi_c`, `omega[0]`, `omega[2]`, the second
//! component of `b3` and `r''_y` are odd; the Euler rates are (odd, even,
//! odd). (There is no x–y exchange symmetry: the ZYX Euler angles treat roll
//! and pitch differently.)
//!
//! Hence the flow of the mirrored leg is the mirrored flow, and since
//! `Grd(origin)` and `Grd(d)` are boxes centred on reference states with
//! `psi = 0`, both are invariant under `Sx` and `Sy`, and the altitude band
//! concerns only `z`, which neither mirror touches. So if a box sequence
//! encloses every trajectory of the flight to `(dr, dc)` from `Grd(origin)`,
//! its mirror image encloses every trajectory of the flight to `(±dr, ±dc)`,
//! with the same `t*`, the same verdict and the same reasons. Mirroring an
//! interval `[lo, hi] -> [-hi, -lo]` is exact in floating point, so nothing
//! is lost in the transfer: the mirrored tubes are exactly as sound as the
//! computed ones, and a grid of `(2R−1)(2C−1)` displacements needs only
//! `R·C` reach computations.
//!
//! Footprints are recomputed from the mirrored boxes (not mirrored
//! themselves), so they need no symmetry argument of their own.
//!
//! # A flight's own mirrors
//!
//! A leg with no x displacement is its own x mirror (`leg_x = leg`), so
//! `Sx` maps that flight's set of trajectories onto itself; likewise `Sy`
//! for no y displacement. The initial box is then the union of a half (a
//! quarter, for a hover) `H` and its images, the set reached from the box
//! is the union of the set reached from `H` and its images, and a box
//! enclosing the latter encloses the former once it is closed under the
//! mirrors (`SelfMirrors::close`: per component, the hull of `[lo, hi]`
//! and `[-hi, -lo]`, exact in floating point). The subdivided engine
//! (`split`) computes only `H`.

use crate::flight::TubeStep;

/// State components negated by the x mirror: x, vx, theta, psi.
const X_COMPONENTS: [usize; 4] = [0, 3, 7, 8];
/// State components negated by the y mirror: y, vy, phi, psi.
const Y_COMPONENTS: [usize; 4] = [1, 4, 6, 8];

/// The mirrors that map a flight onto itself.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SelfMirrors {
    /// `Sx`: the leg has no x displacement.
    pub x: bool,
    /// `Sy`: the leg has no y displacement.
    pub y: bool,
}

impl SelfMirrors {
    pub fn of(leg: &crate::model::Leg) -> SelfMirrors {
        SelfMirrors {
            x: leg.r1[0] == leg.r0[0],
            y: leg.r1[1] == leg.r0[1],
        }
    }

    /// How many images of the fundamental part there are (1, 2 or 4).
    pub fn order(self) -> usize {
        (1 + self.x as usize) * (1 + self.y as usize)
    }

    /// The first state component of each mirror: the fundamental part of a
    /// mirror-invariant box is where these are ≥ 0.
    pub fn cut_components(self) -> impl Iterator<Item = usize> {
        [(self.x, X_COMPONENTS[0]), (self.y, Y_COMPONENTS[0])]
            .into_iter()
            .filter_map(|(on, i)| on.then_some(i))
    }

    /// The smallest box containing `[lo, hi]` and its images under the
    /// mirrors, in place.
    pub fn close_box(self, lo: &mut [f64; 9], hi: &mut [f64; 9]) {
        let mut close = |comps: [usize; 4]| {
            for i in comps {
                let m = hi[i].max(-lo[i]);
                lo[i] = -m;
                hi[i] = m;
            }
        };
        if self.x {
            close(X_COMPONENTS);
        }
        if self.y {
            close(Y_COMPONENTS);
        }
    }

    /// The sign vectors of the mirrors' group (the identity first): a set
    /// closed under the mirrors is the union of these images of its
    /// fundamental part.
    pub fn images(self) -> Vec<[f64; 9]> {
        let sign = |comps: [usize; 4]| {
            let mut s = [1.0; 9];
            for i in comps {
                s[i] = -1.0;
            }
            s
        };
        let mut out = vec![[1.0; 9]];
        if self.x {
            out.push(sign(X_COMPONENTS));
        }
        if self.y {
            let sy = sign(Y_COMPONENTS);
            let n = out.len();
            for k in 0..n {
                let v: [f64; 9] = core::array::from_fn(|i| out[k][i] * sy[i]);
                out.push(v);
            }
        }
        out
    }

    /// [`SelfMirrors::close_box`] of a tube step.
    pub fn close(self, step: &TubeStep) -> TubeStep {
        let mut s = step.clone();
        self.close_box(&mut s.lo, &mut s.hi);
        s
    }
}

/// Which mirrors carry the canonical displacement to a given one.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Mirror {
    /// Negate y (rows): `dr < 0`.
    pub rows: bool,
    /// Negate x (columns): `dc < 0`.
    pub cols: bool,
}

impl Mirror {
    pub const NONE: Mirror = Mirror {
        rows: false,
        cols: false,
    };

    pub fn is_identity(self) -> bool {
        self == Mirror::NONE
    }
}

/// The canonical representative `(|dr|, |dc|)` of `d` and the mirror that
/// maps its flight onto `d`'s.
pub fn canonical(d: [i32; 2]) -> ([i32; 2], Mirror) {
    (
        [d[0].abs(), d[1].abs()],
        Mirror {
            rows: d[0] < 0,
            cols: d[1] < 0,
        },
    )
}

/// Negates component `i` of a box exactly: `[lo, hi] -> [-hi, -lo]`.
fn negate(step: &mut TubeStep, i: usize) {
    let (lo, hi) = (step.lo[i], step.hi[i]);
    step.lo[i] = -hi;
    step.hi[i] = -lo;
}

/// The image of one step box under the mirror.
pub fn mirror_step(step: &TubeStep, m: Mirror) -> TubeStep {
    let mut s = step.clone();
    // psi is in both lists: mirroring both ways negates it twice, which is
    // the identity, as the composed map requires.
    if m.cols {
        for i in X_COMPONENTS {
            negate(&mut s, i);
        }
    }
    if m.rows {
        for i in Y_COMPONENTS {
            negate(&mut s, i);
        }
    }
    s
}

/// The image of a tube under the mirror.
pub fn mirror_steps(steps: &[TubeStep], m: Mirror) -> Vec<TubeStep> {
    if m.is_identity() {
        return steps.to_vec();
    }
    steps.iter().map(|s| mirror_step(s, m)).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::{closed_loop, reference, Leg, Params};
    use rand::{Rng, SeedableRng};

    fn apply(x: &[f64; 9], m: Mirror) -> [f64; 9] {
        let s = TubeStep {
            t0: 0.0,
            t1: 0.0,
            lo: *x,
            hi: *x,
        };
        mirror_step(&s, m).lo
    }

    /// The theorem, checked numerically on the model's own f64 code:
    /// `f_{mirrored leg}(t, S x) = S f_leg(t, x)` at random times and states,
    /// for all four mirrors. A model change that broke the symmetry (a yaw
    /// reference, an asymmetric gain) fails here.
    #[test]
    fn the_vector_field_commutes_with_the_mirrors() {
        let p = Params::default();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        for _ in 0..2000 {
            let d = [rng.random_range(-3i32..=3), rng.random_range(-3i32..=3)];
            let (c, m) = canonical(d);
            let z = 3.0;
            let leg_c = Leg::new(&p, [0.0, 0.0, z], [c[1] as f64 * 4.0, c[0] as f64 * 4.0, z]);
            let leg_d = Leg::new(&p, [0.0, 0.0, z], [d[1] as f64 * 4.0, d[0] as f64 * 4.0, z]);
            assert_eq!(leg_c.duration, leg_d.duration);
            let t = rng.random_range(0.0..leg_c.duration + 1.0);
            let x: [f64; 9] = core::array::from_fn(|i| {
                let s = [1.0, 1.0, 0.5, 0.5, 0.5, 0.5, 0.1, 0.1, 0.1][i];
                let c = if i == 2 { z } else { 0.0 };
                c + s * rng.random_range(-1.0..=1.0)
            });
            let f = closed_loop(&p, &reference(&p, &leg_c, t), &x);
            let g = closed_loop(&p, &reference(&p, &leg_d, t), &apply(&x, m));
            let sf = apply(&f, m);
            for i in 0..9 {
                let tol = 1e-12 * (1.0 + sf[i].abs());
                assert!(
                    (g[i] - sf[i]).abs() <= tol,
                    "d {d:?} component {i}: {} vs {}",
                    g[i],
                    sf[i]
                );
            }
        }
    }

    #[test]
    fn a_flight_is_its_own_mirror_along_axes_it_does_not_move() {
        let p = Params::default();
        let z = 3.0;
        let own = |dx: f64, dy: f64| SelfMirrors::of(&Leg::new(&p, [0.0; 3], [dx, dy, z]));
        assert_eq!(own(0.0, 0.0), SelfMirrors { x: true, y: true });
        assert_eq!(own(10.0, 0.0), SelfMirrors { x: false, y: true });
        assert_eq!(own(0.0, -10.0), SelfMirrors { x: true, y: false });
        assert_eq!(own(10.0, 10.0).order(), 1);
        assert_eq!(own(0.0, 0.0).order(), 4);
        assert_eq!(own(0.0, 0.0).cut_components().collect::<Vec<_>>(), [0, 1]);
        // Closing: the flipped components become the hull with their
        // negation; the others are untouched.
        let mut lo = [0.2, -0.5, 1.0, -0.1, 0.0, -3.0, -0.3, 0.1, -0.05];
        let mut hi = [0.5, 0.25, 2.0, 0.4, 0.0, 3.0, -0.1, 0.2, 0.01];
        SelfMirrors { x: false, y: true }.close_box(&mut lo, &mut hi);
        assert_eq!(lo, [0.2, -0.5, 1.0, -0.1, 0.0, -3.0, -0.3, 0.1, -0.05]);
        assert_eq!(hi, [0.5, 0.5, 2.0, 0.4, 0.0, 3.0, 0.3, 0.2, 0.05]);
        SelfMirrors { x: true, y: false }.close_box(&mut lo, &mut hi);
        assert_eq!(lo, [-0.5, -0.5, 1.0, -0.4, 0.0, -3.0, -0.3, -0.2, -0.05]);
        assert_eq!(hi, [0.5, 0.5, 2.0, 0.4, 0.0, 3.0, 0.3, 0.2, 0.05]);
    }

    #[test]
    fn mirroring_twice_is_the_identity_and_keeps_boxes_ordered() {
        let s = TubeStep {
            t0: 0.5,
            t1: 0.6,
            lo: core::array::from_fn(|i| -1.0 - i as f64),
            hi: core::array::from_fn(|i| 0.25 * i as f64),
        };
        for m in [
            Mirror::NONE,
            Mirror {
                rows: true,
                cols: false,
            },
            Mirror {
                rows: false,
                cols: true,
            },
            Mirror {
                rows: true,
                cols: true,
            },
        ] {
            let once = mirror_step(&s, m);
            assert!((0..9).all(|i| once.lo[i] <= once.hi[i]));
            assert_eq!(mirror_step(&once, m), s);
        }
        let both = mirror_step(
            &s,
            Mirror {
                rows: true,
                cols: true,
            },
        );
        assert_eq!((both.lo[8], both.hi[8]), (s.lo[8], s.hi[8]));
        assert_eq!((both.lo[2], both.hi[2]), (s.lo[2], s.hi[2]));
        assert_eq!((both.lo[0], both.hi[0]), (-s.hi[0], -s.lo[0]));
    }
}
