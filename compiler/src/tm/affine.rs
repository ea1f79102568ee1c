//! Error propagation with generators affine in `ξ`.
//!
//! The first-order error zonotope of `tm` wraps, at every step, the whole
//! variation of the flow Jacobian over the set (its dependence on `ξ`). Here
//! the flow Jacobian is enclosed, for each fixed `ξ ∈ [-1,1]^9`, as
//!
//! ```text
//! M(ξ) ∈ A0 + Σ_i ξ_i A_i + [-R, R]        (an `AffM`)
//! ```
//!
//! and the errors as `z = Σ_j (g_j + G_j ξ) η_j`, `η ∈ [-1,1]^m` (`AGen`), so
//! that only the part of the Jacobian's variation that is not affine in `ξ`
//! (and `R`) is wrapped. Soundness, for each fixed `ξ`:
//!
//! * `AffM` products: `(A0 + Σ ξ_i A_i + E_A)(B0 + Σ ξ_j B_j + E_B)`
//!   `= A0 B0 + Σ ξ_i (A_i B0 + A0 B_i) + [Σ_ij ξ_i ξ_j A_i B_j + E_A B + A E_B]`,
//!   the bracket bounded entrywise by `(Σ|A_i|)(Σ|B_j|) + R_A |B| + |A| R_B`
//!   with `|ξ_i| ≤ 1`, plus the rounding `γ_9 |A||B| ≤ ERR |A||B|` of the
//!   double products (Higham Thm 3.5). So for each `ξ` the product encloses
//!   the product of the two interval matrices `AffM(ξ)`, and the Dyson series
//!   of `reach::flow_jacobian` (Lohner 1987; Picard iteration of
//!   `Y' = J(t) Y` with `J(t)` in a convex set) carries over unchanged.
//! * Generator update: `M(ξ)(g + Gξ) = A0 g + (A0 G + [A_1 g … A_9 g]) ξ`
//!   `+ Σ_i ξ_i A_i G ξ + E (g + G ξ)`; the last two terms are bounded by
//!   `(Σ_i |A_i|)(|G| 1) + R (|g| + |G| 1)` and boxed.

use super::lohner::{ERR, M9, TINY};
use super::poly::TmN;

/// An interval matrix depending affinely on `ξ`: `a0 + Σ ξ_i ai[i] ± r`.
#[derive(Clone, Debug)]
pub struct AffM {
    pub a0: M9,
    pub ai: [M9; 9],
    pub r: M9,
}

fn inflate(m: M9) -> M9 {
    m.map(|x| x * (1.0 + ERR) + TINY)
}

impl AffM {
    pub fn identity() -> AffM {
        AffM {
            a0: M9::identity(),
            ai: [M9::zeros(); 9],
            r: M9::zeros(),
        }
    }

    /// `Σ_i |ai|`.
    #[inline]
    pub(crate) fn sum_abs_ai(&self) -> M9 {
        // Entry by entry, in the order of `ai` (the same sums as adding
        // the matrices `|ai|`), without a temporary matrix per term: it
        // was 3% of a 4×4 build's instructions at MODEL.md's guard.
        let mut s = M9::zeros();
        let out = s.as_mut_slice();
        for a in &self.ai {
            for (o, x) in out.iter_mut().zip(a.as_slice()) {
                *o += x.abs();
            }
        }
        s
    }

    /// Entrywise bound of `|a0| + Σ|ai| + r` (the magnitude over all `ξ`).
    pub fn mag(&self) -> M9 {
        inflate(self.a0.abs() + self.sum_abs_ai() + self.r)
    }

    /// From Taylor models `J_ij(ξ, τ)`: constant and `ξ`-linear coefficients
    /// at `τ⁰` kept, everything else (τ-dependence, quadratic terms,
    /// remainder) bounded by the range of the rest.
    /// (Rows by reference: the Jacobian's are the partials of the field's
    /// duals, where they stay.)
    pub fn from_tms<const N: usize, const T: usize>(j: [&[TmN<N, T>; 9]; 9]) -> Option<AffM> {
        let mut out = AffM {
            a0: M9::zeros(),
            ai: [M9::zeros(); 9],
            r: M9::zeros(),
        };
        for i in 0..9 {
            for k in 0..9 {
                let t = &j[i][k];
                out.a0[(i, k)] = t.coef(0, 0);
                for v in 0..9 {
                    out.ai[v][(i, k)] = t.coef(1 + v, 0);
                }
                let rest = t.range_above_linear();
                if !rest.is_finite() {
                    return None;
                }
                out.r[(i, k)] = rest.mag();
            }
        }
        Some(out)
    }

