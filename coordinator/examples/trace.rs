//! Prints an episode of the hand-coded policy frame by frame (a debugging aid).
use learning::engine::Engine;
use shared::config::{Algorithm, RunConfig};

fn main() {
    let n: u32 = std::env::args()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(6);
    let steps: u32 = std::env::args()
        .nth(2)
        .and_then(|s| s.parse().ok())
        .unwrap_or(12);
    let mut cfg = RunConfig::default();
    cfg.algorithm = Algorithm::Handcoded;
    cfg.robot.modules = Some(n);
    cfg.steps = 1;
    cfg.episodes = 1;
    let mut e = Engine::new(&cfg).expect("engine");
    // Run single-round episodes without resetting: step the engine's lattice by hand.
    for t in 0..steps {
        let r = e.step_round_for_debug();
        println!(
            "round {t}: moved {r}\n{}",
            world::format::to_text(e.lattice())
        );
    }
}
