//! Restarting a set in the frame of the linearised flow.
//!
//! A merge restarts one Taylor model from a set that contains every
//! piece's enclosure. The box hull of the pieces loses the set's shape: a
//! second into a flight its position, velocity and attitude deviations are
//! strongly correlated (the loop has turned the initial box into a thin,
//! sheared parallelotope), and the box around it holds states far off that
//! shape whose flights diverge. Here the set is restarted as a
//! parallelotope `c + B η`, `η` in a box, with `B` Lohner's QR basis of the
//! flow's secant image of the guard box (`secant_frame`, `orthogonalised`).
//! The secant image itself would be the exact parallelotope for a linear
//! flow, but its columns are nearly parallel (attitude and yaw contract
//! fast), so its inverse amplifies the pieces' error zonotopes by 10²–10⁶;
//! the QR basis is as well conditioned as the guard's scaling and still
//! follows the set's shear (docs/SOUNDNESS.md, "Reframing").
//!
//! Soundness (for any matrix `B` and any double matrix `C`, neither needs to
//! be exact): for every state `x` of a piece's set (or of its mirror image),
//! `x − c = B η + E (x − c)` with `η = C (x − c)` and `E = I − B C`. The box
//! of `η` is enclosed by evaluating `C (P(ξ) − c)` in Taylor-model
//! arithmetic (its range over `ξ`) plus the image of the error zonotope
//! under `C` (magnitudes, with the rounding of the products bounded by
//! `γ_9 |C| |g|`, Higham Thm 3.5), and `E (x − c)` by `|E| |x − c|` with
//! `|E|` enclosed the same way and `|x − c|` bounded by the box hull of the
//! pieces. So the restarted model `c + B (m + r ⊙ ξ) ± |E| |x − c|`
//! (products and sums in Taylor-model arithmetic, rounding in the
//! remainder) contains every state of every piece.

use super::affine::AGen;
use super::lohner::{ERR, M9, TINY};
use super::{InitBox, Tm, TmState};
use crate::interval::Iv;
use crate::reach::FlightProblem;
use crate::scalar::Scalar;

/// Steps per second of the frame's RK4 simulations: the frame only guides
/// the restart (any invertible `B` is sound), so accuracy matters little.
/// At 250 instead of 1000 (session 21), the 16 flights of a 4×4 build at
/// MODEL.md's guard take 50.00e9 → 49.49e9 instructions (callgrind), with
/// every flight's widest half-width the same to 1 mm and the same runs,
/// cuts and handoffs.
const SIM_RATE: f64 = 250.0;

/// The secant frame at time `t`: column `j` is half the difference of the
/// deviations at `t` of the flights from `±guard_j` along component `j`
/// (the rest at the centre). `None` if it is not invertible.
pub fn secant_frame(prob: &FlightProblem, t: f64) -> Option<(M9, M9)> {
    use crate::model::{reference, reference_state, simulate};
    let p = &prob.params;
    let x0r = reference_state(&reference(p, &prob.leg, 0.0));
    let xr = reference_state(&reference(p, &prob.leg, t));
    let n = (t * SIM_RATE).ceil().max(1.0) as usize;
    let dev = |j: usize, s: f64| -> [f64; 9] {
        let mut x0 = x0r;
        x0[j] += s * prob.guard[j];
        let x = simulate(p, &prob.leg, x0, 0.0, t, n, |_, _| {});
        core::array::from_fn(|i| x[i] - xr[i])
    };
    let mut b = M9::zeros();
    for j in 0..9 {
        let (a, m) = (dev(j, 1.0), dev(j, -1.0));
        for i in 0..9 {
            b[(i, j)] = 0.5 * (a[i] - m[i]);
        }
    }
    let b = orthogonalised(&b, &prob.guard);
    let c = b.try_inverse()?;
    (b.iter().chain(c.iter()).all(|x| x.is_finite())).then_some((b, c))
}

