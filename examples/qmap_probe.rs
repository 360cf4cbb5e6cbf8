//! Loads a training run from its checkpoint and prints, for each RM state's demonstration transitions, the pick Q-value at the demonstrated pixel beside the greedy (masked argmax) pixel and value: has the run fitted its demonstrations, and does the greedy pick follow them?
//!
//! `cargo run --release --example qmap_probe -- RUN_DIR` (the run's config.json gives the rest).
use rmi::agent::Dqrm;
use rmi::rm::StateId;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let dir = std::path::PathBuf::from(std::env::args().nth(1).expect("RUN_DIR"));
    let mut agent = Dqrm::open_run(&dir)?;
    let n = agent.reward_machine().num_states();
    let w = agent.mask().shape().1;
    for u in 0..n {
        let demos: Vec<_> = agent.buffer(StateId(u)).demos().to_vec();
        let agent_n = agent.buffer(StateId(u)).len() - demos.len();
        for t in demos {
            let Some(q) = agent.pick_q(StateId(u), t.s.rgb.view())? else {
                continue;
            };
            let (r, c) = (t.action.pick[1] as usize, t.action.pick[0] as usize);
            let ((gr, gc), gv) = agent.mask().argmax(&q);
            println!(
                "u{u} ({agent_n} agent transitions): demo pick (u={c}, v={r}) Q = {:.3}; greedy (u={gc}, v={gr}) Q = {gv:.3}; demo reward {:.3} -> u{}",
                q[r * w + c], t.reward, t.next_state.0
            );
        }
    }
    Ok(())
}
