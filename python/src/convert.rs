//! Python values into the core's types, with the errors Python users expect: a
//! `TypeError` when a value is of the wrong type (a list of strings, an integer array of
//! points), a `ValueError` when it has the wrong shape or value (an N×2 array where N×3 is
//! needed, a NaN, a skewed camera matrix). Every message names the argument.

use nalgebra::{Matrix3, Rotation3, Translation3, UnitQuaternion, Vector6};
use numpy::{PyArrayDescrMethods, PyArrayDyn, PyArrayMethods, PyUntypedArray, PyUntypedArrayMethods};
use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyFloat, PyList, PyString};
use vservo::camera::Intrinsics;
use vservo::estimate::{EstimatorParams, Method, Refine};
use vservo::geometry::Pose;

/// A `ValueError` with `message`.
pub fn value_error(message: impl Into<String>) -> PyErr {
    PyValueError::new_err(message.into())
}

/// A `TypeError` with `message`.
pub fn type_error(message: impl Into<String>) -> PyErr {
    PyTypeError::new_err(message.into())
}

/// The longest a Python `repr` is quoted in an error message.
const MAX_QUOTED: usize = 60;

fn type_name(obj: &Bound<'_, PyAny>) -> String {
    obj.get_type()
        .name()
        .map(|n| n.to_string())
        .unwrap_or_else(|_| "?".into())
}

fn quoted(obj: &Bound<'_, PyAny>) -> String {
    let text = obj.repr().map(|r| r.to_string()).unwrap_or_else(|_| type_name(obj));
    if text.chars().count() > MAX_QUOTED {
        let cut: String = text.chars().take(MAX_QUOTED).collect();
        format!("{cut}…")
    } else {
        text
    }
}

/// An estimator by name, as `vservo estimate --method` takes it.
pub fn method(obj: &Bound<'_, PyAny>) -> PyResult<Method> {
    let name: String = string(obj, "method")?;
    name.parse().map_err(|e: String| value_error(format!("method: {e}")))
}

/// `None`, `"lm"` or `"none"`, as `--refine` takes it.
pub fn refine(obj: Option<&Bound<'_, PyAny>>) -> PyResult<Refine> {
    match obj {
        None => Ok(Refine::None),
        Some(o) if o.is_none() => Ok(Refine::None),
        Some(o) => {
            let name = string(o, "refine")?;
            name.parse().map_err(|e: String| value_error(format!("refine: {e}")))
        }
    }
}

fn string(obj: &Bound<'_, PyAny>, what: &str) -> PyResult<String> {
    obj.cast::<PyString>()
        .map(|s| s.to_string())
        .map_err(|_| type_error(format!("{what}: expected a string, got {}", type_name(obj))))
}

/// `distortion`: only `None` until the core models lens distortion.
pub fn no_distortion(obj: Option<&Bound<'_, PyAny>>) -> PyResult<()> {
    match obj {
        Some(o) if !o.is_none() => Err(value_error(
            "distortion: distortion is not supported by this build (pass None)",
        )),
        _ => Ok(()),
    }
}

/// The estimators' parameters from a dict shaped like a scenario's `estimator_params`,
/// checked by the core (errors name the field, `params.ransac.threshold_px: …`).
pub fn params(obj: Option<&Bound<'_, PyAny>>) -> PyResult<EstimatorParams> {
    let Some(obj) = obj.filter(|o| !o.is_none()) else {
        return Ok(EstimatorParams::default());
    };
    if obj.cast::<PyDict>().is_err() {
        return Err(type_error(format!(
            "params: expected a dict like a scenario's estimator_params, got {}",
            type_name(obj)
        )));
    }
    if let Some((path, x)) = non_finite(obj, "params")? {
        return Err(value_error(format!("{path}: expected a finite number, got {x}")));
    }
    let json = obj.py().import("json")?;
    let text: String = json
        .call_method1("dumps", (obj,))
        .map_err(|e| type_error(format!("params: {}", e.value(obj.py()))))?
        .extract()?;
    vservo::correspondences::parse_estimator_params(&text, "params").map_err(|e| value_error(without_position(&e)))
}

/// The first float of a nest of dicts and lists that is NaN or infinite, and its path
/// (`params.ransac.threshold_px`): JSON has no such numbers.
fn non_finite(obj: &Bound<'_, PyAny>, path: &str) -> PyResult<Option<(String, f64)>> {
    if let Ok(d) = obj.cast::<PyDict>() {
        for (k, v) in d.iter() {
            if let Some(found) = non_finite(&v, &format!("{path}.{k}"))? {
                return Ok(Some(found));
            }
        }
    } else if let Ok(l) = obj.cast::<PyList>() {
        for (i, v) in l.iter().enumerate() {
            if let Some(found) = non_finite(&v, &format!("{path}[{i}]"))? {
                return Ok(Some(found));
            }
        }
    } else if let Ok(f) = obj.cast::<PyFloat>() {
        let x = f.value();
        if !x.is_finite() {
            return Ok(Some((path.to_string(), x)));
        }
    }
    Ok(None)
}

