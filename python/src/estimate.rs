//! `vservo.estimate` and `vservo.estimate_batch`: `vservo estimate` on arrays, through the
//! core's [`vservo::correspondences`] (the same code the command line runs).

use crate::convert;
use crate::results::PoseEstimate;
use crate::EstimateError;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList, PyTuple};
use rayon::prelude::*;
use vservo::camera::Intrinsics;
use vservo::correspondences::{self, CorrespondenceError, EstimateInput};
use vservo::estimate::{EstimatorParams, Method, Refine};

/// What every frame of a call shares.
struct Options {
    method: Method,
    refine: Refine,
    camera: Intrinsics,
    params: EstimatorParams,
}

fn options(
    method: &Bound<'_, PyAny>,
    k: &Bound<'_, PyAny>,
    distortion: Option<&Bound<'_, PyAny>>,
    refine: Option<&Bound<'_, PyAny>>,
    params: Option<&Bound<'_, PyAny>>,
) -> PyResult<Options> {
    let method = convert::method(method)?;
    if method.is_stateful() {
        // the core's own message: the EKF is `vservo.Ekf`
        return Err(convert::value_error(format!(
            "{} (for the EKF, vservo.Ekf)",
            CorrespondenceError::Stateful { method }
        )));
    }
    let camera = convert::intrinsics(k)?;
    convert::no_distortion(distortion)?;
    Ok(Options {
        method,
        refine: convert::refine(refine)?,
        camera,
        params: convert::params(params)?,
    })
}

fn input(
    options: &Options,
    object_points: &Bound<'_, PyAny>,
    image_points: &Bound<'_, PyAny>,
    prefix: &str,
) -> PyResult<EstimateInput> {
    let object_points = convert::rows::<3>(object_points, &format!("{prefix}object_points"))?;
    let image_points = convert::rows::<2>(image_points, &format!("{prefix}image_points"))?;
    if object_points.len() != image_points.len() {
        return Err(convert::value_error(format!(
            "{prefix}object_points and image_points: {} object points but {} image points",
            object_points.len(),
            image_points.len()
        )));
    }
    Ok(EstimateInput {
        camera: options.camera,
        object_points,
        image_points,
        estimator_params: options.params,
    })
}

/// The pose of an object from its points (N×3, object frame, metres) and their pixels
/// (N×2), by one of `vservo.METHODS`, as `vservo estimate` computes it.
///
/// `K` is a 3×3 camera matrix or `(fx, fy, cx, cy)`; `refine="lm"` refines by
/// Levenberg–Marquardt on the reprojection error; `params` is a scenario's
/// `estimator_params` dict; `distortion` must be None in this build. Returns a
/// `PoseEstimate` (`R`, `t`, `camera_from_target`, `rpy`, `reprojection_rms_px`,
/// `iterations`, `inliers`, `alternative`). Raises TypeError (a wrong type), ValueError
/// (a wrong shape or value) or `vservo.EstimateError` (no pose).
#[pyfunction]
#[pyo3(signature = (method, K, object_points, image_points, distortion=None, refine=None, params=None))]
// the Python signature: `K` as the camera matrix is written, seven arguments
#[allow(non_snake_case, clippy::too_many_arguments)]
pub fn estimate(
    py: Python<'_>,
    method: &Bound<'_, PyAny>,
    K: &Bound<'_, PyAny>,
    object_points: &Bound<'_, PyAny>,
    image_points: &Bound<'_, PyAny>,
    distortion: Option<&Bound<'_, PyAny>>,
    refine: Option<&Bound<'_, PyAny>>,
    params: Option<&Bound<'_, PyAny>>,
) -> PyResult<PoseEstimate> {
    let options = options(method, K, distortion, refine, params)?;
    let input = input(&options, object_points, image_points, "")?;
    // other Python threads run while it computes (the whole call costs 1.3–1.5 µs more
    // than the core, docs/python.md)
    py.detach(|| correspondences::estimate(options.method, options.refine, &input))
        .map(PoseEstimate::new)
        .map_err(|e| EstimateError::new_err(e.to_string()))
}

/// `estimate` on many frames `(object_points, image_points)`, whose point counts may
/// differ, in parallel on every core without the GIL.
///
/// Returns `(results, errors)`: one `PoseEstimate` per frame, None for a frame that
/// failed, and the failures' messages by frame index. A frame of the wrong type or shape
/// raises before any frame is estimated.
#[pyfunction]
#[pyo3(signature = (method, K, frames, distortion=None, refine=None, params=None))]
#[allow(non_snake_case)]
pub fn estimate_batch<'py>(
    py: Python<'py>,
    method: &Bound<'py, PyAny>,
    K: &Bound<'py, PyAny>,
    frames: &Bound<'py, PyAny>,
    distortion: Option<&Bound<'py, PyAny>>,
    refine: Option<&Bound<'py, PyAny>>,
    params: Option<&Bound<'py, PyAny>>,
) -> PyResult<Bound<'py, PyTuple>> {
    let options = options(method, K, distortion, refine, params)?;
    let iter = frames.try_iter().map_err(|_| {
        convert::type_error(format!(
            "frames: expected a list of (object_points, image_points), got {}",
            frames.get_type().name().map(|n| n.to_string()).unwrap_or_default()
        ))
    })?;
    let mut inputs = Vec::new();
    for (i, frame) in iter.enumerate() {
        let frame = frame?;
        let prefix = format!("frames[{i}]: ");
        // a tuple or a list of two
        let pair: Vec<Bound<'py, PyAny>> = match frame.cast::<PyTuple>() {
            Ok(t) => t.iter().collect(),
            Err(_) => match frame.cast::<PyList>() {
                Ok(l) => l.iter().collect(),
                Err(_) => Vec::new(),
            },
        };
        if pair.len() != 2 {
            return Err(convert::type_error(format!(
                "{prefix}expected a pair (object_points, image_points), got {}",
                frame.get_type().name().map(|n| n.to_string()).unwrap_or_default()
            )));
        }
        inputs.push(input(&options, &pair[0], &pair[1], &prefix)?);
    }
    let outcomes: Vec<Result<_, String>> = py.detach(|| {
        inputs
            .par_iter()
            .map(|input| correspondences::estimate(options.method, options.refine, input).map_err(|e| e.to_string()))
            .collect()
    });
    let results = PyList::empty(py);
    let errors = PyDict::new(py);
    for (i, outcome) in outcomes.into_iter().enumerate() {
        match outcome {
            Ok(output) => results.append(Bound::new(py, PoseEstimate::new(output))?)?,
            Err(message) => {
                results.append(py.None())?;
                errors.set_item(i, message)?;
            }
        }
    }
    PyTuple::new(py, [results.into_any(), errors.into_any()])
}
