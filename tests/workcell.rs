//! The generated Panda workcell against the real MuJoCo and renderer: loading, determinism, cameras, depth, servo tracking, backend parity.
use std::sync::Arc;

use nalgebra::Vector3;
use rmi::render::Renderer;
use rmi::scene::{workcell_xml, SceneSpec, BLOCK_HALF_SIZE, TABLE_TOP_Z};
use rmi::sim::{Data, Model};

fn workcell(n: usize) -> (Arc<Model>, Data) {
    let xml = workcell_xml(&SceneSpec::with_blocks(n)).unwrap();
    let m = Arc::new(Model::from_xml_string(&xml).unwrap());
    let mut d = Data::new(&m).unwrap();
    d.reset_keyframe(m.keyframe("home").unwrap()).unwrap();
    (m, d)
}

#[test]
fn scenes_for_two_to_six_blocks_load_and_settle() {
    for n in 2..=6 {
        let (m, mut d) = workcell(n);
        let blocks: Vec<_> = (0..n)
            .map(|i| m.body(&format!("block{i}")).unwrap())
            .collect();
        let start: Vec<_> = blocks.iter().map(|&b| d.body_pos(b)).collect();
        d.step_n(500).unwrap();
        for (b, s) in blocks.iter().zip(&start) {
            let p = d.body_pos(*b);
            assert!(
                (p - s).norm() < 2e-3,
                "{n} blocks: block moved from {s} to {p} while resting"
            );
            assert!((p.z - (TABLE_TOP_Z + BLOCK_HALF_SIZE)).abs() < 2e-3);
        }
    }
}

#[test]
fn workcell_stepping_is_bit_identical() {
    let run = || {
        let (_, mut d) = workcell(3);
        for i in 0..1000 {
            for (k, c) in d.ctrl_mut().iter_mut().enumerate().take(7) {
                *c += 1e-4 * ((i + k) as f64).sin();
            }
            d.step().unwrap();
        }
        d.qpos()
            .iter()
            .chain(d.qvel())
            .map(|x| x.to_bits())
            .collect::<Vec<u64>>()
    };
    assert_eq!(run(), run());
}

#[test]
fn arm_reaches_a_commanded_joint_configuration() {
    let (m, mut d) = workcell(2);
    let target = [0.3, -0.6, -0.2, -2.2, 0.1, 1.7, 0.5];
    for (i, &q) in target.iter().enumerate() {
        d.ctrl_mut()[m.actuator(&format!("actuator{}", i + 1)).unwrap().index()] = q;
    }
    d.step_n(2000).unwrap(); // 4 s
    for (i, &q) in target.iter().enumerate() {
        let j = m.joint(&format!("joint{}", i + 1)).unwrap();
        let got = d.qpos()[m.joint_qpos_adr(j)];
        assert!(
            (got - q).abs() < 0.01,
            "joint{} at {got}, commanded {q}",
            i + 1
        );
    }
    assert!(
        d.qvel()[..7].iter().all(|v| v.abs() < 0.01),
        "arm still moving: {:?}",
        &d.qvel()[..7]
    );
}

#[test]
fn each_block_colour_is_at_its_projected_pixel_in_both_cameras() {
    let (m, mut d) = workcell(3);
    let mut r = Renderer::new(&m, 256, 256).unwrap();
    for cam_name in ["front", "top"] {
        let cam = m.camera(cam_name).unwrap();
        let f = r.render(&mut d, cam).unwrap();
        let cm = r.camera_model(&d, cam);
        let distinct: std::collections::HashSet<[u8; 3]> = (0..f.width * f.height)
            .step_by(5)
            .map(|i| f.pixel(i % f.width, i / f.width))
            .collect();
        assert!(
            distinct.len() > 10,
            "{cam_name}: blank frame ({} colours)",
            distinct.len()
        );
        for i in 0..3 {
            let g = m.geom(&format!("block{i}_geom")).unwrap();
            let rgba = m.geom_rgba(g);
            let top_face = d.geom_pos(g) + Vector3::new(0.0, 0.0, BLOCK_HALF_SIZE);
            let (u, v) = cm
                .pixel_of(top_face)
                .unwrap_or_else(|| panic!("block{i} outside the {cam_name} view"));
            let px = f.pixel(u, v);
            let want = (0..3).max_by(|&a, &b| rgba[a].total_cmp(&rgba[b])).unwrap();
            let got = (0..3).max_by_key(|&c| px[c]).unwrap();
            assert_eq!(
                got, want,
                "{cam_name}: block{i} (rgba {rgba:?}) at ({u},{v}) shows {px:?}"
            );
        }
    }
}

