//! `CameraModel`: pinhole intrinsics from MuJoCo's fovy and the frame size, extrinsics from the camera pose; world <-> pixel.
//!
//! Conventions:
//! - Pixels: `u` grows to the right, `v` downwards, origin at the top-left corner of the
//!   image; pixel `(i, j)` covers `[i, i+1) x [j, j+1)`, so its centre is `(i + 0.5, j + 0.5)`.
//! - Camera frame (MuJoCo's): `x` right, `y` up, `z` backwards; the camera looks along `-z`.
//! - Depth: metric distance along the optical axis (`-z` in the camera frame), as the
//!   [`Renderer`](super::Renderer) returns it; not the Euclidean range to the point.
//! - Intrinsics: square pixels, `f = (height / 2) / tan(fovy / 2)`, principal point at the
//!   image centre `(width / 2, height / 2)` (MuJoCo's vertical fovy, aspect from the size).
use nalgebra::{Matrix3, Point2, Vector3};
use serde::{Deserialize, Serialize};

use crate::sim::{CameraId, Data};

/// Intrinsics and extrinsics of one camera at one image size.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CameraModel {
    pub width: usize,
    pub height: usize,
    /// Vertical field of view in degrees.
    pub fovy_deg: f64,
    /// Focal length in pixels (fx = fy).
    pub focal: f64,
    /// Principal point in pixels.
    pub cx: f64,
    pub cy: f64,
    /// Camera position in world coordinates.
    pub position: [f64; 3],
    /// Camera-to-world rotation, row-major (columns: camera x, y, z axes in the world).
    pub rotation: [f64; 9],
}

impl CameraModel {
    /// Builds the model from a fovy, a size and a pose.
    pub fn new(
        width: usize,
        height: usize,
        fovy_deg: f64,
        position: Vector3<f64>,
        rotation: Matrix3<f64>,
    ) -> Self {
        let focal = 0.5 * height as f64 / (0.5 * fovy_deg.to_radians()).tan();
        let mut rot = [0.0; 9];
        for r in 0..3 {
            for c in 0..3 {
                rot[3 * r + c] = rotation[(r, c)];
            }
        }
        CameraModel {
            width,
            height,
            fovy_deg,
            focal,
            cx: width as f64 / 2.0,
            cy: height as f64 / 2.0,
            position: [position.x, position.y, position.z],
            rotation: rot,
        }
    }

    /// The model of camera `cam` in the current state of `data` (after `forward`/`step`).
    pub fn from_data(data: &Data, cam: CameraId, width: usize, height: usize) -> Self {
        let (pos, rot) = data.camera_pose(cam);
        Self::new(width, height, data.model().camera_fovy(cam), pos, rot)
    }

    /// The 3x3 intrinsic matrix K.
    pub fn intrinsics(&self) -> Matrix3<f64> {
        Matrix3::new(
            self.focal, 0.0, self.cx, 0.0, self.focal, self.cy, 0.0, 0.0, 1.0,
        )
    }

    fn rot(&self) -> Matrix3<f64> {
        Matrix3::from_row_slice(&self.rotation)
    }
    fn pos(&self) -> Vector3<f64> {
        Vector3::from_column_slice(&self.position)
    }

    /// Projects a world point to continuous pixel coordinates and its depth; `None` for
    /// points behind the camera.
    pub fn project(&self, world: Vector3<f64>) -> Option<(Point2<f64>, f64)> {
        let pc = self.rot().transpose() * (world - self.pos());
        let depth = -pc.z;
        if depth <= 0.0 {
            return None;
        }
        let u = self.cx + self.focal * pc.x / depth;
        let v = self.cy - self.focal * pc.y / depth;
        Some((Point2::new(u, v), depth))
    }

    /// The pixel (column, row) containing the projection of `world`, if inside the image.
    pub fn pixel_of(&self, world: Vector3<f64>) -> Option<(usize, usize)> {
        let (p, _) = self.project(world)?;
        let (u, v) = (p.x.floor(), p.y.floor());
        (u >= 0.0 && v >= 0.0 && (u as usize) < self.width && (v as usize) < self.height)
            .then_some((u as usize, v as usize))
    }

    /// The world point at continuous pixel coordinates `(u, v)` and optical-axis depth.
    pub fn unproject(&self, u: f64, v: f64, depth: f64) -> Vector3<f64> {
        let pc = Vector3::new(
            (u - self.cx) * depth / self.focal,
            -(v - self.cy) * depth / self.focal,
            -depth,
        );
        self.pos() + self.rot() * pc
    }

    /// The world point seen at the centre of pixel `(col, row)` with the given depth.
    pub fn pixel_to_world(&self, col: usize, row: usize, depth: f64) -> Vector3<f64> {
        self.unproject(col as f64 + 0.5, row as f64 + 0.5, depth)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn looking_down() -> CameraModel {
        // A camera 1 m above the origin looking straight down: camera x = world x,
        // camera y = world y, camera z = world z (up), so it looks along -z.
        CameraModel::new(
            256,
            256,
            45.0,
            Vector3::new(0.0, 0.0, 1.0),
            Matrix3::identity(),
        )
    }

    #[test]
    fn centre_projects_to_principal_point() {
        let c = looking_down();
        let (p, d) = c.project(Vector3::new(0.0, 0.0, 0.0)).unwrap();
        assert!((p.x - 128.0).abs() < 1e-12 && (p.y - 128.0).abs() < 1e-12);
        assert!((d - 1.0).abs() < 1e-12);
        // World +y is image up (smaller v), world +x is image right.
        let (p, _) = c.project(Vector3::new(0.1, 0.1, 0.0)).unwrap();
        assert!(p.x > 128.0 && p.y < 128.0);
    }

    #[test]
    fn round_trip_is_exact() {
        let c = looking_down();
        for &(u, v, d) in &[(0.5, 0.5, 0.3), (200.25, 17.75, 1.7), (128.0, 255.5, 0.9)] {
            let w = c.unproject(u, v, d);
            let (p, depth) = c.project(w).unwrap();
            assert!((p.x - u).abs() < 1e-9 && (p.y - v).abs() < 1e-9 && (depth - d).abs() < 1e-12);
        }
        assert!(
            c.project(Vector3::new(0.0, 0.0, 2.0)).is_none(),
            "behind the camera"
        );
    }

    #[test]
    fn focal_from_fovy() {
        let c = looking_down();
        // tan(22.5 deg) * f = 128
        assert!((c.focal * (22.5f64).to_radians().tan() - 128.0).abs() < 1e-9);
    }
}
