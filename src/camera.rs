//! The pinhole camera of the paper: perspective projection (eq. 2), scaled
//! orthographic projection (eq. 3), visibility and Gaussian pixel noise.
//!
//! Pixel coordinates are `u = fx·Xc/Zc + cx`, `v = fy·Yc/Zc + cy` with
//! `fx = f/px`, `fy = f/py`: eq. (2) plus the principal point. The camera frame is
//! x right, y down, z along the optical axis (Rerun's `RDF`).

use nalgebra::{Point2, Point3};
use rand::Rng;
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};

/// Intrinsic parameters in pixels: all that a pose estimator needs.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Intrinsics {
    /// Focal length in pixels along x, `f/px`.
    pub fx: f64,
    /// Focal length in pixels along y, `f/py`.
    pub fy: f64,
    /// Principal point, x (pixels).
    pub cx: f64,
    /// Principal point, y (pixels).
    pub cy: f64,
}

impl Intrinsics {
    /// Perspective projection of a point given in the camera frame (eq. 2 plus the
    /// principal point). The point must have `z > 0` for the result to mean anything.
    #[inline]
    pub fn project(&self, p_camera: &Point3<f64>) -> Point2<f64> {
        Point2::new(
            self.fx * p_camera.x / p_camera.z + self.cx,
            self.fy * p_camera.y / p_camera.z + self.cy,
        )
    }

    /// The pixels of target points seen from a pose `camera_from_target`, skipping the
    /// points that are not in front of the camera.
    pub fn project_points(
        &self,
        camera_from_target: &nalgebra::Isometry3<f64>,
        points: &[Point3<f64>],
    ) -> Vec<Point2<f64>> {
        points
            .iter()
            .map(|p| camera_from_target * p)
            .filter(|pc| pc.z > 0.0)
            .map(|pc| self.project(&pc))
            .collect()
    }

    /// Normalised image coordinates `(Xc/Zc, Yc/Zc)` of a pixel.
    #[inline]
    pub fn normalize(&self, pixel: &Point2<f64>) -> Point2<f64> {
        Point2::new((pixel.x - self.cx) / self.fx, (pixel.y - self.cy) / self.fy)
    }

    /// True when every parameter is finite and the focal lengths are positive.
    pub fn is_valid(&self) -> bool {
        [self.fx, self.fy, self.cx, self.cy].iter().all(|x| x.is_finite()) && self.fx > 0.0 && self.fy > 0.0
    }
}

/// A physical pinhole camera: focal length, pixel pitch, resolution, principal point.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Camera {
    /// Focal length f (m).
    pub focal_length: f64,
    /// Pixel pitch `[px, py]` (m).
    pub pixel_pitch: [f64; 2],
    /// Image size `[width, height]` (pixels).
    pub resolution: [u32; 2],
    /// Principal point `[cx, cy]` (pixels).
    pub principal_point: [f64; 2],
}

impl Default for Camera {
    /// The paper's camera: f = 6 mm, 10 µm pixels, 1280 × 1024, principal point (640, 512).
    fn default() -> Self {
        Camera {
            focal_length: 0.006,
            pixel_pitch: [1e-5, 1e-5],
            resolution: [1280, 1024],
            principal_point: [640.0, 512.0],
        }
    }
}

/// The smallest depth (m) at which a point counts as in front of the camera.
pub const MIN_DEPTH: f64 = 1e-3;

impl Camera {
    /// The intrinsics in pixels.
    pub fn intrinsics(&self) -> Intrinsics {
        Intrinsics {
            fx: self.focal_length / self.pixel_pitch[0],
            fy: self.focal_length / self.pixel_pitch[1],
            cx: self.principal_point[0],
            cy: self.principal_point[1],
        }
    }

    /// Width and height of the image (pixels).
    pub fn size(&self) -> [f64; 2] {
        [self.resolution[0] as f64, self.resolution[1] as f64]
    }

    /// Horizontal and vertical field of view (rad).
    pub fn field_of_view(&self) -> [f64; 2] {
        let k = self.intrinsics();
        let [w, h] = self.size();
        [
            (self.principal_point[0] / k.fx).atan() + ((w - self.principal_point[0]) / k.fx).atan(),
            (self.principal_point[1] / k.fy).atan() + ((h - self.principal_point[1]) / k.fy).atan(),
        ]
    }

