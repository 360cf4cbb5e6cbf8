//! End-to-end inference on synthetic videos: the inferred reward machine is isomorphic to the ground truth.

use rmi::eval::compare;
mod synthetic_util;
use rmi::infer::{infer_reward_machine, InferenceParams, ThumbnailEmbedder};
use rmi::rm::{RewardMachine, StateId};
use synthetic_util::SyntheticTask;

fn names(n: usize) -> Vec<String> {
    (0..n).map(|i| format!("b{i}")).collect()
}

/// Renders every valid order of `task` (the paper's demo sets), infers the RM with the
/// automatic parameters and checks it against `from_subgoal_order` through the
/// achieved sub-goals at each prototype frame.
fn infers_ground_truth(task: &SyntheticTask, seed: u64) -> rmi::infer::InferenceResult {
    let orders = task.orders();
    let demos: Vec<_> = orders
        .iter()
        .enumerate()
        .map(|(i, o)| task.render(o, seed * 100 + i as u64))
        .collect();
    let frames: Vec<_> = demos.iter().map(|d| d.frames.clone()).collect();
    let mut embedder = ThumbnailEmbedder::default();
    let result = infer_reward_machine(&frames, &mut embedder, &InferenceParams::default())
        .unwrap_or_else(|e| panic!("inference failed: {e}"));
    let gt = RewardMachine::from_subgoal_order(&names(task.colours.len()), &task.before).unwrap();
    let mapping: Vec<Option<StateId>> = result
        .prototypes
        .iter()
        .map(|p| task.state_of(demos[p.demo].achieved[p.frame]).map(StateId))
        .collect();
    let verdict = compare(&result.rm, &gt, &mapping, true).unwrap();
    assert!(
        verdict.isomorphic,
        "{}\nverdict: {}\nmapping {mapping:?}",
        result.report(),
        verdict.to_json_line()
    );
    eprintln!("{}", result.report());
    assert!(rmi::eval::structurally_isomorphic(&result.rm, &gt, true));
    // Prototypes are frames where the arm rests (a sub-goal), not transit frames.
    for p in &result.prototypes {
        assert!(
            demos[p.demo].resting[p.frame],
            "prototype at demo {} frame {} is a transit frame",
            p.demo, p.frame
        );
    }
    result
}

#[test]
fn stack2_one_demo() {
    let r = infers_ground_truth(&SyntheticTask::stack(2), 1);
    assert_eq!(r.rm.num_states(), 3);
}

#[test]
fn place2_two_demos() {
    let r = infers_ground_truth(&SyntheticTask::place(2), 1);
    assert_eq!(r.rm.num_states(), 4);
}

#[test]
fn pyramid3_two_demos() {
    let r = infers_ground_truth(&SyntheticTask::pyramid3(), 1);
    assert_eq!(r.rm.num_states(), 5);
}

#[test]
fn stack3_one_demo() {
    let r = infers_ground_truth(&SyntheticTask::stack(3), 1);
    assert_eq!(r.rm.num_states(), 4);
}

#[test]
fn place3_six_demos() {
    let r = infers_ground_truth(&SyntheticTask::place(3), 1);
    assert_eq!(r.rm.num_states(), 8);
    assert!(r.diagnostics.is_empty(), "{}", r.report());
}

#[test]
fn noisy_frames_and_other_seeds() {
    for seed in 2..5 {
        for task in [
            SyntheticTask::place(2),
            SyntheticTask::pyramid3(),
            SyntheticTask::stack(3),
        ] {
            let noisy = SyntheticTask { noise: 12, ..task };
            infers_ground_truth(&noisy, seed);
        }
    }
}

#[test]
fn a_task_defined_only_by_new_data_place4() {
    // 4 blocks, any order: 16 states, 24 demos would be the full set; 24 orders render quickly.
    let task = SyntheticTask {
        dwell: 20,
        ..SyntheticTask::place(4)
    };
    let r = infers_ground_truth(&task, 7);
    assert_eq!(r.rm.num_states(), 16);
}

#[test]
fn gripper_pauses_shorter_than_half_a_dwell_are_not_sub_goals() {
    // Dwells of 30 frames; grasp pauses of 12 frames (+1 arrival frame), recurring across demos.
    for task in [
        SyntheticTask::stack(2),
        SyntheticTask::place(2),
        SyntheticTask::pyramid3(),
        SyntheticTask::stack(3),
        SyntheticTask::place(3),
    ] {
        let paused = SyntheticTask {
            pause: 12,
            noise: 8,
            ..task
        };
        infers_ground_truth(&paused, 3);
    }
}

