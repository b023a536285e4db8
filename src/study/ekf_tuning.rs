//! Claim 2: "pose estimation using Kalman filter shows better results and its accuracy
//! [is] affected with the values of r and q".
//!
//! The paper's EKF (eq. 15–23, `src/estimate/ekf.rs`, `R = r·I` px², `Q = q·I` on all 12
//! states) runs along the paper's path over a grid of r and q, at several pixel noise
//! levels and path speeds (the path with every period divided by the speed). Every cell
//! sees the same frames: [`EkfStudyConfig::runs`] runs of the path per noise level and
//! speed, each with its own noise. After a warm-up (the filter starts from EPnP with zero
//! rates) each cell gets its RMS translation and rotation errors and its lag behind the
//! path ([`super::measures::best_lag`], the delay that best aligns the estimates with
//! the true path, over all runs). The single-frame estimators on the same frames and the
//! single-frame Cramér–Rao bound along the path are the references.

use super::estimators::SingleFrame;
use super::measures::{best_lag, Lag};
use super::{faster_path, path_frames, stream_seed, PathFrame, Stream};
use crate::crlb::visible_pose_bound;
use crate::estimate::{Ekf, EkfParams, Method, PoseEstimator};
use crate::geometry::{pose_distance, vector_from_pose};
use crate::scenario::{Scenario, SinusoidPath};
use rayon::prelude::*;
use serde::Serialize;

/// The single-frame estimators the EKF is compared with.
pub const REFERENCES: [SingleFrame; 4] = [
    SingleFrame {
        name: "posit",
        method: Method::Posit,
        first_iteration_only: false,
    },
    SingleFrame {
        name: "epnp",
        method: Method::Epnp,
        first_iteration_only: false,
    },
    SingleFrame {
        name: "epnp-gn",
        method: Method::EpnpGn,
        first_iteration_only: false,
    },
    SingleFrame {
        name: "sqpnp",
        method: Method::Sqpnp,
        first_iteration_only: false,
    },
];

/// The sizes of claim 2's study.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EkfStudyConfig {
    /// Measurement variances r (px²).
    pub r: Vec<f64>,
    /// Process variances q (on every state, per frame).
    pub q: Vec<f64>,
    /// Pixel noise levels (px).
    pub noise_px: Vec<f64>,
    /// Path speeds (1: the paper's path).
    pub speeds: Vec<f64>,
    /// Runs of the path per noise level and speed.
    pub runs: usize,
    /// Frames left out at the start of each run (s): the filter's start-up.
    pub warm_up_s: f64,
    /// The largest lag searched (s).
    pub max_lag_s: f64,
}

impl EkfStudyConfig {
    /// `vservo verdict`'s sizes: r = 1 … 10⁵ px², q = 10⁻⁴ … 1, by decades.
    pub fn standard() -> Self {
        EkfStudyConfig {
            r: vec![1.0, 10.0, 100.0, 1e3, 1e4, 1e5],
            q: vec![1e-4, 1e-3, 1e-2, 1e-1, 1.0],
            noise_px: vec![0.5, 1.0, 2.0],
            speeds: vec![1.0, 2.0],
            runs: 8,
            warm_up_s: 1.0,
            max_lag_s: 1.0,
        }
    }

    /// The grid's corners and the paper's cell, one run (tests).
    pub fn smoke() -> Self {
        EkfStudyConfig {
            r: vec![1.0, 1e3, 1e5],
            q: vec![1e-4, 1e-2, 1.0],
            noise_px: vec![0.5, 2.0],
            speeds: vec![1.0, 2.0],
            runs: 1,
            warm_up_s: 1.0,
            max_lag_s: 1.0,
        }
    }
}

/// The errors of one estimator along the path after the warm-up.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TrackErrors {
    /// Frames with an estimate (after the warm-up).
    pub estimates: u64,
    /// Frames without one.
    pub failures: u64,
    /// RMS translation error (mm).
    pub rms_translation_mm: f64,
    /// RMS rotation angle (degrees).
    pub rms_rotation_deg: f64,
    /// The lag of X, Y, Z behind the path.
    pub lag_translation: Option<Lag>,
    /// The lag of roll, pitch, yaw.
    pub lag_rotation: Option<Lag>,
}

/// One cell of the EKF's grid.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EkfCell {
    /// r (px²).
    pub r: f64,
    /// q.
    pub q: f64,
    /// Pixel noise σ (px).
    pub noise_px: f64,
    /// Path speed.
    pub speed: f64,
    /// What it measured.
    #[serde(flatten)]
    pub errors: TrackErrors,
}

/// A single-frame estimator on the same frames.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ReferenceRow {
    /// The estimator.
    pub estimator: String,
    /// Pixel noise σ (px).
    pub noise_px: f64,
    /// Path speed.
    pub speed: f64,
    /// What it measured.
    #[serde(flatten)]
    pub errors: TrackErrors,
}