    /// Enclosure of the product (for each `ξ`).
    pub fn mul(&self, o: &AffM) -> AffM {
        let a0 = self.a0 * o.a0;
        let ai: [M9; 9] = core::array::from_fn(|i| self.ai[i] * o.a0 + self.a0 * o.ai[i]);
        let sa = self.sum_abs_ai();
        let sb = o.sum_abs_ai();
        let ma = self.a0.abs() + sa + self.r;
        let mb = o.a0.abs() + sb + o.r;
        let r = sa * sb + self.r * mb + ma * o.r + (self.a0.abs() + sa) * (o.a0.abs() + sb) * ERR;
        AffM {
            a0,
            ai,
            r: inflate(inflate(r)),
        }
    }

    /// `self + c o` for a double `c ≥ 0`.
    pub fn add_scaled(&self, c: f64, o: &AffM) -> AffM {
        let a0 = self.a0 + o.a0 * c;
        let ai: [M9; 9] = core::array::from_fn(|i| self.ai[i] + o.ai[i] * c);
        let err = (self.a0.abs() + self.sum_abs_ai() + (o.a0.abs() + o.sum_abs_ai()) * c) * ERR;
        AffM {
            a0,
            ai,
            r: inflate(self.r + o.r * c + err),
        }
    }

    /// Enclosure of `{P (I + E) : |E_ij| ≤ c}`: adds `c · rowsum(|P|)`.
    pub fn mul_y(&self, c: f64) -> AffM {
        let m = self.mag();
        let mut out = self.clone();
        for i in 0..9 {
            let rs: f64 = m.row(i).sum() * (1.0 + ERR);
            for j in 0..9 {
                out.r[(i, j)] += c * rs;
            }
        }
        out.r = inflate(out.r);
        out
    }

    pub fn is_finite(&self) -> bool {
        self.a0.iter().all(|x| x.is_finite())
            && self.r.iter().all(|x| x.is_finite())
            && self.ai.iter().all(|a| a.iter().all(|x| x.is_finite()))
    }
}

/// Flow Jacobian over a step: `Σ_{k<K} h^k/k! J^k + h^K/K! J^K [Y]`, with
/// `|Y - I| ≤ c` entrywise on the step (as `reach::flow_jacobian`; the
/// caller computes `c = exp(h ‖|J|‖∞) − 1`, a bound for any step, and
/// bounds the step's norm only to control its accuracy).
pub fn flow(j: &AffM, h: f64, terms: usize, c: f64) -> Option<AffM> {
    let terms = terms.max(1);
    let mut m = AffM::identity();
    let mut p = j.clone();
    let mut coef = h;
    for k in 1..=terms {
        if k == terms {
            p = p.mul_y(c);
        }
        m = m.add_scaled(coef, &p);
        if k < terms {
            p = j.mul(&p);
            coef *= h / (k + 1) as f64;
        }
    }
    m.is_finite().then_some(m)
}

/// An error generator affine in `ξ`: `g + G ξ` (column `i` of `G` is the
/// coefficient of `ξ_i`).
#[derive(Clone, Copy, Debug)]
pub struct AGen {
    pub g: [f64; 9],
    pub gx: M9,
}

impl AGen {
    pub fn axis(i: usize, r: f64) -> AGen {
        let mut g = [0.0; 9];
        g[i] = r;
        AGen { g, gx: M9::zeros() }
    }
    /// The generator `g`, constant in `ξ`.
    pub fn constant(g: [f64; 9]) -> AGen {
        AGen { g, gx: M9::zeros() }
    }
    /// `|g| + |G| 1`: the generator's magnitude over all `ξ`.
    fn mag(&self) -> [f64; 9] {
        let rs = self.row_sums();
        core::array::from_fn(|i| self.g[i].abs() + rs[i])
    }

    /// `|G| 1`, column by column (contiguous storage), each row's sum in
    /// the order of its row: the same sums as row by row, without the
    /// strided reads.
    #[inline]
    fn row_sums(&self) -> [f64; 9] {
        let mut rs = [0.0f64; 9];
        for col in self.gx.as_slice().chunks_exact(9) {
            for i in 0..9 {
                rs[i] += col[i].abs();
            }
        }
        rs
    }
}

/// Box `[-b, b]` containing the zonotope for every `ξ`.
pub fn hull(gens: &[AGen]) -> [f64; 9] {
    let mut b = [0.0f64; 9];
    for g in gens {
        let m = g.mag();
        for i in 0..9 {
            b[i] += m[i];
        }
    }
    let n = gens.len() as f64;
    b.map(|x| x * (1.0 + ERR * (10.0 + n)) + TINY)
}

crate::simd::kernel! {
    /// `M(ξ) z` for every generator, plus the boxed residual (half-widths).
    pub fn propagate(gens: &[AGen], m: &AffM) -> (Vec<AGen>, [f64; 9])
        => propagate_avx2, propagate_body;
}