/// Lohner's QR frame (Lohner 1987; Nedialkov & Jackson 2001) of the
/// parallelepiped `B`, in coordinates scaled by the guard: the columns of
/// `D Q`, where `D^{-1} B P = Q R` with the columns of `D^{-1} B` ordered
/// by decreasing length (`P`). The box in this frame wraps a sheared set
/// more than the parallelepiped would, but the frame is as well
/// conditioned as `D`, so the pieces' error zonotopes are not amplified.
pub fn orthogonalised(b: &M9, guard: &[f64; 9]) -> M9 {
    let a = M9::from_fn(|i, j| b[(i, j)] / guard[i]);
    let mut order: Vec<usize> = (0..9).collect();
    let len: Vec<f64> = (0..9).map(|j| a.column(j).norm()).collect();
    order.sort_by(|&i, &j| len[j].total_cmp(&len[i]).then(i.cmp(&j)));
    let ap = M9::from_fn(|i, j| a[(i, order[j])]);
    let q = ap.qr().q();
    M9::from_fn(|i, j| q[(i, j)] * guard[i])
}

/// `|I − B C|`, entrywise, enclosed: the double products' rounding is at
/// most `γ_9 Σ|B||C|` (Higham Thm 3.5), the subtraction's one ulp.
fn residual_matrix(b: &M9, c: &M9) -> M9 {
    let p = b * c;
    let pa = b.abs() * c.abs();
    M9::from_fn(|i, j| {
        let d = if i == j { 1.0 - p[(i, j)] } else { -p[(i, j)] };
        (d.abs() * (1.0 + ERR) + pa[(i, j)] * ERR) * (1.0 + ERR) + TINY
    })
}

/// Half-widths of the box of `C S z` over the error zonotope `z` (for
/// every `ξ`), `S = diag(signs)`; `mags ≥ Σ_g (|g| + |G| 1)` over its
/// generators (`affine::hull`, the same for every image).
fn zonotope_image(gens: &[AGen], c: &M9, signs: &[f64; 9], mags: &[f64; 9]) -> [f64; 9] {
    let cs = M9::from_fn(|i, j| c[(i, j)] * signs[j]);
    let mut out = [0.0f64; 9];
    for g in gens {
        let gv = nalgebra::SVector::<f64, 9>::from_column_slice(&g.g);
        let v = cs * gv;
        let w = cs * g.gx;
        for k in 0..9 {
            out[k] += v[k].abs() + w.row(k).abs().sum();
        }
    }
    // The products' rounding: at most ERR |C S| (|g| + |G| 1) per
    // generator (Higham Thm 3.5), and |C S| = |C|: in all, ERR |C| mags
    // (once per set, not per generator and image).
    let rounding = c.abs() * nalgebra::SVector::<f64, 9>::from_column_slice(mags);
    let n = gens.len() as f64;
    core::array::from_fn(|k| (out[k] + rounding[k] * ERR) * (1.0 + ERR * (20.0 + n)) + TINY)
}

/// Encloses `C (S P(ξ) − c)` over `ξ` (one interval per component of `η`):
/// row `k` is `Σ_j (C_kj s_j) P_j − Σ_j C_kj c_j`.
fn poly_image(poly: &[Tm; 9], c_vec: &[f64; 9], c: &M9, signs: &[f64; 9]) -> [Iv; 9] {
    core::array::from_fn(|k| {
        let a: [f64; 9] = core::array::from_fn(|j| c[(k, j)] * signs[j]);
        let b = (0..9).fold(Iv::point(0.0), |acc, j| {
            acc + Iv::point(c[(k, j)]) * Iv::point(c_vec[j])
        });
        Tm::combination_range(poly, &a, b)
    })
}

