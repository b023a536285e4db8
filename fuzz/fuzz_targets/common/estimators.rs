//! Shared by the fuzz target and tests/fuzz_regressions.rs (which replays the crashes).
//! Every estimator, with arbitrary parameters (RANSAC's threshold, confidence, iteration
//! limit, seed, local optimisation and final estimator; the refinement after each method
//! and its limits), on arbitrary correspondences and an arbitrary camera: the result is
//! an error, or a finite pose with a finite reprojection error and every point in front
//! of the camera (and a finite second pose, and one inlier flag per point) — never a
//! panic, never a NaN.
//!
//! Half the inputs are raw numbers (anything, NaN and infinities included); the other
//! half are the projections of arbitrary points through an arbitrary pose, then
//! perturbed, which reaches the estimators' numerical code far more often.

use arbitrary::{Arbitrary, Unstructured};
use nalgebra::{Point2, Point3};
use vservo::camera::Intrinsics;
use vservo::estimate::{make_estimator, EstimatorParams, Method, RansacFinal, Refine};
use vservo::geometry::{pose_from_vector, pose_is_finite, PoseVector};

/// The estimators' parameters, squashed into their valid ranges.
#[derive(Debug, Arbitrary)]
pub struct Params {
    threshold: f64,
    confidence: f64,
    iterations: u8,
    seed: u64,
    local_optimisation: bool,
    final_estimator: u8,
    /// bit i: refine the i-th of posit, epnp, sqpnp, ippe, ransac
    refine: u8,
    lm_iterations: u8,
    lm_tolerance: f64,
}

impl Params {
    fn estimator_params(&self) -> EstimatorParams {
        let mut p = EstimatorParams::default();
        p.ransac.threshold_px = squash(self.threshold, 0.01, 100.0);
        p.ransac.confidence = squash(self.confidence, 0.01, 0.9999);
        p.ransac.max_iterations = 1 + self.iterations as usize;
        p.ransac.seed = self.seed;
        p.ransac.local_optimisation = self.local_optimisation;
        p.ransac.final_estimator = match self.final_estimator % 5 {
            0 => RansacFinal::Sqpnp,
            1 => RansacFinal::Epnp,
            2 => RansacFinal::Posit,
            3 => RansacFinal::Ippe,
            _ => RansacFinal::None,
        };
        let refine = |bit: u8| {
            if self.refine & (1 << bit) != 0 {
                Refine::Lm
            } else {
                Refine::None
            }
        };
        p.posit.refine = refine(0);
        p.epnp.refine = refine(1);
        p.sqpnp.refine = refine(2);
        p.ippe.refine = refine(3);
        p.ransac.refine = refine(4);
        p.lm.max_iterations = (self.lm_iterations % 50) as usize;
        p.lm.tolerance = squash(self.lm_tolerance, 1e-14, 1e-2);
        // anything the squashing could not make valid (NaN in, NaN out): the defaults
        if p.validate().is_ok() {
            p
        } else {
            EstimatorParams::default()
        }
    }
}

#[derive(Debug, Arbitrary)]
pub enum Input {
    Raw {
        params: Params,
        camera: [f64; 4],
        object: Vec<[f64; 3]>,
        image: Vec<[f64; 2]>,
    },
    Projected {
        params: Params,
        /// fx, fy (scaled into 1…1e5 px when finite), cx, cy
        camera: [f64; 4],
        /// X, Y, Z, roll, pitch, yaw
        pose: [f64; 6],
        object: Vec<[f64; 3]>,
        /// per-point pixel perturbation, small integers
        noise: Vec<(i8, i8)>,
        /// drop some points
        keep: u64,
    },
}

fn points3(v: &[[f64; 3]]) -> Vec<Point3<f64>> {
    v.iter().take(64).map(|p| Point3::new(p[0], p[1], p[2])).collect()
}

fn check(k: &Intrinsics, object: &[Point3<f64>], image: &[Point2<f64>], params: &EstimatorParams) {
    for m in Method::ALL {
        let mut est = make_estimator(m, params, 0.04);
        // the EKF: initialise, then two updates on the same frame
        let calls = if m == Method::Ekf { 3 } else { 1 };
        for _ in 0..calls {
            if let Ok(e) = est.estimate(k, object, image) {
                assert!(pose_is_finite(&e.camera_from_target), "{m}: non-finite pose");
                assert!(
                    e.reprojection_rms_px.is_none_or(f64::is_finite),
                    "{m}: non-finite RMS {:?}",
                    e.reprojection_rms_px
                );
                for p in object {
                    assert!((e.camera_from_target * p).z > 0.0, "{m}: a point behind the camera");
                }
                if let Some(alt) = e.alternative {
                    assert!(pose_is_finite(&alt.camera_from_target), "{m}: non-finite second pose");
                    assert!(alt.reprojection_rms_px.is_finite(), "{m}: non-finite second RMS");
                }
                if let Some(flags) = est.inliers() {
                    assert_eq!(flags.len(), object.len(), "{m}: one inlier flag per point");
                }
            }
        }
    }
}

fn squash(x: f64, lo: f64, hi: f64) -> f64 {
    if x.is_finite() {
        lo + (hi - lo) * (0.5 + 0.5 * (x / (1.0 + x.abs())))
    } else {
        x
    }
}

/// Decode `data` as an input and check every estimator on it; panics on a violation.
pub fn run(data: &[u8]) {
    let Ok(input) = Input::arbitrary(&mut Unstructured::new(data)) else {
        return;
    };
    match input {
        Input::Raw {
            params,
            camera,
            object,
            image,
        } => {
            let params = params.estimator_params();
            let k = Intrinsics {
                fx: camera[0],
                fy: camera[1],
                cx: camera[2],
                cy: camera[3],
            };
            let object = points3(&object);
            let image: Vec<Point2<f64>> = image.iter().take(64).map(|p| Point2::new(p[0], p[1])).collect();
            check(&k, &object, &image, &params);
            // equal lengths reach past the input checks
            let n = object.len().min(image.len());
            check(&k, &object[..n], &image[..n], &params);
        }
        Input::Projected {
            params,
            camera,
            pose,
            object,
            noise,
            keep,
        } => {
            let k = Intrinsics {
                fx: squash(camera[0], 1.0, 1e5),
                fy: squash(camera[1], 1.0, 1e5),
                cx: squash(camera[2], -1e4, 1e4),
                cy: squash(camera[3], -1e4, 1e4),
            };
            let w = PoseVector::from_fn(|i, _| {
                if i < 2 {
                    squash(pose[i], -10.0, 10.0)
                } else if i == 2 {
                    squash(pose[i], -1.0, 100.0)
                } else {
                    squash(pose[i], -4.0, 4.0)
                }
            });
            let truth = pose_from_vector(&w);
            let object: Vec<Point3<f64>> = points3(&object)
                .into_iter()
                .map(|p| Point3::from(p.coords.map(|x| squash(x, -2.0, 2.0))))
                .enumerate()
                .filter(|(i, _)| keep == 0 || (keep >> (i % 64)) & 1 == 1)
                .map(|(_, p)| p)
                .collect();
            let image: Vec<Point2<f64>> = object
                .iter()
                .enumerate()
                .map(|(i, p)| {
                    let px = k.project(&(truth * p));
                    let (du, dv) = noise.get(i).copied().unwrap_or((0, 0));
                    Point2::new(px.x + du as f64 * 0.25, px.y + dv as f64 * 0.25)
                })
                .collect();
            check(&k, &object, &image, &params.estimator_params());
        }
    }
}
