//! RANSAC over the P3P solver, for correspondences with outliers — M. A. Fischler &
//! R. C. Bolles, "Random Sample Consensus", Comm. ACM 24(6), 1981; with the truncated
//! quadratic score of MSAC (P. H. S. Torr & A. Zisserman, "MLESAC", CVIU 78(1), 2000)
//! and the local optimisation of LO-RANSAC (O. Chum, J. Matas & J. Kittler, "Locally
//! Optimized RANSAC", DAGM 2003).
//!
//! # The method
//!
//! - **Hypotheses.** Draw 3 distinct correspondences (a seeded ChaCha8 generator,
//!   re-seeded with [`RansacParams::seed`] on every call, so the same input always gives
//!   the same output); [`p3p`](super::p3p::p3p) gives up to four poses.
//! - **Score.** Each pose is scored over all correspondences by
//!   `Σ min(e_i², τ²)` (`e_i` the reprojection error in pixels, τ =
//!   [`RansacParams::threshold_px`]; a point behind the camera costs τ²); the inliers
//!   are the points with `e_i < τ`. Lower is better; a pose is abandoned as soon as its
//!   partial score exceeds the best.
//! - **Local optimisation.** Each new best pose is refined by Levenberg–Marquardt on its
//!   inliers ([`super::refine`]), its inliers counted again, and again while they grow
//!   (at most 4 rounds); the refined pose replaces it if it scores better.
//! - **Stopping.** After each new best, the iterations needed to draw an all-inlier
//!   sample with probability [`RansacParams::confidence`] are
//!   `log(1 − confidence) / log(1 − w³)`, `w` the inlier fraction; the loop stops there
//!   or at [`RansacParams::max_iterations`].
//! - **Final pose.** The chosen estimator ([`RansacParams::final_estimator`], SQPnP by
//!   default) on the inliers of the best pose, then (with [`RansacParams::refine`],
//!   `"lm"` by default) Levenberg–Marquardt on them; the inliers are those of the final
//!   pose. If that pose scores worse than the best hypothesis (an estimator that fails
//!   on the inliers, say), the best hypothesis is kept.
//!
//! The estimate's reprojection error is over the inliers; [`PoseEstimator::inliers`]
//! gives the flags (one per correspondence) and [`PoseEstimate::iterations`] the number
//! of samples drawn. Fewer than 4 correspondences, or no pose that explains at least 4 of
//! them, is an error.
#![allow(clippy::needless_range_loop)]

use super::p3p::p3p;
use super::refine::{refine, LmParams, Refine};
use super::{
    check_input, finish, principal_frame, Epnp, EstimateError, Ippe, PoseEstimate, PoseEstimator, Posit, PositParams,
    Sqpnp,
};
use crate::camera::Intrinsics;
use crate::geometry::Pose;
use nalgebra::{Point2, Point3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// The estimator RANSAC runs on the inliers it found.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RansacFinal {
    /// SQPnP (default).
    #[default]
    Sqpnp,
    /// EPnP.
    Epnp,
    /// POSIT (non-coplanar targets only).
    Posit,
    /// IPPE (planar targets only).
    Ippe,
    /// None: the best (locally optimised) hypothesis itself.
    None,
}

/// RANSAC's parameters (`estimator_params.ransac` in a scenario).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RansacParams {
    /// A correspondence is an inlier when its reprojection error is below this (pixels).
    pub threshold_px: f64,
    /// The probability of having drawn at least one all-inlier sample when it stops.
    pub confidence: f64,
    /// Samples at most.
    pub max_iterations: usize,
    /// The seed of the sampling (the same input and seed give the same result).
    pub seed: u64,
    /// Refine each new best hypothesis on its inliers (LO-RANSAC).
    pub local_optimisation: bool,
    /// The estimator run on the final inliers.
    pub final_estimator: RansacFinal,
    /// The refinement after it, on the inliers.
    pub refine: Refine,
}