    /// True when a pixel lies inside the image `[0, w) × [0, h)`.
    pub fn in_image(&self, pixel: &Point2<f64>) -> bool {
        let [w, h] = self.size();
        pixel.x >= 0.0 && pixel.x < w && pixel.y >= 0.0 && pixel.y < h
    }

    /// Perspective projection (eq. 2) of a point in the camera frame, or `None` when
    /// the point is behind the camera or projects outside the image.
    pub fn project_visible(&self, p_camera: &Point3<f64>) -> Option<Point2<f64>> {
        if !(p_camera.z > MIN_DEPTH) {
            return None;
        }
        let pixel = self.intrinsics().project(p_camera);
        self.in_image(&pixel).then_some(pixel)
    }

    /// Scaled orthographic projection (eq. 3) of points in the camera frame: every
    /// point is scaled by `f/Zr`, the depth of a reference point, instead of its own
    /// depth. Returns pixels, principal point included.
    pub fn project_sop(&self, points_camera: &[Point3<f64>], reference_depth: f64) -> Vec<Point2<f64>> {
        let k = self.intrinsics();
        points_camera
            .iter()
            .map(|p| Point2::new(k.fx * p.x / reference_depth + k.cx, k.fy * p.y / reference_depth + k.cy))
            .collect()
    }
}

/// What a camera sees of a target in one frame: the pixels of the visible features
/// and which target point each is.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Observation {
    /// Index into the target's points of each visible feature.
    pub ids: Vec<usize>,
    /// Measured pixel coordinates, noise included, one per id.
    pub pixels: Vec<Point2<f64>>,
    /// The target indices (a subset of `ids`, ascending) of the visible features that are
    /// outliers: displaced by [`ImageNoise::outlier_offset_px`]. Empty without outliers.
    pub outliers: Vec<usize>,
}

impl Observation {
    /// Project target points (given in the camera frame) with the camera; keep those in
    /// front of the camera whose noisy pixel lies inside the image.
    ///
    /// `noise` is a [`PixelNoise`] (Gaussian only) or an [`ImageNoise`] (Gaussian and
    /// outliers); with no outliers both draw the same random numbers.
    pub fn capture<R: Rng + ?Sized, N: NoiseModel + ?Sized>(
        camera: &Camera,
        points_camera: &[Point3<f64>],
        noise: &N,
        rng: &mut R,
    ) -> Observation {
        let mut obs = Observation::default();
        obs.capture_into(camera, points_camera, noise, rng);
        obs
    }

    /// [`Observation::capture`] into this observation, reusing its buffers (a loop that
    /// captures a frame per step allocates nothing once they have grown).
    pub fn capture_into<R: Rng + ?Sized, N: NoiseModel + ?Sized>(
        &mut self,
        camera: &Camera,
        points_camera: &[Point3<f64>],
        noise: &N,
        rng: &mut R,
    ) {
        let k = camera.intrinsics();
        self.ids.clear();
        self.pixels.clear();
        self.outliers.clear();
        for (id, p) in points_camera.iter().enumerate() {
            if !(p.z > MIN_DEPTH) {
                continue;
            }
            let (pixel, outlier) = noise.perturb(k.project(p), rng);
            if camera.in_image(&pixel) {
                self.ids.push(id);
                self.pixels.push(pixel);
                if outlier {
                    self.outliers.push(id);
                }
            }
        }
    }

    /// Number of visible features.
    pub fn len(&self) -> usize {
        self.ids.len()
    }

    /// True when no feature is visible.
    pub fn is_empty(&self) -> bool {
        self.ids.is_empty()
    }
}

/// Zero-mean Gaussian pixel noise of standard deviation `sigma` on each coordinate.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PixelNoise {
    /// Standard deviation (pixels); 0 for noise-free images.
    pub sigma: f64,
}

/// A model of the measurement of one pixel: [`PixelNoise`] or [`ImageNoise`].
pub trait NoiseModel {
    /// The measured pixel for a true one, and whether it is an outlier.
    fn perturb<R: Rng + ?Sized>(&self, pixel: Point2<f64>, rng: &mut R) -> (Point2<f64>, bool);
}

