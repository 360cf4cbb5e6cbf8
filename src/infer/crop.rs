//! Cropping a frame to the part of the workspace that matters (a pixel box).

use ndarray::{s, ArrayView3};
use serde::{Deserialize, Serialize};

use super::Error;

/// A pixel box: columns `x .. x + width`, rows `y .. y + height` (rows top-down).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct PixelBox {
    pub x: usize,
    pub y: usize,
    pub width: usize,
    pub height: usize,
}

impl PixelBox {
    /// The part of `frame` (H, W, 3) inside the box, without copying.
    pub fn apply<'a>(&self, frame: ArrayView3<'a, u8>) -> crate::infer::Result<ArrayView3<'a, u8>> {
        let (h, w, _) = frame.dim();
        let fits = self.width > 0
            && self.height > 0
            && self.x.checked_add(self.width).is_some_and(|e| e <= w)
            && self.y.checked_add(self.height).is_some_and(|e| e <= h);
        if !fits {
            return Err(Error::CropOutside {
                x: self.x,
                y: self.y,
                width: self.width,
                height: self.height,
                frame_width: w,
                frame_height: h,
            });
        }
        Ok(frame.slice_move(s![
            self.y..self.y + self.height,
            self.x..self.x + self.width,
            ..
        ]))
    }
}

/// The default crop of the paper ("the tabletop area where task-relevant objects are
/// located"): the bounding box, in the image of `camera`, of the workspace above the table
/// (`scene::WORKSPACE_MIN..WORKSPACE_MAX`, widened by a block's width, from the table top to
/// 0.25 m above it), clamped to the image.
pub fn table_box(camera: &crate::render::CameraModel) -> PixelBox {
    use crate::scene::{BLOCK_HALF_SIZE, TABLE_TOP_Z, WORKSPACE_MAX, WORKSPACE_MIN};
    let m = 2.0 * BLOCK_HALF_SIZE;
    let (mut u0, mut v0, mut u1, mut v1) = (
        f64::INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::NEG_INFINITY,
    );
    for &x in &[WORKSPACE_MIN[0] - m, WORKSPACE_MAX[0] + m] {
        for &y in &[WORKSPACE_MIN[1] - m, WORKSPACE_MAX[1] + m] {
            for &z in &[TABLE_TOP_Z, TABLE_TOP_Z + 0.25] {
                if let Some((p, _)) = camera.project(nalgebra::Vector3::new(x, y, z)) {
                    u0 = u0.min(p.x);
                    v0 = v0.min(p.y);
                    u1 = u1.max(p.x);
                    v1 = v1.max(p.y);
                }
            }
        }
    }
    let clamp = |v: f64, hi: usize| v.clamp(0.0, hi as f64) as usize;
    let (x0, y0) = (
        clamp(u0.floor(), camera.width),
        clamp(v0.floor(), camera.height),
    );
    let (x1, y1) = (
        clamp(u1.ceil(), camera.width),
        clamp(v1.ceil(), camera.height),
    );
    if x1 <= x0 || y1 <= y0 {
        return PixelBox {
            x: 0,
            y: 0,
            width: camera.width,
            height: camera.height,
        };
    }
    PixelBox {
        x: x0,
        y: y0,
        width: x1 - x0,
        height: y1 - y0,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ndarray::Array3;

    #[test]
    fn crop_takes_the_box_and_rejects_boxes_outside() {
        let frame = Array3::from_shape_fn((10, 20, 3), |(r, c, k)| (r * 20 + c + k) as u8);
        let b = PixelBox {
            x: 5,
            y: 2,
            width: 4,
            height: 3,
        };
        let v = b.apply(frame.view()).unwrap();
        assert_eq!(v.dim(), (3, 4, 3));
        assert_eq!(v[[0, 0, 0]], frame[[2, 5, 0]]);
        assert!(PixelBox {
            x: 18,
            y: 0,
            width: 4,
            height: 3
        }
        .apply(frame.view())
        .is_err());
        assert!(PixelBox {
            x: 0,
            y: 0,
            width: 0,
            height: 3
        }
        .apply(frame.view())
        .is_err());
    }
}
