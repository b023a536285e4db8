//! Image point features and their interaction matrix, after Chaumette & Hutchinson,
//! "Visual servo control, Part I: basic approaches", IEEE Robotics & Automation Magazine
//! 13(4), 2006 (eq. 10–11).
//!
//! A point `P = (X, Y, Z)` in the camera frame is seen at the normalised image
//! coordinates `x = X/Z`, `y = Y/Z` (pixels `u = fx·x + cx`, `v = fy·y + cy`, so the
//! feature does not depend on fx ≠ fy or the principal point). When the camera moves
//! with the twist `[v_c; ω_c]` (its own frame) the feature moves as `ṡ = L·[v_c; ω_c]`,
//!
//! ```text
//! L = | −1/Z    0   x/Z    x·y   −(1 + x²)   y |
//!     |   0   −1/Z  y/Z  1 + y²    −x·y     −x |
//! ```
//!
//! (eq. 11), the interaction matrix. Its depth `Z` must be estimated in practice; IBVS
//! may evaluate `L` at the current features, at the desired ones, or take the mean of
//! both ([`Interaction`]).

use crate::camera::Intrinsics;
use nalgebra::{Matrix2x6, Point2, Point3};
use serde::{Deserialize, Serialize};
use std::fmt;
use std::str::FromStr;

/// One point feature of the loop: where it is and where it should be, with depths.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PointFeature {
    /// Index of the target point.
    pub id: usize,
    /// The current feature, normalised image coordinates `(x, y)`.
    pub current: Point2<f64>,
    /// The depth `Z` (m) of the point in the current camera frame used by the law.
    pub current_depth: f64,
    /// The desired feature `(x*, y*)`.
    pub desired: Point2<f64>,
    /// The depth `Z*` (m) of the point in the desired camera frame used by the law.
    pub desired_depth: f64,
}

/// Normalised image coordinates `(X/Z, Y/Z)` of a point in the camera frame.
pub fn normalised_point(p_camera: &Point3<f64>) -> Point2<f64> {
    Point2::new(p_camera.x / p_camera.z, p_camera.y / p_camera.z)
}

/// Normalised image coordinates of a pixel: `((u − cx)/fx, (v − cy)/fy)`.
pub fn normalised_pixel(k: &Intrinsics, pixel: &Point2<f64>) -> Point2<f64> {
    Point2::new((pixel.x - k.cx) / k.fx, (pixel.y - k.cy) / k.fy)
}

/// The interaction matrix of a point feature at `(x, y)` of depth `z` (eq. 11).
///
/// ```
/// use vservo::control::features::interaction_matrix;
/// // at the image centre, a translation along the optical axis leaves the point still
/// let l = interaction_matrix(0.0, 0.0, 0.5);
/// assert_eq!(l[(0, 2)], 0.0);
/// assert_eq!(l[(0, 0)], -2.0);
/// ```
pub fn interaction_matrix(x: f64, y: f64, z: f64) -> Matrix2x6<f64> {
    let iz = 1.0 / z;
    Matrix2x6::new(
        -iz,
        0.0,
        x * iz,
        x * y,
        -(1.0 + x * x),
        y,
        0.0,
        -iz,
        y * iz,
        1.0 + y * y,
        -x * y,
        -x,
    )
}

/// Where IBVS evaluates the interaction matrix. Scenario names: `"current"`,
/// `"desired"`, `"mean"`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Interaction {
    /// `L(s, Z)`: at the current features and depths (exponential decay of the image
    /// error when exact; the camera may retreat on large rotations).
    #[default]
    Current,
    /// `L(s*, Z*)`: at the desired features, constant over the run.
    Desired,
    /// `(L(s, Z) + L(s*, Z*))/2`: the mean of both.
    Mean,
}

impl Interaction {
    /// Every choice, in a fixed order.
    pub const ALL: [Interaction; 3] = [Interaction::Current, Interaction::Desired, Interaction::Mean];

    /// The scenario name.
    pub fn name(&self) -> &'static str {
        match self {
            Interaction::Current => "current",
            Interaction::Desired => "desired",
            Interaction::Mean => "mean",
        }
    }

    /// The interaction matrix of one feature under this choice.
    pub fn matrix(&self, f: &PointFeature) -> Matrix2x6<f64> {
        let current = || interaction_matrix(f.current.x, f.current.y, f.current_depth);
        let desired = || interaction_matrix(f.desired.x, f.desired.y, f.desired_depth);
        match self {
            Interaction::Current => current(),
            Interaction::Desired => desired(),
            Interaction::Mean => (current() + desired()) * 0.5,
        }
    }
}

