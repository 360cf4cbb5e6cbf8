//! Step 0, the takes' alignment: the whole-pixel shift of each take's view that brings its
//! first frame onto the recording's first (a camera moved between takes).
//!
//! Why: a person who records on several days sets the camera up again each time, a few
//! millimetres or a fraction of a degree elsewhere. At rmi's front camera, 5 mm move the image
//! by about a pixel, and a CNN's pooled features of two takes' start views then lie farther
//! apart than one sub-goal changes them. Every take starts from the task's layout (the initial
//! state), so the two first frames show one scene: the shift that makes them agree best is the
//! camera's move, and cropping each take's frames at that shift undoes it. The comparison
//! standardises each colour channel over the compared region (another light changes a view by
//! a gain and offset per channel, which standardising removes), and caps each pixel's squared
//! difference at one standard deviation squared, so a block a little elsewhere in one take
//! counts as a bounded disagreement and does not pull the shift. Ties go to the smaller shift,
//! so takes from one camera, whose best shift is none, are embedded byte for byte as without
//! this step. The estimate sees only the recording's own frames.

use ndarray::ArrayView3;
use serde::{Deserialize, Serialize};

use super::PixelBox;

/// The largest shift tried on each axis, in pixels.
pub const ALIGN_RADIUS: usize = 6;

/// Cap on one pixel channel's squared difference, in standard deviations squared.
const CAP: f32 = 1.0;

/// A whole-pixel shift of a take's view: its frames are read `dx` columns right and `dy`
/// rows down of where the reference take's are. Whole pixels, because reading between
/// pixels interpolates: on Stack-2 takes from cameras 5 mm apart, the blur of a bilinear
/// read moved EfficientNet-Lite0's features of a take farther from the reference take's
/// (start spread 2.97-3.60) than the whole-pixel read left them (2.32-2.48).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Shift {
    pub dx: i32,
    pub dy: i32,
}

impl Shift {
    /// No shift.
    pub const ZERO: Shift = Shift { dx: 0, dy: 0 };

    /// Whether the take is read where the reference is.
    pub fn is_zero(self) -> bool {
        self == Shift::ZERO
    }

    /// The shift, each axis limited so that `region` moved by it stays inside a `width` x
    /// `height` frame (an episode whose camera moved farther than any take's is read as
    /// near its shift as the frame allows).
    pub fn clamped(self, region: PixelBox, width: usize, height: usize) -> Shift {
        let lim = |d: i32, at: usize, len: usize, side: usize| {
            let lo = -(at as i64);
            let hi = side as i64 - (at + len) as i64;
            i64::from(d).clamp(lo.min(0), hi.max(0)) as i32
        };
        Shift {
            dx: lim(self.dx, region.x, region.width, width),
            dy: lim(self.dy, region.y, region.height, height),
        }
    }

    /// `region` moved by the shift, or `None` where it would leave a `width` x `height`
    /// frame.
    pub fn apply(self, region: PixelBox, width: usize, height: usize) -> Option<PixelBox> {
        let x = region.x as i64 + i64::from(self.dx);
        let y = region.y as i64 + i64::from(self.dy);
        let fits = x >= 0
            && y >= 0
            && x as usize + region.width <= width
            && y as usize + region.height <= height;
        fits.then_some(PixelBox {
            x: x as usize,
            y: y as usize,
            ..region
        })
    }
}

impl std::fmt::Display for Shift {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{:+} px right, {:+} px down", self.dx, self.dy)
    }
}

/// The region compared when the frames are used whole: the frame less `ALIGN_RADIUS` pixels
/// on every side, so that every shift tried stays inside it. `None` for frames too small.
pub fn inner_region(width: usize, height: usize) -> Option<PixelBox> {
    let m = ALIGN_RADIUS;
    (width > 4 * m && height > 4 * m).then_some(PixelBox {
        x: m,
        y: m,
        width: width - 2 * m,
        height: height - 2 * m,
    })
}

/// The pixels of `region` of `frame`, each channel standardised over the region (mean 0,
/// standard deviation 1; a flat channel is only centred), channel-interleaved row by row.
fn standardised(frame: ArrayView3<'_, u8>, region: PixelBox) -> Vec<f32> {
    let n = (region.width * region.height) as f64;
    let mut mean = [0.0f64; 3];
    let mut sq = [0.0f64; 3];
    for r in region.y..region.y + region.height {
        for c in region.x..region.x + region.width {
            for k in 0..3 {
                let v = f64::from(frame[[r, c, k]]);
                mean[k] += v;
                sq[k] += v * v;
            }
        }
    }
    let mut scale = [1.0f32; 3];
    let mut centre = [0.0f32; 3];
    for k in 0..3 {
        let m = mean[k] / n;
        let var = (sq[k] / n - m * m).max(0.0);
        centre[k] = m as f32;
        if var > 1e-6 {
            scale[k] = (1.0 / var.sqrt()) as f32;
        }
    }
    let mut out = Vec::with_capacity(region.width * region.height * 3);
    for r in region.y..region.y + region.height {
        for c in region.x..region.x + region.width {
            for k in 0..3 {
                out.push((f32::from(frame[[r, c, k]]) - centre[k]) * scale[k]);
            }
        }
    }
    out
}

