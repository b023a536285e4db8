//! EPnP — V. Lepetit, F. Moreno-Noguer & P. Fua, "EPnP: An Accurate O(n) Solution to
//! the PnP Problem", IJCV 81(2):155–166, 2009.
//!
//! # The method, following the paper's section 3
//!
//! - **Control points** (§3.1, "parameterization in the general case"). Every object
//!   point is an affine combination of 4 control points, `p_i = Σ_j α_ij c_j` with
//!   `Σ_j α_ij = 1` (eq. 1), with the same `α_ij` in the camera frame (eq. 2). The
//!   control points are the centroid of the object points and the centroid moved along
//!   each principal direction `e_k` of the points by `√λ_k`, λ_k the eigenvalues of
//!   their covariance, so that `α_ik = e_k·(p_i − c_0)/√λ_k` (k = 1..3) and
//!   `α_i0 = 1 − Σ_k α_ik`.
//! - **The linear system** (§3.2, "the solution as weighted sum of eigenvectors").
//!   Each correspondence gives two rows of eq. (5),
//!   `Σ_j α_ij (x_j − ũ_i z_j) = 0` and `Σ_j α_ij (y_j − ṽ_i z_j) = 0` (written here in
//!   normalised image coordinates `ũ = (u − c_x)/f_x`, `ṽ = (v − c_y)/f_y`), stacked into
//!   `M x = 0` (eq. 6), `x` the 12 camera coordinates of the control points. The
//!   solution is a combination `x = Σ_k β_k v_k` of the eigenvectors of `MᵀM` with the
//!   `N ≤ 4` smallest eigenvalues. `MᵀM` is accumulated in O(n) from the sums
//!   `Σ_i α_ij α_il·{1, ũ_i, ṽ_i, ũ_i² + ṽ_i²}`; `M` is never built.
//! - **The betas** (§3.3, "choosing the right linear combination"). The control points
//!   keep their distances, `|Σ_k β_k (v_k[a] − v_k[b])|² = |c_a − c_b|²` for the 6 pairs
//!   (a, b), a linear system `L β̄ = ρ` (6×10) in the products `β_k β_l`. Solutions are
//!   computed for N = 1 (the closed form `β = Σ|v[a] − v[b]|·|c_a − c_b| / Σ|v[a] − v[b]|²`),
//!   N = 2 (linearisation in β11, β12, β22), N = 3 (linearisation in the 6 products of
//!   β1..β3, 6 equations) and N = 4 (the approximation by β11, β12, β13, β14 used in the
//!   authors' code instead of relinearisation).
//! - **Gauss–Newton** (§3.4): each of those is refined by Gauss–Newton on the four betas,
//!   minimising `Σ_(a,b) (|c_a^c − c_b^c|² − |c_a − c_b|²)²`. Each refined solution gives
//!   the camera-frame control points, then the pose by absolute orientation (the
//!   rotation nearest to the 3×3 cross-covariance of the two point sets); the pose with
//!   the smallest reprojection error is the result.
//! - **Planar objects** (§3.5, "planar case"): the covariance of coplanar points has a
//!   zero eigenvalue and 3 control points suffice: `M` is 2n×9, there are 3 distance
//!   constraints, and N = 1, N = 2 (3 unknowns, 3 equations) and N = 3 in the
//!   β11, β12, β13 approximation are solved, each refined by Gauss–Newton on 3 betas.
//!   Points count as planar when their smallest spread is below 10⁻⁵ of the largest.
//!
//! # How it is made fast (the numbers are in `benches/epnp.rs`)
//!
//! - The eigenvectors of `MᵀM` with the smallest eigenvalues come from block inverse
//!   (subspace) iteration with Rayleigh–Ritz steps, not from a full eigendecomposition
//!   ([`eigen`], which states their accuracy).
//! - The barycentric coordinates of the principal frame average to (1, 0, 0, 0), so the
//!   absolute-orientation fit of all n points reduces exactly to a fit of the 3 centred
//!   control points: each candidate pose costs O(1), only its reprojection error O(n).
//!   The nearest rotation comes in closed form from FOAM (`linalg::foam`).
//! - Gauss–Newton starts that land within 0.1 % of a solution already found are merged
//!   with it.
//!
//! # `epnp-gn`
//!
//! The `epnp-gn` method is this EPnP followed by the shared Levenberg–Marquardt
//! refinement of the full 6-DOF pose on the reprojection error ([`super::refine`]);
//! `"refine": "lm"` in `estimator_params.epnp` makes `epnp` the same.
//!
//! # Errors
//!
//! Fewer than 4 points, mismatched lengths, non-finite numbers ([`check_input`]); all
//! object points identical or collinear, or image points that fix no pose
//! ([`EstimateError::Degenerate`]); no candidate with every point in front of the
//! camera ([`EstimateError::BehindCamera`]).
#![allow(clippy::needless_range_loop)]

pub mod eigen;

use super::linalg::{foam, least_squares, normal_least_squares, solve_spd};
use super::{
    check_input, finish, principal_frame, squared_reprojection, EstimateError, PoseEstimate, PoseEstimator,
    PrincipalFrame, Refine,
};
use crate::camera::Intrinsics;
use crate::geometry::Pose;
use eigen::smallest_eigenvectors;
use nalgebra::{Isometry3, Matrix3, Point2, Point3, Translation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

/// EPnP's parameters.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EpnpParams {
    /// Refine the pose afterwards (`"lm"`: the shared Levenberg–Marquardt refinement,
    /// which the `epnp-gn` method always applies).
    pub refine: Refine,
}

/// The EPnP estimator. Its only state is a cache: the principal frame (control points)
/// of the last object points it saw, reused while they stay the same (a servo loop
/// estimates the same target every frame); it changes no result.
#[derive(Debug, Clone, Default)]
pub struct Epnp {
    /// The last object points and their principal frame.
    frame: Option<(Vec<Point3<f64>>, PrincipalFrame)>,
}

