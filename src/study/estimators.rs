//! Claim 1: "POSIT works perfectly in the estimation of the orientation parameters but it
//! poorly estimates the translation parameters because it is based on the SOP model".
//!
//! Two explanations are separated. If the scaled-orthographic (SOP) approximation were to
//! blame, POSIT iterated to convergence would be as good as a perspective method and only
//! its first iteration (POS, the SOP model alone; DeMenthon & Davis 1995) would be poor. If
//! the reference point were to blame, taking the image centroid for the image of the
//! cube's centre (`posit-centroid`) would bias X and Y and leave the rotation alone. So
//! the estimators compared are POSIT and POS, each with an observed corner and with the
//! centroid as reference, against EPnP, EPnP+GN and SQPnP and the Cramér–Rao bound
//! ([`crate::crlb`]), per component of the pose vector:
//!
//! - on the paper's path (`paper_pose_estimation.json`), run [`EstimatorStudyConfig::path_runs`]
//!   times with fresh noise, noise-free and at 1 px;
//! - over a pose-estimation sweep ([`crate::sim::sweep`]) of distance and off-axis angle,
//!   with the bound per component over the same random poses, which also says where the
//!   centroid reading's bias (noise-free) exceeds the noise (the bound at 1 px).

use super::measures::component_variances;
use super::{path_frames, stream_seed, ComponentSums, Stream};
use crate::crlb::visible_pose_bound;
use crate::estimate::{make_estimator, EstimatorParams, Method, PoseEstimator};
use crate::geometry::{pose_distance, pose_vector_error, vector_from_pose};
use crate::scenario::Scenario;
use crate::sim::metrics::report_scale;
use crate::sim::sweep::{self, pose, CellSummary, PosesSpec, Sweep, SweepExperiment, SweepGrid, SweepSpec};
use rayon::prelude::*;
use serde::Serialize;
use std::path::Path;

/// A single-frame estimator of the study.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct SingleFrame {
    /// Its name in the tables.
    pub name: &'static str,
    /// The method.
    pub method: Method,
    /// POSIT stopped after its first iteration: the pose of the SOP model alone (POS).
    pub first_iteration_only: bool,
}

/// The estimators of claim 1, in table order.
pub const SINGLE_FRAME: [SingleFrame; 7] = [
    SingleFrame {
        name: "posit",
        method: Method::Posit,
        first_iteration_only: false,
    },
    SingleFrame {
        name: "posit-centroid",
        method: Method::PositCentroid,
        first_iteration_only: false,
    },
    SingleFrame {
        name: "pos",
        method: Method::Posit,
        first_iteration_only: true,
    },
    SingleFrame {
        name: "pos-centroid",
        method: Method::PositCentroid,
        first_iteration_only: true,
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

/// The estimator parameters of a variant: POS stops POSIT after one iteration (any
/// change of the εi is below the tolerance).
pub fn variant_params(base: &EstimatorParams, first_iteration_only: bool) -> EstimatorParams {
    let mut p = *base;
    if first_iteration_only {
        p.posit.tolerance = f64::MAX;
        p.posit.max_iterations = 1;
    }
    p
}

impl SingleFrame {
    /// The estimator, with the scenario's parameters.
    pub fn make(&self, scenario: &Scenario) -> Box<dyn PoseEstimator> {
        make_estimator(
            self.method,
            &variant_params(&scenario.estimator_params, self.first_iteration_only),
            scenario.period,
        )
    }
}

/// The sizes of claim 1's study.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EstimatorStudyConfig {
    /// Runs of the paper's path, each with fresh noise.
    pub path_runs: usize,
    /// Pixel noise levels (px).
    pub noise_px: Vec<f64>,
    /// Random poses per cell of the sweep.
    pub poses: usize,
    /// Distances of the cube's centre (m).
    pub distance_m: Vec<f64>,
    /// Off-axis angles of the cube's centre (degrees, towards image right).
    pub off_axis_deg: Vec<f64>,
    /// The largest turn of the cube from facing the camera (degrees).
    pub rotation_spread_deg: f64,
}

impl EstimatorStudyConfig {
    /// `vservo verdict`'s sizes.
    pub fn standard() -> Self {
        EstimatorStudyConfig {
            path_runs: 20,
            noise_px: vec![0.0, 1.0],
            poses: 500,
            distance_m: vec![0.3, 0.5, 0.75, 1.0, 1.5, 2.0],
            off_axis_deg: vec![0.0, 5.0, 10.0, 15.0, 20.0, 25.0],
            rotation_spread_deg: 30.0,
        }
    }

    /// The grid's corners, a few trials each (tests).
    pub fn smoke() -> Self {
        EstimatorStudyConfig {
            path_runs: 1,
            noise_px: vec![0.0, 1.0],
            poses: 8,
            distance_m: vec![0.3, 2.0],
            off_axis_deg: vec![0.0, 25.0],
            rotation_spread_deg: 30.0,
        }
    }
}

/// The errors of one estimator at one noise level, per component of the pose vector
/// (X, Y, Z in mm; roll, pitch, yaw in degrees; estimate − truth).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ErrorRow {
    /// The estimator.
    pub estimator: String,
    /// Pixel noise σ (px).
    pub noise_px: f64,
    /// Frames with an estimate.
    pub estimates: u64,
    /// Frames where it failed.
    pub failures: u64,
    /// RMS error per component.
    pub rms: [f64; 6],
    /// Mean error per component: the bias.
    pub bias: [f64; 6],
    /// The standard error of the bias.
    pub bias_standard_error: [f64; 6],
    /// RMS distance of the estimated origin from the true one (mm).
    pub rms_translation_mm: f64,
    /// RMS rotation angle (degrees).
    pub rms_rotation_deg: f64,
}