impl Default for RansacParams {
    fn default() -> Self {
        RansacParams {
            threshold_px: 4.0,
            confidence: 0.999,
            max_iterations: 1000,
            seed: 0,
            local_optimisation: true,
            final_estimator: RansacFinal::Sqpnp,
            refine: Refine::Lm,
        }
    }
}

/// The RANSAC estimator. Stateless between frames; it keeps the inlier flags of its last
/// estimate.
#[derive(Debug, Clone)]
pub struct Ransac {
    /// Its parameters.
    pub params: RansacParams,
    /// The refinement's parameters (local optimisation and the final refinement).
    pub lm: LmParams,
    inliers: Vec<bool>,
}

impl Ransac {
    /// A new estimator.
    pub fn new(params: RansacParams, lm: LmParams) -> Self {
        Ransac {
            params,
            lm,
            inliers: Vec::new(),
        }
    }
}

const MIN_POINTS: usize = 4;
/// Rounds of local optimisation at most per new best hypothesis.
const LO_ROUNDS: usize = 2;
/// Steps of each round's refinement.
const LO_STEPS: usize = 3;

/// A scored hypothesis.
#[derive(Debug, Clone, Copy)]
struct Scored {
    pose: Pose,
    score: f64,
    inliers: usize,
}

impl PoseEstimator for Ransac {
    fn name(&self) -> &'static str {
        "ransac"
    }

    fn estimate(
        &mut self,
        intrinsics: &Intrinsics,
        object_points: &[Point3<f64>],
        image_points: &[Point2<f64>],
    ) -> Result<PoseEstimate, EstimateError> {
        check_input(self.name(), MIN_POINTS, intrinsics, object_points, image_points)?;
        self.inliers.clear();
        // coincident or collinear object points fix no pose, whatever the sample
        principal_frame(object_points)?;
        let n = object_points.len();
        let p = self.params;
        let t2 = p.threshold_px * p.threshold_px;
        let rays: Vec<Vector3<f64>> = image_points
            .iter()
            .map(|m| {
                let q = intrinsics.normalize(m);
                Vector3::new(q.x, q.y, 1.0)
            })
            .collect();
        let mut rng = ChaCha8Rng::seed_from_u64(p.seed);
        let mut best: Option<Scored> = None;
        let mut needed = p.max_iterations;
        let mut samples = 0;
        let mut flags = vec![false; n];
        while samples < needed.min(p.max_iterations) {
            samples += 1;
            let i = rng.random_range(0..n);
            let mut j = rng.random_range(0..n - 1);
            if j >= i {
                j += 1;
            }
            let mut k = rng.random_range(0..n - 2);
            let (lo, hi) = (i.min(j), i.max(j));
            if k >= lo {
                k += 1;
            }
            if k >= hi {
                k += 1;
            }
            let sample = [i, j, k];
            let solutions = p3p(&sample.map(|s| rays[s]), &sample.map(|s| object_points[s].coords));
            for pose in solutions.as_slice() {
                let bound = best.map_or(f64::INFINITY, |b| b.score);
                let Some(scored) = score(intrinsics, pose, object_points, image_points, t2, bound) else {
                    continue;
                };
                let mut candidate = scored;
                if p.local_optimisation && candidate.inliers >= 4 {
                    candidate = self.optimise(intrinsics, object_points, image_points, candidate, &mut flags);
                }
                if best.is_none_or(|b| candidate.score < b.score) {
                    best = Some(candidate);
                    needed = iterations_needed(p.confidence, candidate.inliers, n);
                }
            }
        }
        let best = best
            .filter(|b| b.inliers >= MIN_POINTS)
            .ok_or(EstimateError::Degenerate {
                what: "no pose explains 4 or more correspondences (RANSAC found no consensus)",
            })?;
        let best = self.final_pose(intrinsics, object_points, image_points, best, &mut flags);
        mark_inliers(intrinsics, &best.pose, object_points, image_points, t2, &mut flags);
        let (inlier_objects, inlier_images) = select(object_points, image_points, &flags);
        let mut estimate = finish(intrinsics, best.pose, &inlier_objects, &inlier_images, samples)?;
        // the pose must also put the outliers in front of the camera
        finish(intrinsics, best.pose, object_points, image_points, samples)?;
        estimate.iterations = samples;
        self.inliers = flags;
        Ok(estimate)
    }

    fn inliers(&self) -> Option<&[bool]> {
        (!self.inliers.is_empty()).then_some(self.inliers.as_slice())
    }
}