impl Epnp {
    /// A new estimator.
    ///
    /// ```
    /// use vservo::estimate::{Epnp, PoseEstimator};
    /// use vservo::camera::Camera;
    /// use vservo::geometry::{pose_from_vector, pose_distance, PoseVector};
    /// let k = Camera::default().intrinsics();
    /// let object = vservo::target::Target::cube(0.1).points3();
    /// let truth = pose_from_vector(&PoseVector::new(0.02, -0.01, 0.5, 0.3, 0.2, -0.1));
    /// let image: Vec<_> = object.iter().map(|p| k.project(&(truth * p))).collect();
    /// let est = Epnp::new().estimate(&k, &object, &image).unwrap();
    /// let (dt, dr) = pose_distance(&est.camera_from_target, &truth);
    /// assert!(dt < 1e-9 && dr < 1e-9);
    /// ```
    pub fn new() -> Self {
        Epnp::default()
    }

    /// The principal frame of `object_points`, from the cache when they are the ones of
    /// the last call (compared bit for bit, so that even the sign of a zero is the same).
    fn frame_of(&mut self, object_points: &[Point3<f64>]) -> Result<PrincipalFrame, EstimateError> {
        if let Some((points, frame)) = &self.frame {
            let same = points.len() == object_points.len()
                && points.iter().zip(object_points).all(|(a, b)| {
                    a.coords
                        .iter()
                        .zip(b.coords.iter())
                        .all(|(x, y)| x.to_bits() == y.to_bits())
                });
            if same {
                return Ok(frame.clone());
            }
        }
        let frame = principal_frame(object_points)?;
        // reuse the buffer of the points: no allocation once it is large enough
        let mut points = self.frame.take().map(|(p, _)| p).unwrap_or_default();
        points.clear();
        points.extend_from_slice(object_points);
        self.frame = Some((points, frame.clone()));
        Ok(frame)
    }
}

/// EPnP needs at least 4 correspondences.
const MIN_POINTS: usize = 4;

impl PoseEstimator for Epnp {
    fn name(&self) -> &'static str {
        "epnp"
    }

    fn estimate(
        &mut self,
        intrinsics: &Intrinsics,
        object_points: &[Point3<f64>],
        image_points: &[Point2<f64>],
    ) -> Result<PoseEstimate, EstimateError> {
        check_input(self.name(), MIN_POINTS, intrinsics, object_points, image_points)?;
        let frame = self.frame_of(object_points)?;
        let pose = epnp_pose_in(
            &frame,
            intrinsics,
            object_points,
            image_points,
            smallest_eigenvectors,
            smallest_eigenvectors,
        )?;
        finish(intrinsics, pose, object_points, image_points, 0)
    }
}

/// EPnP proper, on checked input, with the given eigensolvers for the planar (9×9) and
/// the general (12×12) case.
#[cfg(test)]
fn epnp_pose(
    k: &Intrinsics,
    object_points: &[Point3<f64>],
    image_points: &[Point2<f64>],
    eigen9: SmallestEigenvectors<9>,
    eigen12: SmallestEigenvectors<12>,
) -> Result<Pose, EstimateError> {
    let frame = principal_frame(object_points)?;
    epnp_pose_in(&frame, k, object_points, image_points, eigen9, eigen12)
}

/// [`epnp_pose`] with the principal frame of the object points given.
fn epnp_pose_in(
    frame: &PrincipalFrame,
    k: &Intrinsics,
    object_points: &[Point3<f64>],
    image_points: &[Point2<f64>],
    eigen9: SmallestEigenvectors<9>,
    eigen12: SmallestEigenvectors<12>,
) -> Result<Pose, EstimateError> {
    if frame.planar {
        solve::<3, 9, 3, 3>(frame, k, object_points, image_points, eigen9)
    } else {
        solve::<4, 12, 4, 6>(frame, k, object_points, image_points, eigen12)
    }
}

/// A solver for the 4 smallest eigenpairs of a symmetric D×D matrix (ascending values,
/// eigenvectors as the columns of a D×4 block).
type SmallestEigenvectors<const D: usize> = fn(&[[f64; D]; D]) -> Option<([f64; 4], [[f64; 4]; D])>;

