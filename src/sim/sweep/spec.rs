//! The sweep file format (JSON, serde, unknown fields rejected) and its validation, with
//! errors that name the file and the field like the scenario format's.
//!
//! ```json
//! { "name": "paper_sweep", "base": "paper_pbvs_epnp.json",
//!   "estimators": ["truth", "posit", "epnp", "epnp-gn", "ekf"], "laws": ["paper"],
//!   "noise_px": [0, 0.5, 1, 2], "outlier_fraction": [0, 0.1],
//!   "starts": { "random_spread_deg": 30, "count": 100 }, "max_steps": 300, "seed": 1 }
//! ```
//!
//! `base` is a scenario file, relative to the sweep file. The lists form a full grid.
//! Estimators are the scenario format's names (`truth`: the true pose in the loop), laws
//! the `pbvs.law` names, so what the scenario format learns the sweep accepts.
//! `"experiment": "pose_estimation"` sweeps the estimators alone over seeded random
//! poses (`poses`) instead of closing the loop (`starts`). Omitted lists default to the
//! base scenario's value (its noise, its law, its step limit, its seed). Everything else
//! of the base applies to every trial (gain, tolerances, latency, the EKF's control
//! input, …) except its `runs` list: the grid makes the runs.

use crate::scenario::{suggest_known_name, ScenarioError};
use serde::{Deserialize, Serialize};

/// The most trials one sweep may hold (a billion: beyond, split the sweep).
pub const MAX_TRIALS: u64 = 1_000_000_000;

/// The most random starts or poses per cell.
pub const MAX_REPLICATES: usize = 10_000_000;

/// The most values in one grid list.
pub const MAX_LIST: usize = 1000;

/// A sweep file as written.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SweepSpec {
    /// A short name: the output folder `recordings/<name>/` and the recording `<name>.rrd`.
    pub name: String,
    /// What the sweep shows (free text).
    #[serde(default, skip_serializing_if = "String::is_empty")]
    pub description: String,
    /// The scenario every trial starts from, relative to the sweep file.
    pub base: String,
    /// `pbvs` (the closed loop, the default) or `pose_estimation` (the estimators alone).
    #[serde(default)]
    pub experiment: SweepExperiment,
    /// Pose sources: the scenario's estimator names, and `truth` (closed loop only).
    pub estimators: Vec<String>,
    /// Control laws by the scenario format's names (closed loop; default: the base's).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub laws: Option<Vec<String>>,
    /// Gaussian pixel noise levels σ (px; default: the base's `noise.sigma`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub noise_px: Option<Vec<f64>>,
    /// Outlier fractions (0 to 1; default: the base's `noise.outlier_fraction`). Outliers
    /// are displaced by the base's `noise.outlier_offset_px`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub outlier_fraction: Option<Vec<f64>>,
    /// The random starts of the closed loop, the same for every cell of the grid.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub starts: Option<StartsSpec>,
    /// The random poses of the pose-estimation sweep, the same for every cell.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub poses: Option<PosesSpec>,
    /// The step limit of every closed-loop trial (default: the base's `pbvs.max_steps`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_steps: Option<usize>,
    /// The seed every trial's seed comes from (default: the base's `seed`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub seed: Option<u64>,
}

/// What a sweep repeats.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SweepExperiment {
    /// The closed PBVS loop from random starts.
    #[default]
    Pbvs,
    /// The estimators alone on single frames of random poses.
    PoseEstimation,
}

impl SweepExperiment {
    /// The name in the file.
    pub fn as_str(self) -> &'static str {
        match self {
            SweepExperiment::Pbvs => "pbvs",
            SweepExperiment::PoseEstimation => "pose_estimation",
        }
    }
}

/// Random starts: `count` configurations within ±`random_spread_deg` per joint of the
/// desired one, within the joint limits, with the whole target in view (20 px from the
/// border), as a scenario's `"start": {"random_spread_deg": …}` draws one.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StartsSpec {
    /// The spread per joint (degrees; default: the base's `pbvs.start.random_spread_deg`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub random_spread_deg: Option<f64>,
    /// How many starts (trials per cell).
    pub count: usize,
}

/// Random poses of the target in the camera frame, `count` per cell: the target's centre
/// at `distance_m` from the camera, `off_axis_deg` from the optical axis towards +x
/// (image right), turned from facing the camera by a rotation about a uniformly random
/// axis by an angle uniform in [0, `rotation_spread_deg`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PosesSpec {
    /// How many poses (trials per cell).
    pub count: usize,
    /// Distances of the target's centre from the camera (m): a grid axis.
    pub distance_m: Vec<f64>,
    /// Angles of the target's centre from the optical axis (degrees): a grid axis.
    #[serde(default = "default_off_axis")]
    pub off_axis_deg: Vec<f64>,
    /// The largest rotation away from facing the camera (degrees).
    #[serde(default)]
    pub rotation_spread_deg: f64,
}

fn default_off_axis() -> Vec<f64> {
    vec![0.0]
}

impl SweepSpec {
    /// Parse a sweep file's text; `file` names it in errors. Only the format is checked
    /// here; [`super::Sweep::from_spec`] checks the rest against the base scenario.
    pub fn from_json(text: &str, file: &str) -> Result<SweepSpec, ScenarioError> {
        let de = &mut serde_json::Deserializer::from_str(text);
        serde_path_to_error::deserialize(de).map_err(|e| {
            let path = e.path().to_string();
            let message = suggest_known_name(&e.into_inner().to_string());
            ScenarioError {
                file: file.to_string(),
                field: if path == "." || path == "?" || path.is_empty() {
                    "(top level)".into()
                } else {
                    path
                },
                message,
            }
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_issue_example_parses_and_unknown_fields_are_named() {
        let s = SweepSpec::from_json(
            r#"{ "name": "paper_sweep", "base": "paper_pbvs_epnp.json",
               "estimators": ["truth", "posit", "epnp", "epnp-gn", "ekf"], "laws": ["paper"],
               "noise_px": [0, 0.5, 1, 2], "outlier_fraction": [0, 0.1],
               "starts": { "random_spread_deg": 30, "count": 100 }, "max_steps": 300, "seed": 1 }"#,
            "s.json",
        )
        .unwrap();
        assert_eq!(s.experiment, SweepExperiment::Pbvs);
        assert_eq!(s.noise_px.as_deref(), Some(&[0.0, 0.5, 1.0, 2.0][..]));
        let e = SweepSpec::from_json(
            r#"{"name": "x", "base": "b.json", "estimators": [], "starts": {"count": 3, "spread": 2}}"#,
            "s.json",
        )
        .unwrap_err();
        assert_eq!(e.field, "starts.spread", "{e}");
        assert!(
            e.message.contains("did you mean `random_spread_deg`") || e.message.contains("expected one of"),
            "{e}"
        );
        let e = SweepSpec::from_json(
            r#"{"name": "x", "base": "b.json", "estimators": [], "experiment": "pose-estimation"}"#,
            "s.json",
        )
        .unwrap_err();
        assert_eq!(e.field, "experiment", "{e}");
        assert!(e.message.contains("did you mean `pose_estimation`"), "{e}");
    }
}
