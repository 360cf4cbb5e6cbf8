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
        // a point just outside it is not in the mask; the check needs
        // points that project into the image, 1-2 cm past each edge of the workspace).
        let (lo, hi) = (rmi::scene::WORKSPACE_MIN, rmi::scene::WORKSPACE_MAX);
        let mut seen = 0;
        for d in [0.01, 0.02] {
            for p in [
                [hi[0] + d, 0.0],
                [lo[0] - d, 0.0],
                [0.5, hi[1] + d],
                [0.5, lo[1] - d],
            ] {
                let outside = nalgebra::Vector3::new(p[0], p[1], 0.0);
                if let Some((u, v)) = cam.pixel_of(outside) {
                    seen += 1;
                    assert!(
                        !mask.contains(v, u),
                        "{name}: {p:?}, past the workspace, is inside"
                    );
                }
            }
        }
        assert!(
            seen >= 4,
            "{name}: only {seen} points past the workspace project into the image"
        );
        let inside = nalgebra::Vector3::new(0.5, 0.0, 0.0);
        let (u, v) = cam.pixel_of(inside).unwrap();
        assert!(mask.contains(v, u));
        // argmax only looks inside: a huge value outside is ignored.
        let mut q = vec![0.0f32; h * w];
        q[0] = 100.0;
        q[v * w + u] = 1.0;
        assert_eq!(mask.argmax(&q), ((v, u), 1.0));
        // Leaving out the neighbourhood of a pick that closed on nothing: the best pixel
        // outside it wins; with nothing left out, the plain argmax.
        let mut q = vec![0.0f32; h * w];
        q[v * w + u] = 3.0;
        q[v * w + u + 2] = 2.0;
        let (u2, v2) = cam
            .pixel_of(nalgebra::Vector3::new(0.45, 0.1, 0.0))
            .unwrap();
        q[v2 * w + u2] = 1.0;
        assert_eq!(mask.argmax_avoiding(&q, &[], 6), ((v, u), 3.0));
        assert_eq!(mask.argmax_avoiding(&q, &[(v, u)], 6), ((v2, u2), 1.0));
        assert_eq!(mask.argmax_avoiding(&q, &[(v, u)], 1), ((v, u + 2), 2.0));
    }
}

#[test]
fn margin_violators_are_the_best_pixels_above_their_floor_apart_from_each_other() {
    let task = Task::load("stack2").unwrap();
    let cell = Workcell::new(task, EnvConfig::default()).unwrap();
    let mask = ActionMask::table_region(&cell.top_camera()).unwrap();
    let (h, w) = mask.shape();
    let (cr, cc) = (h / 2, w / 2);
    assert!(mask.contains(cr, cc) && mask.contains(cr, cc + 20) && mask.contains(cr + 2, cc + 21));
    let mut q = vec![0.0f32; h * w];
    q[cr * w + cc] = 5.0; // the excluded (demonstrated) pixel
    q[cr * w + cc + 20] = 3.0; // a violator
    q[(cr + 2) * w + cc + 21] = 2.5; // within the spacing of the one above: suppressed
    q[(cr + 30) * w + cc] = 1.0; // a second violator
    q[(cr + 40) * w + cc] = 0.5; // below the floor
    q[5] = 9.0; // outside the mask
    let floor = |r: usize, c: usize| ((r, c) != (cr, cc)).then_some(0.8);
    let v = mask.violators(&q, floor, 4, 8);
    assert_eq!(v, vec![(cr, cc + 20), (cr + 30, cc)]);
    // At most `max` of them, best first.
    assert_eq!(mask.violators(&q, floor, 4, 1), vec![(cr, cc + 20)]);
    // With a spacing of 0 the suppressed pixel counts.
    assert_eq!(mask.violators(&q, floor, 0, 8).len(), 3);
    // A floor per pixel: the demonstrated pixel counts once it is not left out.
    let v = mask.violators(&q, |_, _| Some(0.8), 4, 8);
    assert_eq!(v[0], (cr, cc));
}

#[test]
fn the_large_margin_grows_with_the_distance_to_the_demonstration_up_to_its_radius() {
    use rmi::agent::train::{margin, MARGIN_RADIUS};
    let e = (100, 100);
    assert_eq!(margin(0.1, e, e), 0.0);
    let near = margin(0.1, e, (101, 99));
    assert!(near > 0.0 && near < 0.1, "{near}");
    assert!((margin(0.1, e, (100, 100 + MARGIN_RADIUS)) - 0.1).abs() < 1e-7);
    assert_eq!(
        margin(0.1, e, (40, 200)),
        margin(0.1, e, (100, 100 + MARGIN_RADIUS))
    );
    assert!(margin(0.1, e, (102, 100)) > near);
}
