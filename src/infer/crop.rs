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
    pub fn apply<'a>(&self, frame: ArrayView3<'a, u8>) -> crate::Result<ArrayView3<'a, u8>> {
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
            }
            .into());
        }
        Ok(frame.slice_move(s![
            self.y..self.y + self.height,
            self.x..self.x + self.width,
            ..
        ]))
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
