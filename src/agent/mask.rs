//! The action mask: the pixels of the top-down image that see the table's workspace (Q-values count only there; random actions fall there).
use rand::Rng;

use crate::render::CameraModel;
use crate::scene::{TABLE_TOP_Z, WORKSPACE_MAX, WORKSPACE_MIN};

/// The table region of the top image: pixel `(row, col)` is inside when the ray through its
/// centre meets the table plane inside the workspace rectangle (`scene::WORKSPACE_MIN ..
/// WORKSPACE_MAX` in x and y). Derived from the camera model, not from fixed pixels.
#[derive(Debug, Clone, PartialEq)]
pub struct ActionMask {
    height: usize,
    width: usize,
    inside: Vec<bool>,
    /// The inside pixels as (row, col), row-major.
    pixels: Vec<(usize, usize)>,
}

impl ActionMask {
    /// The table region seen by `camera`; an error when no pixel sees it.
    pub fn table_region(camera: &CameraModel) -> crate::Result<Self> {
        let (h, w) = (camera.height, camera.width);
        let mut inside = vec![false; h * w];
        let mut pixels = Vec::new();
        for row in 0..h {
            for col in 0..w {
                // The ray p(d) = a + (d - 1) (b - a) through the pixel centre, meeting z = table.
                let a = camera.pixel_to_world(col, row, 1.0);
                let b = camera.pixel_to_world(col, row, 2.0);
                let dz = b.z - a.z;
                if dz.abs() < 1e-12 {
                    continue;
                }
                let t = (TABLE_TOP_Z - a.z) / dz;
                if t < -1.0 {
                    continue; // behind the camera
                }
                let p = a + (b - a) * t;
                if (0..2).all(|k| p[k] >= WORKSPACE_MIN[k] && p[k] <= WORKSPACE_MAX[k]) {
                    inside[row * w + col] = true;
                    pixels.push((row, col));
                }
            }
        }
        if pixels.is_empty() {
            return Err(crate::Error::Usage(
                "the top camera sees none of the table's workspace: no action can be chosen (check the camera in the scene)".into(),
            ));
        }
        Ok(ActionMask {
            height: h,
            width: w,
            inside,
            pixels,
        })
    }

    /// The pixels of a `height` x `width` image for which `inside(row, col)` holds; an error
    /// when none does.
    pub fn from_fn(
        height: usize,
        width: usize,
        inside: impl Fn(usize, usize) -> bool,
    ) -> crate::Result<Self> {
        let pixels: Vec<(usize, usize)> = (0..height)
            .flat_map(|r| (0..width).map(move |c| (r, c)))
            .filter(|&(r, c)| inside(r, c))
            .collect();
        if pixels.is_empty() {
            return Err(crate::Error::Usage(format!(
                "an action mask of {height}x{width} pixels with none inside: no action can be chosen"
            )));
        }
        let mut flags = vec![false; height * width];
        for &(r, c) in &pixels {
            flags[r * width + c] = true;
        }
        Ok(ActionMask {
            height,
            width,
            inside: flags,
            pixels,
        })
    }

    /// Image height and width.
    pub fn shape(&self) -> (usize, usize) {
        (self.height, self.width)
    }

    /// Number of pixels inside.
    pub fn len(&self) -> usize {
        self.pixels.len()
    }

    /// Whether no pixel is inside (never, for a mask from [`ActionMask::table_region`]).
    pub fn is_empty(&self) -> bool {
        self.pixels.is_empty()
    }

    /// Whether pixel `(row, col)` is inside.
    pub fn contains(&self, row: usize, col: usize) -> bool {
        row < self.height && col < self.width && self.inside[row * self.width + col]
    }

    /// The inside pixel of the largest value of a row-major (H, W) map and that value (the
    /// first one on ties). NaN values never win.
    pub fn argmax(&self, q: &[f32]) -> ((usize, usize), f32) {
        debug_assert_eq!(q.len(), self.height * self.width);
        let mut best = (self.pixels[0], f32::NEG_INFINITY);
        for &(r, c) in &self.pixels {
            let v = q[r * self.width + c];
            if v > best.1 {
                best = ((r, c), v);
            }
        }
        best
    }

    /// As [`ActionMask::argmax`], leaving out every pixel within Chebyshev distance `radius`
    /// of one in `avoid`; the plain argmax when that leaves none.
    pub fn argmax_avoiding(
        &self,
        q: &[f32],
        avoid: &[(usize, usize)],
        radius: usize,
    ) -> ((usize, usize), f32) {
        if avoid.is_empty() {
            return self.argmax(q);
        }
        let near = |p: (usize, usize)| within(p, avoid, radius);
        let mut best: Option<((usize, usize), f32)> = None;
        for &(r, c) in &self.pixels {
            let v = q[r * self.width + c];
            if v > best.map_or(f32::NEG_INFINITY, |b| b.1) && !near((r, c)) {
                best = Some(((r, c), v));
            }
        }
        best.unwrap_or_else(|| self.argmax(q))
    }

    /// The inside pixels whose value exceeds their floor (`floor(row, col)`; `None` leaves a
    /// pixel out), more than `spacing` pixels (Chebyshev) from each other, best first, at
    /// most `max` of them (a greedy non-maximum suppression over the map). NaN values never
    /// count.
    pub fn violators(
        &self,
        q: &[f32],
        floor: impl Fn(usize, usize) -> Option<f32>,
        spacing: usize,
        max: usize,
    ) -> Vec<(usize, usize)> {
        debug_assert_eq!(q.len(), self.height * self.width);
        let at = |(r, c): (usize, usize)| q[r * self.width + c];
        let mut above: Vec<(usize, usize)> = self
            .pixels
            .iter()
            .copied()
            .filter(|&(r, c)| floor(r, c).is_some_and(|f| at((r, c)) > f))
            .collect();
        above.sort_by(|&a, &b| at(b).total_cmp(&at(a)));
        let mut out: Vec<(usize, usize)> = Vec::new();
        for p in above {
            if out.len() >= max {
                break;
            }
            if out
                .iter()
                .all(|&o| o.0.abs_diff(p.0).max(o.1.abs_diff(p.1)) > spacing)
            {
                out.push(p);
            }
        }
        out
    }

    /// A uniformly random inside pixel.
    pub fn sample(&self, rng: &mut impl Rng) -> (usize, usize) {
        self.pixels[rng.random_range(0..self.pixels.len())]
    }
}

/// Whether pixel `p` lies within Chebyshev distance `radius` of one in `avoid`.
pub fn within(p: (usize, usize), avoid: &[(usize, usize)], radius: usize) -> bool {
    avoid
        .iter()
        .any(|a| a.0.abs_diff(p.0).max(a.1.abs_diff(p.1)) <= radius)
}