impl Ransac {
    /// LO-RANSAC: refine on the inliers while they grow.
    fn optimise(
        &self,
        k: &Intrinsics,
        object_points: &[Point3<f64>],
        image_points: &[Point2<f64>],
        start: Scored,
        flags: &mut [bool],
    ) -> Scored {
        let t2 = self.params.threshold_px * self.params.threshold_px;
        let lm = LmParams {
            max_iterations: LO_STEPS,
            ..self.lm
        };
        let mut current = start;
        for _ in 0..LO_ROUNDS {
            mark_inliers(k, &current.pose, object_points, image_points, t2, flags);
            let (objects, images) = select(object_points, image_points, flags);
            if objects.len() < 4 {
                break;
            }
            let refined = refine(k, &objects, &images, current.pose, &lm);
            let Some(next) = score(k, &refined.pose, object_points, image_points, t2, f64::INFINITY) else {
                break;
            };
            if !(next.score < current.score) {
                break;
            }
            let grew = next.inliers > current.inliers;
            current = next;
            if !grew {
                break;
            }
        }
        current
    }

    /// The final estimator and refinement on the inliers of the best hypothesis.
    fn final_pose(
        &self,
        k: &Intrinsics,
        object_points: &[Point3<f64>],
        image_points: &[Point2<f64>],
        best: Scored,
        flags: &mut [bool],
    ) -> Scored {
        let t2 = self.params.threshold_px * self.params.threshold_px;
        mark_inliers(k, &best.pose, object_points, image_points, t2, flags);
        let (objects, images) = select(object_points, image_points, flags);
        let mut estimator: Option<Box<dyn PoseEstimator>> = match self.params.final_estimator {
            RansacFinal::Sqpnp => Some(Box::new(Sqpnp::new())),
            RansacFinal::Epnp => Some(Box::new(Epnp::new())),
            RansacFinal::Posit => Some(Box::new(Posit::new(PositParams::default()))),
            RansacFinal::Ippe => Some(Box::new(Ippe::new())),
            RansacFinal::None => None,
        };
        let mut pose = match estimator.as_mut() {
            Some(e) => e
                .estimate(k, &objects, &images)
                .map(|est| est.camera_from_target)
                .unwrap_or(best.pose),
            None => best.pose,
        };
        if self.params.refine == Refine::Lm {
            pose = refine(k, &objects, &images, pose, &self.lm).pose;
        }
        match score(k, &pose, object_points, image_points, t2, f64::INFINITY) {
            Some(last) if last.score <= best.score => last,
            _ => best,
        }
    }
}

/// The truncated quadratic score of a pose and its inlier count; `None` as soon as the
/// partial score exceeds `bound`.
fn score(
    k: &Intrinsics,
    pose: &Pose,
    object_points: &[Point3<f64>],
    image_points: &[Point2<f64>],
    t2: f64,
    bound: f64,
) -> Option<Scored> {
    let r = pose.rotation.to_rotation_matrix();
    let t = pose.translation.vector;
    let mut total = 0.0;
    let mut inliers = 0;
    for (p, m) in object_points.iter().zip(image_points) {
        let e2 = squared_error(k, &r, &t, p, m);
        if e2 < t2 {
            total += e2;
            inliers += 1;
        } else {
            total += t2;
        }
        if total > bound {
            return None;
        }
    }
    Some(Scored {
        pose: *pose,
        score: total,
        inliers,
    })
}

