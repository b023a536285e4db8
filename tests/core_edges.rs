//! Edge cases of the simulation core that mutation testing (`scripts/mutants.sh`) found
//! unchecked: each test pins a boundary or a branch that a mutant changed without any
//! other test noticing.

use nalgebra::Point3;
use vservo::camera::{Camera, ImageNoise, MIN_DEPTH};

#[test]
fn a_point_exactly_at_the_minimum_depth_is_not_visible() {
    let cam = Camera::default();
    // on the optical axis, so the pixel is the principal point, inside the image
    assert!(cam.project_visible(&Point3::new(0.0, 0.0, MIN_DEPTH)).is_none());
    assert!(cam
        .project_visible(&Point3::new(0.0, 0.0, MIN_DEPTH * (1.0 + 1e-9)))
        .is_some());
}

#[test]
fn noise_serialises_without_its_defaults_and_with_what_differs() {
    let default = serde_json::to_value(ImageNoise {
        sigma: 1.0,
        ..ImageNoise::default()
    })
    .unwrap();
    assert_eq!(default, serde_json::json!({"sigma": 1.0}));
    let other = ImageNoise {
        sigma: 1.0,
        outlier_fraction: 0.1,
        outlier_offset_px: 20.0,
    };
    let v = serde_json::to_value(other).unwrap();
    assert_eq!(
        v,
        serde_json::json!({"sigma": 1.0, "outlier_fraction": 0.1, "outlier_offset_px": 20.0})
    );
    // and it reads back as it was
    assert_eq!(serde_json::from_value::<ImageNoise>(v).unwrap(), other);
}
