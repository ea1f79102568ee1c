//! The first-order (C¹ Lohner) machinery the Taylor-model engine shares
//! with `reach` (one copy, in `reach.rs`, where the proofs are written):
//! midpoint–radius interval matrices with rigorous rounding terms (Rump,
//! BIT 39(3), 1999), the Picard–Lindelöf a-priori box, the interval Jacobian
//! by forward-mode AD, the Dyson/Picard series for the flow Jacobian with the
//! Grönwall tail, and Girard's zonotope order reduction.

pub(crate) use crate::reach::{
    a_priori, jacobian_iv, ERR, M9, MAX_STEP_NORM, MAX_STEP_NORM_SOUND, MR, TINY,
};
