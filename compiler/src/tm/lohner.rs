//! First-order (C¹ Lohner) machinery for the remainder zonotope, copied
//! verbatim from `reach.rs` (where it is private): midpoint–radius interval
//! matrices with rigorous rounding terms (Rump, BIT 39(3), 1999), the
//! Picard–Lindelöf a-priori box, the interval Jacobian by forward-mode AD,
//! the Dyson/Picard series for the flow Jacobian with the Grönwall tail, and
//! Girard's zonotope order reduction. See `reach.rs` for the proofs. If
//! `reach.rs` exported these (`pub(crate)`), this copy could go.
#![allow(dead_code)]

use crate::interval::Iv;
use crate::model::{self, Params, RefPoint};
use crate::scalar::Dual;
use nalgebra::SMatrix;

pub(crate) type M9 = SMatrix<f64, 9, 9>;

/// Largest `h ‖|J|‖∞` accepted for a step (the series then converges fast).
pub(crate) const MAX_STEP_NORM: f64 = 0.9;

/// Relative bound on floating-point error of dot products of length ≤ 11.
pub(crate) const ERR: f64 = 1e-14;
/// Absolute term covering underflow.
pub(crate) const TINY: f64 = 1e-300;

/// Midpoint–radius interval matrix.
#[derive(Clone, Copy, Debug)]
pub(crate) struct MR {
    pub(crate) mid: M9,
    pub(crate) rad: M9,
}

impl MR {
    fn identity() -> MR {
        MR {
            mid: M9::identity(),
            rad: M9::zeros(),
        }
    }
    pub(crate) fn from_iv(a: &[[Iv; 9]; 9]) -> MR {
        let mut mid = M9::zeros();
        let mut rad = M9::zeros();
        for i in 0..9 {
            for j in 0..9 {
                mid[(i, j)] = a[i][j].mid();
                rad[(i, j)] = a[i][j].rad();
            }
        }
        MR { mid, rad }
    }
    pub(crate) fn is_finite(&self) -> bool {
        self.mid
            .iter()
            .chain(self.rad.iter())
            .all(|x| x.is_finite())
    }
    /// Enclosure of `{J P : J ∈ self, P ∈ o}` for a left factor `[J]` whose
    /// rows 0..3 are exactly
    /// `[0 I 0]` with zero radius (`x' = v`, as `deviation_field` returns):
    /// those rows of the product are rows 3..6 of `o`, copied exactly. The
    /// rounding error of `fl(mid J · mid P)` is bounded by
    /// `γ |mid J| |mid P| ≤ ERR · rowsum(|mid J|)_i · max|mid P|`, O(n²).
    fn jmul(&self, o: &MR) -> MR {
        debug_assert!((0..3)
            .all(|i| (0..9).all(|k| self.rad[(i, k)] == 0.0
                && self.mid[(i, k)] == if k == i + 3 { 1.0 } else { 0.0 })));
        let mut mid = mm_lower(&self.mid, &o.mid);
        let am = self.mid.abs();
        let bm = o.mid.abs();
        let bmax = bm.max();
        let mut rad = mm_lower(&self.rad, &(bm + o.rad));
        if o.rad.iter().any(|&x| x != 0.0) {
            rad += mm_lower(&am, &o.rad);
        }
        for i in 3..9 {
            let rs: f64 = am.row(i).sum();
            let e = ERR * rs * bmax;
            for j in 0..9 {
                rad[(i, j)] += e;
            }
        }
        let mut rad = inflate(rad);
        for i in 0..3 {
            for j in 0..9 {
                mid[(i, j)] = o.mid[(i + 3, j)];
                rad[(i, j)] = o.rad[(i + 3, j)];
            }
        }
        MR { mid, rad }
    }

    /// Enclosure of `{P (I + E) : P ∈ self, |E_ij| ≤ c}`: `P E` is bounded
    /// entrywise by `c · rowsum_i(|mid| + rad)`, an O(n²) bound.
    fn mul_y(&self, c: f64) -> MR {
        let mut rad = self.rad;
        for i in 0..9 {
            let rs: f64 = (0..9)
                .map(|k| self.mid[(i, k)].abs() + self.rad[(i, k)])
                .sum();
            let e = c * rs;
            for j in 0..9 {
                rad[(i, j)] += e;
            }
        }
        MR {
            mid: self.mid,
            rad: inflate(rad),
        }
    }

    /// Enclosure of `{A + c B}` for a double `c >= 0`.
    fn add_scaled(&self, c: f64, o: &MR) -> MR {
        let scaled = o.mid * c;
        let mid = self.mid + scaled;
        let rad = self.rad + o.rad * c + (self.mid.abs() + scaled.abs()) * ERR;
        MR {
            mid,
            rad: inflate(rad),
        }
    }
}

/// Rows 3..9 of `A B` (rows 0..3 left zero), for a left factor whose top
/// rows are the exact `[0 I 0]` of the position equations.
#[inline]
fn mm_lower(a: &M9, b: &M9) -> M9 {
    let (a, bs) = (a.as_slice(), b.as_slice());
    let mut c = [0.0f64; 81];
    for j in 0..9 {
        let cj = &mut c[j * 9 + 3..j * 9 + 9];
        for k in 0..9 {
            let bkj = bs[j * 9 + k];
            let ak = &a[k * 9 + 3..k * 9 + 9];
            for i in 0..6 {
                cj[i] += ak[i] * bkj;
            }
        }
    }
    M9::from_column_slice(&c)
}

/// `A x` for a 9×9 column-major matrix.
#[inline]
pub(crate) fn mv(a: &M9, x: &[f64; 9]) -> [f64; 9] {
    let a = a.as_slice();
    let mut y = [0.0f64; 9];
    for k in 0..9 {
        let xk = x[k];
        for i in 0..9 {
            y[i] += a[k * 9 + i] * xk;
        }
    }
    y
}

