//! `vservo.Ekf`: the paper's 12-state extended Kalman filter ([`vservo::estimate::Ekf`]),
//! one `update` per camera frame, as a loop runs it.

use crate::convert;
use crate::results::PoseEstimate;
use crate::EstimateError;
use nalgebra::{Point2, Point3};
use pyo3::prelude::*;
use vservo::camera::Intrinsics;
use vservo::correspondences::EstimateOutput;
use vservo::estimate::{Ekf as CoreEkf, Method, PoseEstimator};

/// The paper's 12-state extended Kalman filter over a fixed set of object points (N×3),
/// one `update` per camera frame `period` seconds apart.
///
/// `r` (px²) and `q` are the measurement and process noise variances (the paper's 1000
/// and 0.01); `params` is a scenario's `estimator_params` dict (its `ekf` section).
#[pyclass(module = "vservo", name = "Ekf")]
pub struct Ekf {
    filter: CoreEkf,
    camera: Intrinsics,
    object_points: Vec<Point3<f64>>,
}

#[pymethods]
impl Ekf {
    #[new]
    #[pyo3(signature = (K, object_points, period, r=None, q=None, params=None))]
    #[allow(non_snake_case)]
    fn new(
        K: &Bound<'_, PyAny>,
        object_points: &Bound<'_, PyAny>,
        period: f64,
        r: Option<f64>,
        q: Option<f64>,
        params: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<Self> {
        let camera = convert::intrinsics(K)?;
        let object_points: Vec<Point3<f64>> = convert::rows::<3>(object_points, "object_points")?
            .iter()
            .map(|p| Point3::new(p[0], p[1], p[2]))
            .collect();
        let period = convert::positive(period, "period", " of seconds")?;
        let mut params = convert::params(params)?;
        if let Some(r) = r {
            params.ekf.r = r;
        }
        if let Some(q) = q {
            params.ekf.q = q;
        }
        params.validate().map_err(|(field, message)| {
            let name = match field.as_str() {
                "ekf.r" if r.is_some() => "r".to_string(),
                "ekf.q" if q.is_some() => "q".to_string(),
                _ => format!("params.{field}"),
            };
            convert::value_error(format!("{name}: {message}"))
        })?;
        Ok(Ekf {
            filter: CoreEkf::new(params.ekf, period),
            camera,
            object_points,
        })
    }

    /// Take one frame: predict, then correct with the image points (N×2, one per object
    /// point, or one per index of `ids` when only some are seen; none: predict only).
    ///
    /// `twist` is the camera's own motion since the previous frame, `[v, ω]` (6,) in the
    /// camera frame (m/s, rad/s): the control input of the prediction. The first update
    /// initialises the filter. Returns a `PoseEstimate`.
    #[pyo3(signature = (image_points, twist=None, ids=None))]
    fn update(
        &mut self,
        image_points: &Bound<'_, PyAny>,
        twist: Option<&Bound<'_, PyAny>>,
        ids: Option<Vec<i64>>,
    ) -> PyResult<PoseEstimate> {
        let image: Vec<Point2<f64>> = convert::rows::<2>(image_points, "image_points")?
            .iter()
            .map(|p| Point2::new(p[0], p[1]))
            .collect();
        let object: Vec<Point3<f64>> = match &ids {
            None => self.object_points.clone(),
            Some(ids) => ids
                .iter()
                .map(|&i| {
                    usize::try_from(i)
                        .ok()
                        .and_then(|i| self.object_points.get(i).copied())
                        .ok_or_else(|| {
                            convert::value_error(format!(
                                "ids: {i} is not the index of one of the {} object points",
                                self.object_points.len()
                            ))
                        })
                })
                .collect::<PyResult<_>>()?,
        };
        if object.len() != image.len() {
            let what = if ids.is_some() { "ids" } else { "object points" };
            return Err(convert::value_error(format!(
                "image_points: {} image points but {} {what}",
                image.len(),
                object.len()
            )));
        }
        let twist = twist.filter(|t| !t.is_none()).map(convert::twist).transpose()?;
        if let Some(twist) = twist {
            let period = self.filter.period;
            self.filter.camera_motion(&twist, period);
        }
        let estimate = self
            .filter
            .estimate(&self.camera, &object, &image)
            .map_err(|e| EstimateError::new_err(e.to_string()))?;
        Ok(PoseEstimate::new(EstimateOutput::new(
            Method::Ekf,
            false,
            &estimate,
            None,
        )))
    }

    /// Forget the state: the next update starts again from a fresh estimate.
    fn reset(&mut self) {
        self.filter.reset();
    }

    /// True once a frame has initialised the filter.
    #[getter]
    fn initialised(&self) -> bool {
        self.filter.state().is_some()
    }

    /// The time between frames (s).
    #[getter]
    fn period(&self) -> f64 {
        self.filter.period
    }

    /// The measurement noise variance per pixel coordinate (px²).
    #[getter]
    fn r(&self) -> f64 {
        self.filter.params.r
    }

    /// The process noise variance on every state.
    #[getter]
    fn q(&self) -> f64 {
        self.filter.params.q
    }

    fn __repr__(&self) -> String {
        format!(
            "Ekf(period={}, r={}, q={}, object_points={}, initialised={})",
            self.filter.period,
            self.filter.params.r,
            self.filter.params.q,
            self.object_points.len(),
            if self.filter.state().is_some() { "True" } else { "False" }
        )
    }
}
