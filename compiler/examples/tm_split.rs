//! Subdivided Taylor-model tubes (`split::tube`) on one flight of a spec:
//! verdict, pieces, tubes computed, time.
//! Usage: tm_split SPEC.toml dr dc [max_pieces] [fraction]
//! Env: MERGE=t1,t2,.. (merge times), GROUP_MERGE=never|always|at-once,
//! STEP=h (Taylor-model step of the subdivision), INITIAL=n (initial pieces of the whole box),
//! REFRAME=t|none (reframing time), HANDOFF=first,every|none (handoffs to `reach`).
//! Prints a digest of the tube's steps (bit-identical runs print the same).
fn main() {
    let a: Vec<String> = std::env::args().collect();
    let spec = shieldc::spec::load_spec(std::path::Path::new(&a[1])).expect("spec");
    let dr: i32 = a[2].parse().unwrap();
    let dc: i32 = a[3].parse().unwrap();
    let maxp: usize = a.get(4).and_then(|s| s.parse().ok()).unwrap_or(64);
    let frac: f64 = a.get(5).and_then(|s| s.parse().ok()).unwrap_or(1.0);
    let mut prob = shieldc::compile::flight_problem(&spec, [dr, dc]);
    prob.guard = prob.guard.map(|g| g * frac);
    let t0 = std::time::Instant::now();
    let mut cfg = shieldc::split::SplitConfig {
        max_pieces: maxp,
        ..Default::default()
    };
    if let Ok(v) = std::env::var("GROUP_MERGE") {
        cfg.group_merge = match v.as_str() {
            "never" => shieldc::split::GroupMerge::Never,
            "always" => shieldc::split::GroupMerge::Always,
            _ => shieldc::split::GroupMerge::WhenWholeFailsAtOnce,
        };
    }
    if let Ok(v) = std::env::var("MERGE") {
        let m: Vec<f64> = v.split(',').map(|x| x.parse().unwrap()).collect();
        cfg.merge_at = core::array::from_fn(|i| m[i.min(m.len() - 1)]);
    }
    if let Ok(v) = std::env::var("INITIAL") {
        cfg.initial_pieces = v.parse().unwrap();
    }
    if let Ok(v) = std::env::var("REFRAME") {
        cfg.reframe_at = v.parse().ok();
    }
    if let Ok(v) = std::env::var("HANDOFF") {
        let m: Vec<f64> = v.split(',').filter_map(|x| x.parse().ok()).collect();
        cfg.handoff = (m.len() == 2).then(|| (m[0], m[1]));
    }
    if let Ok(v) = std::env::var("STEP") {
        cfg.step = v.parse().unwrap();
    }
    let tm_cfg = shieldc::tm::TmConfig::default();
    let (tube, st) = shieldc::split::tube(&prob, &tm_cfg, &cfg);
    println!(
        "{:?} t*={:.3} steps={} max_hw_xy={:.3} pieces={}x{} runs={} groups_merged={} merged_at={:?} reframed_at={:?} handoffs={} at {:?} time={:.1}s",
        tube.status,
        tube.t_end,
        tube.steps.len(),
        tube.max_half_width_xy,
        st.pieces,
        st.images,
        st.runs,
        st.groups_merged,
        st.merged_at,
        st.reframed_at,
        st.handoffs,
        st.handed_off_at,
        t0.elapsed().as_secs_f64()
    );
    let mut h = blake3::Hasher::new();
    for s in &tube.steps {
        for v in [s.t0, s.t1].iter().chain(s.lo.iter()).chain(s.hi.iter()) {
            h.update(&v.to_le_bytes());
        }
    }
    eprintln!("digest={}", &h.finalize().to_hex()[..16]);
}