pub(crate) fn inflate(m: M9) -> M9 {
    m.map(|x| x * (1.0 + ERR) + TINY)
}

/// Interval evaluation of `F` over a deviation box.
pub(crate) fn field_iv(p: &Params, rf: &RefPoint<Iv>, e: &[Iv; 9]) -> [Iv; 9] {
    model::deviation_field(p, rf, e)
}

/// Jacobian enclosure `D_e F` over the deviation box `e`.
pub(crate) fn jacobian_iv(p: &Params, rf: &RefPoint<Iv>, e: &[Iv; 9]) -> [[Iv; 9]; 9] {
    let rd = rf.map(Dual::konst);
    let ed: [Dual<Iv>; 9] = core::array::from_fn(|i| Dual::var(e[i], i));
    let out = model::deviation_field(p, &rd, &ed);
    core::array::from_fn(|i| out[i].d)
}

/// Box `[-b, b]` with `b = Σ_j |g_j|` (rounded up): the hull of a
/// zero-centred zonotope.
pub(crate) fn zono_hull(gens: &[[f64; 9]]) -> [f64; 9] {
    let mut b = [0.0f64; 9];
    for g in gens {
        for i in 0..9 {
            b[i] += g[i].abs();
        }
    }
    let n = gens.len() as f64;
    b.map(|x| x * (1.0 + ERR * (1.0 + n)) + TINY)
}

/// Girard's reduction: box the generators with the smallest
/// `‖g‖₁ - ‖g‖∞` until at most `max` remain.
pub(crate) fn reduce(gens: &mut Vec<[f64; 9]>, max: usize) {
    if gens.len() <= max {
        return;
    }
    let keep = max.saturating_sub(9);
    let score = |g: &[f64; 9]| {
        let l1: f64 = g.iter().map(|x| x.abs()).sum();
        let li = g.iter().fold(0.0f64, |a, x| a.max(x.abs()));
        l1 - li
    };
    // Scores computed once; deterministic total order: score descending,
    // then original index.
    let mut scored: Vec<(f64, usize)> = gens
        .iter()
        .enumerate()
        .map(|(i, g)| (score(g), i))
        .collect();
    scored.sort_by(|a, b| {
        b.0.partial_cmp(&a.0)
            .unwrap_or(core::cmp::Ordering::Equal)
            .then(a.1.cmp(&b.1))
    });
    let idx: Vec<usize> = scored.into_iter().map(|(_, i)| i).collect();
    let kept: Vec<[f64; 9]> = idx[..keep].iter().map(|&i| gens[i]).collect();
    let boxed = zono_hull(&idx[keep..].iter().map(|&i| gens[i]).collect::<Vec<_>>());
    *gens = kept;
    for i in 0..9 {
        if boxed[i] > 0.0 {
            let mut g = [0.0; 9];
            g[i] = boxed[i];
            gens.push(g);
        }
    }
}

/// `[M] ⊇ Dphi_h` over the box, given `[J]`.
pub(crate) fn flow_jacobian(j: &MR, h: f64, terms: usize) -> Option<MR> {
    // [Y] = I ± (exp(h|J|) - I), entrywise, from the comparison system.
    let n_abs = (j.mid.abs() + j.rad) * h;
    let norm = n_abs.row_iter().map(|r| r.sum()).fold(0.0f64, f64::max);
    // NaN compares false, so a NaN norm also refuses the step.
    if norm.is_nan() || norm >= MAX_STEP_NORM {
        return None;
    }
    // Every entry of exp(h|J|) - I is at most its row sum, which is at most
    // exp(‖h|J|‖∞) - 1.
    let c = (norm.exp() - 1.0) * (1.0 + 1e-12) + TINY;
    // Σ_{k<K} h^k/k! [J]^k + h^K/K! [J]^K [Y], term by term. The rounding of
    // the coefficients h^k/k! (relative ≤ K·2⁻⁵²) is covered by `ERR`.
    let terms = terms.max(1);
    let mut m = MR::identity();
    let mut p = *j;
    let mut coef = h;
    for k in 1..=terms {
        if k == terms {
            p = p.mul_y(c);
        }
        m = m.add_scaled(coef, &p);
        if k < terms {
            p = j.jmul(&p);
            coef *= h / (k + 1) as f64;
        }
    }
    m.is_finite().then_some(m)
}

/// A-priori enclosure `S ⊇ B + [0,h] F(S)`; `None` if not found.
pub(crate) fn a_priori(p: &Params, rf: &RefPoint<Iv>, b: &[f64; 9], h: f64) -> Option<[Iv; 9]> {
    let bx: [Iv; 9] = b.map(Iv::sym);
    let hh = Iv::new(0.0, h);
    let step = |s: &[Iv; 9]| -> [Iv; 9] {
        let f = field_iv(p, rf, s);
        core::array::from_fn(|i| bx[i] + hh * f[i])
    };
    let mut guess = step(&bx);
    for _ in 0..8 {
        // Inflate the guess, then verify the Picard inclusion.
        let infl: [Iv; 9] = core::array::from_fn(|i| {
            let w = guess[i].width() * 0.1 + 1e-12 + b[i] * 1e-6;
            Iv::new((guess[i].lo - w).next_down(), (guess[i].hi + w).next_up())
        });
        let next = step(&infl);
        if next
            .iter()
            .zip(infl.iter())
            .all(|(n, g)| n.is_finite() && n.subset_of(*g))
        {
            return Some(next);
        }
        guess = next;
    }
    None
}