/// The Cramér–Rao bound over the same frames: `√(mean of the per-frame variances)`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct BoundRow {
    /// Pixel noise σ (px).
    pub noise_px: f64,
    /// Per component (mm, degrees).
    pub rms: [f64; 6],
    /// Translation (mm).
    pub translation_mm: f64,
    /// Rotation angle (degrees).
    pub rotation_deg: f64,
}

/// Claim 1 on the paper's path.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PathStudy {
    /// Frames per run of the path.
    pub frames: usize,
    /// Runs per noise level.
    pub runs: usize,
    /// One row per noise level and estimator, noise-major.
    pub rows: Vec<ErrorRow>,
    /// The bound per noise level.
    pub bounds: Vec<BoundRow>,
}

impl PathStudy {
    /// The row of `estimator` at `noise_px`.
    pub fn row(&self, estimator: &str, noise_px: f64) -> Option<&ErrorRow> {
        self.rows
            .iter()
            .find(|r| r.estimator == estimator && r.noise_px == noise_px)
    }

    /// The bound at `noise_px`.
    pub fn bound(&self, noise_px: f64) -> Option<&BoundRow> {
        self.bounds.iter().find(|b| b.noise_px == noise_px)
    }
}

/// One cell of the sweep for one estimator.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SweepRow {
    /// The estimator.
    pub estimator: String,
    /// Pixel noise σ (px).
    pub noise_px: f64,
    /// Distance (m).
    pub distance_m: f64,
    /// Off-axis angle (degrees).
    pub off_axis_deg: f64,
    /// Trials without an estimate.
    pub failures: u64,
    /// RMS error per component (mm, degrees).
    pub rms: Option<[f64; 6]>,
    /// Mean error per component.
    pub bias: Option<[f64; 6]>,
    /// RMS translation error (mm).
    pub rms_translation_mm: Option<f64>,
    /// RMS rotation error (degrees).
    pub rms_rotation_deg: Option<f64>,
    /// RMS translation error ÷ the bound over the same trials (none without noise).
    pub translation_ratio: Option<f64>,
    /// RMS rotation error ÷ the bound.
    pub rotation_ratio: Option<f64>,
}

/// The bound at 1 px over the random poses of one sweep cell.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SweepBound {
    /// Distance (m).
    pub distance_m: f64,
    /// Off-axis angle (degrees).
    pub off_axis_deg: f64,
    /// Per component at σ = 1 px (mm, degrees); it scales with σ.
    pub rms_1px: [f64; 6],
    /// Translation at 1 px (mm).
    pub translation_mm_1px: f64,
    /// Rotation at 1 px (degrees).
    pub rotation_deg_1px: f64,
}

