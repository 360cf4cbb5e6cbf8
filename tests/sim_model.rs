//! Integration tests of the safe MuJoCo layer against the real libmujoco 2.2.2.
use std::sync::Arc;

use rmi::sim::{Data, Error, Model, ObjKind};

const PENDULUM: &str = r#"
<mujoco model="pendulum">
  <compiler angle="radian"/>
  <option timestep="0.002"/>
  <worldbody>
    <geom name="floor" type="plane" size="1 1 0.1"/>
    <body name="link" pos="0 0 1">
      <joint name="hinge" type="hinge" axis="0 1 0" range="-3 3" limited="true"/>
      <geom name="rod" type="capsule" fromto="0 0 0 0.3 0 0" size="0.02" mass="1"/>
      <site name="tip" pos="0.3 0 0"/>
    </body>
    <body name="box" pos="0.5 0 0.2">
      <freejoint name="box_free"/>
      <geom name="box_geom" type="box" size="0.025 0.025 0.025" mass="0.1"/>
    </body>
  </worldbody>
  <actuator>
    <motor name="torque" joint="hinge" ctrlrange="-1 1" ctrllimited="true"/>
  </actuator>
  <keyframe>
    <key name="tilted" qpos="0.5 0.5 0 0.2 1 0 0 0"/>
  </keyframe>
</mujoco>
"#;

fn pendulum() -> Arc<Model> {
    Arc::new(Model::from_xml_string(PENDULUM).expect("pendulum loads"))
}

#[test]
fn loads_and_resolves_names() {
    let m = pendulum();
    assert_eq!((m.nq(), m.nv(), m.nu()), (8, 7, 1));
    let j = m.joint("hinge").unwrap();
    assert_eq!(m.joint_qpos_adr(j), 0);
    assert_eq!(m.joint_range(j), Some((-3.0, 3.0)));
    assert_eq!(
        m.name_of(ObjKind::Body, m.body("box").unwrap().index())
            .as_deref(),
        Some("box")
    );
    match m.site("nope") {
        Err(Error::NotFound {
            kind: ObjKind::Site,
            name,
            available,
        }) => {
            assert_eq!(name, "nope");
            assert_eq!(available, vec!["tip".to_string()]);
        }
        other => panic!("expected NotFound, got {other:?}"),
    }
}

#[test]
fn malformed_mjcf_returns_mujocos_message_and_process_goes_on() {
    let err =
        Model::from_xml_string("<mujoco><worldbody><geom type=\"box\"/></worldbody>").unwrap_err();
    let msg = err.to_string();
    assert!(msg.contains("cannot load MuJoCo model"), "{msg}");
    assert!(
        msg.len() > 40,
        "MuJoCo's own text should be included: {msg}"
    );
    let err = Model::from_xml_string(
        "<mujoco><worldbody><geom type=\"nosuchtype\" size=\"1\"/></worldbody></mujoco>",
    )
    .unwrap_err();
    assert!(
        err.to_string().contains("nosuchtype") || err.to_string().to_lowercase().contains("type"),
        "{err}"
    );
    let err = Model::from_xml_file("/nonexistent/model.xml").unwrap_err();
    assert!(err.to_string().contains("/nonexistent/model.xml"), "{err}");
    // The process is still alive and MuJoCo still works.
    let m = pendulum();
    let mut d = Data::new(&m).unwrap();
    d.step().unwrap();
}

#[test]
fn stepping_is_bit_identical_from_the_same_start() {
    let m = pendulum();
    let key = m.keyframe("tilted").unwrap();
    let run = || {
        let mut d = Data::new(&m).unwrap();
        d.reset_keyframe(key).unwrap();
        for i in 0..1000 {
            d.ctrl_mut()[0] = (i as f64 * 0.01).sin();
            d.step().unwrap();
        }
        d.state()
    };
    let (a, b) = (run(), run());
    assert_eq!(
        a.qpos.iter().map(|x| x.to_bits()).collect::<Vec<_>>(),
        b.qpos.iter().map(|x| x.to_bits()).collect::<Vec<_>>()
    );
    assert_eq!(
        a.qvel.iter().map(|x| x.to_bits()).collect::<Vec<_>>(),
        b.qvel.iter().map(|x| x.to_bits()).collect::<Vec<_>>()
    );
    assert!(a.time > 1.99 && a.time < 2.01);
    // The box fell onto the floor and rests there (half size 0.025).
    assert!((a.qpos[3] - 0.025).abs() < 2e-3, "box z = {}", a.qpos[3]);
}

