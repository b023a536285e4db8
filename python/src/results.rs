//! The result objects: what `vservo estimate` prints, as numpy arrays. Each holds the
//! core's output and makes a fresh array on every access (a caller may change it freely).

use numpy::ndarray::{Array1, Array2};
use numpy::{IntoPyArray, PyArray1, PyArray2};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};
use vservo::correspondences::{EstimateOutput, EstimatedPose};

fn rotation<'py>(py: Python<'py>, pose: &EstimatedPose) -> Bound<'py, PyArray2<f64>> {
    Array2::from_shape_fn((3, 3), |(i, j)| pose.rotation[i][j]).into_pyarray(py)
}

fn vector3<'py>(py: Python<'py>, v: &[f64; 3]) -> Bound<'py, PyArray1<f64>> {
    Array1::from(v.to_vec()).into_pyarray(py)
}

/// `[[R, t], [0, 0, 0, 1]]`.
fn homogeneous<'py>(py: Python<'py>, pose: &EstimatedPose) -> Bound<'py, PyArray2<f64>> {
    Array2::from_shape_fn((4, 4), |(i, j)| match (i, j) {
        (3, 3) => 1.0,
        (3, _) => 0.0,
        (_, 3) => pose.translation[i],
        _ => pose.rotation[i][j],
    })
    .into_pyarray(py)
}

/// The fields `vservo estimate` prints for a pose, into `dict`.
fn pose_fields(dict: &Bound<'_, PyDict>, pose: &EstimatedPose) -> PyResult<()> {
    let py = dict.py();
    let rows: Vec<Vec<f64>> = pose.rotation.iter().map(|r| r.to_vec()).collect();
    dict.set_item("rotation", PyList::new(py, rows)?)?;
    dict.set_item("translation", pose.translation.to_vec())?;
    dict.set_item("rpy", pose.rpy.to_vec())?;
    dict.set_item("reprojection_rms_px", pose.reprojection_rms_px)?;
    Ok(())
}

fn pose_repr(pose: &EstimatedPose) -> String {
    let t = pose.translation;
    let rpy = pose.rpy;
    let rms = pose
        .reprojection_rms_px
        .map(|e| format!("{e:.4}"))
        .unwrap_or_else(|| "None".into());
    format!(
        "t=[{:.6}, {:.6}, {:.6}], rpy=[{:.6}, {:.6}, {:.6}], reprojection_rms_px={rms}",
        t[0], t[1], t[2], rpy[0], rpy[1], rpy[2]
    )
}

/// A pose of the object in the camera frame, `camera_from_target`: `P_c = R·P_o + t`.
#[pyclass(frozen, module = "vservo", name = "PoseEstimate")]
pub struct PoseEstimate {
    output: EstimateOutput,
}

impl PoseEstimate {
    /// Wrap the core's output.
    pub fn new(output: EstimateOutput) -> Self {
        PoseEstimate { output }
    }
}

#[pymethods]
impl PoseEstimate {
    /// The method that made the estimate.
    #[getter]
    fn method(&self) -> &str {
        &self.output.method
    }

    /// `"lm"` when a Levenberg–Marquardt refinement followed the method, else `None`.
    #[getter]
    fn refine(&self) -> Option<&str> {
        self.output.refine.as_deref()
    }

    /// The rotation `R` (3×3).
    #[getter(R)]
    fn rotation<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        rotation(py, &self.output.pose)
    }

    /// The translation `t` (3,), metres.
    #[getter]
    fn t<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        vector3(py, &self.output.pose.translation)
    }

    /// `[[R, t], [0, 0, 0, 1]]` (4×4).
    #[getter]
    fn camera_from_target<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        homogeneous(py, &self.output.pose)
    }

    /// `[roll, pitch, yaw]` (rad), `R = Rz(roll)·Ry(pitch)·Rx(yaw)` (the paper's eq. 1).
    #[getter]
    fn rpy<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        vector3(py, &self.output.pose.rpy)
    }

    /// The RMS reprojection error (pixels); RANSAC: over its inliers; `None` when the
    /// estimate explains no measurement (the EKF predicting without one).
    #[getter]
    fn reprojection_rms_px(&self) -> Option<f64> {
        self.output.pose.reprojection_rms_px
    }

    /// The iterations the method used.
    #[getter]
    fn iterations(&self) -> usize {
        self.output.iterations
    }

    /// One flag per correspondence, `True` for an inlier (RANSAC); else `None`.
    #[getter]
    fn inliers<'py>(&self, py: Python<'py>) -> Option<Bound<'py, PyArray1<bool>>> {
        self.output.inliers.as_ref().map(|f| f.clone().into_pyarray(py))
    }

    /// The second planar pose, which reprojects worse (IPPE); else `None`.
    #[getter]
    fn alternative(&self) -> Option<AlternativePose> {
        self.output.alternative.clone().map(|pose| AlternativePose { pose })
    }

    /// The estimate as `vservo estimate` prints it (its JSON object, as a dict).
    fn to_dict<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        let o = &self.output;
        d.set_item("method", &o.method)?;
        if let Some(r) = &o.refine {
            d.set_item("refine", r)?;
        }
        pose_fields(&d, &o.pose)?;
        d.set_item("iterations", o.iterations)?;
        if let Some(a) = &o.alternative {
            let alt = PyDict::new(py);
            pose_fields(&alt, a)?;
            d.set_item("alternative", alt)?;
        }
        if let Some(f) = &o.inliers {
            d.set_item("inliers", f.clone())?;
        }
        Ok(d)
    }

    fn __repr__(&self) -> String {
        let mut extra = String::new();
        if let Some(f) = &self.output.inliers {
            extra.push_str(&format!(", inliers={}/{}", f.iter().filter(|x| **x).count(), f.len()));
        }
        if self.output.alternative.is_some() {
            extra.push_str(", alternative=…");
        }
        format!(
            "PoseEstimate(method={:?}, {}, iterations={}{extra})",
            self.output.method,
            pose_repr(&self.output.pose),
            self.output.iterations
        )
    }
}

/// The other solution of an ambiguous problem (IPPE's second planar pose).
#[pyclass(frozen, module = "vservo", name = "AlternativePose")]
pub struct AlternativePose {
    pose: EstimatedPose,
}

#[pymethods]
impl AlternativePose {
    /// The rotation `R` (3×3).
    #[getter(R)]
    fn rotation<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        rotation(py, &self.pose)
    }

    /// The translation `t` (3,), metres.
    #[getter]
    fn t<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        vector3(py, &self.pose.translation)
    }

    /// `[[R, t], [0, 0, 0, 1]]` (4×4).
    #[getter]
    fn camera_from_target<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        homogeneous(py, &self.pose)
    }

    /// `[roll, pitch, yaw]` (rad).
    #[getter]
    fn rpy<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        vector3(py, &self.pose.rpy)
    }

    /// Its RMS reprojection error (pixels).
    #[getter]
    fn reprojection_rms_px(&self) -> Option<f64> {
        self.pose.reprojection_rms_px
    }

    fn __repr__(&self) -> String {
        format!("AlternativePose({})", pose_repr(&self.pose))
    }
}