/// EPnP with `NC` control points (4, or 3 for planar objects): `D = 3·NC` unknowns,
/// `NB` betas (4, or 3), `NP = NC(NC−1)/2` distance constraints. Returns the best pose.
fn solve<const NC: usize, const D: usize, const NB: usize, const NP: usize>(
    frame: &PrincipalFrame,
    k: &Intrinsics,
    object_points: &[Point3<f64>],
    image_points: &[Point2<f64>],
    eigen: SmallestEigenvectors<D>,
) -> Result<Pose, EstimateError> {
    debug_assert!(D == 3 * NC && NP == NC * (NC - 1) / 2 && NB <= 4 && NC - 1 <= 3);
    // --- control points in the object frame, relative to the centroid (§3.1)
    let mut cw = [Vector3::zeros(); NC];
    for j in 1..NC {
        cw[j] = frame.axes[j - 1] * frame.spread[j - 1];
    }
    let scaled_axes: [Vector3<f64>; 3] = std::array::from_fn(|j| {
        if j + 1 < NC {
            frame.axes[j] / frame.spread[j]
        } else {
            Vector3::zeros()
        }
    });
    // --- MᵀM from the weighted sums Σ α_j α_k {1, x, y, x² + y²} (§3.2)
    let mut s1 = [[0.0; NC]; NC];
    let mut sx = [[0.0; NC]; NC];
    let mut sy = [[0.0; NC]; NC];
    let mut sr = [[0.0; NC]; NC];
    let (ifx, ify) = (1.0 / k.fx, 1.0 / k.fy);
    for (p, m) in object_points.iter().zip(image_points) {
        let d = p.coords - frame.centroid;
        let mut a = [0.0; NC];
        a[0] = 1.0;
        for j in 1..NC {
            a[j] = scaled_axes[j - 1].dot(&d);
            a[0] -= a[j];
        }
        let x = (m.x - k.cx) * ifx;
        let y = (m.y - k.cy) * ify;
        let r = x * x + y * y;
        for j in 0..NC {
            for l in j..NC {
                let w = a[j] * a[l];
                s1[j][l] += w;
                sx[j][l] += w * x;
                sy[j][l] += w * y;
                sr[j][l] += w * r;
            }
        }
    }
    let mut mtm = [[0.0; D]; D];
    for j in 0..NC {
        for l in 0..NC {
            let (a, b) = if j <= l { (j, l) } else { (l, j) };
            let (r, c) = (3 * j, 3 * l);
            mtm[r][c] = s1[a][b];
            mtm[r + 1][c + 1] = s1[a][b];
            mtm[r][c + 2] = -sx[a][b];
            mtm[r + 2][c] = -sx[a][b];
            mtm[r + 1][c + 2] = -sy[a][b];
            mtm[r + 2][c + 1] = -sy[a][b];
            mtm[r + 2][c + 2] = sr[a][b];
        }
    }
    let (_, v) = eigen(&mtm).ok_or(EstimateError::Degenerate {
        what: "the projection equations have no well-defined null space",
    })?;

    // --- the distance constraints (§3.3): for each pair (a, b) of control points, the
    // Gram matrix of the differences d_k = v_k[a] − v_k[b] and ρ = |c_a − c_b|²
    let mut gram = [[[0.0; NB]; NB]; NP];
    let mut rho = [0.0; NP];
    let mut pair = 0;
    for a in 0..NC {
        for b in a + 1..NC {
            let d: [Vector3<f64>; NB] = std::array::from_fn(|kk| {
                Vector3::new(
                    v[3 * a][kk] - v[3 * b][kk],
                    v[3 * a + 1][kk] - v[3 * b + 1][kk],
                    v[3 * a + 2][kk] - v[3 * b + 2][kk],
                )
            });
            for kk in 0..NB {
                for ll in 0..NB {
                    gram[pair][kk][ll] = d[kk].dot(&d[ll]);
                }
            }
            rho[pair] = (cw[a] - cw[b]).norm_squared();
            pair += 1;
        }
    }

    // --- initial betas for N = 1, 2, 3, 4
    let mut starts: [Option<[f64; NB]>; 4] = [None; 4];
    // N = 1: closed form of §3.3
    {
        let (mut num, mut den) = (0.0, 0.0);
        for p in 0..NP {
            num += gram[p][0][0].sqrt() * rho[p].sqrt();
            den += gram[p][0][0];
        }
        if den > 0.0 {
            let mut b = [0.0; NB];
            b[0] = num / den;
            starts[0] = Some(b);
        }
    }
    // N = 2: β11, β12, β22
    {
        let rows: [[f64; 3]; NP] = std::array::from_fn(|p| {
            let g = &gram[p];
            [g[0][0], 2.0 * g[0][1], g[1][1]]
        });
        if let Some(s) = normal_least_squares(&rows, &rho) {
            let mut b = [0.0; NB];
            b[0] = s[0].abs().sqrt();
            b[1] = s[2].abs().sqrt().copysign(s[1]);
            starts[1] = Some(b);
        }
    }
    if NB == 4 {
        // N = 3: β11, β12, β22, β13, β23, β33 (6 unknowns, 6 equations)
        let rows: [[f64; 6]; NP] = std::array::from_fn(|p| {
            let g = &gram[p];
            [g[0][0], 2.0 * g[0][1], g[1][1], 2.0 * g[0][2], 2.0 * g[1][2], g[2][2]]
        });
        if let Some(s) = least_squares(&rows, &rho) {
            let mut b = [0.0; NB];
            b[0] = s[0].abs().sqrt();
            b[1] = s[2].abs().sqrt().copysign(s[1]);
            b[2] = s[5].abs().sqrt().copysign(s[3]);
            starts[2] = Some(b);
        }
    }
    // N = NB: the approximation β11, β12, …, β1NB
    {
        let rows: [[f64; NB]; NP] = std::array::from_fn(|p| {
            std::array::from_fn(|kk| if kk == 0 { gram[p][0][0] } else { 2.0 * gram[p][0][kk] })
        });
        if let Some(s) = normal_least_squares(&rows, &rho) {
            let b1 = s[0].abs().sqrt();
            if b1 > 0.0 {
                let b: [f64; NB] = std::array::from_fn(|kk| if kk == 0 { b1 } else { s[kk] / b1 });
                starts[3] = Some(b);
            }
        }
    }

    // --- refine each start, turn it into a pose, keep the best reprojection
    let mut done: [[f64; NB]; 4] = [[0.0; NB]; 4];
    let mut n_done = 0;
    let mut best: Option<(f64, Pose)> = None;
    let mut any_degenerate = false;
    for start in starts.iter().rev().flatten() {
        let Some(mut beta) = refine_betas(&gram, &rho, *start, &done[..n_done]) else {
            continue;
        };
        if !beta.iter().all(|b| b.is_finite()) {
            continue;
        }
        // camera-frame control points; the centroid (control point 0) must be in front
        let mut cc = control_points_camera::<NC, D, NB>(&v, &beta);
        if cc[0].z < 0.0 {
            beta.iter_mut().for_each(|b| *b = -*b);
            cc.iter_mut().for_each(|c| *c = -*c);
        }
        // skip a start that converged to a solution already evaluated
        let norm = beta.iter().map(|b| b * b).sum::<f64>().sqrt();
        if done[..n_done]
            .iter()
            .any(|o| o.iter().zip(&beta).map(|(x, y)| (x - y) * (x - y)).sum::<f64>().sqrt() <= 1e-6 * norm)
        {
            continue;
        }
        done[n_done] = beta;
        n_done += 1;
        // absolute orientation: the all-point fit equals the centred control-point fit
        let mut h = Matrix3::zeros();
        for j in 1..NC {
            h += (cc[j] - cc[0]) * cw[j].transpose();
        }
        let Some(rotation) = foam(&h) else {
            any_degenerate = true;
            continue;
        };
        let translation = cc[0] - rotation * frame.centroid;
        let pose = Isometry3::from_parts(
            Translation3::from(translation),
            UnitQuaternion::from_rotation_matrix(&rotation),
        );
        if let Some(err) = squared_reprojection(k, &pose, object_points, image_points) {
            if best.as_ref().is_none_or(|(e, _)| err < *e) {
                best = Some((err, pose));
            }
        }
    }
    match best {
        Some((_, pose)) => Ok(pose),
        None if any_degenerate || n_done == 0 => Err(EstimateError::Degenerate {
            what: "the image points do not determine a pose",
        }),
        None => Err(EstimateError::BehindCamera),
    }
}
/// The camera-frame control points `c_j = Σ_k β_k v_k[j]` (eq. 8).
fn control_points_camera<const NC: usize, const D: usize, const NB: usize>(
    v: &[[f64; 4]; D],
    beta: &[f64; NB],
) -> [Vector3<f64>; NC] {
    std::array::from_fn(|j| {
        let mut c = Vector3::zeros();
        for kk in 0..NB {
            c += Vector3::new(v[3 * j][kk], v[3 * j + 1][kk], v[3 * j + 2][kk]) * beta[kk];
        }
        c
    })
}