#[test]
fn state_save_restore_and_clone_reproduce_the_future() {
    let m = pendulum();
    let mut d = Data::new(&m).unwrap();
    d.step_n(100).unwrap();
    let s = d.state();
    let mut twin = d.clone();
    d.step_n(200).unwrap();
    twin.step_n(200).unwrap();
    assert_eq!(d.qpos(), twin.qpos());
    let end = d.state();
    d.set_state(&s).unwrap();
    d.step_n(200).unwrap();
    // Restoring qpos/qvel/act/ctrl/warm-start reproduces the future up to solver round-off
    // (MuJoCo keeps other solver scratch state); exact replays start from a reset instead.
    let again = d.state();
    assert_eq!(again.time, end.time);
    for (a, b) in again
        .qpos
        .iter()
        .zip(&end.qpos)
        .chain(again.qvel.iter().zip(&end.qvel))
    {
        assert!((a - b).abs() < 1e-9, "{a} vs {b}");
    }
}

#[test]
fn contacts_and_jacobians() {
    let m = pendulum();
    let mut d = Data::new(&m).unwrap();
    d.step_n(500).unwrap();
    let (floor, boxg) = (m.geom("floor").unwrap(), m.geom("box_geom").unwrap());
    let cs = d.contacts();
    assert!(cs
        .iter()
        .any(|c| (c.geom1 == floor && c.geom2 == boxg) || (c.geom1 == boxg && c.geom2 == floor)));
    let f = d.contact_force(0).unwrap();
    assert!(f[0] > 0.0, "normal force positive: {f:?}");
    assert!(d.contact_force(99).is_err());
    // Tip Jacobian: the tip moves along the arc, |dp/dq| = 0.3 m.
    let tip = m.site("tip").unwrap();
    let (jp, _) = d.jac_site(tip).unwrap();
    assert_eq!(jp.shape(), (3, 7));
    let col = jp.column(0);
    assert!((col.norm() - 0.3).abs() < 1e-9, "{col}");
}

#[test]
fn diverging_simulation_is_a_typed_unstable_error() {
    let m = pendulum();
    let mut d = Data::new(&m).unwrap();
    d.qvel_mut()[0] = f64::NAN;
    match d.step() {
        Err(Error::Unstable { .. }) => {}
        other => panic!("expected Unstable, got {other:?}"),
    }
    // MuJoCo reset the state; stepping again works.
    d.step().unwrap();
    assert!(d.qvel().iter().all(|v| v.is_finite()));
}

#[test]
fn set_state_rejects_wrong_lengths() {
    let m = pendulum();
    let mut d = Data::new(&m).unwrap();
    let mut s = d.state();
    s.qpos.pop();
    assert!(matches!(d.set_state(&s), Err(Error::SizeMismatch { .. })));
}

/// Without the `mujoco4` feature the process runs the MuJoCo 2.2.2 the build named: the AVX build of `scripts/build_mujoco.sh`
/// when `MUJOCO_LIB_DIR` was set for the build (scripts/setup.sh's env.sh), else Debian's.
#[cfg(not(feature = "mujoco4"))]
#[test]
fn runs_the_library_the_build_linked() {
    let model = Model::from_xml_string(PENDULUM).unwrap();
    let mut data = Data::new(&Arc::new(model)).unwrap();
    data.step().unwrap();
    assert_eq!(rmi::sim::version(), "2.2.2");
    let loaded = rmi::sim::library_path().expect("no libmujoco in /proc/self/maps");
    assert!(
        loaded.to_string_lossy().contains("libmujoco.so.2.2.2"),
        "{}",
        loaded.display()
    );
    match option_env!("MUJOCO_LIB_DIR") {
        Some(dir) => {
            let want = std::fs::canonicalize(dir).unwrap();
            assert_eq!(
                std::fs::canonicalize(loaded.parent().unwrap()).unwrap(),
                want
            );
            assert!(rmi::sim::is_avx_build(&loaded));
        }
        None => assert!(!rmi::sim::is_avx_build(&loaded), "{}", loaded.display()),
    }
}