/// The single-frame bound along the path after the warm-up: `√(mean per-frame variance)`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TrackBound {
    /// Pixel noise σ (px).
    pub noise_px: f64,
    /// Path speed.
    pub speed: f64,
    /// Translation (mm).
    pub translation_mm: f64,
    /// Rotation angle (degrees).
    pub rotation_deg: f64,
}

/// What claim 2's study measured.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EkfStudy {
    /// The EKF's other parameters (initial uncertainty, initialiser), as in the scenario.
    pub ekf_params: EkfParams,
    /// Frames per run.
    pub frames: usize,
    /// Frames per run left out as the warm-up.
    pub warm_up_frames: usize,
    /// Every cell: condition-major (noise, then speed), then r, then q.
    pub cells: Vec<EkfCell>,
    /// The single-frame estimators per condition.
    pub references: Vec<ReferenceRow>,
    /// The bound per condition.
    pub bounds: Vec<TrackBound>,
}

impl EkfStudy {
    /// The cell at (r, q, noise, speed).
    pub fn cell(&self, r: f64, q: f64, noise_px: f64, speed: f64) -> Option<&EkfCell> {
        self.cells
            .iter()
            .find(|c| c.r == r && c.q == q && c.noise_px == noise_px && c.speed == speed)
    }

    /// The reference `estimator` at (noise, speed).
    pub fn reference(&self, estimator: &str, noise_px: f64, speed: f64) -> Option<&ReferenceRow> {
        self.references
            .iter()
            .find(|c| c.estimator == estimator && c.noise_px == noise_px && c.speed == speed)
    }

    /// The bound at (noise, speed).
    pub fn bound(&self, noise_px: f64, speed: f64) -> Option<&TrackBound> {
        self.bounds.iter().find(|c| c.noise_px == noise_px && c.speed == speed)
    }
}

/// The estimates of one estimator over runs of the path, after the warm-up, folded into
/// errors and lags against `path`.
struct Track<'a> {
    path: &'a SinusoidPath,
    times: Vec<f64>,
    translations: Vec<[f64; 3]>,
    angles: Vec<[f64; 3]>,
    sum_sq: (f64, f64),
    failures: u64,
}

impl<'a> Track<'a> {
    fn new(path: &'a SinusoidPath) -> Self {
        Track {
            path,
            times: Vec::new(),
            translations: Vec::new(),
            angles: Vec::new(),
            sum_sq: (0.0, 0.0),
            failures: 0,
        }
    }

    /// Run `estimator` (fresh) over a run's frames, keeping those after `warm_up`.
    fn add_run(
        &mut self,
        estimator: &mut dyn PoseEstimator,
        scenario: &Scenario,
        frames: &[PathFrame],
        warm_up: usize,
    ) {
        let target = scenario.target().points3();
        let k = scenario.camera.intrinsics();
        let mut object = Vec::with_capacity(target.len());
        for (i, f) in frames.iter().enumerate() {
            object.clear();
            object.extend(f.observation.ids.iter().map(|&id| target[id]));
            let outcome = estimator.estimate(&k, &object, &f.observation.pixels);
            if i < warm_up {
                continue;
            }
            match outcome {
                Ok(est) => {
                    let (dt, dr) = pose_distance(&est.camera_from_target, &f.camera_from_target);
                    self.sum_sq.0 += (dt * 1e3).powi(2);
                    self.sum_sq.1 += dr.to_degrees().powi(2);
                    let w = vector_from_pose(&est.camera_from_target);
                    self.times.push(f.time);
                    self.translations.push([w[0], w[1], w[2]]);
                    self.angles.push([w[3], w[4], w[5]]);
                }
                Err(_) => self.failures += 1,
            }
        }
    }

    fn finish(&self, max_lag_s: f64, period: f64) -> TrackErrors {
        let n = self.times.len();
        let path = self.path;
        let lag_translation = best_lag(
            &self.times,
            &self.translations,
            |t| std::array::from_fn(|i| path_component(path, i, t)),
            max_lag_s,
            period,
        );
        let lag_rotation = best_lag(
            &self.times,
            &self.angles,
            |t| std::array::from_fn(|i| path_component(path, 3 + i, t)),
            max_lag_s,
            period,
        );
        let nf = n.max(1) as f64;
        TrackErrors {
            estimates: n as u64,
            failures: self.failures,
            rms_translation_mm: (self.sum_sq.0 / nf).sqrt(),
            rms_rotation_deg: (self.sum_sq.1 / nf).sqrt(),
            lag_translation,
            lag_rotation,
        }
    }
}

/// Component `i` of the path's pose vector at time `t` (m, rad): the one sinusoid of
/// [`SinusoidPath::pose_vector`] (the lag search evaluates it often).
fn path_component(path: &SinusoidPath, i: usize, t: f64) -> f64 {
    let (mean, amplitude) = if i < 3 {
        (path.mean_xyz[i], path.amplitude_xyz[i])
    } else {
        (
            path.mean_rpy_deg[i - 3].to_radians(),
            path.amplitude_rpy_deg[i - 3].to_radians(),
        )
    };
    let phase = std::f64::consts::TAU * t / path.period_s[i] + path.phase_deg[i].to_radians();
    mean + amplitude * phase.sin()
}