/// The paper's Gauss–Newton on the betas (§3.3, eq. 15): minimise
/// `Σ_pairs (βᵀ G β − ρ)²`, the squared mismatch of the control-point distances.
fn refine_betas<const NB: usize, const NP: usize>(
    gram: &[[[f64; NB]; NB]; NP],
    rho: &[f64; NP],
    mut beta: [f64; NB],
    known: &[[f64; NB]],
) -> Option<[f64; NB]> {
    const MAX_ITERATIONS: usize = 8;
    // a start within 0.1 % of a solution already found: it ends there
    if near_known(&beta, known, 1e-6) {
        return None;
    }
    for _ in 0..MAX_ITERATIONS {
        // normal equations of the residuals ρ − βᵀGβ, Jacobian rows 2Gβ
        let mut jtj = [[0.0; NB]; NB];
        let mut jtr = [0.0; NB];
        for p in 0..NP {
            let (row, res) = distance_row(&gram[p], rho[p], &beta);
            // the lower triangle: all that `solve_spd` reads
            for kk in 0..NB {
                for ll in 0..kk + 1 {
                    jtj[kk][ll] += row[kk] * row[ll];
                }
                jtr[kk] += row[kk] * res;
            }
        }
        let Some(step) = solve_spd(jtj, jtr) else {
            break;
        };
        let mut step2 = 0.0;
        let mut beta2 = 0.0;
        for kk in 0..NB {
            beta[kk] += step[kk];
            step2 += step[kk] * step[kk];
            beta2 += beta[kk] * beta[kk];
        }
        if !(step2 > 1e-10 * beta2) {
            break;
        }
        // within 0.1 % of a solution already found (either sign): Gauss–Newton
        // contracts there, so this start ends on it too
        if near_known(&beta, known, 1e-6) {
            return None;
        }
    }
    Some(beta)
}

/// One distance constraint's Gauss–Newton row at `beta`: the gradient `2Gβ` of `βᵀGβ`
/// (G symmetric) and the residual `ρ − βᵀGβ`.
#[inline(always)]
fn distance_row<const NB: usize>(gram: &[[f64; NB]; NB], rho: f64, beta: &[f64; NB]) -> ([f64; NB], f64) {
    let mut row = [0.0; NB];
    let mut quad = 0.0;
    for kk in 0..NB {
        let mut gb = 0.0;
        for ll in 0..NB {
            gb += gram[kk][ll] * beta[ll];
        }
        row[kk] = 2.0 * gb;
        quad += beta[kk] * gb;
    }
    (row, rho - quad)
}

/// True when `beta` is within `√fraction2` (relative) of a known solution or its negative.
fn near_known<const NB: usize>(beta: &[f64; NB], known: &[[f64; NB]], fraction2: f64) -> bool {
    known.iter().any(|o| {
        let (mut minus, mut plus, mut norm) = (0.0, 0.0, 0.0);
        for kk in 0..NB {
            minus += (beta[kk] - o[kk]) * (beta[kk] - o[kk]);
            plus += (beta[kk] + o[kk]) * (beta[kk] + o[kk]);
            norm += o[kk] * o[kk];
        }
        minus.min(plus) <= fraction2 * norm
    })
}

#[cfg(test)]
mod tests {
    use super::eigen::full_eigenpairs;
    use super::*;
    use crate::camera::{Camera, PixelNoise};
    use crate::estimate::{make_estimator, EstimatorParams, Method};
    use crate::geometry::{pose_distance, pose_from_vector, PoseVector};
    use crate::target::Target;
    use proptest::prelude::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;
    use std::f64::consts::{FRAC_PI_2, PI};

    fn intrinsics() -> Intrinsics {
        Camera::default().intrinsics()
    }

    fn epnp() -> Box<dyn PoseEstimator> {
        Box::new(Epnp::new())
    }

    fn epnp_gn() -> Box<dyn PoseEstimator> {
        make_estimator(Method::EpnpGn, &EstimatorParams::default(), 0.04)
    }

    fn project(k: &Intrinsics, pose: &Pose, points: &[Point3<f64>]) -> Vec<Point2<f64>> {
        points.iter().map(|p| k.project(&(pose * p))).collect()
    }

    /// A random pose with the target centre `depth` in front, inside the field of view,
    /// turned by random roll, pitch and yaw.
    fn random_pose(rng: &mut ChaCha8Rng, depth: f64) -> Pose {
        pose_from_vector(&PoseVector::new(
            rng.random_range(-0.3..0.3) * depth,
            rng.random_range(-0.3..0.3) * depth,
            depth,
            rng.random_range(-PI..PI),
            rng.random_range(-FRAC_PI_2..FRAC_PI_2),
            rng.random_range(-PI..PI),
        ))
    }

    fn assert_recovers(est: &mut dyn PoseEstimator, truth: &Pose, object: &[Point3<f64>], tol: f64) {
        let k = intrinsics();
        let image = project(&k, truth, object);
        let e = est
            .estimate(&k, object, &image)
            .unwrap_or_else(|err| panic!("{}: {err} for {truth:?}", est.name()));
        let (dt, dr) = pose_distance(&e.camera_from_target, truth);
        assert!(
            dt < tol && dr < tol,
            "{}: dt {dt:e} m, dr {dr:e} rad for {truth:?}",
            est.name()
        );
        let rms = e.reprojection_rms_px.unwrap();
        assert!(rms < 1e-4, "{rms}");
    }