#[inline(always)]
fn propagate_body(gens: &[AGen], m: &AffM) -> (Vec<AGen>, [f64; 9]) {
    let sai = m.sum_abs_ai();
    let mut out = Vec::with_capacity(gens.len() + 9);
    let mut sg = [0.0f64; 9]; // Σ_j |G_j| 1
    let mut hl = [0.0f64; 9]; // Σ_j |g_j| + |G_j| 1
    for gen in gens {
        let g = mat_vec(&m.a0, &gen.g);
        let mut gx = mat_mat(&m.a0, &gen.gx);
        for i in 0..9 {
            let col = mat_vec(&m.ai[i], &gen.g);
            for r in 0..9 {
                gx[(r, i)] += col[r];
            }
        }
        let rs = gen.row_sums();
        for r in 0..9 {
            sg[r] += rs[r];
            hl[r] += gen.g[r].abs() + rs[r];
        }
        out.push(AGen {
            g: core::array::from_fn(|i| g[i]),
            gx,
        });
    }
    let n = gens.len() as f64;
    let sg = nalgebra::SVector::<f64, 9>::from_column_slice(&sg) * (1.0 + ERR * (10.0 + n));
    let hl = nalgebra::SVector::<f64, 9>::from_column_slice(&hl) * (1.0 + ERR * (10.0 + n));
    // Σ_i ξ_i A_i G ξ, E (g + G ξ), and the rounding of the new coefficients
    // (each a dot product of ≤ 18 terms: ≤ ERR (|A0| + Σ|A_i|) hull).
    let res = sai * sg + m.r * hl + (m.a0.abs() + sai) * hl * ERR;
    let res: [f64; 9] = core::array::from_fn(|i| res[i] * (1.0 + ERR) * (1.0 + ERR) + TINY);
    (out, res)
}

/// `a v`, each entry summed over `k` in order from the first product, as
/// nalgebra's product does (the same bits), but inlined, so that it runs
/// in the vectors of its caller ([`propagate`]'s AVX2 copy).
#[inline(always)]
fn mat_vec(a: &M9, v: &[f64; 9]) -> [f64; 9] {
    let a = a.as_slice();
    let mut out: [f64; 9] = core::array::from_fn(|r| a[r] * v[0]);
    for k in 1..9 {
        let col = &a[9 * k..9 * k + 9];
        for r in 0..9 {
            out[r] += col[r] * v[k];
        }
    }
    out
}

/// `a b`, column by column ([`mat_vec`]).
#[inline(always)]
fn mat_mat(a: &M9, b: &M9) -> M9 {
    let mut out = M9::zeros();
    for j in 0..9 {
        let bj: [f64; 9] = core::array::from_fn(|k| b[(k, j)]);
        let c = mat_vec(a, &bj);
        out.column_mut(j).copy_from_slice(&c);
    }
    out
}

/// Girard's reduction for affine generators (`reach::girard`).
pub fn reduce(gens: &mut Vec<AGen>, max: usize) {
    crate::reach::girard(gens, max, AGen::mag, hull, AGen::axis);
}

#[cfg(test)]
mod tests {
    use super::*;

    /// [`propagate`]'s AVX2 copy (`crate::simd`) computes the same bits
    /// as the plain one, and both as nalgebra's products did (the
    /// summation order `mat_vec` keeps).
    #[test]
    fn propagate_is_the_same_bits_with_and_without_avx2() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
        let mat =
            |rng: &mut rand_chacha::ChaCha8Rng| M9::from_fn(|_, _| rng.random_range(-1.5..1.5));
        let m = AffM {
            a0: mat(&mut rng),
            ai: core::array::from_fn(|_| mat(&mut rng)),
            r: mat(&mut rng).abs(),
        };
        let gens: Vec<AGen> = (0..40)
            .map(|_| AGen {
                g: core::array::from_fn(|_| rng.random_range(-1.0..1.0)),
                gx: mat(&mut rng),
            })
            .collect();
        let bits = |x: &[f64]| x.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
        let (g1, r1) = propagate_body(&gens, &m);
        for (gen, out) in gens.iter().zip(&g1) {
            let gv = nalgebra::SVector::<f64, 9>::from_column_slice(&gen.g);
            let mut gx = m.a0 * gen.gx;
            for i in 0..9 {
                let col = m.ai[i] * gv;
                for r in 0..9 {
                    gx[(r, i)] += col[r];
                }
            }
            assert_eq!(bits((m.a0 * gv).as_slice()), bits(&out.g));
            assert_eq!(bits(gx.as_slice()), bits(out.gx.as_slice()));
        }
        #[cfg(target_arch = "x86_64")]
        if crate::simd::avx2() {
            // SAFETY: AVX2 is present (checked).
            let (g2, r2) = unsafe { propagate_avx2(&gens, &m) };
            assert_eq!(bits(&r1), bits(&r2));
            for (a, b) in g1.iter().zip(&g2) {
                assert_eq!(bits(&a.g), bits(&b.g));
                assert_eq!(bits(a.gx.as_slice()), bits(b.gx.as_slice()));
            }
        }
    }
}
