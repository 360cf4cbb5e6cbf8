//! Recordings from other tools (`rmi infer --demos` on PNG/JPEG folders, H.264 video, robomimic HDF5, 84x84 frames): rmi's own Stack-2 demonstration converted to each infers an RM isomorphic to the ground truth and to the one inferred from rmi's dataset; bad recordings are errors naming the file and what to do.
//!
//! The demonstration is recorded once per test binary with `rmi demos` (defaults: 10
//! frames/s, 30 rest frames; 329 frames). `rmi compare --demos` maps each inferred state to
//! the ground truth through the dataset's object poses at its prototype frame, which is
//! the same frame index in every conversion (each keeps every frame, in order).
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::OnceLock;

mod cli_util;
use cli_util::rmi;

use ndarray::Array3;
use rmi::eval::structurally_isomorphic;
use rmi::infer::PixelBox;
use rmi::recording::{OpenOptions, Recording};
use rmi::rm::RewardMachine;

fn run_rmi(args: &[&str], path_env: Option<&str>) -> Output {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_rmi"));
    cmd.args(args);
    if let Some(p) = path_env {
        cmd.env("PATH", p);
    }
    cmd.output().expect("rmi runs")
}

/// Runs rmi expecting a clean failure (an error message, exit code 1, no panic); returns stderr.
fn rmi_fails(args: &[&str], path_env: Option<&str>) -> String {
    let out = run_rmi(args, path_env);
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    assert_eq!(
        out.status.code(),
        Some(1),
        "rmi {args:?} should fail with an error:\n{stderr}"
    );
    assert!(
        stderr.starts_with("error: ") && !stderr.contains("panicked"),
        "{stderr}"
    );
    stderr
}