    /// Gram matrices `G_kl = d_k·d_l` of random difference vectors, as `solve` builds
    /// them, and the squared distances `ρ = βᵀGβ` of a random β.
    fn random_constraints<const NB: usize, const NP: usize>(
        rng: &mut ChaCha8Rng,
    ) -> ([[[f64; NB]; NB]; NP], [f64; NP], [f64; NB]) {
        let beta: [f64; NB] = std::array::from_fn(|_| rng.random_range(-2.0..2.0));
        let gram: [[[f64; NB]; NB]; NP] = std::array::from_fn(|_| {
            let d: [Vector3<f64>; NB] = std::array::from_fn(|_| Vector3::from_fn(|_, _| rng.random_range(-1.0..1.0)));
            std::array::from_fn(|k| std::array::from_fn(|l| d[k].dot(&d[l])))
        });
        let rho = std::array::from_fn(|p| {
            let g = &gram[p];
            (0..NB)
                .map(|k| (0..NB).map(|l| beta[k] * g[k][l] * beta[l]).sum::<f64>())
                .sum()
        });
        (gram, rho, beta)
    }

    /// The Gauss–Newton rows of the betas' refinement against central finite differences
    /// of `βᵀGβ`, and the residual against `ρ − βᵀGβ` summed here term by term, for 4 and
    /// 3 betas. (`βᵀGβ` is quadratic: central differences are exact but for rounding,
    /// ~1e-10 relative with h = 1e-6; the tolerance is 1e-8.)
    #[test]
    fn the_betas_gauss_newton_rows_match_finite_differences() {
        fn check<const NB: usize, const NP: usize>(rng: &mut ChaCha8Rng) {
            let (gram, rho, _) = random_constraints::<NB, NP>(rng);
            let beta: [f64; NB] = std::array::from_fn(|_| rng.random_range(-2.0..2.0));
            for p in 0..NP {
                let g = &gram[p];
                let quad = |b: &[f64; NB]| {
                    (0..NB)
                        .map(|k| (0..NB).map(|l| b[k] * g[k][l] * b[l]).sum::<f64>())
                        .sum::<f64>()
                };
                let (row, res) = distance_row(g, rho[p], &beta);
                assert!(
                    (res - (rho[p] - quad(&beta))).abs() < 1e-12 * (1.0 + rho[p].abs()),
                    "{res}"
                );
                let h = 1e-6;
                for k in 0..NB {
                    let (mut up, mut down) = (beta, beta);
                    up[k] += h;
                    down[k] -= h;
                    let fd = (quad(&up) - quad(&down)) / (2.0 * h);
                    assert!(
                        (row[k] - fd).abs() < 1e-8 * (1.0 + fd.abs()),
                        "NB {NB} pair {p} β{k}: {} against {fd}",
                        row[k]
                    );
                }
            }
        }
        let mut rng = ChaCha8Rng::seed_from_u64(433);
        for _ in 0..100 {
            check::<4, 6>(&mut rng);
            check::<3, 3>(&mut rng);
        }
    }

    /// Gauss–Newton on consistent constraints converges quadratically: from 1 % off the
    /// betas that satisfy them, the refinement ends on them (or their negatives) to 1e-9.
    #[test]
    fn the_betas_refinement_ends_on_an_exact_solution() {
        let mut rng = ChaCha8Rng::seed_from_u64(434);
        let mut worst: f64 = 0.0;
        for _ in 0..200 {
            let (gram, rho, truth) = random_constraints::<4, 6>(&mut rng);
            let start = truth.map(|b| b * (1.0 + rng.random_range(-0.01..0.01)));
            let beta = refine_betas(&gram, &rho, start, &[]).unwrap();
            let norm = truth.iter().map(|b| b * b).sum::<f64>().sqrt();
            let off = |sign: f64| (0..4).map(|k| (beta[k] - sign * truth[k]).powi(2)).sum::<f64>().sqrt() / norm;
            worst = worst.max(off(1.0).min(off(-1.0)));
        }
        assert!(worst < 1e-9, "{worst}");
    }

    proptest! {
        #![proptest_config(crate::estimate::proptest_seed::config(3000))]

        /// Noise-free cube, 0.3–1.5 m in front, random rotations: exact to 1e-6 m, 1e-6 rad.
        #[test]
        fn cube_noise_free_is_exact(
            depth in 0.3..1.5f64,
            x in -0.3..0.3f64,
            y in -0.3..0.3f64,
            roll in -PI..PI,
            pitch in -FRAC_PI_2..FRAC_PI_2,
            yaw in -PI..PI,
        ) {
            let truth = pose_from_vector(&PoseVector::new(x * depth, y * depth, depth, roll, pitch, yaw));
            let cube = Target::cube(0.1).points3();
            assert_recovers(epnp().as_mut(), &truth, &cube, 1e-6);
            assert_recovers(epnp_gn().as_mut(), &truth, &cube, 1e-6);
        }
    }

    /// The two cases proptest once shrank failures to (they were kept in
    /// `proptest-regressions/estimate/epnp.txt`, which proptest stopped reading when
    /// EPnP became `epnp/mod.rs`): now plain tests. The cube face-on at 0.3 m, and the
    /// random cloud of 6 points from seed 0 at 0.4 m.
    #[test]
    fn former_proptest_failures_are_exact() {
        let cube = Target::cube(0.1).points3();
        let face_on = pose_from_vector(&PoseVector::new(0.0, 0.0, 0.3, 0.0, 0.0, 0.0));
        assert_recovers(epnp().as_mut(), &face_on, &cube, 1e-6);
        assert_recovers(epnp_gn().as_mut(), &face_on, &cube, 1e-6);
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let object: Vec<Point3<f64>> = (0..6)
            .map(|_| {
                Point3::new(
                    rng.random_range(-0.15..0.15),
                    rng.random_range(-0.15..0.15),
                    rng.random_range(-0.15..0.15),
                ) + Vector3::new(0.3, -0.2, 0.1)
            })
            .collect();
        let mut truth = random_pose(&mut rng, 0.4);
        truth.translation.vector -= truth.rotation * Vector3::new(0.3, -0.2, 0.1);
        assert_recovers(epnp().as_mut(), &truth, &object, 1e-6);
        assert_recovers(epnp_gn().as_mut(), &truth, &object, 1e-6);
    }