/// Where IBVS takes the depths of its interaction matrix. Scenario names: `"estimated"`,
/// `"true"`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Depth {
    /// From the pose in the loop (the estimate, or the truth for the truth run), as a
    /// real system would.
    #[default]
    Estimated,
    /// The true depths, whatever estimator is in the loop (a reference).
    True,
}

impl Depth {
    /// The scenario name.
    pub fn name(&self) -> &'static str {
        match self {
            Depth::Estimated => "estimated",
            Depth::True => "true",
        }
    }
}

impl fmt::Display for Interaction {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Interaction {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        Interaction::ALL
            .into_iter()
            .find(|i| i.name() == s)
            .ok_or_else(|| format!("unknown interaction `{s}` (expected current, desired or mean)"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::Camera;
    use crate::geometry::Pose;
    use nalgebra::{Vector3, Vector6};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// The camera moved by the body twist `tw` for `h` seconds (first order is enough
    /// for a central difference): `camera0_from_camera1`.
    fn moved(tw: &Vector6<f64>, h: f64) -> Pose {
        let v = Vector3::new(tw[0], tw[1], tw[2]);
        let w = Vector3::new(tw[3], tw[4], tw[5]);
        crate::geometry::pose_from_twist(&(v * h), &(w * h))
    }

    /// ṡ = L·twist against central finite differences of the projection, over random
    /// points and twists, with fx ≠ fy and an off-centre principal point (the feature is
    /// normalised, so they must not matter).
    #[test]
    fn interaction_matrix_matches_finite_differences_of_the_projection() {
        let mut rng = ChaCha8Rng::seed_from_u64(101);
        let mut k = Camera::default().intrinsics();
        k.fx = 700.0;
        k.fy = 540.0;
        k.cx = 581.0;
        k.cy = 430.5;
        let h = 1e-6;
        let mut worst: f64 = 0.0;
        for _ in 0..200 {
            let p = Point3::new(
                rng.random_range(-0.4..0.4),
                rng.random_range(-0.3..0.3),
                rng.random_range(0.2..1.5),
            );
            let tw = Vector6::from_fn(|_, _| rng.random_range(-1.0..1.0));
            // the pixel seen by the moved camera, normalised with the intrinsics
            let seen = |t: f64| {
                let c0_from_c1 = moved(&tw, t);
                let pc = c0_from_c1.inverse() * p;
                normalised_pixel(&k, &k.project(&pc))
            };
            let (a, b) = (seen(h), seen(-h));
            let fd = nalgebra::Vector2::new(a.x - b.x, a.y - b.y) / (2.0 * h);
            let s = normalised_point(&p);
            let analytic = interaction_matrix(s.x, s.y, p.z) * tw;
            worst = worst.max((fd - analytic).norm() / (1.0 + analytic.norm()));
        }
        // measured: 1.0e-10 (central differences of h = 1e-6); 1e-8 leaves a margin of 100
        // and is still 1e8 times smaller than a sign error would give
        assert!(worst < 1e-8, "worst relative difference {worst:e}");
    }

    #[test]
    fn interaction_choices() {
        let f = PointFeature {
            id: 0,
            current: Point2::new(0.1, 0.2),
            current_depth: 0.5,
            desired: Point2::new(-0.1, 0.0),
            desired_depth: 0.4,
        };
        let c = Interaction::Current.matrix(&f);
        let d = Interaction::Desired.matrix(&f);
        assert_eq!(c, interaction_matrix(0.1, 0.2, 0.5));
        assert_eq!(d, interaction_matrix(-0.1, 0.0, 0.4));
        assert!((Interaction::Mean.matrix(&f) - (c + d) / 2.0).norm() < 1e-15);
        for i in Interaction::ALL {
            assert_eq!(i.name().parse::<Interaction>().unwrap(), i);
            assert_eq!(serde_json::to_string(&i).unwrap(), format!("\"{}\"", i.name()));
        }
        assert!("Current".parse::<Interaction>().is_err());
    }
}
