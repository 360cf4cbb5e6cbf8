//! Robustness: over 10 seeds per task (layout jitter, noisy frames, grasp pauses), how many synthetic demo sets give the exact reward machine.

use rmi::eval::compare;
mod synthetic_util;
use rmi::infer::{infer_reward_machine, InferenceParams, ThumbnailEmbedder};
use rmi::rm::{RewardMachine, StateId};
use synthetic_util::SyntheticTask;

/// The task with its block spots moved by up to 2 px (one layout per seed), as the tasks
/// issue's seeded layout jitter would.
fn jittered(task: &SyntheticTask, seed: u64) -> SyntheticTask {
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut j = |p: &(f64, f64)| {
        (
            p.0 + rng.random_range(-2.0..2.0),
            p.1 + rng.random_range(-2.0..0.0),
        )
    };
    let starts = task.starts.iter().map(&mut j).collect();
    // Goals of stacked blocks keep their relative offsets: jitter the whole goal layout at once.
    let (dx, dy) = j(&(0.0, 0.0));
    let goals = task.goals.iter().map(|p| (p.0 + dx, p.1 + dy)).collect();
    SyntheticTask {
        starts,
        goals,
        ..task.clone()
    }
}

fn exact(task: &SyntheticTask, seed: u64) -> Result<(), String> {
    let task = &jittered(task, seed);
    let demos: Vec<_> = task
        .orders()
        .iter()
        .enumerate()
        .map(|(i, o)| task.render(o, seed * 1000 + i as u64))
        .collect();
    let frames: Vec<_> = demos.iter().map(|d| d.frames.clone()).collect();
    let r = infer_reward_machine(
        &frames,
        &mut ThumbnailEmbedder::default(),
        &InferenceParams::default(),
    )
    .map_err(|e| e.to_string())?;
    let names: Vec<String> = (0..task.colours.len()).map(|i| format!("b{i}")).collect();
    let gt = RewardMachine::from_subgoal_order(&names, &task.before).unwrap();
    let mapping: Vec<_> = r
        .prototypes
        .iter()
        .map(|p| task.state_of(demos[p.demo].achieved[p.frame]).map(StateId))
        .collect();
    let v = compare(&r.rm, &gt, &mapping, true).unwrap();
    if v.isomorphic {
        Ok(())
    } else {
        Err(v.to_json_line())
    }
}

#[test]
fn ten_seeds_per_task_give_the_exact_machine() {
    let tasks = [
        ("Stack-2", SyntheticTask::stack(2)),
        ("Place-2", SyntheticTask::place(2)),
        ("Pyramid-3", SyntheticTask::pyramid3()),
        ("Stack-3", SyntheticTask::stack(3)),
        ("Place-3", SyntheticTask::place(3)),
    ];
    let mut failures = Vec::new();
    for (name, task) in tasks {
        let task = SyntheticTask {
            noise: 12,
            pause: 8,
            ..task
        };
        let ok = (0..10)
            .filter(|&s| match exact(&task, s) {
                Ok(()) => true,
                Err(e) => {
                    failures.push(format!("{name} seed {s}: {e}"));
                    false
                }
            })
            .count();
        println!("{name}: {ok}/10 seeds give the exact reward machine");
    }
    assert!(failures.is_empty(), "{failures:#?}");
}