    proptest! {
        #![proptest_config(crate::estimate::proptest_seed::config(1000))]

        /// Random non-planar clouds of 6–50 points, noise-free: exact.
        #[test]
        fn random_clouds_are_exact(n in 6usize..=50, seed in any::<u64>(), depth in 0.4..2.0f64) {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            let object: Vec<Point3<f64>> = (0..n)
                .map(|_| {
                    Point3::new(
                        rng.random_range(-0.15..0.15),
                        rng.random_range(-0.15..0.15),
                        rng.random_range(-0.15..0.15),
                    ) + Vector3::new(0.3, -0.2, 0.1)
                })
                .collect();
            // the cloud's centre (0.3, −0.2, 0.1) in the object frame is put `depth` ahead
            let mut truth = random_pose(&mut rng, depth);
            truth.translation.vector -= truth.rotation * Vector3::new(0.3, -0.2, 0.1);
            assert_recovers(epnp().as_mut(), &truth, &object, 1e-6);
            assert_recovers(epnp_gn().as_mut(), &truth, &object, 1e-6);
        }

        /// Planar targets of 4 and 9 points (3 control points), seen within 60° of
        /// face-on, any roll: exact.
        #[test]
        fn planar_targets_are_exact(
            depth in 0.3..1.5f64,
            roll in -PI..PI,
            pitch in -1.0..1.0f64,
            yaw in -1.0..1.0f64,
            x in -0.2..0.2f64,
            y in -0.2..0.2f64,
        ) {
            let square: Vec<Point3<f64>> = [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)]
                .iter()
                .map(|&(u, v)| Point3::new(0.05 * u, 0.05 * v, 0.0))
                .collect();
            let grid: Vec<Point3<f64>> = (0..9)
                .map(|i| Point3::new(0.04 * (i % 3) as f64 - 0.01, 0.05 * (i / 3) as f64, 0.02))
                .collect();
            let truth = pose_from_vector(&PoseVector::new(x * depth, y * depth, depth, roll, pitch, yaw));
            for object in [&square, &grid] {
                assert!(principal_frame(object).unwrap().planar);
                assert_recovers(epnp().as_mut(), &truth, object, 1e-6);
                assert_recovers(epnp_gn().as_mut(), &truth, object, 1e-6);
            }
        }
    }

    #[test]
    fn planar_target_tilted_in_the_object_frame() {
        // a plane that is not z = 0 in the object frame
        let n = Vector3::new(0.3, -0.5, 0.8).normalize();
        let u = n.cross(&Vector3::x()).normalize();
        let w = n.cross(&u);
        let object: Vec<Point3<f64>> = (0..7)
            .map(|i| {
                let a = i as f64 * 0.9;
                Point3::from(u * (0.08 * a.cos()) + w * (0.05 * (1.3 * a).sin()) + Vector3::new(0.1, 0.0, -0.05))
            })
            .collect();
        assert!(principal_frame(&object).unwrap().planar);
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        for _ in 0..200 {
            // keep the plane facing the camera: compose a face-on pose with a small tilt
            let face_on = Isometry3::from_parts(
                Translation3::new(0.0, 0.0, 0.0),
                UnitQuaternion::rotation_between(&n, &-Vector3::z()).unwrap_or_else(UnitQuaternion::identity),
            );
            let tilt = pose_from_vector(&PoseVector::new(
                rng.random_range(-0.1..0.1),
                rng.random_range(-0.1..0.1),
                rng.random_range(0.4..1.2),
                rng.random_range(-PI..PI),
                rng.random_range(-0.8..0.8),
                rng.random_range(-0.8..0.8),
            ));
            let truth = tilt * face_on;
            assert_recovers(epnp().as_mut(), &truth, &object, 1e-6);
        }
    }

    #[test]
    fn pure_translations_are_exact() {
        let cube = Target::cube(0.1).points3();
        for t in [
            Vector3::new(0.0, 0.0, 0.5),
            Vector3::new(0.0, 0.0, 0.3),
            Vector3::new(0.0, 0.0, 1.5),
            Vector3::new(0.1, -0.05, 1.0),
            Vector3::new(-0.2, 0.15, 0.7),
        ] {
            let truth = Isometry3::from_parts(Translation3::from(t), UnitQuaternion::identity());
            assert_recovers(epnp().as_mut(), &truth, &cube, 1e-6);
            assert_recovers(epnp_gn().as_mut(), &truth, &cube, 1e-6);
        }
    }

    /// 1 px noise, cube 0.5 m away, 500 trials: the refinement is not worse on average,
    /// and both are near the Cramér–Rao bound (`crate::crlb::pose_bound`, its RMS over
    /// the same poses). Measured on 2026-12-15: bound 2.059 mm / 9.206 mrad RMS, EPnP
    /// 1.242× / 1.119× the bound, EPnP+GN 0.983× / 1.015×. The limits are those × 1.1
    /// (a 500-trial RMS moves by ≈ 1/√1000 ≈ 3 % with the draw: three of those), and
    /// EPnP+GN no better than 0.9× (the bound is a bound).
    #[test]
    fn refinement_is_not_worse_under_noise() {
        let k = intrinsics();
        let cube = Target::cube(0.1).points3();
        let noise = PixelNoise { sigma: 1.0 };
        let mut rng = ChaCha8Rng::seed_from_u64(2016);
        // mean and mean-square translation (m) and rotation (rad) errors
        let (mut plain, mut refined) = ([0.0; 4], [0.0; 4]);
        let (mut iterations, trials) = (0, 500);
        let mut bound = [0.0; 2];
        for _ in 0..trials {
            let truth = pose_from_vector(&PoseVector::new(
                0.0,
                0.0,
                0.5,
                rng.random_range(-PI..PI),
                rng.random_range(-FRAC_PI_2..FRAC_PI_2),
                rng.random_range(-PI..PI),
            ));
            let image: Vec<_> = project(&k, &truth, &cube)
                .into_iter()
                .map(|p| noise.apply(p, &mut rng))
                .collect();
            let crlb = crate::crlb::pose_bound(&k, &truth, &cube, noise.sigma).unwrap();
            bound[0] += crlb.translation_rms_m.powi(2) / trials as f64;
            bound[1] += crlb.rotation_rms_rad.powi(2) / trials as f64;
            let a = epnp().estimate(&k, &cube, &image).unwrap();
            let b = epnp_gn().estimate(&k, &cube, &image).unwrap();
            assert!(b.reprojection_rms_px.unwrap() <= a.reprojection_rms_px.unwrap() + 1e-12);
            iterations += b.iterations;
            for (acc, e) in [(&mut plain, &a), (&mut refined, &b)] {
                let (dt, dr) = pose_distance(&e.camera_from_target, &truth);
                acc[0] += dt / trials as f64;
                acc[1] += dr / trials as f64;
                acc[2] += dt * dt / trials as f64;
                acc[3] += dr * dr / trials as f64;
            }
        }
        for (name, e) in [("epnp", &plain), ("epnp-gn", &refined)] {
            println!(
                "1 px, 0.5 m, {trials} trials, {name}: mean {:.3} mm {:.3} mrad, rms {:.3} mm {:.3} mrad",
                e[0] * 1e3,
                e[1] * 1e3,
                e[2].sqrt() * 1e3,
                e[3].sqrt() * 1e3
            );
        }
        println!("{:.2} refinement steps on average", iterations as f64 / trials as f64);
        assert!(refined[0] <= plain[0] && refined[1] <= plain[1]);
        let bound = [bound[0].sqrt(), bound[1].sqrt()];
        let ratio = |e: &[f64; 4]| [e[2].sqrt() / bound[0], e[3].sqrt() / bound[1]];
        let (p, r) = (ratio(&plain), ratio(&refined));
        println!(
            "bound {:.3} mm {:.3} mrad; epnp {:.3}× / {:.3}×, epnp-gn {:.3}× / {:.3}×",
            bound[0] * 1e3,
            bound[1] * 1e3,
            p[0],
            p[1],
            r[0],
            r[1]
        );
        assert!(p[0] <= 1.242 * 1.1 && p[1] <= 1.119 * 1.1, "epnp: {p:?} × the bound");
        assert!(r[0] <= 0.983 * 1.1 && r[1] <= 1.015 * 1.1, "epnp-gn: {r:?} × the bound");
        assert!(r[0] >= 0.9 && r[1] >= 0.9, "epnp-gn below the bound: {r:?}");
        assert!(iterations >= trials, "the refinement must take steps on noisy data");
    }

    #[test]
    fn few_points_are_refused() {
        let k = intrinsics();
        let cube = Target::cube(0.1).points3();
        let truth = pose_from_vector(&PoseVector::new(0.0, 0.0, 0.5, 0.1, 0.2, 0.3));
        let image = project(&k, &truth, &cube);
        assert_eq!(
            epnp().estimate(&k, &cube[..3], &image[..3]),
            Err(EstimateError::InsufficientCorrespondences {
                method: "epnp",
                required: 4,
                actual: 3
            })
        );
        assert!(matches!(
            epnp_gn().estimate(&k, &cube[..2], &image[..2]),
            Err(EstimateError::InsufficientCorrespondences { method: "epnp-gn", .. })
        ));
        assert_eq!(
            epnp().estimate(&k, &cube, &image[..7]),
            Err(EstimateError::MismatchedLengths { object: 8, image: 7 })
        );
    }

    #[test]
    fn non_finite_input_is_refused() {
        let k = intrinsics();
        let cube = Target::cube(0.1).points3();
        let truth = pose_from_vector(&PoseVector::new(0.0, 0.0, 0.5, 0.1, 0.2, 0.3));
        let image = project(&k, &truth, &cube);
        let mut bad_object = cube.clone();
        bad_object[3].y = f64::NAN;
        let mut bad_image = image.clone();
        bad_image[5].x = f64::INFINITY;
        for est in [epnp().as_mut(), epnp_gn().as_mut()] {
            assert!(matches!(
                est.estimate(&k, &bad_object, &image),
                Err(EstimateError::InvalidInput { .. })
            ));
            assert!(matches!(
                est.estimate(&k, &cube, &bad_image),
                Err(EstimateError::InvalidInput { .. })
            ));
            let bad_k = Intrinsics { fx: f64::NAN, ..k };
            assert!(matches!(
                est.estimate(&bad_k, &cube, &image),
                Err(EstimateError::InvalidInput { .. })
            ));
        }
    }

    #[test]
    fn degenerate_objects_are_refused() {
        let k = intrinsics();
        let same = vec![Point3::new(0.1, 0.2, 0.3); 6];
        let image: Vec<_> = (0..6)
            .map(|i| Point2::new(600.0 + i as f64, 500.0 - i as f64))
            .collect();
        let collinear: Vec<_> = (0..6)
            .map(|i| Point3::new(0.1, 0.02 * i as f64, -0.01 * i as f64))
            .collect();
        for est in [epnp().as_mut(), epnp_gn().as_mut()] {
            assert_eq!(
                est.estimate(&k, &same, &image),
                Err(EstimateError::Degenerate {
                    what: "all object points coincide"
                })
            );
            assert_eq!(
                est.estimate(&k, &collinear, &image),
                Err(EstimateError::Degenerate {
                    what: "the object points are collinear"
                })
            );
        }
    }

    #[test]
    fn degenerate_images_give_an_error_or_a_finite_pose() {
        let k = intrinsics();
        let cube = Target::cube(0.1).points3();
        let cases: [Vec<Point2<f64>>; 3] = [
            vec![Point2::new(640.0, 512.0); 8],
            (0..8).map(|i| Point2::new(100.0 * i as f64, 512.0)).collect(),
            (0..8).map(|i| Point2::new(1e12 * i as f64, -1e12)).collect(),
        ];
        for image in &cases {
            for est in [epnp().as_mut(), epnp_gn().as_mut()] {
                if let Ok(e) = est.estimate(&k, &cube, image) {
                    assert!(crate::geometry::pose_is_finite(&e.camera_from_target));
                }
            }
        }
        // every point seen at the principal point: no pose
        assert!(epnp().estimate(&k, &cube, &cases[0]).is_err());
    }

    #[test]
    fn four_and_five_general_points() {
        // N = 4 and N = 2 null spaces: solved most of the time, never a NaN
        let k = intrinsics();
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        for n in [4usize, 5] {
            let mut exact = 0;
            for _ in 0..200 {
                let object: Vec<Point3<f64>> = (0..n)
                    .map(|_| {
                        Point3::new(
                            rng.random_range(-0.1..0.1),
                            rng.random_range(-0.1..0.1),
                            rng.random_range(-0.1..0.1),
                        )
                    })
                    .collect();
                let truth = random_pose(&mut rng, 0.6);
                let image = project(&k, &truth, &object);
                if let Ok(e) = epnp_gn().estimate(&k, &object, &image) {
                    let (dt, dr) = pose_distance(&e.camera_from_target, &truth);
                    exact += usize::from(dt < 1e-6 && dr < 1e-6);
                }
            }
            println!("n = {n}: {exact}/200 exact");
            assert!(exact >= 150, "n = {n}: only {exact}/200 exact");
        }
    }

    #[test]
    fn names_and_params() {
        assert_eq!(epnp().name(), "epnp");
        assert_eq!(epnp_gn().name(), "epnp-gn");
        let p: EpnpParams = serde_json::from_str(r#"{"refine": "lm"}"#).unwrap();
        assert_eq!(p, EpnpParams { refine: Refine::Lm });
        assert!(serde_json::from_str::<EpnpParams>(r#"{"gn_iterations": 3}"#).is_err());
        // `epnp` with "refine": "lm" is `epnp-gn`, under its own name
        let params = EstimatorParams {
            epnp: p,
            ..EstimatorParams::default()
        };
        assert_eq!(make_estimator(Method::Epnp, &params, 0.04).name(), "epnp");
        let json = serde_json::to_string(&EpnpParams::default()).unwrap();
        assert_eq!(
            serde_json::from_str::<EpnpParams>(&json).unwrap(),
            EpnpParams::default()
        );
    }

    /// With the fast eigensolver EPnP gives nearly the poses a full eigendecomposition
    /// gives (the numbers `eigen`'s documentation states).
    #[test]
    fn same_poses_as_with_a_full_eigendecomposition() {
        let k = intrinsics();
        let noise = PixelNoise { sigma: 1.0 };
        let mut rng = ChaCha8Rng::seed_from_u64(17);
        let cube = Target::cube(0.1).points3();
        let grid: Vec<Point3<f64>> = (0..9)
            .map(|i| Point3::new(0.05 * (i % 3) as f64 - 0.05, 0.05 * (i / 3) as f64 - 0.05, 0.0))
            .collect();
        for (object, trials) in [(&cube, 1000), (&grid, 300)] {
            let mut differences = vec![];
            let (mut fast, mut full) = (0.0, 0.0);
            for _ in 0..trials {
                let depth = rng.random_range(0.3..1.5);
                let mut truth = random_pose(&mut rng, depth);
                if object.len() == 9 {
                    // keep the grid within 60° of facing the camera
                    truth.rotation = UnitQuaternion::from_euler_angles(
                        rng.random_range(-1.0..1.0),
                        rng.random_range(-1.0..1.0),
                        rng.random_range(-PI..PI),
                    );
                }
                let image: Vec<_> = project(&k, &truth, object)
                    .into_iter()
                    .map(|p| noise.apply(p, &mut rng))
                    .collect();
                let a = epnp_pose(&k, object, &image, smallest_eigenvectors, smallest_eigenvectors).unwrap();
                let b = epnp_pose(&k, object, &image, full_eigenpairs::<9>, full_eigenpairs::<12>).unwrap();
                let (dt, dr) = pose_distance(&a, &b);
                differences.push(dt / depth + dr);
                for (acc, pose) in [(&mut fast, &a), (&mut full, &b)] {
                    let (dt, dr) = pose_distance(pose, &truth);
                    *acc += (dt / depth).powi(2) + dr * dr;
                }
            }
            differences.sort_by(f64::total_cmp);
            let median = differences[trials / 2];
            let p99 = differences[trials * 99 / 100];
            println!(
                "{} points: pose differences median {median:e}, 99th percentile {p99:e}, max {:e}; squared errors {fast} vs {full}",
                object.len(),
                differences[trials - 1]
            );
            // measured (relative translation + rotation): cube median 2.1e-7, 99th
            // percentile 2.0e-5, max 4.3e-5; grid 4.7e-8, 1.3e-5, 2.7e-5; the sums of
            // squared errors agree to 1.2e-6. Bounds: about 3× those.
            let max = differences[trials - 1];
            assert!(
                median < 1e-6 && p99 < 6e-5 && max < 1.5e-4,
                "median {median:e}, 99th percentile {p99:e}, max {max:e}"
            );
            assert!((fast / full - 1.0).abs() < 5e-6, "squared errors {fast} vs {full}");
        }
    }

    /// A target straddling the camera plane: the pose that fits puts points behind it.
    #[test]
    fn points_behind_the_camera_are_refused() {
        let k = intrinsics();
        let cube = Target::cube(0.1).points3();
        let truth = pose_from_vector(&PoseVector::new(0.01, -0.02, 0.02, 0.3, 0.2, 0.1));
        let image = project(&k, &truth, &cube);
        for est in [epnp().as_mut(), epnp_gn().as_mut()] {
            let result = est.estimate(&k, &cube, &image);
            assert!(
                matches!(result, Err(EstimateError::BehindCamera)),
                "{}: {result:?}",
                est.name()
            );
        }
    }

    #[test]
    fn huge_numbers_do_not_make_nan_poses() {
        let k = intrinsics();
        let cube = Target::cube(0.1).points3();
        let scaled: Vec<Point3<f64>> = cube.iter().map(|p| p * 1e150).collect();
        let shifted: Vec<Point3<f64>> = cube.iter().map(|p| p + Vector3::new(1e9, -1e9, 1e9)).collect();
        let truth = pose_from_vector(&PoseVector::new(0.0, 0.0, 0.5, 0.1, 0.2, 0.3));
        let image = project(&k, &truth, &cube);
        let far: Vec<Point2<f64>> = image.iter().map(|p| Point2::new(p.x * 1e200, -p.y * 1e200)).collect();
        for (object, pixels) in [(&scaled, &image), (&shifted, &image), (&cube, &far)] {
            for est in [epnp().as_mut(), epnp_gn().as_mut()] {
                if let Ok(e) = est.estimate(&k, object, pixels) {
                    assert!(crate::geometry::pose_is_finite(&e.camera_from_target));
                    assert!(e.reprojection_rms_px.is_some_and(f64::is_finite));
                }
            }
        }
    }
}
