//! vservo from Python: the extension module `vservo._vservo`, re-exported by the package
//! `vservo` (`python/vservo/__init__.py`, typed by `_vservo.pyi`).
//!
//! A thin layer over vservo's simulation core (built without Rerun): it converts numpy
//! arrays and Python values into the core's types ([`convert`]), calls the core, and turns
//! its results into objects holding numpy arrays ([`results`]) and its errors into Python
//! exceptions with the core's one-line message. One module per area: [`estimate`]
//! (`estimate`, `estimate_batch`), [`ekf`] (`Ekf`), [`crlb`] (`crlb`).
#![deny(missing_docs)]

mod convert;
mod crlb;
mod ekf;
mod estimate;
mod results;

use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;

pyo3::create_exception!(
    vservo,
    EstimateError,
    PyValueError,
    "An estimator could not make a pose from these correspondences (too few points, a degenerate configuration, no solution in front of the camera…): vservo's one-line message."
);

/// The extension module.
#[pymodule]
fn _vservo(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(estimate::estimate, m)?)?;
    m.add_function(wrap_pyfunction!(estimate::estimate_batch, m)?)?;
    m.add_function(wrap_pyfunction!(crlb::crlb, m)?)?;
    m.add_class::<ekf::Ekf>()?;
    m.add_class::<results::PoseEstimate>()?;
    m.add_class::<results::AlternativePose>()?;
    m.add_class::<crlb::PoseBound>()?;
    m.add("EstimateError", m.py().get_type::<EstimateError>())?;
    let methods: Vec<&str> = vservo::correspondences::one_shot_methods();
    m.add("METHODS", methods)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
