//! robomimic-style HDF5 files (what robosuite and robomimic users have): `data/demo_<k>/obs/<camera>_image`, read with the `hdf5-metno` crate on the system's libhdf5.
//!
//! Each group `data/demo_<k>` is one demonstration, in order of `k`; its frames are the
//! dataset `obs/<image key>`, `(T, H, W, 3)` uint8, rows as stored. The key is given
//! (`agentview_image`, or `agentview` for short) or, when there is one camera, found: the
//! only `*_image` dataset of the first demonstration's `obs`.
//!
//! Why `hdf5-metno`: it is the maintained fork of the `hdf5` crate (same API). `hdf5`
//! 0.8.1, its last release (2021), pins ndarray 0.15 (rmi uses 0.17) and its `H5Type`
//! descriptors dereference a null pointer when built with rustc 1.89 or later
//! (aldanor/hdf5-rust#308); rmi builds with a newer compiler.

use std::path::Path;

use hdf5_metno as h5;
use ndarray::{s, Array3, Array4, Axis, Ix3, Ix4};

use super::{natural_cmp, Error};

/// HDF5's file signature.
const SIGNATURE: &[u8; 8] = b"\x89HDF\r\n\x1a\n";

/// What robomimic's layout is, for messages.
const LAYOUT: &str =
    "rmi reads robomimic's layout: data/demo_<k>/obs/<camera>_image, (T, H, W, 3) uint8";

/// Whether the file starts with HDF5's signature (a file without an HDF5 extension).
pub fn has_signature(path: &Path) -> bool {
    use std::io::Read;
    let mut head = [0u8; 8];
    std::fs::File::open(path)
        .and_then(|mut f| f.read_exact(&mut head))
        .is_ok()
        && &head == SIGNATURE
}

fn err(path: &Path, problem: impl Into<String>, fix: impl Into<String>) -> crate::recording::Error {
    Error::Hdf5 {
        path: path.to_path_buf(),
        problem: problem.into(),
        fix: fix.into(),
    }
}

fn open(path: &Path) -> crate::recording::Result<h5::File> {
    h5::File::open(path).map_err(|e| {
        err(
            path,
            format!("cannot open it as an HDF5 file ({e})"),
            "check that the file is complete (not truncated or still being written)",
        )
    })
}

/// The frames dataset of every demonstration (`data/demo_<k>/obs/<key>`), in order of `k`,
/// each checked to be `(T, H, W, 3)` uint8.
pub fn list(path: &Path, image_key: Option<&str>) -> crate::recording::Result<Vec<String>> {
    let file = open(path)?;
    let data = file.group("data").map_err(|_| {
        err(
            path,
            format!(
                "no group /data (the file has: {})",
                members(&file).join(", ")
            ),
            LAYOUT,
        )
    })?;
    let mut demos: Vec<String> = members(&data)
        .into_iter()
        .filter(|m| m.starts_with("demo_") && data.group(m).is_ok())
        .collect();
    if demos.is_empty() {
        return Err(err(
            path,
            format!(
                "/data has no demo_<k> groups (it has: {})",
                members(&data).join(", ")
            ),
            LAYOUT,
        ));
    }
    demos.sort_by(|a, b| natural_cmp(a, b));
    let obs_of = |demo: &str| -> crate::recording::Result<h5::Group> {
        data.group(&format!("{demo}/obs"))
            .map_err(|_| err(path, format!("data/{demo} has no obs group"), LAYOUT))
    };
    let first_obs = obs_of(&demos[0])?;
    let first_keys = members(&first_obs);
    let key = match image_key {
        Some(k) if first_keys.iter().any(|m| m == k) => k.to_string(),
        Some(k) if first_keys.iter().any(|m| *m == format!("{k}_image")) => format!("{k}_image"),
        Some(k) => {
            return Err(Error::MissingImageKey {
                path: path.to_path_buf(),
                group: format!("data/{}/obs", demos[0]),
                key: k.to_string(),
                keys: first_keys,
            })
        }
        None => {
            let images: Vec<&String> = first_keys
                .iter()
                .filter(|m| m.ends_with("_image"))
                .collect();
            match images.as_slice() {
                [one] => {
                    tracing::info!("{}: reading the camera {one}", path.display());
                    (*one).clone()
                }
                [] => {
                    return Err(err(
                        path,
                        format!(
                            "data/{}/obs has no *_image dataset (it has: {})",
                            demos[0],
                            first_keys.join(", ")
                        ),
                        "pass the dataset of the frames with --image-key",
                    ))
                }
                several => {
                    return Err(err(
                        path,
                        format!(
                            "data/{}/obs has several camera images ({})",
                            demos[0],
                            several
                                .iter()
                                .map(|s| s.as_str())
                                .collect::<Vec<_>>()
                                .join(", ")
                        ),
                        "pick one with --image-key",
                    ))
                }
            }
        }
    };
    let mut out = Vec::with_capacity(demos.len());
    for demo in &demos {
        let obs = obs_of(demo)?;
        let name = format!("data/{demo}/obs/{key}");
        let ds = obs.dataset(&key).map_err(|_| Error::MissingImageKey {
            path: path.to_path_buf(),
            group: format!("data/{demo}/obs"),
            key: key.clone(),
            keys: members(&obs),
        })?;
        check_dataset(path, &name, &ds)?;
        out.push(name);
    }
    Ok(out)
}

