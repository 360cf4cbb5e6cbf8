//! Video files decoded by the `ffmpeg` program (Debian's `ffmpeg` package) into RGB frames.
//!
//! Why the program and not a crate: the crates that wrap FFmpeg's libraries
//! (`ffmpeg-next`, `ffmpeg-sys-next`) bind one range of libavcodec versions at build time
//! and need its headers and libclang to build, and put FFmpeg's C API behind `unsafe`;
//! the program reads every container and codec FFmpeg knows, its command line has been
//! stable across releases, and a missing or broken install is one clear error at run time
//! instead of a build failure of the whole crate.
//!
//! `ffmpeg -i FILE -map 0:v:0 -fps_mode passthrough -f image2pipe -c:v ppm -` writes
//! every decoded frame of the first video stream exactly once (no frame dropped or
//! duplicated to a frame rate), each as a binary PPM: a header with its width and height,
//! then rgb24 rows top-down. The per-frame header makes the stream self-describing, so no
//! `ffprobe` call is needed and the frames' size is what ffmpeg decoded (display rotation
//! applied).

use std::io::Read;
use std::path::Path;
use std::process::{Command, Stdio};

use ndarray::Array3;

use super::Error;

/// The program run to decode videos (found on PATH).
pub const FFMPEG: &str = "ffmpeg";

/// Decodes every frame of the first video stream of `path` as (H, W, 3) RGB.
pub fn decode(path: &Path) -> crate::recording::Result<Vec<Array3<u8>>> {
    let mut child = Command::new(FFMPEG)
        .args(["-nostdin", "-hide_banner", "-v", "error", "-i"])
        .arg(path)
        .args([
            "-map",
            "0:v:0",
            "-fps_mode",
            "passthrough",
            "-f",
            "image2pipe",
            "-c:v",
            "ppm",
            "-",
        ])
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .map_err(|e| match e.kind() {
            std::io::ErrorKind::NotFound | std::io::ErrorKind::PermissionDenied => {
                Error::FfmpegMissing {
                    path: path.to_path_buf(),
                    reason: e.to_string(),
                }
            }
            _ => Error::Video {
                path: path.to_path_buf(),
                problem: format!("cannot start ffmpeg: {e}"),
            },
        })?;
    // stderr on its own thread, so a chatty ffmpeg never blocks on a full pipe.
    let mut stderr = child.stderr.take().expect("piped");
    let errors = std::thread::spawn(move || {
        let mut s = String::new();
        let _ = stderr.read_to_string(&mut s);
        s
    });
    let mut bytes = Vec::new();
    let read = child.stdout.take().expect("piped").read_to_end(&mut bytes);
    let status = child.wait();
    let errors = errors.join().unwrap_or_default();
    let video_err = |problem: String| Error::Video {
        path: path.to_path_buf(),
        problem,
    };
    let status = status.map_err(|e| video_err(format!("waiting for ffmpeg: {e}")))?;
    read.map_err(|e| video_err(format!("reading ffmpeg's output: {e}")))?;
    let tail = last_lines(&errors, 3);
    if !status.success() {
        return Err(video_err(format!(
            "ffmpeg {status}: {}",
            if tail.is_empty() { "no message" } else { &tail }
        )));
    }
    if !tail.is_empty() {
        tracing::warn!("{}: ffmpeg reported: {tail}", path.display());
    }
    let frames = parse_ppm_stream(&bytes).map_err(video_err)?;
    if frames.is_empty() {
        return Err(video_err(format!(
            "it has no video frames{}",
            if tail.is_empty() {
                String::new()
            } else {
                format!(" ({tail})")
            }
        )));
    }
    Ok(frames)
}

fn last_lines(s: &str, n: usize) -> String {
    let lines: Vec<&str> = s.lines().filter(|l| !l.trim().is_empty()).collect();
    lines[lines.len().saturating_sub(n)..].join(" | ")
}

/// Splits a stream of binary PPM images (P6, maxval 255) into (H, W, 3) frames.
pub fn parse_ppm_stream(mut bytes: &[u8]) -> Result<Vec<Array3<u8>>, String> {
    let mut frames = Vec::new();
    while !bytes.is_empty() {
        let t = frames.len();
        let (w, h, rest) = ppm_header(bytes).map_err(|e| format!("frame {t}: {e}"))?;
        let n = w
            .checked_mul(h)
            .and_then(|p| p.checked_mul(3))
            .ok_or_else(|| format!("frame {t}: {w}x{h} is too large"))?;
        if rest.len() < n {
            return Err(format!(
                "frame {t}: {w}x{h} needs {n} bytes, the stream ends after {}",
                rest.len()
            ));
        }
        frames.push(Array3::from_shape_vec((h, w, 3), rest[..n].to_vec()).expect("h*w*3 bytes"));
        bytes = &rest[n..];
    }
    Ok(frames)
}

/// Reads `P6 <w> <h> <maxval>` and the one whitespace byte after it.
fn ppm_header(b: &[u8]) -> Result<(usize, usize, &[u8]), String> {
    if !b.starts_with(b"P6") {
        return Err("not a binary PPM frame (ffmpeg's rgb24 output)".into());
    }
    let mut i = 2;
    let mut fields = [0usize; 3];
    for f in fields.iter_mut() {
        while i < b.len() && (b[i].is_ascii_whitespace() || b[i] == b'#') {
            if b[i] == b'#' {
                while i < b.len() && b[i] != b'\n' {
                    i += 1;
                }
            } else {
                i += 1;
            }
        }
        let start = i;
        while i < b.len() && b[i].is_ascii_digit() {
            i += 1;
        }
        *f = std::str::from_utf8(&b[start..i])
            .ok()
            .and_then(|s| s.parse().ok())
            .ok_or("truncated PPM header")?;
    }
    if i >= b.len() || !b[i].is_ascii_whitespace() {
        return Err("truncated PPM header".into());
    }
    let [w, h, maxval] = fields;
    if maxval != 255 || w == 0 || h == 0 {
        return Err(format!(
            "PPM frame {w}x{h} with maxval {maxval}, expected 8-bit RGB"
        ));
    }
    Ok((w, h, &b[i + 1..]))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ppm_streams_split_into_frames_and_truncation_is_an_error() {
        let mut s = b"P6\n2 1\n255\n".to_vec();
        s.extend([1, 2, 3, 4, 5, 6]);
        s.extend(b"P6\n1 2\n255\n");
        s.extend([7, 8, 9, 10, 11, 12]);
        let f = parse_ppm_stream(&s).unwrap();
        assert_eq!(f.len(), 2);
        assert_eq!(f[0].dim(), (1, 2, 3));
        assert_eq!(f[0][[0, 1, 0]], 4);
        assert_eq!(f[1].dim(), (2, 1, 3));
        assert_eq!(f[1][[1, 0, 2]], 12);
        let err = parse_ppm_stream(&s[..s.len() - 1]).unwrap_err();
        assert!(err.contains("frame 1"), "{err}");
        assert!(parse_ppm_stream(b"P5\n1 1\n255\n\0").is_err());
    }
}