/// With the `mujoco4` feature (the default) the process runs MuJoCo 4.1.0 from the PyPI
/// wheel's folder that the build linked (`MUJOCO4_DIR`, or the set-up's venv), and none of
/// the 2.2.2 libraries.
#[cfg(feature = "mujoco4")]
#[test]
fn runs_the_library_the_build_linked() {
    let model = Model::from_xml_string(PENDULUM).unwrap();
    let mut data = Data::new(&Arc::new(model)).unwrap();
    data.step().unwrap();
    assert_eq!(rmi::sim::version(), "4.1.0");
    let loaded = rmi::sim::library_path().expect("no libmujoco in /proc/self/maps");
    assert_eq!(
        loaded.file_name().unwrap().to_string_lossy(),
        "libmujoco.so.4.1.0"
    );
    let want = std::fs::canonicalize(env!("RMI_MUJOCO4_DIR")).unwrap();
    assert_eq!(
        std::fs::canonicalize(loaded.parent().unwrap()).unwrap(),
        want
    );
    let maps = std::fs::read_to_string("/proc/self/maps").unwrap();
    assert!(
        !maps.contains("libmujoco.so.2.2.2"),
        "both libraries are mapped"
    );
}

/// The AVX build is told from Debian's by the BUILD-INFO file its folder carries.
#[test]
fn avx_build_is_told_by_its_build_info() {
    let dir = std::env::temp_dir().join(format!("rmi-avx-probe-{}", std::process::id()));
    std::fs::create_dir_all(dir.join("lib")).unwrap();
    let lib = dir.join("lib/libmujoco.so.2.2.2");
    assert!(!rmi::sim::is_avx_build(&lib), "no BUILD-INFO yet");
    std::fs::write(dir.join("BUILD-INFO"), "MuJoCo 2.2.2").unwrap();
    assert!(rmi::sim::is_avx_build(&lib));
    assert!(!rmi::sim::is_avx_build(std::path::Path::new(
        "/usr/lib/x86_64-linux-gnu/libmujoco.so.2.2.2"
    )));
    std::fs::remove_dir_all(&dir).unwrap();
}

/// Three boxes dropped on a floor and on each other beside the driven pendulum: contacts,
/// friction cones and a 21-dof constraint problem, for [`same_trajectory_on_every_build`].
const PILE: &str = r#"
<mujoco model="pile">
  <option timestep="0.002" cone="elliptic"/>
  <worldbody>
    <geom name="floor" type="plane" size="1 1 0.1"/>
    <body name="link" pos="0 0 0.5">
      <joint name="hinge" type="hinge" axis="0 1 0" damping="0.1"/>
      <geom type="capsule" fromto="0 0 0 0.3 0 0" size="0.02" mass="1"/>
    </body>
    <body pos="0.5 0 0.05"><freejoint/><geom type="box" size="0.025 0.025 0.025" mass="0.1"/></body>
    <body pos="0.51 0.005 0.12" euler="0 0 20"><freejoint/><geom type="box" size="0.025 0.025 0.025" mass="0.1"/></body>
    <body pos="0.49 -0.004 0.2" euler="10 0 0"><freejoint/><geom type="box" size="0.02 0.03 0.02" mass="0.1"/></body>
  </worldbody>
  <actuator><motor joint="hinge" ctrlrange="-1 1" ctrllimited="true"/></actuator>
</mujoco>
"#;