#[test]
fn pca_to_8_dimensions_then_the_kd_tree() {
    let task = SyntheticTask {
        noise: 8,
        ..SyntheticTask::place(3)
    };
    let orders = task.orders();
    let demos: Vec<_> = orders
        .iter()
        .enumerate()
        .map(|(i, o)| task.render(o, i as u64))
        .collect();
    let frames: Vec<_> = demos.iter().map(|d| d.frames.clone()).collect();
    let params = InferenceParams {
        pca_dim: Some(8),
        ..Default::default()
    };
    let r = infer_reward_machine(&frames, &mut ThumbnailEmbedder::default(), &params).unwrap();
    let gt = RewardMachine::from_subgoal_order(&names(3), &[]).unwrap();
    let mapping: Vec<_> = r
        .prototypes
        .iter()
        .map(|p| task.state_of(demos[p.demo].achieved[p.frame]).map(StateId))
        .collect();
    let v = compare(&r.rm, &gt, &mapping, true).unwrap();
    assert!(v.isomorphic, "{}\n{}", r.report(), v.to_json_line());
    // The labeling function carries the PCA: raw embeddings of a prototype frame label it.
    let mut e = ThumbnailEmbedder::default();
    use rmi::infer::Embedder;
    for (i, p) in r.prototypes.iter().enumerate() {
        let phi = e
            .embed(&[frames[p.demo][p.frame].view()])
            .unwrap()
            .mapv(f64::from);
        assert_eq!(
            r.labeling.label(phi.row(0)),
            vec![rmi::rm::PropositionId(i)]
        );
    }
}

#[test]
fn the_crop_keeps_out_a_flickering_margin() {
    use rand::{Rng, SeedableRng};
    use rmi::infer::PixelBox;
    let task = SyntheticTask::place(2);
    let orders = task.orders();
    let demos: Vec<_> = orders
        .iter()
        .enumerate()
        .map(|(i, o)| task.render(o, i as u64))
        .collect();
    // Put each 64x64 frame at (16, 8) in a 96x96 frame whose margin flickers every frame.
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
    let frames: Vec<Vec<ndarray::Array3<u8>>> = demos
        .iter()
        .map(|d| {
            d.frames
                .iter()
                .map(|f| {
                    let mut big =
                        ndarray::Array3::<u8>::from_shape_fn((96, 96, 3), |_| rng.random());
                    big.slice_mut(ndarray::s![8..72, 16..80, ..]).assign(f);
                    big
                })
                .collect()
        })
        .collect();
    let crop = PixelBox {
        x: 16,
        y: 8,
        width: 64,
        height: 64,
    };
    let params = InferenceParams {
        crop: Some(crop),
        ..Default::default()
    };
    let r = infer_reward_machine(&frames, &mut ThumbnailEmbedder::default(), &params).unwrap();
    let gt = RewardMachine::from_subgoal_order(&names(2), &[]).unwrap();
    let mapping: Vec<_> = r
        .prototypes
        .iter()
        .map(|p| task.state_of(demos[p.demo].achieved[p.frame]).map(StateId))
        .collect();
    let v = compare(&r.rm, &gt, &mapping, true).unwrap();
    assert!(v.isomorphic, "{}\n{}", r.report(), v.to_json_line());
    // Without the crop the flicker hides the dwells.
    let uncropped = infer_reward_machine(
        &frames,
        &mut ThumbnailEmbedder::default(),
        &InferenceParams::default(),
    );
    let wrong = match uncropped {
        Err(_) => true,
        Ok(u) => !rmi::eval::structurally_isomorphic(&u.rm, &gt, true),
    };
    assert!(
        wrong,
        "the flickering margin should break inference without the crop"
    );
}

#[test]
fn demo_sets_have_the_papers_counts() {
    assert_eq!(SyntheticTask::place(3).orders().len(), 6);
    assert_eq!(SyntheticTask::place(2).orders().len(), 2);
    assert_eq!(SyntheticTask::pyramid3().orders().len(), 2);
    assert_eq!(SyntheticTask::stack(3).orders().len(), 1);
}

#[test]
fn a_demo_dwells_and_ends_with_everything_achieved() {
    let task = SyntheticTask::place(2);
    let d = task.render(&[1, 0], 0);
    assert_eq!(d.frames.len(), 30 + 2 * (3 * 12 + 30));
    assert_eq!(*d.achieved.last().unwrap(), 0b11);
    assert_eq!(d.frames[0], d.frames[29]);
    assert_ne!(d.frames[0], d.frames[40]);
    assert_eq!(task.state_of(0b10), Some(2));
    assert_eq!(task.state_of(0b11), Some(3));
    assert_eq!(SyntheticTask::stack(2).state_of(0b10), None);
}