/// The squared reprojection error of one point (∞ behind the camera).
#[inline]
fn squared_error(
    k: &Intrinsics,
    r: &nalgebra::Rotation3<f64>,
    t: &Vector3<f64>,
    p: &Point3<f64>,
    m: &Point2<f64>,
) -> f64 {
    let pc = r * p.coords + t;
    if !(pc.z > 0.0) {
        return f64::INFINITY;
    }
    let iz = 1.0 / pc.z;
    let du = k.fx * pc.x * iz + k.cx - m.x;
    let dv = k.fy * pc.y * iz + k.cy - m.y;
    du * du + dv * dv
}

fn mark_inliers(
    k: &Intrinsics,
    pose: &Pose,
    object_points: &[Point3<f64>],
    image_points: &[Point2<f64>],
    t2: f64,
    flags: &mut [bool],
) {
    let r = pose.rotation.to_rotation_matrix();
    let t = pose.translation.vector;
    for ((p, m), f) in object_points.iter().zip(image_points).zip(flags.iter_mut()) {
        *f = squared_error(k, &r, &t, p, m) < t2;
    }
}

fn select(
    object_points: &[Point3<f64>],
    image_points: &[Point2<f64>],
    flags: &[bool],
) -> (Vec<Point3<f64>>, Vec<Point2<f64>>) {
    object_points
        .iter()
        .zip(image_points)
        .zip(flags)
        .filter(|(_, f)| **f)
        .map(|((p, m), _)| (*p, *m))
        .unzip()
}

