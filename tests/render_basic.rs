//! Off-screen rendering against the real renderer (EGL or OSMesa): non-blank frames, colours at projected pixels, metric depth, backend parity.
use std::sync::Arc;

use rmi::render::{CameraModel, Frame, GlBackend, Renderer};
use rmi::sim::{Data, Model};

const SCENE: &str = r#"
<mujoco model="render-check">
  <compiler angle="radian"/>
  <visual>
    <global offwidth="512" offheight="512"/>
    <quality shadowsize="0" offsamples="0"/>
    <map znear="0.01" zfar="10"/>
    <headlight ambient="0.5 0.5 0.5" diffuse="0.5 0.5 0.5"/>
  </visual>
  <worldbody>
    <light pos="0 0 3" dir="0 0 -1" castshadow="false"/>
    <geom name="table" type="box" pos="0 0 -0.02" size="0.6 0.6 0.02" rgba="0.6 0.6 0.6 1"/>
    <geom name="red" type="box" pos="0.2 0.1 0.025" size="0.025 0.025 0.025" rgba="1 0 0 1"/>
    <geom name="green" type="box" pos="-0.15 -0.2 0.025" size="0.025 0.025 0.025" rgba="0 1 0 1"/>
    <geom name="blue" type="box" pos="0.0 0.25 0.025" size="0.025 0.025 0.025" rgba="0 0 1 1"/>
    <camera name="top" pos="0 0 1.5" xyaxes="1 0 0 0 1 0" fovy="30"/>
    <camera name="front" pos="1.2 0 0.7" xyaxes="0 1 0 -0.5 0 0.866" fovy="45"/>
  </worldbody>
</mujoco>
"#;

fn setup() -> (Arc<Model>, Data) {
    let m = Arc::new(Model::from_xml_string(SCENE).unwrap());
    let d = Data::new(&m).unwrap();
    (m, d)
}

fn dominant(px: [u8; 3]) -> usize {
    (0..3).max_by_key(|&c| px[c]).unwrap()
}

fn check_camera(r: &mut Renderer, m: &Model, d: &mut Data, cam: &str) -> Frame {
    let cam = m.camera(cam).unwrap();
    let f = r.render(d, cam).unwrap();
    let cm: CameraModel = r.camera_model(d, cam);
    let distinct: std::collections::HashSet<[u8; 3]> = (0..f.width * f.height)
        .step_by(7)
        .map(|i| f.pixel(i % f.width, i / f.width))
        .collect();
    assert!(
        distinct.len() > 4,
        "frame looks blank: {} distinct colours",
        distinct.len()
    );
    for (name, channel) in [("red", 0), ("green", 1), ("blue", 2)] {
        // The top face centre of each block.
        let g = m.geom(name).unwrap();
        let top = d.geom_pos(g) + nalgebra::Vector3::new(0.0, 0.0, 0.025);
        let (u, v) = cm.pixel_of(top).expect("block in view");
        let px = f.pixel(u, v);
        assert_eq!(
            dominant(px),
            channel,
            "{name} at ({u},{v}) has colour {px:?}"
        );
        assert!(px[channel] > 100, "{name}: {px:?}");
    }
    f
}

#[test]
fn frames_show_each_block_at_its_projected_pixel_and_depth_is_metric() {
    let (m, mut d) = setup();
    let mut r = Renderer::new(&m, 256, 256).unwrap();
    let top = check_camera(&mut r, &m, &mut d, "top");
    check_camera(&mut r, &m, &mut d, "front");
    // The table surface (z = 0) from the top camera at z = 1.5: depth 1.5 m everywhere on it.
    let cm = r.camera_model(&d, m.camera("top").unwrap());
    for &(u, v) in &[(20usize, 20usize), (128, 60), (230, 200)] {
        let z = top.depth_at(u, v) as f64;
        assert!((z - 1.5).abs() < 0.002, "table depth at ({u},{v}) = {z}");
        // pixel -> world -> pixel round trip within one pixel, and the world point is on the table.
        let w = cm.pixel_to_world(u, v, z);
        assert!(w.z.abs() < 0.002, "{w}");
        assert_eq!(cm.pixel_of(w), Some((u, v)));
    }
}

#[test]
fn wrong_sizes_and_foreign_data_are_errors() {
    let (m, _) = setup();
    assert!(Renderer::new(&m, 1024, 1024)
        .unwrap_err()
        .to_string()
        .contains("offwidth"));
    let mut r = Renderer::new(&m, 64, 64).unwrap();
    let other = Arc::new(Model::from_xml_string(SCENE).unwrap());
    let mut d2 = Data::new(&other).unwrap();
    assert!(r.render(&mut d2, m.camera("top").unwrap()).is_err());
}

/// Child half of the parity test: renders with the platform in RMI_GL and writes raw RGB.
/// Ignored in a normal run; `egl_and_osmesa_give_the_same_image` runs it in child processes.
#[test]
#[ignore = "run by egl_and_osmesa_give_the_same_image in a child process"]
fn child_render_for_parity() {
    let out = std::env::var("RMI_PARITY_OUT").expect("RMI_PARITY_OUT names the output file");
    let (m, mut d) = setup();
    let mut r = Renderer::new(&m, 128, 128).unwrap();
    let mut bytes = r.render(&mut d, m.camera("front").unwrap()).unwrap().rgb;
    bytes.extend(r.render(&mut d, m.camera("top").unwrap()).unwrap().rgb);
    std::fs::write(out, bytes).unwrap();
}

#[test]
fn egl_and_osmesa_give_the_same_image() {
    let dir = tempfile::tempdir().unwrap();
    let mut images = Vec::new();
    for backend in ["egl", "osmesa"] {
        let out = dir.path().join(backend);
        let st = std::process::Command::new(std::env::current_exe().unwrap())
            .args([
                "--exact",
                "child_render_for_parity",
                "--ignored",
                "--test-threads=1",
            ])
            .env("RMI_GL", backend)
            .env("RMI_PARITY_OUT", &out)
            .status()
            .unwrap();
        assert!(st.success(), "{backend} child failed");
        images.push(std::fs::read(&out).unwrap());
    }
    assert_eq!(images[0].len(), 2 * 128 * 128 * 3);
    let differing = images[0]
        .iter()
        .zip(&images[1])
        .filter(|(a, b)| (**a as i32 - **b as i32).abs() > 2)
        .count();
    assert!(
        differing <= images[0].len() / 1000,
        "{differing} bytes differ between EGL and OSMesa"
    );
    let _ = GlBackend::OsMesa;
}
