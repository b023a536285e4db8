//! `vservo.crlb`: the Cramér–Rao bound of a pose from point features
//! ([`vservo::crlb::pose_bound`]).

use crate::convert;
use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyArray2};
use pyo3::prelude::*;
use vservo::crlb::{pose_bound, PoseBound as CoreBound};

/// The bound at one pose for one noise level.
#[pyclass(frozen, module = "vservo", name = "PoseBound")]
pub struct PoseBound {
    bound: CoreBound,
}

#[pymethods]
impl PoseBound {
    /// The smallest possible RMS error of the translation (mm), as a sweep's `crlb` gives it.
    #[getter]
    fn translation_mm(&self) -> f64 {
        self.bound.translation_rms_m * 1e3
    }

    /// The smallest possible RMS rotation angle (degrees).
    #[getter]
    fn rotation_deg(&self) -> f64 {
        self.bound.rotation_rms_rad.to_degrees()
    }

    /// The bound on the covariance of `[δt, δθ]` (6×6; m², m·rad, rad²): `σ²·(JᵀJ)⁻¹`,
    /// `δt` the translation's error, `δθ` the rotation's, as a θu vector in the camera frame.
    #[getter]
    fn covariance<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        let c = self.bound.covariance();
        Array2::from_shape_fn((6, 6), |(i, j)| c[(i, j)]).into_pyarray(py)
    }

    /// The pixel noise σ (px) the bound is for.
    #[getter]
    fn sigma_px(&self) -> f64 {
        self.bound.sigma_px
    }

    /// The number of features that entered the bound.
    #[getter]
    fn features(&self) -> usize {
        self.bound.features
    }

    fn __repr__(&self) -> String {
        format!(
            "PoseBound(translation_mm={:.6}, rotation_deg={:.6}, sigma_px={}, features={})",
            self.translation_mm(),
            self.rotation_deg(),
            self.bound.sigma_px,
            self.bound.features
        )
    }
}

/// The Cramér–Rao bound of the pose `camera_from_target` (4×4) estimated from every
/// object point (N×3) seen with Gaussian pixel noise of `sigma_px` on each coordinate.
///
/// Returns a `PoseBound` (`translation_mm`, `rotation_deg`, the 6×6 `covariance` of
/// `[δt, δθ]`). Raises ValueError when the points do not determine the pose or one is
/// behind the camera.
#[pyfunction]
#[pyo3(signature = (K, camera_from_target, object_points, sigma_px))]
#[allow(non_snake_case)]
pub fn crlb(
    K: &Bound<'_, PyAny>,
    camera_from_target: &Bound<'_, PyAny>,
    object_points: &Bound<'_, PyAny>,
    sigma_px: f64,
) -> PyResult<PoseBound> {
    let camera = convert::intrinsics(K)?;
    let pose = convert::pose(camera_from_target, "camera_from_target")?;
    let points: Vec<nalgebra::Point3<f64>> = convert::rows::<3>(object_points, "object_points")?
        .iter()
        .map(|p| nalgebra::Point3::new(p[0], p[1], p[2]))
        .collect();
    pose_bound(&camera, &pose, &points, sigma_px)
        .map(|bound| PoseBound { bound })
        .map_err(|e| convert::value_error(e.to_string()))
}