/// Samples needed to draw one all-inlier triple with probability `confidence` when
/// `inliers` of the `n` correspondences are inliers. A sample is 3 distinct
/// correspondences, so it is all inliers with probability C(inliers, 3) / C(n, 3), not
/// the usual w³ (w = inliers / n), which assumes draws with replacement and, for few
/// points, stops too early: on the cube's 8 points with 4 inliers, w³ = 1/8 against the
/// true 4/56, and RANSAC stopped after 52 samples where 94 are needed (after 52, no
/// all-inlier sample has been drawn with probability 2.1 %, not the 0.1 % that
/// `confidence` = 0.999 asks for).
fn iterations_needed(confidence: f64, inliers: usize, n: usize) -> usize {
    if inliers < 3 || n < 3 {
        return usize::MAX;
    }
    if inliers >= n {
        return 1;
    }
    let (i, n) = (inliers as f64, n as f64);
    let all_inliers = (i * (i - 1.0) * (i - 2.0)) / (n * (n - 1.0) * (n - 2.0));
    let k = (1.0 - confidence).ln() / (1.0 - all_inliers).ln();
    if k.is_finite() && k >= 0.0 {
        (k.ceil() as usize).max(1)
    } else {
        usize::MAX
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::{Camera, PixelNoise};
    use crate::estimate::{make_estimator, EstimatorParams, Method, SqpnpParams};
    use crate::geometry::{pose_distance, pose_from_vector, PoseVector};
    use nalgebra::Vector2;
    use std::f64::consts::PI;

    struct Case {
        truth: Pose,
        object: Vec<Point3<f64>>,
        image: Vec<Point2<f64>>,
        outlier: Vec<bool>,
    }

    /// `n` random points in a 0.3 m box 0.8 m away, 1 px noise, every 10 points 3
    /// outliers (30 %) displaced 20–150 px in a random direction.
    fn case(rng: &mut ChaCha8Rng, n: usize, fraction_of_ten: usize) -> Case {
        let k = Camera::default().intrinsics();
        let noise = PixelNoise { sigma: 1.0 };
        let object: Vec<Point3<f64>> = (0..n)
            .map(|_| {
                Point3::new(
                    rng.random_range(-0.15..0.15),
                    rng.random_range(-0.15..0.15),
                    rng.random_range(-0.15..0.15),
                )
            })
            .collect();
        let truth = pose_from_vector(&PoseVector::new(
            rng.random_range(-0.08..0.08),
            rng.random_range(-0.08..0.08),
            0.8,
            rng.random_range(-PI..PI),
            rng.random_range(-1.5..1.5),
            rng.random_range(-PI..PI),
        ));
        let outlier: Vec<bool> = (0..n).map(|i| i % 10 < fraction_of_ten).collect();
        let image = object
            .iter()
            .zip(&outlier)
            .map(|(p, &out)| {
                let px = noise.apply(k.project(&(truth * p)), rng);
                if out {
                    let (r, a) = (rng.random_range(20.0..150.0), rng.random_range(-PI..PI));
                    Point2::new(px.x + r * a.cos(), px.y + r * a.sin())
                } else {
                    px
                }
            })
            .collect();
        Case {
            truth,
            object,
            image,
            outlier,
        }
    }

    fn ransac() -> Ransac {
        Ransac::new(RansacParams::default(), LmParams::default())
    }

    /// SQPnP refined by LM: RANSAC's default final fit, run on its own.
    fn sqpnp_lm() -> Box<dyn PoseEstimator> {
        let params = EstimatorParams {
            sqpnp: SqpnpParams { refine: Refine::Lm },
            ..EstimatorParams::default()
        };
        make_estimator(Method::Sqpnp, &params, 0.04)
    }

    /// The test: 40 points, 30 % outliers displaced 20–150 px, 1 px noise, 300
    /// trials. Against SQPnP + LM on the true inliers alone: RMS errors within 2× (measured
    /// 1.007× / 1.003×: once the inliers are found the final fit is the same); every outlier
    /// rejected in most trials (measured: all 300) and few inliers lost (measured 5 of
    /// 8400). The bounds below are the measured values with a small margin.
    #[test]
    fn forty_points_with_thirty_percent_outliers() {
        let k = Camera::default().intrinsics();
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let trials = 300;
        let (mut ransac_sq, mut clean_sq) = ([0.0; 2], [0.0; 2]);
        let (mut all_rejected, mut inliers_lost, mut samples) = (0, 0, 0);
        for _ in 0..trials {
            let c = case(&mut rng, 40, 3);
            let mut r = ransac();
            let est = r.estimate(&k, &c.object, &c.image).unwrap();
            samples += est.iterations;
            let flags = r.inliers().unwrap();
            assert_eq!(flags.len(), 40);
            if flags.iter().zip(&c.outlier).all(|(f, o)| !(*f && *o)) {
                all_rejected += 1;
            }
            inliers_lost += flags.iter().zip(&c.outlier).filter(|(f, o)| !**f && !**o).count();
            let (objects, images) = select(&c.object, &c.image, &c.outlier.iter().map(|o| !o).collect::<Vec<_>>());
            let clean = sqpnp_lm().estimate(&k, &objects, &images).unwrap();
            for (acc, pose) in [
                (&mut ransac_sq, &est.camera_from_target),
                (&mut clean_sq, &clean.camera_from_target),
            ] {
                let (dt, dr) = pose_distance(pose, &c.truth);
                acc[0] += dt * dt;
                acc[1] += dr * dr;
            }
        }
        let ratio = [(ransac_sq[0] / clean_sq[0]).sqrt(), (ransac_sq[1] / clean_sq[1]).sqrt()];
        println!(
            "RMS error ratio to the inliers alone {:.3} / {:.3}; all outliers rejected in {all_rejected}/{trials}; {inliers_lost} inliers lost; {:.1} samples on average",
            ratio[0],
            ratio[1],
            samples as f64 / trials as f64
        );
        assert!(ratio[0] < 1.05 && ratio[1] < 1.05, "{ratio:?}");
        assert!(all_rejected >= trials * 99 / 100, "{all_rejected}");
        assert!(inliers_lost <= 20, "{inliers_lost}");
    }

    /// The final pose is the final estimator (SQPnP) and LM on the inliers within the
    /// threshold: on 40 points with 1 px noise and 30 % outliers, RANSAC's pose equals
    /// SQPnP + LM on the correspondences it reports as inliers, to 1e-9, in 290 of 300
    /// trials measured (the flags come from the final pose, the fit from the best
    /// hypothesis's: they differ when a point sits near the threshold). Fitting on the
    /// points within 2.8 px (threshold + threshold for its square) leaves 209, within 1 px
    /// none: the limit, 280, is the measured value less a margin of 10.
    #[test]
    fn the_final_pose_is_the_final_fit_on_the_inliers() {
        let k = Camera::default().intrinsics();
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let mut same = 0;
        for _ in 0..300 {
            let c = case(&mut rng, 40, 3);
            let mut r = ransac();
            let est = r.estimate(&k, &c.object, &c.image).unwrap();
            let (objects, images) = select(&c.object, &c.image, r.inliers().unwrap());
            let fit = sqpnp_lm().estimate(&k, &objects, &images).unwrap();
            let (dt, dr) = pose_distance(&est.camera_from_target, &fit.camera_from_target);
            same += usize::from(dt < 1e-9 && dr < 1e-9);
        }
        assert!(same >= 280, "{same} of 300");
    }

    /// Without outliers and noise: exact, every correspondence an inlier, deterministic.
    #[test]
    fn noise_free_is_exact_and_deterministic() {
        let k = Camera::default().intrinsics();
        let mut rng = ChaCha8Rng::seed_from_u64(6);
        for n in [4, 5, 8, 40] {
            for _ in 0..50 {
                let mut c = case(&mut rng, n, 0);
                c.image = c.object.iter().map(|p| k.project(&(c.truth * p))).collect();
                let mut r = ransac();
                let a = r.estimate(&k, &c.object, &c.image).unwrap();
                let (dt, dr) = pose_distance(&a.camera_from_target, &c.truth);
                assert!(dt < 1e-9 && dr < 1e-9, "n = {n}: {dt} {dr}");
                assert!(r.inliers().unwrap().iter().all(|f| *f));
                let b = ransac().estimate(&k, &c.object, &c.image).unwrap();
                assert_eq!(a, b);
            }
        }
    }

    /// The same input and seed give the same result; another seed samples differently
    /// but finds the same consensus.
    #[test]
    fn seeded_and_deterministic() {
        let k = Camera::default().intrinsics();
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let c = case(&mut rng, 40, 3);
        let mut first = ransac();
        let a = first.estimate(&k, &c.object, &c.image).unwrap();
        let flags = first.inliers().unwrap().to_vec();
        for _ in 0..3 {
            let mut again = ransac();
            assert_eq!(again.estimate(&k, &c.object, &c.image).unwrap(), a);
            assert_eq!(again.inliers().unwrap(), flags.as_slice());
            // and the same estimator a second time (no state carried over)
            assert_eq!(first.estimate(&k, &c.object, &c.image).unwrap(), a);
        }
        let mut other = Ransac::new(
            RansacParams {
                seed: 99,
                ..RansacParams::default()
            },
            LmParams::default(),
        );
        let b = other.estimate(&k, &c.object, &c.image).unwrap();
        assert_eq!(other.inliers().unwrap(), flags.as_slice());
        let (dt, dr) = pose_distance(&a.camera_from_target, &b.camera_from_target);
        assert!(dt < 1e-9 && dr < 1e-9);
    }

    /// Garbage (no consensus) is an error; too few points are refused; nothing panics.
    #[test]
    fn no_consensus_is_an_error() {
        let k = Camera::default().intrinsics();
        let mut rng = ChaCha8Rng::seed_from_u64(8);
        let c = case(&mut rng, 40, 0);
        let scattered: Vec<Point2<f64>> = (0..40)
            .map(|_| Point2::new(rng.random_range(0.0..1280.0), rng.random_range(0.0..1024.0)))
            .collect();
        let mut r = Ransac::new(
            RansacParams {
                threshold_px: 0.5,
                max_iterations: 200,
                ..RansacParams::default()
            },
            LmParams::default(),
        );
        match r.estimate(&k, &c.object, &scattered) {
            Err(EstimateError::Degenerate { .. }) => {}
            Ok(e) => panic!(
                "a consensus in noise: {} inliers, {e:?}",
                r.inliers().unwrap().iter().filter(|f| **f).count()
            ),
            Err(e) => panic!("{e}"),
        }
        assert!(matches!(
            ransac().estimate(&k, &c.object[..3], &c.image[..3]),
            Err(EstimateError::InsufficientCorrespondences { method: "ransac", .. })
        ));
    }

    #[test]
    fn iterations_needed_follows_the_formula() {
        // 700 inliers of 1000, confidence 0.99: log(0.01) / log(1 − 0.3423) = 10.98
        assert_eq!(iterations_needed(0.99, 700, 1000), 11);
        // 4 inliers of 8: an all-inlier triple has probability 4/56, log(0.001) / log(52/56)
        // = 93.2 (w³ = 1/8 would give 51.7)
        assert_eq!(iterations_needed(0.999, 4, 8), 94);
        assert_eq!(iterations_needed(0.999, 3, 8), 384);
        assert_eq!(iterations_needed(0.999, 8, 8), 1);
        assert_eq!(iterations_needed(0.999, 2, 8), usize::MAX);
        assert!(iterations_needed(0.999, 5, 10) > iterations_needed(0.99, 5, 10));
    }

    /// The stopping rule as the estimator runs it: the cube's 8 corners, noise-free, `m` of
    /// them displaced 50 px. RANSAC finds the 8 − m inliers and draws exactly the samples
    /// that C(8 − m, 3) / C(8, 3) asks for at confidence 0.999: 8, 16, 36, 94 for m = 1…4
    /// (w³ would stop at 7, 13, 25, 52: after 52 samples with 4 inliers of 8, none was all
    /// inliers with probability 2.1 %, not 0.1 %). Measured: all 200 frames of each m as
    /// stated.
    #[test]
    fn samples_drawn_on_the_cube_follow_the_stopping_rule() {
        let k = Camera::default().intrinsics();
        let object = crate::target::Target::cube(0.1).points3();
        let mut rng = ChaCha8Rng::seed_from_u64(8);
        for (m, needed) in [(1, 8), (2, 16), (3, 36), (4, 94)] {
            for frame in 0..200 {
                let truth = pose_from_vector(&PoseVector::new(
                    rng.random_range(-0.05..0.05),
                    rng.random_range(-0.05..0.05),
                    0.5,
                    rng.random_range(-0.3..0.3),
                    rng.random_range(-0.3..0.3),
                    rng.random_range(-0.3..0.3),
                ));
                let mut image: Vec<Point2<f64>> = object.iter().map(|p| k.project(&(truth * p))).collect();
                let mut order: Vec<usize> = (0..8).collect();
                let mut outlier = [false; 8];
                for i in 0..m {
                    let j = rng.random_range(i..8);
                    order.swap(i, j);
                    let a: f64 = rng.random_range(-PI..PI);
                    image[order[i]] += Vector2::new(50.0 * a.cos(), 50.0 * a.sin());
                    outlier[order[i]] = true;
                }
                let mut r = ransac();
                let est = r.estimate(&k, &object, &image).expect("the consensus is found");
                let inliers: Vec<bool> = outlier.iter().map(|o| !o).collect();
                assert_eq!(r.inliers(), Some(inliers.as_slice()), "m {m}, frame {frame}");
                assert_eq!(est.iterations, needed, "m {m}, frame {frame}");
            }
        }
    }
}