/// The restart of the union of `sets` and of their images under the sign
/// vectors `images` (the identity among them), in the frame `(b, c)` from
/// [`secant_frame`]; `hull` is a box containing all of them (it bounds
/// `|x − c|`): the frame, the box of `η` and the set it stands for.
/// `None` if some bound is not finite.
pub fn restart(
    sets: &[&TmState],
    images: &[[f64; 9]],
    hull: &InitBox,
    (b, c): (&M9, &M9),
) -> Option<(Frame, InitBox, TmState)> {
    let centre: [f64; 9] = core::array::from_fn(|i| 0.5 * hull.lo[i] + 0.5 * hull.hi[i]);
    let mut lo = [f64::INFINITY; 9];
    let mut hi = [f64::NEG_INFINITY; 9];
    for st in sets {
        let mags = super::affine::hull(&st.gens);
        for s in images {
            let p = poly_image(&st.poly, &centre, c, s);
            let z = zonotope_image(&st.gens, c, s, &mags);
            for k in 0..9 {
                let e = p[k] + Iv::sym(z[k]);
                lo[k] = lo[k].min(e.lo);
                hi[k] = hi[k].max(e.hi);
            }
        }
    }
    // |x − c| ≤ dist, rounded up (the subtraction of a double from a
    // double is exact to one ulp).
    let dist: [f64; 9] = core::array::from_fn(|i| {
        let a = (Iv::point(hull.hi[i]) - Iv::point(centre[i])).hi;
        let b = (Iv::point(centre[i]) - Iv::point(hull.lo[i])).hi;
        a.max(b).max(0.0)
    });
    let e = residual_matrix(b, c);
    let res: [f64; 9] = core::array::from_fn(|k| {
        let s: f64 = (0..9).map(|j| e[(k, j)] * dist[j]).sum();
        s * (1.0 + ERR) + TINY
    });
    let all = lo.iter().chain(&hi).chain(&res);
    if !all.into_iter().all(|x| x.is_finite()) {
        return None;
    }
    let frame = Frame {
        c: centre,
        b: *b,
        res,
    };
    let eta = InitBox { lo, hi };
    let st = frame.state(&eta)?;
    Some((frame, eta, st))
}

/// A frame `x = c + B η ± res` in which a set restarted at a merge time is
/// given by a box of `η` (an [`InitBox`] in frame coordinates). Every
/// sub-box of that box is a piece of the set in the same frame: `res`
/// bounds `E (x − c)` for the whole set, hence for every part of it.
#[derive(Clone, Debug, PartialEq)]
pub struct Frame {
    pub c: [f64; 9],
    pub b: M9,
    pub res: [f64; 9],
}