/// The final state of [`PILE`] after 3000 steps of a fixed pseudo-random torque (times
/// `1 + perturb`), bit for bit.
fn pile_final_qpos(perturb: f64) -> Vec<u64> {
    let model = Arc::new(Model::from_xml_string(PILE).unwrap());
    let mut data = Data::new(&model).unwrap();
    let mut x: u64 = 1;
    for _ in 0..3000 {
        x = x
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        data.ctrl_mut()[0] = ((x >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * (1.0 + perturb);
        data.step().unwrap();
    }
    data.qpos().iter().map(|v| v.to_bits()).collect()
}

/// Debian's libmujoco 2.2.2 and rmi's AVX build (`scripts/build_mujoco.sh`: -O3 -mavx, no
/// FMA) give the same trajectory to the last bit, so results do not depend on which one a
/// machine links. The reference was recorded on Debian's library; whichever library this
/// test runs on (`runs_the_library_the_build_linked` says which) must reproduce it. A build
/// with other floating-point semantics (-march=native's FMA contraction, -ffast-math) fails
/// here. MuJoCo 4.1 (the `mujoco4` feature) has other algorithms and its own trajectory,
/// pinned separately: the test pins the build it runs on.
#[test]
fn same_trajectory_on_every_build() {
    let got = pile_final_qpos(0.0);
    if std::env::var_os("RMI_PRINT_PILE").is_some() {
        println!("{got:#x?}");
    }
    let want = if cfg!(feature = "mujoco4") {
        PILE_QPOS_MUJOCO_4_1.to_vec()
    } else {
        PILE_QPOS_DEBIAN.to_vec()
    };
    assert_eq!(got.len(), 22);
    assert_eq!(got, want, "{:?}", rmi::sim::library_path());
    // Control: a torque changed in its 12th digit gives another state, so the comparison
    // does see a difference in the last bits.
    assert_ne!(pile_final_qpos(1e-12), want);
    // The two versions' trajectories differ, so the pin tells them apart.
    assert_ne!(PILE_QPOS_MUJOCO_4_1, PILE_QPOS_DEBIAN);
}

/// [`PILE`]'s final state on MuJoCo 4.1.0 (the PyPI wheel's library, `--features mujoco4`).
const PILE_QPOS_MUJOCO_4_1: [u64; 22] = [
    0x3ff9111cde00651c,
    0x3fdfffc8ef2d748f,
    0x3eefa72e0eb4fd42,
    0x3f994ca064972733,
    0x3fefffffe1e2e567,
    0xbf3392f2cd5f411f,
    0xbf220e3bdc884078,
    0x3f1093d094d998ca,
    0x3fe050ac4aea91a8,
    0x3f7515d28f9a9d83,
    0x3fb30fb4e58bfb3f,
    0x3fef81a45d9175d5,
    0xbf487103182a5c57,
    0xbf54ea10a4791c6b,
    0x3fc664e700c0a28e,
    0x3fdf3b255a581c35,
    0xbf3fd49b0834b0a3,
    0x3fbe7e11b3cfa3b8,
    0x3fefffc443c87761,
    0x3f469a8a3bbd3990,
    0xbf7ec8b30b48853f,
    0xbf1587f26334a10c,
];

const PILE_QPOS_DEBIAN: [u64; 22] = [
    0x3ff9111cde00651c,
    0x3fdfffbb0e040c57,
    0x3ee86d46eb25572a,
    0x3f994c9f89f5ab64,
    0x3fefffffe3e9977f,
    0xbf2f7d1ef812db8e,
    0xbf2bfe449d49736a,
    0x3f02f2b17427bd25,
    0x3fe05032ade5fa84,
    0x3f74d92f29314d5d,
    0x3fb3005d7e09ed70,
    0x3fef8240f30ba864,
    0xbf4fe7e3561b6000,
    0xbf69aa99e9a0b691,
    0x3fc6564fadedef76,
    0x3fdf28a06632c438,
    0xbf55f88647258c30,
    0x3fbe531c7a850ca0,
    0x3feffea2e82598f0,
    0x3f681ebf8263b63a,
    0xbf926b6e54dd68fc,
    0x3f4a95e376daad06,
];