fn run(cmd: &mut Command) {
    let out = cmd.output().unwrap_or_else(|e| panic!("{cmd:?}: {e}"));
    assert!(
        out.status.success(),
        "{cmd:?} failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

struct Fixture {
    _dir: tempfile::TempDir,
    /// The dataset of `rmi demos --task stack2`.
    demos: PathBuf,
    frames: Vec<PathBuf>,
    /// The default crop `rmi infer` chose from the front camera (the table).
    crop: PixelBox,
    /// The RM inferred from the dataset.
    reference: RewardMachine,
}

fn fixture() -> &'static Fixture {
    static F: OnceLock<Fixture> = OnceLock::new();
    F.get_or_init(|| {
        let dir = tempfile::tempdir().unwrap();
        let demos = dir.path().join("demos");
        rmi(&["demos", "--task", "stack2", "--out", s(&demos)]);
        let out = dir.path().join("rm");
        rmi(&["infer", "--demos", s(&demos), "--out", s(&out)]);
        assert_isomorphic(&out, &demos, "rmi's own dataset");
        let index: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(out.join("inference.json")).unwrap())
                .unwrap();
        let crop: PixelBox = serde_json::from_value(index["crop"].clone()).unwrap();
        let mut frames: Vec<PathBuf> = std::fs::read_dir(demos.join("demo_000/front"))
            .unwrap()
            .map(|e| e.unwrap().path())
            .collect();
        frames.sort();
        Fixture {
            reference: read_rm(&out),
            _dir: dir,
            demos,
            frames,
            crop,
        }
    })
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

fn read_rm(out: &Path) -> RewardMachine {
    RewardMachine::from_json(&std::fs::read_to_string(out.join("rm.json")).unwrap()).unwrap()
}

fn crop_arg(b: PixelBox) -> String {
    format!("{},{},{},{}", b.x, b.y, b.width, b.height)
}

/// The verdict of `rmi compare --rm OUT/rm.json --demos DEMOS` (the ground truth of the task).
fn verdict(out: &Path, demos: &Path) -> serde_json::Value {
    let v = rmi(&[
        "compare",
        "--rm",
        s(&out.join("rm.json")),
        "--demos",
        s(demos),
    ]);
    serde_json::from_str(v.lines().last().unwrap()).unwrap()
}

fn assert_isomorphic(out: &Path, demos: &Path, what: &str) {
    let v = verdict(out, demos);
    let report = std::fs::read_to_string(out.join("report.txt")).unwrap_or_default();
    assert_eq!(v["isomorphic"], true, "{what}: {v}\n{report}");
}

/// Infers from `recording` with `extra` flags, and checks the RM against the ground truth
/// and the RM inferred from rmi's dataset.
/// Writes it to `out`.
fn infer_same_rm(recording: &Path, out: &Path, extra: &[&str], what: &str) {
    let f = fixture();
    let mut args = vec!["infer", "--demos", s(recording), "--out", s(out)];
    args.extend(extra);
    rmi(&args);
    assert_isomorphic(out, &f.demos, what);
    assert!(
        structurally_isomorphic(&read_rm(out), &f.reference, true),
        "{what}: not the RM inferred from the PNG dataset"
    );
}

fn save_png(frame: &Array3<u8>, path: &Path) {
    let (h, w, _) = frame.dim();
    image::RgbImage::from_raw(w as u32, h as u32, frame.iter().copied().collect())
        .unwrap()
        .save(path)
        .unwrap();
}

#[test]
fn png_and_jpeg_folders_from_another_tool_infer_the_same_rm() {
    let f = fixture();
    let dir = tempfile::tempdir().unwrap();
    // Another tool's names: unpadded, from 1 (name order is numeric: frame_2 before frame_10).
    let png = dir.path().join("png");
    let jpeg = dir.path().join("jpeg");
    let scrambled = dir.path().join("scrambled");
    for d in [&png, &jpeg, &scrambled] {
        std::fs::create_dir_all(d.join("take_1")).unwrap();
    }
    for (t, src) in f.frames.iter().enumerate() {
        let img = image::open(src).unwrap().to_rgb8();
        img.save(png.join(format!("take_1/frame_{}.png", t + 1)))
            .unwrap();
        let mut jpg = std::fs::File::create(jpeg.join(format!("take_1/{}.jpg", t + 1))).unwrap();
        image::codecs::jpeg::JpegEncoder::new_with_quality(&mut jpg, 90)
            .encode_image(&img)
            .unwrap();
    }
    // The control: the frames in the order a plain (not numeric) sort of the PNG folder's
    // names gives (frame_1, frame_10, frame_100, ...).
    let mut names: Vec<String> = (1..=f.frames.len())
        .map(|t| format!("frame_{t}.png"))
        .collect();
    names.sort();
    for (k, name) in names.iter().enumerate() {
        let t: usize = name["frame_".len()..name.len() - 4].parse().unwrap();
        std::fs::copy(
            &f.frames[t - 1],
            scrambled.join(format!("take_1/{k:06}.png")),
        )
        .unwrap();
    }
    let rec = Recording::open(&png, &OpenOptions::default()).unwrap();
    assert_eq!(rec.format(), rmi::recording::Format::ImageFolders);
    assert!(rec.meta().is_none(), "no meta.json, no task, no camera");
    let crop = crop_arg(f.crop);
    let out = dir.path().join("png-rm");
    infer_same_rm(&png, &out, &["--crop", &crop], "PNG folder");
    let index = std::fs::read_to_string(out.join("inference.json")).unwrap();
    assert!(index.contains("\"task\": null"), "{index}");
    let out = dir.path().join("jpeg-rm");
    infer_same_rm(&jpeg, &out, &["--crop", &crop], "JPEG folder (quality 90)");
    // Control: frames out of order are no demonstration of the task, and the check says so.
    let out = dir.path().join("scrambled-rm");
    rmi(&[
        "infer",
        "--demos",
        s(&scrambled),
        "--out",
        s(&out),
        "--crop",
        &crop,
    ]);
    let v = verdict(&out, &f.demos);
    assert_eq!(
        v["isomorphic"], false,
        "frames in plain name order are not the task: {v}"
    );
}

#[test]
fn h264_video_at_crf_23_infers_the_same_rm() {
    let f = fixture();
    let dir = tempfile::tempdir().unwrap();
    let videos = dir.path().join("videos");
    std::fs::create_dir_all(&videos).unwrap();
    let mp4 = videos.join("demo_000.mp4");
    run(Command::new("ffmpeg")
        .args(["-nostdin", "-v", "error", "-framerate", "10", "-i"])
        .arg(f.demos.join("demo_000/front/%06d.png"))
        .args(["-c:v", "libx264", "-crf", "23", "-pix_fmt", "yuv420p"])
        .arg(&mp4));
    // Every frame comes back, at its size, and the encoding is lossy.
    let decoded = Recording::open(&mp4, &OpenOptions::default())
        .unwrap()
        .read_demo(0)
        .unwrap();
    assert_eq!(
        decoded.len(),
        f.frames.len(),
        "ffmpeg dropped or added frames"
    );
    let mut diff = 0u64;
    for (d, p) in decoded.iter().zip(&f.frames) {
        let png = image::open(p).unwrap().to_rgb8();
        assert_eq!(d.dim(), (png.height() as usize, png.width() as usize, 3));
        diff += d
            .iter()
            .zip(png.as_raw())
            .map(|(a, b)| u64::from(a.abs_diff(*b)))
            .sum::<u64>();
    }
    let mean = diff as f64 / (decoded.len() * decoded[0].len()) as f64;
    assert!(
        mean > 0.2,
        "H.264 at crf 23 should be lossy: mean difference {mean}"
    );
    eprintln!("H.264 crf 23: mean absolute difference {mean:.3} per channel");
    let crop = crop_arg(f.crop);
    let o = dir.path();
    infer_same_rm(
        &videos,
        &o.join("r1"),
        &["--crop", &crop],
        "folder of mp4 files",
    );
    infer_same_rm(&mp4, &o.join("r2"), &["--crop", &crop], "one mp4 file");
}

fn python() -> String {
    let p = std::env::var("RMI_PYTHON").unwrap_or_else(|_| {
        format!(
            "{}/.cache/rmi/venv/bin/python",
            std::env::var("HOME").unwrap()
        )
    });
    let ok = Command::new(&p)
        .args(["-c", "import h5py"])
        .status()
        .is_ok_and(|s| s.success());
    assert!(
        ok,
        "{p} cannot import h5py: run bash scripts/setup.sh (it installs h5py in rmi's venv)"
    );
    p
}

/// Writes the dataset in robomimic's layout with h5py, as robomimic's
/// dataset_states_to_obs.py does (gzip-compressed images, several cameras, low-dim obs).
const WRITE_ROBOMIMIC: &str = r#"
import sys, glob, json
import numpy as np, h5py
from PIL import Image
demos, out = sys.argv[1], sys.argv[2]
with h5py.File(out, "w") as f:
    data = f.create_group("data")
    dirs = sorted(glob.glob(demos + "/demo_*"))
    total = 0
    for k, d in enumerate(dirs):
        front = np.stack([np.asarray(Image.open(p).convert("RGB")) for p in sorted(glob.glob(d + "/front/*.png"))])
        top = np.stack([np.asarray(Image.open(p).convert("RGB")) for p in sorted(glob.glob(d + "/top/*.png"))])
        robot = np.load(d + "/robot.npy")
        g = data.create_group(f"demo_{k}")
        g.attrs["num_samples"] = len(front)
        obs = g.create_group("obs")
        obs.create_dataset("agentview_image", data=front, compression="gzip")
        obs.create_dataset("robot0_eye_in_hand_image", data=top, compression="gzip")
        obs.create_dataset("robot0_joint_pos", data=robot[:, :7])
        g.create_dataset("actions", data=np.zeros((len(front), 7)))
        total += len(front)
    data.attrs["total"] = total
    data.attrs["env_args"] = json.dumps({"env_name": "Stack2", "type": 1})
"#;

#[test]
fn robomimic_hdf5_infers_the_same_rm_and_its_camera_is_chosen_by_image_key() {
    let f = fixture();
    let dir = tempfile::tempdir().unwrap();
    let h5 = dir.path().join("image.hdf5");
    run(Command::new(python())
        .args(["-c", WRITE_ROBOMIMIC])
        .arg(&f.demos)
        .arg(&h5));
    let crop = crop_arg(f.crop);
    infer_same_rm(
        &h5,
        &dir.path().join("rm"),
        &["--image-key", "agentview_image", "--crop", &crop],
        "robomimic HDF5",
    );
    let out = dir.path().join("out");
    // Controls: a camera the file lacks is refused with the keys it has; two cameras and no key is refused.
    let err = rmi_fails(
        &[
            "infer",
            "--demos",
            s(&h5),
            "--out",
            s(&out),
            "--image-key",
            "frontview_image",
        ],
        None,
    );
    assert!(
        err.contains(s(&h5))
            && err.contains("data/demo_0/obs has no dataset \"frontview_image\"")
            && err.contains("agentview_image, robot0_eye_in_hand_image, robot0_joint_pos")
            && err.contains("--image-key"),
        "{err}"
    );
    let err = rmi_fails(&["infer", "--demos", s(&h5), "--out", s(&out)], None);
    assert!(
        err.contains("several camera images (agentview_image, robot0_eye_in_hand_image)")
            && err.contains("--image-key"),
        "{err}"
    );
    let err = rmi_fails(
        &[
            "infer",
            "--demos",
            s(&h5),
            "--out",
            s(&out),
            "--image-key",
            "robot0_joint_pos",
        ],
        None,
    );
    assert!(err.contains("not RGB frames (T, H, W, 3) uint8"), "{err}");
    assert!(!out.exists(), "nothing is written on an error");
}

/// Writes the front frames of the dataset downscaled to `size x size` (an area filter),
/// one folder, and returns the folder and the table crop scaled to that size.
fn downscaled(dir: &Path, size: u32) -> (PathBuf, PixelBox) {
    let f = fixture();
    let folder = dir.join(format!("s{size}"));
    std::fs::create_dir_all(folder.join("demo_000")).unwrap();
    for (t, src) in f.frames.iter().enumerate() {
        let img = image::open(src).unwrap().to_rgb8();
        let small = image::imageops::resize(&img, size, size, image::imageops::Triangle);
        small
            .save(folder.join(format!("demo_000/{t:06}.png")))
            .unwrap();
    }
    let side = 256;
    let size = size as usize;
    let c = f.crop;
    let (x0, y0) = (c.x * size / side, c.y * size / side);
    let x1 = ((c.x + c.width) * size).div_ceil(side);
    let y1 = ((c.y + c.height) * size).div_ceil(side);
    (
        folder,
        PixelBox {
            x: x0,
            y: y0,
            width: x1 - x0,
            height: y1 - y0,
        },
    )
}

#[test]
fn frames_downscaled_to_84x84_and_to_the_thumbnail_grid_infer_the_same_rm() {
    let dir = tempfile::tempdir().unwrap();
    let (s84, crop84) = downscaled(dir.path(), 84);
    let crop = crop_arg(crop84);
    let o = dir.path();
    infer_same_rm(
        &s84,
        &o.join("r1"),
        &["--crop", &crop],
        "84x84 frames, table crop",
    );
    infer_same_rm(&s84, &o.join("r2"), &[], "84x84 whole frames");
    // The artefact an agent loads labels 84x84 frames: each prototype has its own proposition.
    let inference = rmi::infer::Inference::load(&o.join("r1")).unwrap();
    assert_eq!(inference.crop, Some(crop84));
    let mut labeler = inference.labeler().unwrap();
    for (i, p) in inference.prototypes.iter().enumerate() {
        assert_eq!(p.front.dim(), (84, 84, 3));
        assert_eq!(
            labeler.label_frame(p.front.view()).unwrap(),
            vec![rmi::rm::PropositionId(i)]
        );
    }
    // The smallest size docs/recordings.md states ("Smallest frames"): the default
    // thumbnail's 16x16 grid, one pixel a cell.
    let (s16, _) = downscaled(dir.path(), 16);
    infer_same_rm(&s16, &o.join("r3"), &[], "16x16 whole frames");
    // Control: below the grid the embedder refuses the frames and says what to do.
    let (s12, _) = downscaled(dir.path(), 12);
    let err = rmi_fails(
        &[
            "infer",
            "--demos",
            s(&s12),
            "--out",
            s(&dir.path().join("o")),
        ],
        None,
    );
    assert!(
        err.contains("at least 16x16 pixels") && err.contains("--grid"),
        "{err}"
    );
}

/// Two seconds of ffmpeg's test pattern: H.264 in .mp4, VP9 in .webm.
fn write_video(path: &Path, size: &str) {
    let codec = if path.extension().is_some_and(|e| e == "webm") {
        "libvpx-vp9"
    } else {
        "libx264"
    };
    run(Command::new("ffmpeg")
        .args(["-nostdin", "-v", "error", "-f", "lavfi", "-i"])
        .arg(format!("testsrc=duration=2:size={size}:rate=10"))
        .args(["-c:v", codec, "-pix_fmt", "yuv420p"])
        .arg(path));
}

#[test]
fn bad_recordings_are_errors_naming_the_file_and_what_to_do() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let out = d.join("out");
    let infer = |demos: &Path, extra: &[&str]| {
        let mut a = vec!["infer", "--demos", s(demos), "--out", s(&out)];
        a.extend(extra);
        rmi_fails(&a, None)
    };
    let frame = |v: u8, side: usize| Array3::<u8>::from_elem((side, side, 3), v);

    // An empty folder, a folder of loose frames, a demonstration folder without frames.
    let empty = d.join("empty");
    std::fs::create_dir_all(&empty).unwrap();
    let err = infer(&empty, &[]);
    assert!(
        err.contains("no demonstrations") && err.contains("rmi demos"),
        "{err}"
    );
    let loose = d.join("loose");
    std::fs::create_dir_all(&loose).unwrap();
    save_png(&frame(0, 32), &loose.join("0.png"));
    let err = infer(&loose, &[]);
    assert!(err.contains("folder of its own"), "{err}");
    let no_frames = d.join("noframes/demo_a");
    std::fs::create_dir_all(&no_frames).unwrap();
    std::fs::write(no_frames.join("notes.txt"), "x").unwrap();
    let err = infer(&d.join("noframes"), &[]);
    assert!(
        err.contains(s(&no_frames)) && err.contains("no PNG or JPEG frames"),
        "{err}"
    );

    // Mixed frame sizes, inside one demonstration and between two.
    let mixed = d.join("mixed");
    for (demo, side) in [("a", [32, 32, 32, 24]), ("b", [32, 32, 32, 32])] {
        std::fs::create_dir_all(mixed.join(demo)).unwrap();
        for (t, sd) in side.iter().enumerate() {
            save_png(&frame(t as u8, *sd), &mixed.join(format!("{demo}/{t}.png")));
        }
    }
    let err = infer(&mixed, &[]);
    assert!(
        err.contains(s(&mixed.join("a/3.png")))
            && err.contains("24x24")
            && err.contains("one size"),
        "{err}"
    );
    std::fs::remove_file(mixed.join("a/3.png")).unwrap();
    for t in 0..4 {
        save_png(&frame(t, 40), &mixed.join(format!("b/{t}.png")));
    }
    let err = infer(&mixed, &[]);
    assert!(
        err.contains(s(&mixed.join("b/0.png"))) && err.contains("40x40") && err.contains("32x32"),
        "{err}"
    );

    // A corrupt video, a truncated one, and a good one without ffmpeg on PATH.
    let videos = d.join("videos");
    std::fs::create_dir_all(&videos).unwrap();
    let garbage = videos.join("a.mp4");
    std::fs::write(&garbage, b"this is not a video").unwrap();
    let err = infer(&garbage, &[]);
    assert!(
        err.contains(s(&garbage)) && err.contains("ffmpeg could not decode"),
        "{err}"
    );
    let good = d.join("good.mp4");
    write_video(&good, "64x64");
    let bytes = std::fs::read(&good).unwrap();
    let truncated = d.join("truncated.mp4");
    std::fs::write(&truncated, &bytes[..bytes.len() / 2]).unwrap();
    let err = infer(&truncated, &[]);
    assert!(
        err.contains(s(&truncated)) && err.contains("ffmpeg could not decode"),
        "{err}"
    );
    let err = rmi_fails(&["infer", "--demos", s(&good), "--out", s(&out)], Some(""));
    assert!(
        err.contains(s(&good))
            && err.contains("needs ffmpeg")
            && err.contains("apt-get install ffmpeg"),
        "{err}"
    );
    // Videos of two sizes: the second is named.
    let two = d.join("two");
    std::fs::create_dir_all(&two).unwrap();
    std::fs::copy(&good, two.join("1.mp4")).unwrap();
    write_video(&two.join("2.webm"), "48x32");
    let err = infer(&two, &[]);
    assert!(
        err.contains(&format!("{} frame 0", s(&two.join("2.webm")))) && err.contains("48x32"),
        "{err}"
    );

    // HDF5 files: not HDF5, without /data, without camera images.
    let fake = d.join("fake.hdf5");
    std::fs::write(&fake, b"not hdf5").unwrap();
    let err = infer(&fake, &[]);
    assert!(
        err.contains(s(&fake)) && err.contains("cannot open it as an HDF5 file"),
        "{err}"
    );
    let other = d.join("other.h5");
    {
        let file = hdf5_metno::File::create(&other).unwrap();
        file.create_group("episodes").unwrap();
    }
    let err = infer(&other, &[]);
    assert!(
        err.contains("no group /data (the file has: episodes)")
            && err.contains("demo_<k>/obs/<camera>_image"),
        "{err}"
    );
    let states = d.join("states.hdf5");
    {
        let file = hdf5_metno::File::create(&states).unwrap();
        let obs = file.create_group("data/demo_0/obs").unwrap();
        obs.new_dataset::<f64>()
            .shape((5, 7))
            .create("robot0_joint_pos")
            .unwrap();
    }
    let err = infer(&states, &[]);
    assert!(
        err.contains("data/demo_0/obs has no *_image dataset (it has: robot0_joint_pos)"),
        "{err}"
    );

    // Flags and files that do not fit.
    let err = infer(&mixed, &["--image-key", "agentview_image"]);
    assert!(err.contains("--image-key applies to HDF5 files"), "{err}");
    let txt = d.join("demo.txt");
    std::fs::write(&txt, "x").unwrap();
    let err = infer(&txt, &[]);
    assert!(
        err.contains("not a format rmi reads") && err.contains(".mp4"),
        "{err}"
    );
    let err = infer(&d.join("missing.mp4"), &[]);
    assert!(err.contains("no such file or folder"), "{err}");
    assert!(!out.exists(), "nothing is written on an error");
}