/// Run claim 2's study on `scenario`'s camera, cube, path and EKF parameters.
pub fn run(config: &EkfStudyConfig, seed: u64, scenario: &Scenario) -> Result<EkfStudy, String> {
    let spec = scenario
        .pose_estimation
        .as_ref()
        .ok_or_else(|| format!("{}: expected a `pose_estimation` section", scenario.name))?;
    let frame_count = scenario.pose_estimation_steps();
    let warm_up = (config.warm_up_s / scenario.period).round() as usize;
    if warm_up >= frame_count {
        return Err(format!(
            "the warm-up of {} s leaves no frame of the {frame_count}-frame path",
            config.warm_up_s
        ));
    }
    let runs = config.runs.max(1);
    // the conditions, noise-major, and their paths and frames
    let conditions: Vec<(f64, f64)> = config
        .noise_px
        .iter()
        .flat_map(|&n| config.speeds.iter().map(move |&s| (n, s)))
        .collect();
    let paths: Vec<SinusoidPath> = conditions.iter().map(|&(_, s)| faster_path(&spec.path, s)).collect();
    let frames: Vec<Vec<Vec<PathFrame>>> = conditions
        .par_iter()
        .enumerate()
        .map(|(c, &(sigma, _))| {
            (0..runs)
                .map(|r| {
                    path_frames(
                        scenario,
                        &paths[c],
                        frame_count,
                        sigma,
                        stream_seed(seed, Stream::EkfFrames, (c * runs + r) as u64),
                    )
                })
                .collect()
        })
        .collect();
    let base = scenario.estimator_params.ekf;
    let jobs: Vec<(usize, f64, f64)> = (0..conditions.len())
        .flat_map(|c| {
            config
                .r
                .iter()
                .flat_map(move |&r| config.q.iter().map(move |&q| (c, r, q)))
        })
        .collect();
    let cells: Vec<EkfCell> = jobs
        .par_iter()
        .map(|&(c, r, q)| {
            let mut track = Track::new(&paths[c]);
            for run in &frames[c] {
                let mut ekf = Ekf::new(EkfParams { r, q, ..base }, scenario.period);
                track.add_run(&mut ekf, scenario, run, warm_up);
            }
            EkfCell {
                r,
                q,
                noise_px: conditions[c].0,
                speed: conditions[c].1,
                errors: track.finish(config.max_lag_s, scenario.period),
            }
        })
        .collect();
    let reference_jobs: Vec<(usize, SingleFrame)> = (0..conditions.len())
        .flat_map(|c| REFERENCES.iter().map(move |&e| (c, e)))
        .collect();
    let references: Vec<ReferenceRow> = reference_jobs
        .par_iter()
        .map(|&(c, e)| {
            let mut track = Track::new(&paths[c]);
            for run in &frames[c] {
                let mut estimator = e.make(scenario);
                track.add_run(estimator.as_mut(), scenario, run, warm_up);
            }
            ReferenceRow {
                estimator: e.name.to_string(),
                noise_px: conditions[c].0,
                speed: conditions[c].1,
                errors: track.finish(config.max_lag_s, scenario.period),
            }
        })
        .collect();
    let target = scenario.target().points3();
    let bounds = conditions
        .iter()
        .enumerate()
        .map(|(c, &(sigma, speed))| {
            let (mut t, mut r, mut n) = (0.0, 0.0, 0u64);
            // the true poses are those of every run; the first run's suffice
            for f in frames[c][0].iter().skip(warm_up) {
                if let Ok(b) = visible_pose_bound(&scenario.camera, &f.camera_from_target, &target, sigma) {
                    t += (b.translation_rms_m * 1e3).powi(2);
                    r += b.rotation_rms_rad.to_degrees().powi(2);
                    n += 1;
                }
            }
            let n = n.max(1) as f64;
            TrackBound {
                noise_px: sigma,
                speed,
                translation_mm: (t / n).sqrt(),
                rotation_deg: (r / n).sqrt(),
            }
        })
        .collect();
    Ok(EkfStudy {
        ekf_params: base,
        frames: frame_count,
        warm_up_frames: warm_up,
        cells,
        references,
        bounds,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_path_component_is_that_of_the_pose_vector() {
        let s = Scenario::from_json(include_str!("../../scenarios/paper_pose_estimation.json"), "p.json").unwrap();
        let path = faster_path(&s.pose_estimation.unwrap().path, 2.0);
        for k in 0..50 {
            let t = k as f64 * 0.17;
            let w = path.pose_vector(t);
            for i in 0..6 {
                assert!((path_component(&path, i, t) - w[i]).abs() < 1e-15, "{i} at {t}");
            }
        }
    }
}