/// Claim 1 over the sweep of distance and off-axis angle.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SweepStudy {
    /// Random poses per cell.
    pub poses: usize,
    /// Every estimator's cells.
    pub rows: Vec<SweepRow>,
    /// The bound per cell.
    pub bounds: Vec<SweepBound>,
}

impl SweepStudy {
    /// The cell of `estimator` at `noise_px`, `distance_m`, `off_axis_deg`.
    pub fn row(&self, estimator: &str, noise_px: f64, distance_m: f64, off_axis_deg: f64) -> Option<&SweepRow> {
        self.rows.iter().find(|r| {
            r.estimator == estimator
                && r.noise_px == noise_px
                && r.distance_m == distance_m
                && r.off_axis_deg == off_axis_deg
        })
    }

    /// The bound of a cell.
    pub fn bound(&self, distance_m: f64, off_axis_deg: f64) -> Option<&SweepBound> {
        self.bounds
            .iter()
            .find(|b| b.distance_m == distance_m && b.off_axis_deg == off_axis_deg)
    }
}

/// What claim 1's study measured.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EstimatorStudy {
    /// The estimators, in table order.
    pub estimators: Vec<SingleFrame>,
    /// On the paper's path.
    pub path: PathStudy,
    /// Over distance and off-axis angle.
    pub sweep: SweepStudy,
}

/// Run claim 1's study on `scenario`'s camera, cube and path (the sweep's base is
/// [`super::PATH_SCENARIO`] in `scenarios_dir`).
pub fn run(
    config: &EstimatorStudyConfig,
    seed: u64,
    scenario: &Scenario,
    scenarios_dir: &Path,
) -> Result<EstimatorStudy, String> {
    let estimators: Vec<SingleFrame> = SINGLE_FRAME.to_vec();
    let path = path_study(config, seed, scenario, &estimators)?;
    let sweep = sweep_study(config, seed, scenarios_dir, &estimators)?;
    Ok(EstimatorStudy {
        estimators,
        path,
        sweep,
    })
}

/// Sums over one run of the path: per estimator the component errors, squared distances
/// and angles, failures; and the bound's per-frame variances at 1 px.
#[derive(Debug, Clone, Default)]
struct PathSums {
    errors: Vec<(ComponentSums, f64, f64, u64)>,
    bound: [f64; 6],
    bound_translation: f64,
    bound_rotation: f64,
    frames: u64,
}