fn members(g: &h5::Group) -> Vec<String> {
    let mut m = g.member_names().unwrap_or_default();
    m.sort_by(|a, b| natural_cmp(a, b));
    m
}

fn check_dataset(path: &Path, name: &str, ds: &h5::Dataset) -> crate::recording::Result<()> {
    let shape = ds.shape();
    let is_u8 = ds.dtype().is_ok_and(|t| t.is::<u8>());
    if !is_u8 || shape.len() != 4 || shape[3] != 3 {
        let dtype = ds
            .dtype()
            .ok()
            .and_then(|t| t.to_descriptor().ok())
            .map_or_else(|| "unknown type".to_string(), |d| d.to_string());
        return Err(err(
            path,
            format!("{name} is {dtype} of shape {shape:?}, not RGB frames (T, H, W, 3) uint8"),
            "pass the dataset of a camera's images with --image-key",
        ));
    }
    Ok(())
}

fn dataset(path: &Path, name: &str) -> crate::recording::Result<h5::Dataset> {
    let file = open(path)?;
    let ds = file
        .dataset(name)
        .map_err(|e| err(path, format!("cannot open {name} ({e})"), LAYOUT))?;
    check_dataset(path, name, &ds)?;
    Ok(ds)
}

/// Every frame of the dataset `name` (`data/demo_<k>/obs/<key>`).
pub fn read(path: &Path, name: &str) -> crate::recording::Result<Vec<Array3<u8>>> {
    let ds = dataset(path, name)?;
    let all: Array4<u8> = ds.read::<u8, Ix4>().map_err(|e| {
        err(
            path,
            format!("cannot read {name} ({e})"),
            "check that the file is complete (not truncated or still being written)",
        )
    })?;
    Ok(all.axis_iter(Axis(0)).map(|f| f.to_owned()).collect())
}

/// Frame `t` of the dataset `name`.
pub fn read_frame(path: &Path, name: &str, t: usize) -> crate::recording::Result<Array3<u8>> {
    let ds = dataset(path, name)?;
    let n = ds.shape()[0];
    if t >= n {
        return Err(err(
            path,
            format!("{name} has {n} frames, no frame {t}"),
            "the file changed while it was read; read it again",
        ));
    }
    ds.read_slice::<u8, _, Ix3>(s![t, .., .., ..]).map_err(|e| {
        err(
            path,
            format!("cannot read frame {t} of {name} ({e})"),
            "check that the file is complete (not truncated or still being written)",
        )
    })
}
