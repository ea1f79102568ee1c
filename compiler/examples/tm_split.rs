//! Subdivided Taylor-model tubes (`split::tube`) on one flight of a spec:
//! verdict, pieces, tubes computed, time.
//! Usage: tm_split SPEC.toml dr dc [max_pieces] [fraction]
//!        tm_split SPEC.toml all [max_pieces] [fraction]   (every flight with dr, dc ≥ 0, one at a time)
//! Env: MERGE=t1,t2,.. (merge times), GROUP_MERGE=never|always|at-once,
//! STEP=h (Taylor-model step of the subdivision), INITIAL=n (initial pieces of the whole box),
//! REFRAME=t|none (reframing time), HANDOFF=first,every|none (handoffs to `reach`),
//! FRAME_MERGES=0|1 (merges in the linearised flow's frame), OPENING=from,part,whole|none (`split::ShareOpening`; default: SplitConfig's),
//! JAC_ORDER=n (`TmConfig::jacobian_order`), TM_NORM=x (`TmConfig::max_step_norm`), LATE=from,stride,step_norm,dyson_terms|none (`SplitConfig::late`), MAX_GENS=n (`TmConfig::max_generators`), LOWER=from,cubic,jacobian_order|none (`SplitConfig::lower`), WIDEST=1 (prints the tube's x/y half-widths at a few times and its widest steps).
//! Prints a digest of the tube's steps (bit-identical runs print the same).
fn main() {
    let a: Vec<String> = std::env::args().collect();
    let spec = shieldc::spec::load_spec(std::path::Path::new(&a[1])).expect("spec");
    let all = a[2] == "all";
    let rest = if all { &a[3..] } else { &a[4..] };
    let flights: Vec<[i32; 2]> = if all {
        let (r, c) = (spec.grid.rows as i32, spec.grid.cols as i32);
        (0..r)
            .flat_map(|dr| (0..c).map(move |dc| [dr, dc]))
            .collect()
    } else {
        vec![[a[2].parse().unwrap(), a[3].parse().unwrap()]]
    };
    let maxp: usize = rest.first().and_then(|s| s.parse().ok()).unwrap_or(64);
    let frac: f64 = rest.get(1).and_then(|s| s.parse().ok()).unwrap_or(1.0);
    let problem = |d: [i32; 2]| {
        let mut prob = shieldc::compile::flight_problem(&spec, d);
        prob.guard = prob.guard.map(|g| g * frac);
        prob
    };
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
    if let Ok(v) = std::env::var("LOWER") {
        let m: Vec<f64> = v.split(',').filter_map(|x| x.parse().ok()).collect();
        cfg.lower = (m.len() == 3).then(|| shieldc::split::Lower {
            from: m[0],
            cubic: m[1],
            jacobian_order: m[2] as usize,
        });
    }
    if let Ok(v) = std::env::var("FRAME_MERGES") {
        cfg.frame_merges = v == "1";
    }
    if let Ok(v) = std::env::var("LATE") {
        let m: Vec<f64> = v.split(',').filter_map(|x| x.parse().ok()).collect();
        cfg.late = (m.len() == 4).then(|| shieldc::split::Late {
            from: m[0],
            stride: m[1] as u64,
            step_norm: m[2],
            dyson_terms: m[3] as usize,
        });
    }
    if let Ok(v) = std::env::var("STEP") {
        cfg.step = v.parse().unwrap();
    }
    if let Ok(v) = std::env::var("OPENING") {
        let m: Vec<f64> = v.split(',').filter_map(|x| x.parse().ok()).collect();
        cfg.share_opening = (m.len() == 3).then(|| shieldc::split::ShareOpening {
            from: m[0],
            part: m[1],
            whole: m[2],
        });
    }
    let mut tm_cfg = shieldc::tm::TmConfig::default();
    if let Ok(v) = std::env::var("DYSON") {
        tm_cfg.dyson_terms = v.parse().expect("DYSON");
    }
    if let Ok(v) = std::env::var("TM_NORM") {
        tm_cfg.max_step_norm = v.parse().expect("TM_NORM");
    }
    if let Ok(v) = std::env::var("MAX_GENS") {
        tm_cfg.max_generators = v.parse().unwrap();
    }
    if let Ok(v) = std::env::var("JAC_ORDER") {
        tm_cfg.jacobian_order = v.parse().unwrap();
    }
    let clock = std::time::Instant::now();
    let opening = cfg
        .share_opening
        .and_then(|_| shieldc::opening::Opening::compute(&problem([0, 0]), &tm_cfg, &cfg));
    if cfg.share_opening.is_some() {
        println!(
            "opening: {} time={:.2}s",
            if opening.is_some() {
                "computed"
            } else {
                "failed"
            },
            clock.elapsed().as_secs_f64()
        );
    }
    for d in flights {
        run(&problem(d), &tm_cfg, &cfg, opening.as_ref(), d);
    }
    println!("total time={:.1}s", clock.elapsed().as_secs_f64());
}

fn run(
    prob: &shieldc::reach::FlightProblem,
    tm_cfg: &shieldc::tm::TmConfig,
    cfg: &shieldc::split::SplitConfig,
    opening: Option<&shieldc::opening::Opening>,
    d: [i32; 2],
) {
    let t0 = std::time::Instant::now();
    let (tube, st) = shieldc::split::tube_opened(prob, tm_cfg, cfg, opening);
    println!(
        "{} {} {:?} t*={:.3} steps={} max_hw_xy={:.3} pieces={}x{} runs={} groups_merged={} merged_at={:?} reframed_at={:?} handoffs={} at {:?} opening={:?} time={:.2}s",
        d[0],
        d[1],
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
        st.opening,
        t0.elapsed().as_secs_f64()
    );
    if std::env::var("WIDEST").is_ok() {
        let mut w: Vec<(f64, f64)> = tube
            .steps
            .iter()
            .map(|s| {
                (
                    s.t0,
                    (0..2)
                        .map(|i| 0.5 * (s.hi[i] - s.lo[i]))
                        .fold(0.0, f64::max),
                )
            })
            .collect();
        for t in [0.25, 0.5, 0.75, 1.0, 1.5, 2.0, 3.0] {
            if let Some(x) = w.iter().find(|x| x.0 >= t) {
                eprintln!("  width at {:.2}: {:.3}", x.0, x.1);
            }
        }
        w.sort_by(|a, b| b.1.total_cmp(&a.1));
        eprintln!("widest steps: {:?}", &w[..3.min(w.len())]);
    }
    let mut h = blake3::Hasher::new();
    for s in &tube.steps {
        for v in [s.t0, s.t1].iter().chain(s.lo.iter()).chain(s.hi.iter()) {
            h.update(&v.to_le_bytes());
        }
    }
    println!("digest={}", &h.finalize().to_hex()[..16]);
}
