//! `rmi train`: DQRM on an inferred reward machine (or the ground truth) with a progress bar; a thin layer over `agent::Dqrm`.

use indicatif::{ProgressBar, ProgressStyle};

use rmi::agent::Dqrm;
use rmi::Result;

pub use rmi::agent::flags::TrainFlags as Args;

/// Runs `rmi train`.
pub fn run(a: Args) -> Result<()> {
    let cfg = a.config()?;
    let episodes = cfg.episodes;
    let mut agent = Dqrm::new(cfg, &a.out, a.resume)?;
    let bar = ProgressBar::new(episodes as u64).with_style(
        ProgressStyle::with_template(
            "[{bar:25}] {pos}/{len} episodes {msg} ({elapsed}, {eta} left)",
        )
        .expect("static template")
        .progress_chars("=> "),
    );
    bar.set_position(agent.episodes_done() as u64);
    let mut last = String::from("no evaluation yet");
    if let Some(e) = agent.evaluations().last() {
        last = format!(
            "eval reward {:.3}, error {:.3} m",
            e.total_reward, e.placement_error
        );
    }
    let summary = agent.train(None, &mut |row, eval| {
        if let Some(e) = eval {
            last = format!(
                "eval reward {:.3}, error {:.3} m",
                e.total_reward, e.placement_error
            );
        }
        bar.set_message(format!(
            "eps {:.2} | {last} | {:.1} s/episode",
            row.epsilon, row.episode_s
        ));
        bar.inc(1);
    })?;
    bar.finish();
    println!("{}", serde_json::to_string(&summary).expect("plain data"));
    println!("wrote {}", a.out.display());
    Ok(())
}
