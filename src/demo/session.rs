//! What changes between a person's recording sessions: the front camera's pose and the lights, drawn per take and applied to the rendered frames.
use nalgebra::{Matrix3, Rotation3, Unit, Vector3};
use rand::Rng;
use serde::{Deserialize, Serialize};

use crate::render::Renderer;
use crate::sim::{CameraId, Data, Model};

/// Largest `--camera-jitter` (m).
pub const MAX_CAMERA_JITTER: f64 = 0.05;
/// Largest `--camera-tilt` (degrees).
pub const MAX_CAMERA_TILT: f64 = 10.0;
/// Largest `--light-jitter` (fraction of the diffuse intensity).
pub const MAX_LIGHT_JITTER: f64 = 0.9;
/// How far a light's direction turns per unit of `--light-jitter` at most (degrees): 20 %
/// turns it by up to 9 degrees.
pub const LIGHT_TURN_PER_JITTER: f64 = 45.0;

/// One take's session: the front camera moved and turned, every light scaled and turned.
/// The zero draw changes nothing.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct SessionDraw {
    /// The front camera's offset from its pose in the scene (x, y, z metres, world frame).
    pub camera_offset: [f64; 3],
    /// The front camera's turn, as an axis times its angle (radians, world frame).
    pub camera_rotation: [f64; 3],
    /// The gain on each scene light's diffuse intensity, in scene order (the headlight first
    /// when it is on); empty: none.
    pub light_gains: Vec<f64>,
    /// The turn of every model light's direction, axis times angle (radians).
    pub light_rotation: [f64; 3],
}

/// A uniform direction and an angle uniform in `0..=max` radians: their product.
fn turn(rng: &mut impl Rng, max: f64) -> [f64; 3] {
    if max <= 0.0 {
        return [0.0; 3];
    }
    // A uniform direction: a normal 3-vector, normalised.
    let v = loop {
        let v = Vector3::new(
            rng.sample::<f64, _>(rand_distr::StandardNormal),
            rng.sample::<f64, _>(rand_distr::StandardNormal),
            rng.sample::<f64, _>(rand_distr::StandardNormal),
        );
        if v.norm() > 1e-9 {
            break v.normalize();
        }
    };
    let a = rng.random_range(0.0..=max);
    [v.x * a, v.y * a, v.z * a]
}

fn rotation(axis_angle: &[f64; 3]) -> Rotation3<f64> {
    let v = Vector3::from_column_slice(axis_angle);
    match Unit::try_new(v, 1e-12) {
        Some(axis) => Rotation3::from_axis_angle(&axis, v.norm()),
        None => Rotation3::identity(),
    }
}

impl SessionDraw {
    /// Draws a take's session: the camera moved by up to `camera_jitter` metres on each axis
    /// and turned by up to `camera_tilt` degrees about a random axis; each of the scene's
    /// lights (`scene_lights`, the headlight included) scaled by `1 ± light_jitter` and
    /// every light's direction turned by up to `light_jitter *`
    /// [`LIGHT_TURN_PER_JITTER`] degrees. Each from its own part of `rng`'s stream, in that
    /// order.
    pub fn draw(
        rng: &mut impl Rng,
        camera_jitter: f64,
        camera_tilt: f64,
        light_jitter: f64,
        scene_lights: usize,
    ) -> SessionDraw {
        let mut d = SessionDraw::default();
        if camera_jitter > 0.0 {
            for k in 0..3 {
                d.camera_offset[k] = rng.random_range(-camera_jitter..=camera_jitter);
            }
        }
        d.camera_rotation = turn(rng, camera_tilt.to_radians());
        if light_jitter > 0.0 {
            d.light_gains = (0..scene_lights)
                .map(|_| 1.0 + rng.random_range(-light_jitter..=light_jitter))
                .collect();
            d.light_rotation = turn(rng, (light_jitter * LIGHT_TURN_PER_JITTER).to_radians());
        }
        d
    }

    /// Whether the draw changes nothing.
    pub fn is_zero(&self) -> bool {
        self == &SessionDraw::default()
    }

    /// Scene lights of `model`: its lights and the headlight when it is on.
    pub fn scene_lights(model: &Model) -> usize {
        model.nlight() + usize::from(model.headlight_active())
    }

    /// Sets the renderer's light gains for this session (none: the model's).
    pub fn apply_lights(&self, renderer: &mut Renderer) -> Result<(), crate::render::Error> {
        let gains: Vec<f32> = self.light_gains.iter().map(|&g| g as f32).collect();
        renderer.set_light_gains(&gains)
    }

    /// Moves the front camera `front` and turns the lights of `data`, whose kinematics
    /// `forward` has just computed: the next render sees the session's scene.
    pub fn apply_pose(&self, data: &mut Data, front: CameraId) {
        if self.camera_offset != [0.0; 3] || self.camera_rotation != [0.0; 3] {
            let (pos, mat) = data.camera_pose(front);
            let r = rotation(&self.camera_rotation);
            let pos = pos + Vector3::from_column_slice(&self.camera_offset);
            let mat: Matrix3<f64> = r.matrix() * mat;
            data.set_camera_pose(front, &pos, &mat);
        }
        if self.light_rotation != [0.0; 3] {
            let r = rotation(&self.light_rotation);
            for d in data.light_xdir_mut().chunks_exact_mut(3) {
                let v = r * Vector3::new(d[0], d[1], d[2]);
                d.copy_from_slice(v.as_slice());
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn draws_stay_within_their_bounds_and_zero_settings_draw_nothing() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        assert!(SessionDraw::draw(&mut rng, 0.0, 0.0, 0.0, 2).is_zero());
        for _ in 0..200 {
            let d = SessionDraw::draw(&mut rng, 0.005, 0.5, 0.2, 2);
            assert!(d.camera_offset.iter().all(|x| x.abs() <= 0.005));
            let a = Vector3::from_column_slice(&d.camera_rotation).norm();
            assert!(a <= 0.5f64.to_radians() + 1e-12, "{a}");
            assert_eq!(d.light_gains.len(), 2);
            assert!(d.light_gains.iter().all(|g| (0.8..=1.2).contains(g)));
            let l = Vector3::from_column_slice(&d.light_rotation).norm();
            assert!(l <= 9f64.to_radians() + 1e-12);
        }
        // The rotation turns by the drawn angle.
        let r = rotation(&[0.0, 0.0, std::f64::consts::FRAC_PI_2]);
        let v = r * Vector3::x();
        assert!((v - Vector3::y()).norm() < 1e-12);
        assert_eq!(rotation(&[0.0; 3]), Rotation3::identity());
    }
}
