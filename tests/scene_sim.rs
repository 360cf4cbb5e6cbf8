//! The generated scenes through the Rust MuJoCo API: the naming contract, masses, cameras and the `home` keyframe.

use nalgebra::Vector3;
use rmi::scene::{self, names, workcell_xml, BlockSpec, SceneSpec};
use rmi::sim::{Data, Model};
use std::sync::Arc;

fn load(spec: &SceneSpec) -> (Arc<Model>, Data) {
    let xml = workcell_xml(spec).expect("valid scene");
    let model = Arc::new(Model::from_xml_string(&xml).expect("scene loads"));
    let mut data = Data::new(&model).expect("data");
    data.reset_keyframe(model.keyframe(names::HOME_KEY).expect("home"))
        .expect("reset");
    (model, data)
}

#[test]
fn every_name_of_the_contract_resolves_for_one_to_six_blocks() {
    for n in 1..=6 {
        let (m, _data) = load(&SceneSpec::with_blocks(n));
        for (j, a) in names::ARM_JOINTS.iter().zip(names::ARM_ACTUATORS) {
            m.joint(j).expect("arm joint");
            m.actuator(a).expect("arm servo");
        }
        for f in names::FINGER_JOINTS {
            m.joint(f).expect("finger joint");
        }
        for g in names::FINGER_PADS {
            m.geom(g).expect("pad");
        }
        m.actuator(names::GRIPPER_ACTUATOR).expect("gripper");
        m.site(names::TCP_SITE).expect("tcp");
        m.body(names::TABLE_BODY).expect("table");
        m.geom(names::TABLE_TOP_GEOM).expect("table top");
        m.camera(names::FRONT_CAMERA).expect("front camera");
        m.camera(names::TOP_CAMERA).expect("top camera");
        for i in 0..n {
            let b = m.body(&names::block_body(i)).expect("block body");
            m.joint(&names::block_joint(i)).expect("block free joint");
            let g = m.geom(&names::block_geom(i)).expect("block geom");
            assert_eq!(m.geom_body(g), b);
            assert!((m.body_mass(b) - scene::BLOCK_MASS).abs() < 1e-9);
            assert_eq!(m.geom_size(g), [scene::BLOCK_HALF_SIZE; 3]);
            assert_eq!(m.geom_rgba(g), scene::PALETTE[i].1);
        }
        assert!(m.body(&names::block_body(n)).is_err(), "no extra block");
        // 7 arm joints + 2 fingers + a free joint (7 coordinates) per block.
        assert_eq!(m.nq(), 9 + 7 * n);
        assert_eq!(m.nu(), 8);
    }
}

#[test]
fn home_keyframe_sets_the_rest_pose_the_open_gripper_and_the_block_poses() {
    let mut spec = SceneSpec::with_blocks(2);
    spec.blocks[1] = BlockSpec::on_table(5, 0.62, -0.2);
    let (m, d) = load(&spec);
    let qpos = d.qpos();
    for k in 0..7 {
        let adr = m.joint_qpos_adr(m.joint(names::ARM_JOINTS[k]).expect("joint"));
        assert_eq!(qpos[adr], scene::HOME_ARM_QPOS[k]);
        assert_eq!(
            d.ctrl()[m.actuator(names::ARM_ACTUATORS[k]).expect("servo").index()],
            scene::HOME_ARM_QPOS[k]
        );
    }
    assert_eq!(
        d.ctrl()[m
            .actuator(names::GRIPPER_ACTUATOR)
            .expect("gripper")
            .index()],
        scene::GRIPPER_OPEN
    );
    let p = d.body_pos(m.body("block1").expect("block1"));
    assert_eq!(p, Vector3::new(0.62, -0.2, scene::BLOCK_HALF_SIZE));
    // At rest the hand is behind the block area, high above the table, pointing down.
    let tcp = m.site(names::TCP_SITE).expect("tcp");
    let (pos, rot) = (d.site_pos(tcp), d.site_mat(tcp));
    assert!(
        pos.x < scene::WORKSPACE_MIN[0] - 0.1 && pos.z > 0.4,
        "rest tcp at {pos:?}"
    );
    assert!(
        (rot.column(2) + Vector3::z()).norm() < 1e-3,
        "tcp z axis {:?}",
        rot.column(2)
    );
}

#[test]
fn top_camera_looks_straight_down_on_the_workspace_and_front_camera_at_the_robot() {
    let (m, d) = load(&SceneSpec::with_blocks(1));
    let (pos, rot) = d.camera_pose(m.camera(names::TOP_CAMERA).expect("top"));
    let look = -rot.column(2);
    assert!(
        (look + Vector3::z()).norm() < 1e-6,
        "top camera looks along {look:?}"
    );
    let centre = 0.5 * (Vector3::from(scene::WORKSPACE_MIN) + Vector3::from(scene::WORKSPACE_MAX));
    assert!(
        (pos.xy() - centre.xy()).norm() < 1e-6,
        "top camera above {pos:?}"
    );
    // The whole workspace footprint is inside the top camera's field of view.
    let half_view = (pos.z - scene::TABLE_TOP_Z)
        * (0.5 * m.camera_fovy(m.camera("top").expect("top")).to_radians()).tan();
    let half_ws = 0.5 * (scene::WORKSPACE_MAX[1] - scene::WORKSPACE_MIN[1]);
    assert!(
        half_view > half_ws + scene::BLOCK_HALF_SIZE,
        "top view {half_view} m < workspace {half_ws} m"
    );
    let (fpos, frot) = d.camera_pose(m.camera(names::FRONT_CAMERA).expect("front"));
    let flook = -frot.column(2);
    assert!(
        fpos.x > scene::WORKSPACE_MAX[0] && flook.x < -0.8 && flook.z < 0.0,
        "front camera at {fpos:?} looking {flook:?}"
    );
}