/// A serde message without its position in the JSON text (" at line 1 column 27"): the
/// text is the package's rendering of the user's dict, not something the user wrote.
fn without_position(message: &str) -> String {
    match message.rfind(" at line ") {
        Some(i) if message[i..].contains(" column ") => message[..i].to_string(),
        _ => message.to_string(),
    }
}

/// Which element types an array may have.
#[derive(Clone, Copy, PartialEq)]
pub enum Elements {
    /// float32 or float64 only (points: an integer array of pixels is more likely a
    /// mistake than a measurement).
    Floats,
    /// Any real numbers (a camera matrix, a pose, a twist written with integers).
    Reals,
}

/// A float array as an `f64` array: an ndarray of float32 or float64 (or of integers,
/// with [`Elements::Reals`]), or nested lists of numbers (`numpy.asarray`). Strings,
/// booleans and other objects are refused; shapes are checked by the callers.
pub fn float_array<'py>(
    obj: &Bound<'py, PyAny>,
    what: &str,
    expected: &str,
    elements: Elements,
) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
    let py = obj.py();
    let refused = |got: String| type_error(format!("{what}: expected {expected} of float32 or float64, got {got}"));
    if obj.is_none() {
        return Err(refused("None".into()));
    }
    let (array, from_python) = match obj.cast::<PyUntypedArray>() {
        Ok(a) => (a.clone(), false),
        Err(_) => {
            let converted = py
                .import("numpy")?
                .call_method1("asarray", (obj,))
                .ok()
                .and_then(|a| a.cast_into::<PyUntypedArray>().ok())
                .ok_or_else(|| refused(quoted(obj)))?;
            (converted, true)
        }
    };
    let dtype = array.dtype();
    if dtype.is_equiv_to(&numpy::dtype::<f64>(py)) {
        return Ok(array.cast_into::<PyArrayDyn<f64>>()?);
    }
    if dtype.is_equiv_to(&numpy::dtype::<f32>(py)) {
        // widening is exact: the values are the float32 ones
        return array.cast_into::<PyArrayDyn<f32>>()?.cast_array::<f64>(false);
    }
    let kind = dtype.kind();
    // integers written in Python lists, or anywhere a camera matrix, pose or twist is given
    let integers_ok = from_python || elements == Elements::Reals;
    if (kind == b'i' || kind == b'u') && integers_ok || kind == b'f' && elements == Elements::Reals {
        return Ok(array
            .call_method1("astype", ("float64",))?
            .cast_into::<PyArrayDyn<f64>>()?);
    }
    Err(refused(if from_python {
        quoted(obj)
    } else {
        format!(
            "an array of {}",
            dtype
                .getattr("name")
                .map(|s| s.to_string())
                .unwrap_or_else(|_| "another type".into())
        )
    }))
}

/// Rows of `C` floats (`N×C`), every entry finite.
pub fn rows<const C: usize>(obj: &Bound<'_, PyAny>, what: &str) -> PyResult<Vec<[f64; C]>> {
    let expected = format!("an N×{C} array");
    let array = float_array(obj, what, &expected, Elements::Floats)?;
    let readonly = array.readonly();
    let view = readonly.as_array();
    let shape = view.shape();
    if shape.len() != 2 || shape[1] != C {
        return Err(value_error(format!(
            "{what}: expected {expected}, got shape {}",
            shape_text(shape)
        )));
    }
    let mut out = Vec::with_capacity(shape[0]);
    for (i, row) in view.outer_iter().enumerate() {
        let mut r = [0.0; C];
        for (j, x) in row.iter().enumerate() {
            if !x.is_finite() {
                return Err(value_error(format!(
                    "{what}[{i}, {j}]: expected a finite number, got {x}"
                )));
            }
            r[j] = *x;
        }
        out.push(r);
    }
    Ok(out)
}

/// A shape as Python prints it: `(5, 2)`, `(3,)`.
fn shape_text(shape: &[usize]) -> String {
    match shape {
        [n] => format!("({n},)"),
        _ => format!(
            "({})",
            shape.iter().map(|n| n.to_string()).collect::<Vec<_>>().join(", ")
        ),
    }
}