#[test]
fn top_camera_depth_of_the_table_is_within_2mm_and_pixels_round_trip() {
    let (m, mut d) = workcell(2);
    let mut r = Renderer::new(&m, 256, 256).unwrap();
    let cam = m.camera("top").unwrap();
    let f = r.render(&mut d, cam).unwrap();
    let cm = r.camera_model(&d, cam);
    let mut checked = 0;
    for v in (8..248).step_by(24) {
        for u in (8..248).step_by(24) {
            let z = f.depth_at(u, v) as f64;
            let w = cm.pixel_to_world(u, v, z);
            // Only pixels that see the bare table top (not a block, not the arm).
            if (w.z - TABLE_TOP_Z).abs() > 0.01 {
                continue;
            }
            let truth = cm.position[2] - TABLE_TOP_Z; // the top camera looks straight down
            assert!(
                (z - truth).abs() < 0.002,
                "table depth at ({u},{v}) = {z}, truth {truth}"
            );
            assert!((w.z - TABLE_TOP_Z).abs() < 0.002);
            assert_eq!(cm.pixel_of(w), Some((u, v)), "round trip of ({u},{v})");
            checked += 1;
        }
    }
    assert!(checked > 50, "only {checked} table pixels seen");
}

#[test]
fn egl_and_osmesa_render_the_same_workcell_in_separate_processes() {
    let dir = tempfile::tempdir().unwrap();
    let mut imgs = Vec::new();
    for gl in ["egl", "osmesa"] {
        for cam in ["front", "top"] {
            let out = dir.path().join(format!("{gl}_{cam}.png"));
            let st = std::process::Command::new(env!("CARGO_BIN_EXE_rmi"))
                .args([
                    "render", "--task", "place3", "--camera", cam, "--size", "128", "--out",
                ])
                .arg(&out)
                .env("RMI_GL", gl)
                .output()
                .unwrap();
            assert!(
                st.status.success(),
                "{gl}: {}",
                String::from_utf8_lossy(&st.stderr)
            );
            imgs.push(image::open(&out).unwrap().to_rgb8().into_raw());
        }
    }
    for k in 0..2 {
        let (a, b) = (&imgs[k], &imgs[k + 2]);
        assert_eq!(a.len(), 128 * 128 * 3);
        let off = a
            .iter()
            .zip(b)
            .filter(|(x, y)| (**x as i32 - **y as i32).abs() > 2)
            .count();
        assert!(
            off <= a.len() / 1000,
            "camera {k}: {off} bytes differ between EGL and OSMesa"
        );
    }
}

#[test]
fn bad_gl_platform_and_size_are_clear_errors() {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_rmi"))
        .args(["render", "--camera", "top", "--out", "/tmp/never.png"])
        .env("RMI_GL", "vulkan")
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("RMI_GL") && err.contains("osmesa"), "{err}");
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_rmi"))
        .args(["render", "--task", "stack9", "--out", "/tmp/never.png"])
        .output()
        .unwrap();
    assert!(String::from_utf8_lossy(&out.stderr).contains("unknown task"));
    assert!(!std::path::Path::new("/tmp/never.png").exists());
}
