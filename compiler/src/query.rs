//! `shieldc query`: the runtime's answer for a scenario's map — a thin layer
//! that turns a parsed [`Scenario`] into the runtime's `EnvModel` and
//! formats verdicts. The semantics live in the runtime (one owner).

use crate::spec::{FireSpec, Scenario};
use forshield_runtime::{EnvModel, Obs, QueryError, Reason, Scratch, Shield, Table, Verdict};
use serde_json::{json, Value};

/// The runtime's unsafe-state mask of a scenario's fire model (bit `k` set:
/// cell code `k` is unsafe; obstacles always are).
pub fn unsafe_mask(fire: &FireSpec) -> Result<u16, String> {
    let mut mask = forshield_runtime::env::UNSAFE_OBSTACLE;
    for &c in &fire.unsafe_states {
        if c >= 16 {
            return Err(format!("unsafe state code {c} out of range"));
        }
        mask |= 1 << c;
    }
    Ok(mask)
}

/// The runtime's environment model for a scenario (borrows its kernel).
pub fn env_model(s: &Scenario) -> Result<EnvModel<'_>, String> {
    let f = &s.fire;
    EnvModel::new(&f.kernel, f.side, f.divisor, f.period, unsafe_mask(f)?)
        .map_err(|e| format!("{e:?}"))
}

/// Human form of a verdict.
pub fn reason_text(v: &Verdict) -> String {
    match v {
        Verdict::Safe => "safe".to_owned(),
        Verdict::Unsafe(r) => r.to_string(),
    }
}

/// JSON form of one answer: `{"goal": [r, c], "safe": bool, "reason": "..."}`.
pub fn verdict_json(goal: (u32, u32), v: &Verdict) -> Value {
    let mut o = json!({"goal": [goal.0, goal.1], "safe": v.is_safe(), "reason": reason_text(v)});
    if let Verdict::Unsafe(Reason::Cell {
        cell,
        state,
        epoch,
        window,
    }) = v
    {
        o["cell"] = json!([cell.0, cell.1]);
        o["state"] = json!(state.name());
        o["epoch"] = json!(epoch);
        o["window"] = json!(window);
    }
    o
}

/// A goal and the runtime's verdict on it.
pub type Answer = ((u32, u32), Verdict);

/// Answers `goals` for one observation on the scenario's initial map.
pub fn answer(
    table: &Table<'_>,
    s: &Scenario,
    obs: Obs,
    goals: &[(u32, u32)],
) -> Result<Vec<Answer>, String> {
    let model = env_model(s)?;
    let shield = Shield::new(*table, model);
    let mut buf = vec![0u8; shield.scratch_len()];
    let mut out = Vec::with_capacity(goals.len());
    for &g in goals {
        let mut scratch = Scratch::new(&mut buf);
        let v = shield
            .check(&s.map, s.rows, s.cols, obs, g, &mut scratch)
            .map_err(|e: QueryError| e.to_string())?;
        out.push((g, v));
    }
    Ok(out)
}