impl Frame {
    /// The Taylor-model set `c + B (m + r ⊙ ξ) ± res ⊇ c + B [lo, hi] ± res`
    /// of the box `eta` (`None` if not finite).
    pub fn state(&self, eta: &InitBox) -> Option<TmState> {
        // η ∈ [m − r, m + r] ⊇ [lo, hi].
        let (lo, hi) = (eta.lo, eta.hi);
        let m: [f64; 9] = core::array::from_fn(|k| 0.5 * lo[k] + 0.5 * hi[k]);
        let r: [f64; 9] = core::array::from_fn(|k| {
            (Iv::point(hi[k]) - Iv::point(m[k]))
                .hi
                .max((Iv::point(m[k]) - Iv::point(lo[k])).hi)
        });
        if !r.iter().chain(&m).all(|x| x.is_finite()) {
            return None;
        }
        // Products and sums in Taylor-model arithmetic: their rounding goes
        // into the models' remainders.
        let poly: [Tm; 9] = core::array::from_fn(|k| {
            let mut t = Tm::constant(self.c[k]);
            for j in 0..9 {
                if self.b[(k, j)] != 0.0 {
                    t = t + Tm::xi(j, m[j], r[j]).scale(self.b[(k, j)]);
                }
            }
            t.add_iv(Iv::sym(self.res[k]))
        });
        poly.iter().all(|t| t.is_finite()).then(|| TmState {
            poly: Box::new(poly),
            gens: Vec::new(),
            hull: [0.0; 9],
            last: None,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    /// A nonlinear set: `P(ξ) = c + A ξ + quadratic terms`, an error
    /// zonotope with `ξ`-dependent generators.
    fn random_set(rng: &mut impl Rng) -> TmState {
        let poly = core::array::from_fn(|i| {
            let mut t = Tm::constant(rng.random_range(-0.5..0.5));
            for j in 0..9 {
                let a = if i == j { 1.0 } else { 0.3 };
                t = t + Tm::xi(j, 0.0, rng.random_range(-a..a));
            }
            let q = Tm::xi((i + 1) % 9, 0.0, 1.0) * Tm::xi((i + 4) % 9, 0.0, 1.0);
            t + q.scale(rng.random_range(-0.01..0.01))
        });
        let gens = (0..20)
            .map(|_| AGen {
                g: core::array::from_fn(|_| rng.random_range(-0.02..0.02)),
                gx: M9::from_fn(|_, _| rng.random_range(-0.0002..0.0002)),
            })
            .collect();
        let mut st = TmState {
            poly: Box::new(poly),
            gens,
            hull: [0.0; 9],
            last: None,
        };
        st.hull = super::super::affine::hull(&st.gens);
        st
    }

    /// The point of `st` (imaged by `s`) at `ξ` and zonotope parameters
    /// chosen by `eta(g_at_xi)`.
    fn point(
        st: &TmState,
        s: &[f64; 9],
        xi: &[f64; 9],
        mut eta: impl FnMut(&[f64; 9]) -> f64,
    ) -> [f64; 9] {
        let mut x: [f64; 9] = core::array::from_fn(|i| st.poly[i].eval(xi, 0.0));
        for g in &st.gens {
            let gi: [f64; 9] = core::array::from_fn(|i| {
                g.g[i] + (0..9).map(|j| g.gx[(i, j)] * xi[j]).sum::<f64>()
            });
            let e = eta(&gi);
            for i in 0..9 {
                x[i] += gi[i] * e;
            }
        }
        core::array::from_fn(|i| s[i] * x[i])
    }

    /// Points of the sets and of their images: random ones, and for each
    /// component `k` of `η = C (x − c)` and each sign the point of each set
    /// that (to first order) extremises it.
    fn points(sets: &[TmState], images: &[[f64; 9]], c: &M9, rng: &mut impl Rng) -> Vec<[f64; 9]> {
        let mut out = Vec::new();
        let sign = |v: f64| if v < 0.0 { -1.0 } else { 1.0 };
        for st in sets {
            for s in images {
                for _ in 0..200 {
                    let xi: [f64; 9] = core::array::from_fn(|_| rng.random_range(-1.0..1.0));
                    out.push(point(st, s, &xi, |_| rng.random_range(-1.0..1.0)));
                }
                for k in 0..9 {
                    for dir in [1.0, -1.0] {
                        // d η_k / d ξ_j of the linear part.
                        let xi: [f64; 9] = core::array::from_fn(|j| {
                            let d: f64 = (0..9)
                                .map(|i| c[(k, i)] * s[i] * st.poly[i].coef(1 + j, 0))
                                .sum();
                            dir * sign(d)
                        });
                        out.push(point(st, s, &xi, |gi| {
                            dir * sign((0..9).map(|i| c[(k, i)] * s[i] * gi[i]).sum())
                        }));
                    }
                }
            }
        }
        out
    }

    /// How many points lie outside `c + B [lo, hi] ± res` (the parameter
    /// solved for with `C`; `slack` relative tolerance for its rounding).
    fn outside(pts: &[[f64; 9]], f: &Frame, eta: &InitBox, c: &M9) -> usize {
        pts.iter()
            .filter(|x| {
                let d = nalgebra::SVector::<f64, 9>::from_fn(|i, _| x[i] - f.c[i]);
                let e = c * d;
                (0..9).any(|k| {
                    let tol = 1e-9 * (eta.hi[k] - eta.lo[k]);
                    e[k] < eta.lo[k] - tol || e[k] > eta.hi[k] + tol
                })
            })
            .count()
    }

    #[test]
    fn restart_contains_every_piece_and_image() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        let sets: Vec<TmState> = (0..3).map(|_| random_set(&mut rng)).collect();
        let images = [[1.0; 9], [1.0, -1.0, 1.0, 1.0, -1.0, 1.0, -1.0, 1.0, -1.0]];
        // A sheared, badly scaled frame, and its orthogonalisation.
        let guard = [1.0, 1.0, 0.5, 0.5, 0.5, 0.5, 0.1, 0.1, 0.1];
        let raw = M9::from_fn(|i, j| {
            if i == j {
                guard[i]
            } else {
                0.2 * guard[i] * ((i + 2 * j) % 3) as f64
            }
        });
        let b = orthogonalised(&raw, &guard);
        let c = b.try_inverse().unwrap();
        // The hull of everything (for |x − c|): generous, as the caller's.
        let mut hull = InitBox {
            lo: [f64::INFINITY; 9],
            hi: [f64::NEG_INFINITY; 9],
        };
        for st in &sets {
            let d = st.deviation_box();
            for i in 0..9 {
                let m = d[i].mag();
                hull.lo[i] = hull.lo[i].min(-m);
                hull.hi[i] = hull.hi[i].max(m);
            }
        }
        let refs: Vec<&TmState> = sets.iter().collect();
        let (f, eta, _) = restart(&refs, &images, &hull, (&b, &c)).unwrap();
        let pts = points(&sets, &images, &c, &mut rng);
        assert_eq!(outside(&pts, &f, &eta, &c), 0);
        // The bound is tight enough to matter: shrunk by 2%, it misses some.
        let shrunk = InitBox {
            lo: core::array::from_fn(|k| eta.lo[k] + 0.02 * (eta.hi[k] - eta.lo[k])),
            hi: core::array::from_fn(|k| eta.hi[k] - 0.02 * (eta.hi[k] - eta.lo[k])),
        };
        assert!(outside(&pts, &f, &shrunk, &c) > 0);
        // Without the images, the mirrored points are not all covered.
        let (f1, eta1, _) = restart(&refs, &images[..1], &hull, (&b, &c)).unwrap();
        assert!(outside(&pts, &f1, &eta1, &c) > 0);
        // The frame's set encloses its box: every η of the box, mapped by
        // `B`, lies in the models (evaluated with their remainders).
        let st = f.state(&eta).unwrap();
        for _ in 0..200 {
            let eta_pt: [f64; 9] =
                core::array::from_fn(|k| rng.random_range(eta.lo[k]..=eta.hi[k]));
            let m: [f64; 9] = core::array::from_fn(|k| 0.5 * eta.lo[k] + 0.5 * eta.hi[k]);
            let r: [f64; 9] = core::array::from_fn(|k| 0.5 * (eta.hi[k] - eta.lo[k]));
            let xi: [f64; 9] =
                core::array::from_fn(|k| ((eta_pt[k] - m[k]) / r[k]).clamp(-1.0, 1.0));
            for i in 0..9 {
                let x: f64 = f.c[i] + (0..9).map(|j| b[(i, j)] * eta_pt[j]).sum::<f64>();
                let v = st.poly[i].eval(&xi, 0.0);
                let rr = st.poly[i].r;
                let slack = 1e-12 * (1.0 + x.abs());
                assert!(
                    x >= v + rr.lo - slack && x <= v + rr.hi + slack,
                    "{i}: {x} vs {v} + {rr:?}"
                );
            }
        }
    }

    /// Deterministic: the same problem gives the same frame bit for bit, and
    /// the QR frame is well conditioned where the secant frame is not.
    #[test]
    fn secant_frame_is_deterministic_and_well_conditioned() {
        let text = include_str!("../../../scenarios/grid4x4-thesis-guard.toml");
        let spec = crate::spec::parse_spec(text, "grid4x4-thesis-guard.toml", "t").unwrap();
        let prob = crate::compile::flight_problem(&spec, [0, 1]);
        let (b1, c1) = secant_frame(&prob, 1.0).unwrap();
        let (b2, c2) = secant_frame(&prob, 1.0).unwrap();
        assert_eq!(b1, b2);
        assert_eq!(c1, c2);
        let scaled = M9::from_fn(|i, j| b1[(i, j)] / prob.guard[i]);
        let sv = scaled.singular_values();
        assert!(
            sv.max() / sv.min() < 1.0 + 1e-9,
            "orthonormal in guard units: {sv:?}"
        );
    }
}