/// A fixed-shape float array of finite numbers, row-major.
fn fixed(obj: &Bound<'_, PyAny>, what: &str, expected: &str, shapes: &[&[usize]]) -> PyResult<(Vec<usize>, Vec<f64>)> {
    let array = float_array(obj, what, expected, Elements::Reals)?;
    let readonly = array.readonly();
    let view = readonly.as_array();
    let shape = view.shape().to_vec();
    if !shapes.contains(&shape.as_slice()) {
        return Err(value_error(format!(
            "{what}: expected {expected}, got shape {}",
            shape_text(&shape)
        )));
    }
    let values: Vec<f64> = view.iter().copied().collect();
    if let Some(x) = values.iter().find(|x| !x.is_finite()) {
        return Err(value_error(format!("{what}: expected finite numbers, got {x}")));
    }
    Ok((shape, values))
}

/// The camera matrix: `[[fx, 0, cx], [0, fy, cy], [0, 0, 1]]` or `(fx, fy, cx, cy)`.
pub fn intrinsics(obj: &Bound<'_, PyAny>) -> PyResult<Intrinsics> {
    let (shape, v) = fixed(obj, "K", "a 3×3 camera matrix or (fx, fy, cx, cy)", &[&[3, 3], &[4]])?;
    let k = if shape == [4] {
        Intrinsics {
            fx: v[0],
            fy: v[1],
            cx: v[2],
            cy: v[3],
        }
    } else {
        let fixed_entries = [
            (0, 1, 0.0, "the skew"),
            (1, 0, 0.0, ""),
            (2, 0, 0.0, ""),
            (2, 1, 0.0, ""),
            (2, 2, 1.0, ""),
        ];
        for (i, j, want, name) in fixed_entries {
            let got = v[3 * i + j];
            if got != want {
                let what = if name.is_empty() {
                    String::new()
                } else {
                    format!(" ({name})")
                };
                return Err(value_error(format!(
                    "K: expected [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]: K[{i}, {j}]{what} must be {want}, got {got}"
                )));
            }
        }
        Intrinsics {
            fx: v[0],
            fy: v[4],
            cx: v[2],
            cy: v[5],
        }
    };
    if !k.is_valid() {
        return Err(value_error(format!(
            "K: fx and fy must be positive, got fx = {}, fy = {}",
            k.fx, k.fy
        )));
    }
    Ok(k)
}

/// ‖RᵀR − I‖ (Frobenius) above which a matrix is not taken for a rotation.
pub const ROTATION_TOLERANCE: f64 = 1e-6;

/// A rigid transform from a 4×4 matrix `[[R, t], [0, 0, 0, 1]]` (`R` a rotation to
/// within [`ROTATION_TOLERANCE`]).
pub fn pose(obj: &Bound<'_, PyAny>, what: &str) -> PyResult<Pose> {
    let (_, v) = fixed(obj, what, "a 4×4 matrix [[R, t], [0, 0, 0, 1]]", &[&[4, 4]])?;
    let bottom = [v[12], v[13], v[14], v[15]];
    if bottom != [0.0, 0.0, 0.0, 1.0] {
        return Err(value_error(format!(
            "{what}: the last row must be [0, 0, 0, 1], got {bottom:?}"
        )));
    }
    let r = Matrix3::new(v[0], v[1], v[2], v[4], v[5], v[6], v[8], v[9], v[10]);
    let off = (r.transpose() * r - Matrix3::identity()).norm();
    // (the entries are finite: `off` is a number)
    if off > ROTATION_TOLERANCE || r.determinant() < 0.0 {
        return Err(value_error(format!(
            "{what}: the upper-left 3×3 block is not a rotation (‖RᵀR − I‖ = {off:.3e}, det = {:.6})",
            r.determinant()
        )));
    }
    let q = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r));
    Ok(Pose::from_parts(
        Translation3::new(v[3], v[7], v[11]),
        UnitQuaternion::new_normalize(q.into_inner()),
    ))
}

/// A camera twist `[v, ω]` (6,), finite.
pub fn twist(obj: &Bound<'_, PyAny>) -> PyResult<Vector6<f64>> {
    let (_, v) = fixed(obj, "twist", "a (6,) array [vx, vy, vz, wx, wy, wz]", &[&[6]])?;
    Ok(Vector6::from_column_slice(&v))
}

/// A finite positive number.
pub fn positive(value: f64, what: &str, unit: &str) -> PyResult<f64> {
    if value.is_finite() && value > 0.0 {
        Ok(value)
    } else {
        Err(value_error(format!(
            "{what}: expected a positive number{unit}, got {value}"
        )))
    }
}