fn path_study(
    config: &EstimatorStudyConfig,
    seed: u64,
    scenario: &Scenario,
    estimators: &[SingleFrame],
) -> Result<PathStudy, String> {
    let spec = scenario
        .pose_estimation
        .as_ref()
        .ok_or_else(|| format!("{}: expected a `pose_estimation` section", scenario.name))?;
    let frame_count = scenario.pose_estimation_steps();
    let target = scenario.target().points3();
    let k = scenario.camera.intrinsics();
    let runs = config.path_runs.max(1);
    let jobs: Vec<(usize, usize)> = (0..config.noise_px.len())
        .flat_map(|n| (0..runs).map(move |r| (n, r)))
        .collect();
    let sums: Vec<PathSums> = jobs
        .par_iter()
        .map(|&(n, r)| {
            let sigma = config.noise_px[n];
            let frames = path_frames(
                scenario,
                &spec.path,
                frame_count,
                sigma,
                stream_seed(seed, Stream::PathFrames, (n * runs + r) as u64),
            );
            let mut out = PathSums {
                errors: vec![(ComponentSums::default(), 0.0, 0.0, 0); estimators.len()],
                ..Default::default()
            };
            let mut made: Vec<Box<dyn PoseEstimator>> = estimators.iter().map(|e| e.make(scenario)).collect();
            let mut object = Vec::with_capacity(target.len());
            for f in &frames {
                if let Ok(b) = visible_pose_bound(&scenario.camera, &f.camera_from_target, &target, 1.0) {
                    if let Some(v) = component_variances(&b, &f.camera_from_target) {
                        for (i, (sum, var)) in out.bound.iter_mut().zip(v).enumerate() {
                            *sum += var * report_scale(i).powi(2);
                        }
                        out.bound_translation += b.translation_rms_m.powi(2) * 1e6;
                        out.bound_rotation += b.rotation_rms_rad.to_degrees().powi(2);
                        out.frames += 1;
                    }
                }
                object.clear();
                object.extend(f.observation.ids.iter().map(|&i| target[i]));
                for (e, sums) in made.iter_mut().zip(out.errors.iter_mut()) {
                    match e.estimate(&k, &object, &f.observation.pixels) {
                        Ok(est) => {
                            let w = pose_vector_error(
                                &vector_from_pose(&est.camera_from_target),
                                &vector_from_pose(&f.camera_from_target),
                            );
                            sums.0.add(&std::array::from_fn(|i| w[i] * report_scale(i)));
                            let (dt, dr) = pose_distance(&est.camera_from_target, &f.camera_from_target);
                            sums.1 += (dt * 1e3).powi(2);
                            sums.2 += dr.to_degrees().powi(2);
                        }
                        Err(_) => sums.3 += 1,
                    }
                }
            }
            out
        })
        .collect();
    let mut rows = Vec::new();
    let mut bounds = Vec::new();
    for (n, &sigma) in config.noise_px.iter().enumerate() {
        let of_noise = &sums[n * runs..(n + 1) * runs];
        let frames_bounded: u64 = of_noise.iter().map(|s| s.frames).sum();
        let fb = frames_bounded.max(1) as f64;
        bounds.push(BoundRow {
            noise_px: sigma,
            rms: std::array::from_fn(|i| sigma * (of_noise.iter().map(|s| s.bound[i]).sum::<f64>() / fb).sqrt()),
            translation_mm: sigma * (of_noise.iter().map(|s| s.bound_translation).sum::<f64>() / fb).sqrt(),
            rotation_deg: sigma * (of_noise.iter().map(|s| s.bound_rotation).sum::<f64>() / fb).sqrt(),
        });
        for (j, e) in estimators.iter().enumerate() {
            let mut c = ComponentSums::default();
            let (mut t2, mut r2, mut failures) = (0.0, 0.0, 0);
            for s in of_noise {
                let (cs, t, r, f) = &s.errors[j];
                c.n += cs.n;
                for i in 0..6 {
                    c.sum[i] += cs.sum[i];
                    c.sum_sq[i] += cs.sum_sq[i];
                }
                t2 += t;
                r2 += r;
                failures += f;
            }
            let n_est = c.n.max(1) as f64;
            rows.push(ErrorRow {
                estimator: e.name.to_string(),
                noise_px: sigma,
                estimates: c.n,
                failures,
                rms: c.rms().unwrap_or([f64::NAN; 6]),
                bias: c.mean().unwrap_or([f64::NAN; 6]),
                bias_standard_error: c.standard_error().unwrap_or([f64::NAN; 6]),
                rms_translation_mm: (t2 / n_est).sqrt(),
                rms_rotation_deg: (r2 / n_est).sqrt(),
            });
        }
    }
    Ok(PathStudy {
        frames: frame_count,
        runs,
        rows,
        bounds,
    })
}

/// The pose-estimation sweep of `estimators` (all with or all without the first-iteration
/// stop), on the path scenario's camera and cube.
fn sweep_of(
    config: &EstimatorStudyConfig,
    seed: u64,
    scenarios_dir: &Path,
    methods: &[Method],
    first_iteration_only: bool,
) -> Result<Sweep, String> {
    let spec = SweepSpec {
        name: "verdict_estimators".into(),
        description: "claim 1 of docs/verdict.md".into(),
        base: super::PATH_SCENARIO.into(),
        experiment: SweepExperiment::PoseEstimation,
        estimators: methods.iter().map(|m| m.as_str().to_string()).collect(),
        laws: None,
        noise_px: Some(config.noise_px.clone()),
        outlier_fraction: Some(vec![0.0]),
        starts: None,
        poses: Some(PosesSpec {
            count: config.poses,
            distance_m: config.distance_m.clone(),
            off_axis_deg: config.off_axis_deg.clone(),
            rotation_spread_deg: config.rotation_spread_deg,
        }),
        max_steps: None,
        seed: Some(seed),
    };
    let mut sweep =
        Sweep::from_spec(spec, "vservo verdict (claim 1's sweep)", scenarios_dir).map_err(|e| e.to_string())?;
    sweep.base.estimator_params = variant_params(&sweep.base.estimator_params, first_iteration_only);
    Ok(sweep)
}