impl NoiseModel for PixelNoise {
    fn perturb<R: Rng + ?Sized>(&self, pixel: Point2<f64>, rng: &mut R) -> (Point2<f64>, bool) {
        (self.apply(pixel, rng), false)
    }
}

/// The default displacement of an outlier (pixels).
pub const DEFAULT_OUTLIER_OFFSET_PX: f64 = 50.0;

fn default_outlier_offset_px() -> f64 {
    DEFAULT_OUTLIER_OFFSET_PX
}

fn is_zero(x: &f64) -> bool {
    *x == 0.0
}

fn is_default_offset(x: &f64) -> bool {
    *x == DEFAULT_OUTLIER_OFFSET_PX
}

/// The image noise of a scenario (its `noise` section): Gaussian pixel noise of
/// standard deviation `sigma` on each coordinate, and a fraction of outliers — features
/// displaced by `outlier_offset_px` in a random direction (a mismatched or spurious
/// detection).
///
/// Per feature in front of the camera: the Gaussian noise as [`PixelNoise::apply`]
/// (two normal draws when `sigma > 0`); then, only when `outlier_fraction > 0`, one
/// uniform draw decides whether it is an outlier and, if so, one more draws the
/// direction. With `outlier_fraction = 0` the random numbers drawn, and so every
/// result, are exactly those of [`PixelNoise`]. A feature displaced out of the image is
/// not seen, like any other.
///
/// ```
/// let n: vservo::camera::ImageNoise = serde_json::from_str(r#"{"sigma": 1, "outlier_fraction": 0.1}"#).unwrap();
/// assert_eq!(n.outlier_offset_px, 50.0);
/// ```
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ImageNoise {
    /// Standard deviation of the Gaussian noise (pixels); 0 for noise-free images.
    pub sigma: f64,
    /// The probability (0 to 1) that a feature is an outlier (default 0).
    #[serde(default, skip_serializing_if = "is_zero")]
    pub outlier_fraction: f64,
    /// How far an outlier is displaced (pixels, default 50), in a uniformly random direction.
    #[serde(default = "default_outlier_offset_px", skip_serializing_if = "is_default_offset")]
    pub outlier_offset_px: f64,
}

impl Default for ImageNoise {
    /// Noise-free, no outliers.
    fn default() -> Self {
        ImageNoise {
            sigma: 0.0,
            outlier_fraction: 0.0,
            outlier_offset_px: DEFAULT_OUTLIER_OFFSET_PX,
        }
    }
}

impl From<PixelNoise> for ImageNoise {
    fn from(p: PixelNoise) -> Self {
        ImageNoise {
            sigma: p.sigma,
            ..ImageNoise::default()
        }
    }
}

impl ImageNoise {
    /// Gaussian noise only.
    pub fn gaussian(sigma: f64) -> Self {
        ImageNoise {
            sigma,
            ..ImageNoise::default()
        }
    }

    /// Its Gaussian part.
    pub fn pixel_noise(&self) -> PixelNoise {
        PixelNoise { sigma: self.sigma }
    }
}

impl NoiseModel for ImageNoise {
    fn perturb<R: Rng + ?Sized>(&self, pixel: Point2<f64>, rng: &mut R) -> (Point2<f64>, bool) {
        let noisy = self.pixel_noise().apply(pixel, rng);
        // no draw at all without outliers: the sequence stays that of `PixelNoise`
        if !(self.outlier_fraction > 0.0) {
            return (noisy, false);
        }
        let u: f64 = rng.random();
        if u >= self.outlier_fraction {
            return (noisy, false);
        }
        let angle = rng.random_range(0.0..std::f64::consts::TAU);
        let offset = if self.outlier_offset_px.is_finite() {
            self.outlier_offset_px
        } else {
            0.0
        };
        (
            Point2::new(noisy.x + offset * angle.cos(), noisy.y + offset * angle.sin()),
            true,
        )
    }
}

