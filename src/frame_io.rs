//! Frames as image files: the one reader (PNG or JPEG to an (H, W, 3) RGB array, every colour conversion explicit) and the one PNG writer.
use std::path::Path;

use image::DynamicImage;
use ndarray::Array3;

/// Why an image file could not become an RGB frame.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("image {path}: {reason}")]
pub struct FrameError {
    pub path: std::path::PathBuf,
    pub reason: String,
}

/// Reads a PNG or JPEG (by content, not by name) as RGB, rows top-down. Conversions:
/// grayscale frames become gray RGB (the value in all three channels); 16-bit channels are
/// scaled to 8 bits; an alpha channel is dropped when every pixel is opaque, and a frame
/// with transparent pixels is refused (what lies behind them is unknown, so no RGB value
/// is right). Other formats and broken files are errors naming the file.
pub fn read_rgb(path: &Path) -> Result<Array3<u8>, FrameError> {
    let err = |reason: String| FrameError {
        path: path.to_path_buf(),
        reason,
    };
    let reader = image::ImageReader::open(path)
        .map_err(|e| err(format!("cannot open it: {e}")))?
        .with_guessed_format()
        .map_err(|e| err(format!("cannot read it: {e}")))?;
    match reader.format() {
        Some(image::ImageFormat::Png | image::ImageFormat::Jpeg) => {}
        Some(other) => {
            return Err(err(format!(
                "{other:?} images are not read: convert it to PNG or JPEG"
            )))
        }
        None => return Err(err("not a PNG or JPEG file".into())),
    }
    let img = reader
        .decode()
        .map_err(|e| err(format!("cannot decode it: {e}")))?;
    let rgb = match &img {
        DynamicImage::ImageRgb8(_) | DynamicImage::ImageLuma8(_) => img.to_rgb8(),
        DynamicImage::ImageRgba8(_) | DynamicImage::ImageLumaA8(_) => {
            let rgba = img.to_rgba8();
            if let Some((x, y, _)) = rgba.enumerate_pixels().find(|(_, _, p)| p[3] != 255) {
                return Err(err(format!(
                    "it has transparent pixels (the first at x {x}, y {y}): flatten it onto a background first"
                )));
            }
            img.to_rgb8()
        }
        DynamicImage::ImageRgb16(_) | DynamicImage::ImageLuma16(_) => img.to_rgb8(),
        DynamicImage::ImageRgba16(_) | DynamicImage::ImageLumaA16(_) => {
            let rgba = img.to_rgba16();
            if rgba.pixels().any(|p| p[3] != u16::MAX) {
                return Err(err(
                    "it has transparent pixels: flatten it onto a background first".into(),
                ));
            }
            img.to_rgb8()
        }
        other => {
            return Err(err(format!(
                "its pixel type {:?} is not read: save it as 8-bit RGB",
                other.color()
            )))
        }
    };
    let (w, h) = rgb.dimensions();
    Array3::from_shape_vec((h as usize, w as usize, 3), rgb.into_raw())
        .map_err(|e| err(format!("bad image buffer: {e}")))
}

/// An (H, W, 3) RGB array as an image, or `None` for another shape.
pub fn rgb_image(frame: &Array3<u8>) -> Option<image::RgbImage> {
    let (h, w, c) = frame.dim();
    (c == 3)
        .then(|| image::RgbImage::from_raw(w as u32, h as u32, frame.iter().copied().collect()))
        .flatten()
}

/// Encodes an image as PNG in memory (image's default PNG settings, as [`write_png`]).
pub fn png_bytes(img: &image::RgbImage) -> Result<Vec<u8>, String> {
    let mut buf = Vec::new();
    img.write_to(&mut std::io::Cursor::new(&mut buf), image::ImageFormat::Png)
        .map_err(|e| e.to_string())?;
    Ok(buf)
}

/// Writes an image as a PNG file at `path` (image's default PNG settings). Callers that need
/// the file to appear whole write under a temporary name and rename it.
pub fn write_png(path: &Path, img: &image::RgbImage) -> Result<(), FrameError> {
    img.save_with_format(path, image::ImageFormat::Png)
        .map_err(|e| FrameError {
            path: path.to_path_buf(),
            reason: format!("cannot write it: {e}"),
        })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn png_jpeg_gray_and_opaque_rgba_are_read_transparent_and_other_formats_refused() {
        let t = tempfile::tempdir().unwrap();
        let p = |n: &str| t.path().join(n);
        let rgb =
            image::RgbImage::from_fn(8, 4, |x, y| image::Rgb([x as u8 * 30, y as u8 * 60, 7]));
        rgb.save(p("a.png")).unwrap();
        let a = read_rgb(&p("a.png")).unwrap();
        assert_eq!(a.dim(), (4, 8, 3));
        assert_eq!(a[[3, 2, 0]], 60);
        assert_eq!(a[[3, 2, 1]], 180);
        // JPEG, even under a misleading name.
        rgb.save_with_format(p("b.png"), image::ImageFormat::Jpeg)
            .unwrap();
        assert_eq!(read_rgb(&p("b.png")).unwrap().dim(), (4, 8, 3));
        // Gray: the value in all three channels.
        image::GrayImage::from_pixel(3, 2, image::Luma([77]))
            .save(p("g.png"))
            .unwrap();
        let g = read_rgb(&p("g.png")).unwrap();
        assert!(g.iter().all(|&v| v == 77) && g.dim() == (2, 3, 3));
        // Opaque RGBA: alpha dropped; a transparent pixel: refused, naming it.
        let mut rgba = image::RgbaImage::from_pixel(3, 2, image::Rgba([1, 2, 3, 255]));
        rgba.save(p("o.png")).unwrap();
        assert_eq!(read_rgb(&p("o.png")).unwrap()[[1, 1, 2]], 3);
        rgba.put_pixel(2, 1, image::Rgba([1, 2, 3, 0]));
        rgba.save(p("t.png")).unwrap();
        let e = read_rgb(&p("t.png")).unwrap_err().to_string();
        assert!(
            e.contains("transparent") && e.contains("x 2, y 1") && e.contains("t.png"),
            "{e}"
        );
        // Another format, and junk.
        // (a BMP header: recognised by its magic bytes, not decoded)
        std::fs::write(
            p("c.bmp"),
            b"BM\x36\x00\x00\x00\x00\x00\x00\x00\x36\x00\x00\x00",
        )
        .unwrap();
        let e = read_rgb(&p("c.bmp")).unwrap_err().to_string();
        assert!(e.contains("Bmp") && e.contains("PNG or JPEG"), "{e}");
        std::fs::write(p("j.png"), b"not an image").unwrap();
        assert!(read_rgb(&p("j.png")).is_err());
    }
}