fn sweep_study(
    config: &EstimatorStudyConfig,
    seed: u64,
    scenarios_dir: &Path,
    estimators: &[SingleFrame],
) -> Result<SweepStudy, String> {
    let mut rows = Vec::new();
    let mut first: Option<Sweep> = None;
    for first_iteration_only in [false, true] {
        let of_kind: Vec<&SingleFrame> = estimators
            .iter()
            .filter(|e| e.first_iteration_only == first_iteration_only)
            .collect();
        if of_kind.is_empty() {
            continue;
        }
        let methods: Vec<Method> = of_kind.iter().map(|e| e.method).collect();
        let sweep = sweep_of(config, seed, scenarios_dir, &methods, first_iteration_only)?;
        let summary = sweep::run(&sweep, None, &mut |_| Ok(()), &mut |_, _| {})?;
        for cell in &summary.cells {
            let CellSummary::Pose(c) = cell else {
                return Err("internal error: claim 1's sweep is not a pose-estimation sweep".into());
            };
            let method = match c.key.source {
                crate::sim::pbvs::PoseSource::Estimator(m) => m,
                crate::sim::pbvs::PoseSource::Truth => continue,
            };
            let Some(e) = of_kind.iter().find(|e| e.method == method) else {
                continue;
            };
            rows.push(SweepRow {
                estimator: e.name.to_string(),
                noise_px: c.key.noise_px,
                distance_m: c.key.distance_m.unwrap_or(f64::NAN),
                off_axis_deg: c.key.off_axis_deg.unwrap_or(f64::NAN),
                failures: c.failures,
                rms: c.rms.map(|v| v.to_array()),
                bias: c.bias.map(|v| v.to_array()),
                rms_translation_mm: c.rms_translation_mm,
                rms_rotation_deg: c.rms_rotation_deg,
                translation_ratio: c.translation_ratio,
                rotation_ratio: c.rotation_ratio,
            });
        }
        first.get_or_insert(sweep);
    }
    // table order: the estimators' order, then the sweep's cell order
    let order = |name: &str| estimators.iter().position(|e| e.name == name).unwrap_or(usize::MAX);
    rows.sort_by_key(|r| order(&r.estimator));
    let sweep = first.ok_or("claim 1 has no estimators")?;
    let SweepGrid::PoseEstimation(grid) = &sweep.grid else {
        return Err("internal error: claim 1's sweep has no poses".into());
    };
    let target = sweep.base.target().points3();
    let cells: Vec<(f64, f64)> = grid
        .distance_m
        .iter()
        .flat_map(|&d| grid.off_axis_deg.iter().map(move |&a| (d, a)))
        .collect();
    let bounds = cells
        .par_iter()
        .map(|&(d, a)| {
            let mut v = [0.0; 6];
            let (mut t, mut r, mut n) = (0.0, 0.0, 0u64);
            for k in 0..grid.poses {
                let p = pose::random_pose(&sweep, grid, k, d, a);
                let Ok(b) = visible_pose_bound(&sweep.base.camera, &p, &target, 1.0) else {
                    continue;
                };
                let Some(c) = component_variances(&b, &p) else {
                    continue;
                };
                for i in 0..6 {
                    v[i] += c[i] * report_scale(i).powi(2);
                }
                t += b.translation_rms_m.powi(2) * 1e6;
                r += b.rotation_rms_rad.to_degrees().powi(2);
                n += 1;
            }
            let n = n.max(1) as f64;
            SweepBound {
                distance_m: d,
                off_axis_deg: a,
                rms_1px: v.map(|x| (x / n).sqrt()),
                translation_mm_1px: (t / n).sqrt(),
                rotation_deg_1px: (r / n).sqrt(),
            }
        })
        .collect();
    Ok(SweepStudy {
        poses: grid.poses,
        rows,
        bounds,
    })
}