/// The mean capped squared difference of two standardised regions.
fn cost(a: &[f32], b: &[f32]) -> f64 {
    let sum: f64 = a
        .iter()
        .zip(b)
        .map(|(x, y)| f64::from(((x - y) * (x - y)).min(CAP)))
        .sum();
    sum / a.len().max(1) as f64
}

/// The shift, within `ALIGN_RADIUS` pixels on each axis, that brings `region` of `first`
/// (a take's first frame) closest to `region` of `reference` (the recording's first frame),
/// by the capped difference of standardised colours; shifts that would leave the frame are
/// not tried. Ties go to the smaller shift, so two frames of one camera give [`Shift::ZERO`].
/// `None` when the frames differ in size or the region leaves them.
pub fn estimate(
    first: ArrayView3<'_, u8>,
    reference: ArrayView3<'_, u8>,
    region: PixelBox,
) -> Option<Shift> {
    let (h, w, c) = first.dim();
    if first.dim() != reference.dim() || c != 3 {
        return None;
    }
    Shift::ZERO.apply(region, w, h)?;
    let target = standardised(reference, region);
    let r = ALIGN_RADIUS as i32;
    let mut shifts: Vec<Shift> = (-r..=r)
        .flat_map(|dy| (-r..=r).map(move |dx| Shift { dx, dy }))
        .collect();
    shifts.sort_by_key(|s| (s.dx.abs().max(s.dy.abs()), s.dx.abs() + s.dy.abs()));
    let mut best = (Shift::ZERO, f64::INFINITY);
    for s in shifts {
        let Some(moved) = s.apply(region, w, h) else {
            continue;
        };
        let c = cost(&standardised(first, moved), &target);
        if c < best.1 {
            best = (s, c);
        }
    }
    Some(best.0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use ndarray::Array3;

    /// A textured frame: a few blocks of colour on a gradient, as a scene would show.
    fn scene(h: usize, w: usize, block_at: (usize, usize)) -> Array3<u8> {
        Array3::from_shape_fn((h, w, 3), |(r, c, k)| {
            let inside =
                |(br, bc): (usize, usize), s: usize| r >= br && r < br + s && c >= bc && c < bc + s;
            if inside(block_at, 8) {
                [220u8, 30, 30][k]
            } else if inside((40, 20), 10) || inside((12, 50), 6) {
                [30u8, 200, 60][k]
            } else {
                (60 + (r * 2 + c) % 90 + 10 * k) as u8
            }
        })
    }

    /// `frame` seen by a camera moved so that content appears `dx` left and `dy` up:
    /// pixel (r, c) of the result shows (r + dy, c + dx) of a larger scene.
    fn moved(dx: usize, dy: usize, block_at: (usize, usize)) -> (Array3<u8>, Array3<u8>) {
        let big = scene(80, 96, block_at);
        let reference = big.slice(ndarray::s![8..72, 8..88, ..]).to_owned();
        let take = big
            .slice(ndarray::s![8 + dy..72 + dy, 8 + dx..88 + dx, ..])
            .to_owned();
        (reference, take)
    }

    #[test]
    fn finds_the_camera_move_and_no_move_for_one_camera() {
        let region = inner_region(80, 64).unwrap();
        let (reference, take) = moved(2, 1, (20, 30));
        // Content that sits 2 columns left, 1 row up in the take is read 2 left, 1 up.
        assert_eq!(
            estimate(take.view(), reference.view(), region),
            Some(Shift { dx: -2, dy: -1 })
        );
        // Control: the same camera gives no shift.
        assert_eq!(
            estimate(reference.view(), reference.view(), region),
            Some(Shift::ZERO)
        );
    }

    #[test]
    fn a_block_elsewhere_and_another_light_do_not_pull_the_shift() {
        let region = inner_region(80, 64).unwrap();
        // One camera, one block 5 pixels elsewhere: no shift.
        let (reference, _) = moved(0, 0, (20, 30));
        let (_, other_layout) = moved(0, 0, (24, 33));
        assert_eq!(
            estimate(other_layout.view(), reference.view(), region),
            Some(Shift::ZERO)
        );
        // A moved camera under 30 % more light, with the block elsewhere too.
        let (_, take) = moved(3, 0, (24, 33));
        let brighter = take.mapv(|v| (f32::from(v) * 1.1 + 12.0).min(255.0) as u8);
        assert_eq!(
            estimate(brighter.view(), reference.view(), region),
            Some(Shift { dx: -3, dy: 0 })
        );
    }

    #[test]
    fn shifts_stay_inside_the_frame() {
        let region = PixelBox {
            x: 0,
            y: 2,
            width: 10,
            height: 4,
        };
        assert_eq!(Shift { dx: -1, dy: 0 }.apply(region, 12, 8), None);
        assert_eq!(
            Shift { dx: 2, dy: 2 }.apply(region, 12, 8),
            Some(PixelBox {
                x: 2,
                y: 4,
                width: 10,
                height: 4
            })
        );
        assert_eq!(Shift { dx: 3, dy: 0 }.apply(region, 12, 8), None);
        // Clamped, a shift past the edge stops at it.
        assert_eq!(
            Shift { dx: 3, dy: -5 }.clamped(region, 12, 8),
            Shift { dx: 2, dy: -2 }
        );
        assert_eq!(
            Shift { dx: -1, dy: 1 }.clamped(region, 12, 8),
            Shift { dx: 0, dy: 1 }
        );
        assert_eq!(inner_region(20, 20), None);
    }
}
