//! Computes one flight's tube of the shipped 4×4 spec (for profiling the
//! reach engine under `valgrind --tool=callgrind`, which counts
//! instructions and so is repeatable on a noisy machine).
fn main() {
    let dc: i32 = std::env::args()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(1);
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/grid4x4.toml");
    let spec = shieldc::spec::load_spec(&path).expect("spec");
    let prob = shieldc::compile::flight_problem(&spec, [0, dc]);
    let tube = shieldc::reach::tube(&prob, &shieldc::reach::ReachConfig::default());
    println!(
        "{:?} {} steps, t* = {}",
        tube.status,
        tube.steps.len(),
        tube.t_end
    );
}
