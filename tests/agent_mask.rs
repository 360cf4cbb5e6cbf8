//! The action mask is the table's workspace as the top camera sees it: the expert's pick and place pixels lie inside, the image border and the floor beyond the table do not.
use rmi::agent::mask::ActionMask;
use rmi::env::{EnvConfig, Workcell};
use rmi::task::Task;

#[test]
fn the_mask_holds_every_expert_pixel_and_excludes_what_is_off_the_workspace() {
    for name in ["stack2", "place3", "pyramid3"] {
        let task = Task::load(name).unwrap();
        let cell = Workcell::new(task.clone(), EnvConfig::default()).unwrap();
        let cam = cell.top_camera();
        let mask = ActionMask::table_region(&cam).unwrap();
        let (h, w) = mask.shape();
        assert_eq!((h, w), (cam.height, cam.width));
        // A sizeable region, but not the whole image.
        let frac = mask.len() as f64 / (h * w) as f64;
        assert!(frac > 0.1 && frac < 0.95, "{name}: mask covers {frac}");
        for b in 0..task.num_blocks() {
            let a = rmi::demo::action_for(&cell, b).unwrap();
            for px in [a.pick, a.place] {
                assert!(
                    mask.contains(px[1] as usize, px[0] as usize),
                    "{name}: expert pixel {px:?} of block {b} outside the mask"
                );
            }
        }
        for (r, c) in [(0, 0), (0, w - 1), (h - 1, 0), (h - 1, w - 1)] {
            assert!(!mask.contains(r, c), "{name}: corner ({r}, {c}) inside");
        }
        // Every pixel inside maps onto the workspace rectangle on the table (the control:
        // a point just outside it is not in the mask).
        let outside = nalgebra::Vector3::new(rmi::scene::WORKSPACE_MAX[0] + 0.03, 0.0, 0.0);
        if let Some((u, v)) = cam.pixel_of(outside) {
            assert!(
                !mask.contains(v, u),
                "{name}: a point 3 cm past the workspace is inside"
            );
        }
        let inside = nalgebra::Vector3::new(0.5, 0.0, 0.0);
        let (u, v) = cam.pixel_of(inside).unwrap();
        assert!(mask.contains(v, u));
        // argmax only looks inside: a huge value outside is ignored.
        let mut q = vec![0.0f32; h * w];
        q[0] = 100.0;
        q[v * w + u] = 1.0;
        assert_eq!(mask.argmax(&q), ((v, u), 1.0));
    }
}