impl PixelNoise {
    /// Add noise to one pixel. Draws exactly two normal samples when `sigma > 0`, none
    /// otherwise, so runs are reproducible for a seed.
    pub fn apply<R: Rng + ?Sized>(&self, pixel: Point2<f64>, rng: &mut R) -> Point2<f64> {
        if self.sigma > 0.0 {
            // sigma > 0 and finite is checked by scenario validation; fall back to no noise
            match Normal::new(0.0, self.sigma) {
                Ok(n) => Point2::new(pixel.x + n.sample(rng), pixel.y + n.sample(rng)),
                Err(_) => pixel,
            }
        } else {
            pixel
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn paper_camera_intrinsics_and_fov() {
        let cam = Camera::default();
        let k = cam.intrinsics();
        assert!((k.fx - 600.0).abs() < 1e-9 && (k.fy - 600.0).abs() < 1e-9);
        let [h, _] = cam.field_of_view();
        assert!((h.to_degrees() - 93.7).abs() < 0.05, "{}", h.to_degrees());
    }

    #[test]
    fn projection_round_trip() {
        let k = Camera::default().intrinsics();
        for i in 0..100 {
            let t = i as f64 * 0.1;
            let p = Point3::new(t.sin() * 0.3, (1.3 * t).cos() * 0.2, 0.4 + 0.05 * t);
            let px = k.project(&p);
            let n = k.normalize(&px);
            let back = Point3::new(n.x * p.z, n.y * p.z, p.z);
            assert!((back - p).norm() < 1e-12);
        }
        // eq. (2) by hand: x = f·X/(px·Z)
        let px = k.project(&Point3::new(0.1, -0.05, 0.5));
        assert!((px.x - (0.006 * 0.1 / (1e-5 * 0.5) + 640.0)).abs() < 1e-9);
        assert!((px.y - (0.006 * -0.05 / (1e-5 * 0.5) + 512.0)).abs() < 1e-9);
    }

    #[test]
    fn sop_equals_perspective_at_the_reference_depth() {
        let cam = Camera::default();
        let pts = [Point3::new(0.05, 0.02, 0.5), Point3::new(-0.03, 0.04, 0.5)];
        let sop = cam.project_sop(&pts, 0.5);
        for (p, s) in pts.iter().zip(&sop) {
            assert!((cam.intrinsics().project(p) - s).norm() < 1e-12);
        }
        // off the reference depth SOP and perspective differ
        let off = cam.project_sop(&[Point3::new(0.05, 0.0, 0.55)], 0.5)[0];
        assert!((cam.intrinsics().project(&Point3::new(0.05, 0.0, 0.55)) - off).norm() > 1.0);
    }

    #[test]
    fn visibility() {
        let cam = Camera::default();
        assert!(cam.project_visible(&Point3::new(0.0, 0.0, 1.0)).is_some());
        assert!(cam.project_visible(&Point3::new(0.0, 0.0, -1.0)).is_none());
        assert!(cam.project_visible(&Point3::new(2.0, 0.0, 1.0)).is_none());
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let pts = [
            Point3::new(0.0, 0.0, 1.0),
            Point3::new(0.0, 0.0, -1.0),
            Point3::new(0.0, 5.0, 1.0),
        ];
        let obs = Observation::capture(&cam, &pts, &PixelNoise::default(), &mut rng);
        assert_eq!(obs.ids, vec![0]);
    }

    /// Each coordinate gets its own N(0, σ²) (σ = 2 px, around a pixel that is not the
    /// origin), independent of the other: per axis the mean, the standard deviation and
    /// the share within ±σ (68.27 % for a normal distribution), and the correlation of
    /// the two axes, each within 4 standard errors of its expected value over n = 20 000
    /// draws (mean σ/√n = 0.014 px, σ ≈ σ/√(2n) = 0.010 px, share √(p(1−p)/n) = 0.33 %,
    /// correlation 1/√n = 0.007). Pooling x² + y² would let noise on one axis only, with
    /// √2·σ, pass. A seed gives the same draws.
    #[test]
    fn noise_is_seeded_and_has_the_right_spread_on_each_axis() {
        let sigma = 2.0;
        let noise = PixelNoise { sigma };
        let centre = Point2::new(320.5, 240.25);
        let mut a = rand_chacha::ChaCha8Rng::seed_from_u64(9);
        let mut b = rand_chacha::ChaCha8Rng::seed_from_u64(9);
        let n = 20000;
        let mut d = Vec::with_capacity(n);
        for _ in 0..n {
            let pa = noise.apply(centre, &mut a);
            assert_eq!(pa, noise.apply(centre, &mut b));
            d.push(pa - centre);
        }
        let nf = n as f64;
        let mean = |axis: usize| d.iter().map(|v| v[axis]).sum::<f64>() / nf;
        let (mx, my) = (mean(0), mean(1));
        let sd = |axis: usize, m: f64| (d.iter().map(|v| (v[axis] - m).powi(2)).sum::<f64>() / (nf - 1.0)).sqrt();
        let (sx, sy) = (sd(0, mx), sd(1, my));
        let within = |axis: usize| d.iter().filter(|v| v[axis].abs() <= sigma).count() as f64 / nf;
        let correlation = d.iter().map(|v| (v.x - mx) * (v.y - my)).sum::<f64>() / ((nf - 1.0) * sx * sy);
        eprintln!(
            "mean ({mx:.4}, {my:.4}) px, σ ({sx:.4}, {sy:.4}) px, within ±σ ({:.4}, {:.4}), correlation {correlation:.4}",
            within(0),
            within(1)
        );
        for (axis, m, s) in [(0, mx, sx), (1, my, sy)] {
            assert!(m.abs() < 4.0 * sigma / nf.sqrt(), "axis {axis}: mean {m}");
            assert!(
                (s - sigma).abs() < 4.0 * sigma / (2.0 * nf).sqrt(),
                "axis {axis}: σ {s}"
            );
            let p = 0.682_689;
            assert!(
                (within(axis) - p).abs() < 4.0 * (p * (1.0 - p) / nf).sqrt(),
                "axis {axis}: {}",
                within(axis)
            );
        }
        assert!(correlation.abs() < 4.0 / nf.sqrt(), "correlation {correlation}");
    }

    /// Without outliers, `ImageNoise` draws exactly what `PixelNoise` draws.
    #[test]
    fn image_noise_without_outliers_is_pixel_noise() {
        let cam = Camera::default();
        let pts: Vec<Point3<f64>> = (0..50)
            .map(|i| Point3::new(0.01 * (i % 7) as f64 - 0.03, 0.01 * (i % 5) as f64, 0.5))
            .collect();
        for sigma in [0.0, 1.5] {
            let mut a = rand_chacha::ChaCha8Rng::seed_from_u64(4);
            let mut b = rand_chacha::ChaCha8Rng::seed_from_u64(4);
            let oa = Observation::capture(&cam, &pts, &PixelNoise { sigma }, &mut a);
            let ob = Observation::capture(&cam, &pts, &ImageNoise::gaussian(sigma), &mut b);
            assert_eq!(oa, ob);
            assert!(ob.outliers.is_empty());
            assert_eq!(a.random::<u64>(), b.random::<u64>(), "same number of draws");
        }
    }

    #[test]
    fn outliers_are_displaced_by_the_offset_at_the_given_rate() {
        let noise = ImageNoise {
            sigma: 0.0,
            outlier_fraction: 0.25,
            outlier_offset_px: 40.0,
        };
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let n = 20000;
        let mut count = 0;
        for _ in 0..n {
            let (p, outlier) = noise.perturb(Point2::new(100.0, 200.0), &mut rng);
            let d = (p - Point2::new(100.0, 200.0)).norm();
            if outlier {
                count += 1;
                assert!((d - 40.0).abs() < 1e-9, "{d}");
            } else {
                assert_eq!(d, 0.0);
            }
        }
        let rate = count as f64 / n as f64;
        assert!((rate - 0.25).abs() < 0.02, "{rate}");
        // every feature an outlier at fraction 1; the observation lists them
        let cam = Camera::default();
        let all = ImageNoise {
            outlier_fraction: 1.0,
            ..noise
        };
        let pts = [Point3::new(0.0, 0.0, 1.0), Point3::new(0.05, 0.0, 1.0)];
        let obs = Observation::capture(&cam, &pts, &all, &mut rng);
        assert_eq!(obs.outliers, obs.ids);
    }
}
