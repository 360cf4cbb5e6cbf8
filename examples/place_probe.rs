//! Loads a training run from its checkpoint and prints, for each RM state's demonstrated picks, the place Q-values at every demonstrated place pixel under every goal candidate: does the place network send the picked block to its own goal, or to another block's?
//!
//! `cargo run --release --example place_probe -- RUN_DIR` (the run's config.json gives the rest).
use rmi::agent::Dqrm;
use rmi::rm::StateId;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let dir = std::path::PathBuf::from(std::env::args().nth(1).expect("RUN_DIR"));
    let mut agent = Dqrm::open_run(&dir)?;
    let n = agent.reward_machine().num_states();
    let w = agent.mask().shape().1;
    for u in 0..n {
        let demos: Vec<_> = agent.buffer(StateId(u)).demos().to_vec();
        let places: Vec<(usize, usize)> = demos
            .iter()
            .map(|t| (t.action.place[1] as usize, t.action.place[0] as usize))
            .collect();
        for t in &demos {
            let pick = (t.action.pick[1] as usize, t.action.pick[0] as usize);
            let Some(maps) = agent.place_q(StateId(u), t.s.rgb.view(), pick)? else {
                continue;
            };
            let own = (t.action.place[1] as usize, t.action.place[0] as usize);
            print!(
                "u{u} pick (v={}, u={}) -> u{}:",
                pick.0, pick.1, t.next_state.0
            );
            for (k, q) in maps.iter().enumerate() {
                let ((gr, gc), gv) = agent.mask().argmax(q);
                print!(" | cand {k}: greedy (v={gr}, u={gc}) {gv:.3}");
                for &(r, c) in &places {
                    let mark = if (r, c) == own { "*" } else { "" };
                    print!("; place{mark} (v={r}, u={c}) {:.3}", q[r * w + c]);
                }
            }
            println!();
        }
    }
    Ok(())
}
