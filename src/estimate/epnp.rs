//! EPnP — V. Lepetit, F. Moreno-Noguer & P. Fua, "EPnP: An Accurate O(n) Solution to
//! the PnP Problem", IJCV 81(2):155–166, 2009 — with an optional Gauss–Newton refinement
//! of the pose on the reprojection error (`epnp-gn`).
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
//! - The 4 eigenvectors of `MᵀM` with the smallest eigenvalues come from block inverse
//!   (subspace) iteration on `MᵀM + σI` (σ = 10⁻⁹ of the mean eigenvalue) with
//!   Rayleigh–Ritz steps (4×4 Jacobi), not from a full 12×12 eigendecomposition.
//!   Grouping the unknowns by coordinate, `MᵀM = [[G, 0, −Gx], [0, G, −Gy],
//!   [−Gx, −Gy, Gr]]` (4×4 blocks), so `MᵀM + σI` is factored by block elimination with
//!   two 4×4 Cholesky factors (of `G + σI` and of its Schur complement), and an
//!   eigenvector `(p, q, r)` with a small eigenvalue has `p ≈ G⁻¹Gx r`, `q ≈ G⁻¹Gy r`:
//!   the iteration starts from that 4-dimensional subspace, which is already close, and
//!   usually stops after 1 or 2 iterations, when the smallest Ritz pair's residual is
//!   below 10⁻¹³ and the others' below 10⁻³ of the mean eigenvalue. That gives the same
//!   poses as a full eigendecomposition (a test compares them).
//! - The barycentric coordinates of the principal frame average to (1, 0, 0, 0), so the
//!   absolute-orientation fit of all n points reduces exactly to a fit of the 3 centred
//!   control points: each candidate pose costs O(1), only its reprojection error O(n).
//!   The nearest rotation comes from Newton's iteration for the polar factor, or from
//!   an SVD when the cross-covariance is (nearly) singular or a reflection.
//! - Gauss–Newton starts that land within 0.1 % of a solution already found are merged
//!   with it.
//!
//! # `epnp-gn`
//!
//! With [`EpnpParams::gauss_newton`] (the `epnp-gn` method), the EPnP pose starts a
//! Gauss–Newton minimisation of the sum of squared reprojection errors (pixels) over
//! the full 6-DOF pose — not the paper's refinement of the betas, which plain EPnP
//! already does. The perturbation is `R ← exp([ω]×)·R`, `t ← exp([ω]×)·t + v`, with the
//! analytic Jacobian of the pinhole projection. A step is accepted only if it does not
//! increase the error (it is halved up to 4 times otherwise), so the refined pose never
//! reprojects worse than EPnP's. It stops when a step turns by less than
//! [`EpnpParams::gn_tolerance`] rad and moves by less than that fraction of the target's
//! distance, or after [`EpnpParams::gn_iterations`] steps. [`PoseEstimate::iterations`]
//! is the number of accepted steps (0 for plain `epnp`).
//!
//! # Errors
//!
//! Fewer than 4 points, mismatched lengths, non-finite numbers ([`check_input`]); all
//! object points identical or collinear, or image points that fix no pose
//! ([`EstimateError::Degenerate`]); no candidate with every point in front of the
//! camera ([`EstimateError::BehindCamera`]).
#![allow(clippy::needless_range_loop)]

use super::{check_input, finish, EstimateError, PoseEstimate, PoseEstimator};
use crate::camera::Intrinsics;
use crate::geometry::{nearest_rotation, Pose};
use nalgebra::{Isometry3, Matrix3, Point2, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

/// EPnP's parameters.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EpnpParams {
    /// Refine with Gauss–Newton on the reprojection error (the `epnp-gn` method).
    pub gauss_newton: bool,
    /// Maximum Gauss–Newton iterations of the pose refinement.
    pub gn_iterations: usize,
    /// The pose refinement stops when a step's rotation (rad) and its translation
    /// relative to the distance of the target are both below this.
    pub gn_tolerance: f64,
}

impl Default for EpnpParams {
    fn default() -> Self {
        EpnpParams {
            gauss_newton: false,
            gn_iterations: 10,
            gn_tolerance: 1e-7,
        }
    }
}

/// The EPnP estimator (stateless).
#[derive(Debug, Clone)]
pub struct Epnp {
    /// Its parameters.
    pub params: EpnpParams,
}

impl Epnp {
    /// A new estimator.
    ///
    /// ```
    /// use vservo::estimate::{Epnp, EpnpParams, PoseEstimator};
    /// use vservo::camera::Camera;
    /// use vservo::geometry::{pose_from_vector, pose_distance, PoseVector};
    /// let k = Camera::default().intrinsics();
    /// let object = vservo::target::Target::cube(0.1).points3();
    /// let truth = pose_from_vector(&PoseVector::new(0.02, -0.01, 0.5, 0.3, 0.2, -0.1));
    /// let image: Vec<_> = object.iter().map(|p| k.project(&(truth * p))).collect();
    /// let mut epnp = Epnp::new(EpnpParams { gauss_newton: true, ..EpnpParams::default() });
    /// assert_eq!(epnp.name(), "epnp-gn");
    /// let est = epnp.estimate(&k, &object, &image).unwrap();
    /// let (dt, dr) = pose_distance(&est.camera_from_target, &truth);
    /// assert!(dt < 1e-9 && dr < 1e-9);
    /// ```
    pub fn new(params: EpnpParams) -> Self {
        Epnp { params }
    }
}

/// EPnP needs at least 4 correspondences.
const MIN_POINTS: usize = 4;

/// Object points whose smallest spread (√eigenvalue of the covariance) is below this
/// fraction of the largest are treated as planar (3 control points); a second spread
/// below it means collinear points.
const FLAT_RATIO: f64 = 1e-5;

/// All object points count as one when their spread is below this fraction of
/// (1 m + the distance of their centroid from the origin).
const COINCIDENT: f64 = 1e-10;

impl PoseEstimator for Epnp {
    fn name(&self) -> &'static str {
        if self.params.gauss_newton {
            "epnp-gn"
        } else {
            "epnp"
        }
    }

    fn estimate(
        &mut self,
        intrinsics: &Intrinsics,
        object_points: &[Point3<f64>],
        image_points: &[Point2<f64>],
    ) -> Result<PoseEstimate, EstimateError> {
        check_input(self.name(), MIN_POINTS, intrinsics, object_points, image_points)?;
        let pose = epnp_pose(
            intrinsics,
            object_points,
            image_points,
            smallest_eigenvectors,
            smallest_eigenvectors,
        )?;
        let (pose, iterations) = if self.params.gauss_newton {
            refine_pose(
                intrinsics,
                object_points,
                image_points,
                pose,
                self.params.gn_iterations,
                self.params.gn_tolerance,
            )
        } else {
            (pose, 0)
        };
        finish(intrinsics, pose, object_points, image_points, iterations)
    }
}

/// EPnP proper, on checked input, with the given eigensolvers for the planar (9×9) and
/// the general (12×12) case.
fn epnp_pose(
    k: &Intrinsics,
    object_points: &[Point3<f64>],
    image_points: &[Point2<f64>],
    eigen9: SmallestEigenvectors<9>,
    eigen12: SmallestEigenvectors<12>,
) -> Result<Pose, EstimateError> {
    let frame = principal_frame(object_points)?;
    if frame.planar {
        solve::<3, 9, 3, 3>(&frame, k, object_points, image_points, eigen9)
    } else {
        solve::<4, 12, 4, 6>(&frame, k, object_points, image_points, eigen12)
    }
}

/// The centroid and principal axes of the object points (the control points' frame).
struct PrincipalFrame {
    /// Centroid of the object points, the first control point.
    centroid: Vector3<f64>,
    /// Principal directions, largest spread first (unit vectors).
    axes: [Vector3<f64>; 3],
    /// The spread along each axis, √eigenvalue of the covariance.
    spread: [f64; 3],
    /// True when the third spread vanishes: 3 control points.
    planar: bool,
}

fn principal_frame(points: &[Point3<f64>]) -> Result<PrincipalFrame, EstimateError> {
    let n = points.len() as f64;
    let centroid = points.iter().fold(Vector3::zeros(), |s, p| s + p.coords) / n;
    let mut cov = Matrix3::zeros();
    for p in points {
        let d = p.coords - centroid;
        cov += d * d.transpose();
    }
    cov /= n;
    let eig = cov.symmetric_eigen();
    let mut order = [0usize, 1, 2];
    order.sort_by(|&a, &b| eig.eigenvalues[b].total_cmp(&eig.eigenvalues[a]));
    let spread = order.map(|i| eig.eigenvalues[i].max(0.0).sqrt());
    let axes = order.map(|i| eig.eigenvectors.column(i).into_owned());
    if !spread.iter().all(|s| s.is_finite()) || !axes.iter().all(|a| a.iter().all(|x| x.is_finite())) {
        return Err(EstimateError::InvalidInput { what: "object points" });
    }
    if spread[0] <= COINCIDENT * (1.0 + centroid.norm()) {
        return Err(EstimateError::Degenerate {
            what: "all object points coincide",
        });
    }
    if spread[1] <= FLAT_RATIO * spread[0] {
        return Err(EstimateError::Degenerate {
            what: "the object points are collinear",
        });
    }
    Ok(PrincipalFrame {
        centroid,
        axes,
        spread,
        planar: spread[2] <= FLAT_RATIO * spread[0],
    })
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
    for start in starts.iter().flatten() {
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
        let Some(rotation) = rotation_from_cross_covariance(&h) else {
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

/// The rotation nearest to a cross-covariance matrix `H` (absolute orientation, the
/// `U·diag(1, 1, det)·Vᵀ` of its SVD). When `det H > 0` and `H` is well conditioned this
/// is the orthogonal polar factor of `H`, found by scaled Newton iteration
/// `R ← (γR + R⁻ᵀ/γ)/2` (Higham), which converges quadratically; otherwise (planar
/// objects, reflections, near-singular `H`) by [`nearest_rotation`]'s SVD.
fn rotation_from_cross_covariance(h: &Matrix3<f64>) -> Option<Rotation3<f64>> {
    let norm = h.norm();
    let det = h.determinant();
    if !(norm > 0.0 && det > 1e-9 * norm * norm * norm) {
        return nearest_rotation(h);
    }
    let mut r = *h;
    for _ in 0..16 {
        let Some(inv) = r.try_inverse() else {
            return nearest_rotation(h);
        };
        let inv_t = inv.transpose();
        let gamma = (inv_t.norm() / r.norm()).sqrt();
        let next = (r * gamma + inv_t / gamma) * 0.5;
        let change = (next - r).norm();
        r = next;
        if change <= 1e-15 {
            break;
        }
    }
    if ((r.transpose() * r) - Matrix3::identity()).norm() > 1e-12 || !(r.determinant() > 0.0) {
        return nearest_rotation(h);
    }
    Some(Rotation3::from_matrix_unchecked(r))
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
    for _ in 0..MAX_ITERATIONS {
        // normal equations of the residuals ρ − βᵀGβ, Jacobian rows 2Gβ
        let mut jtj = [[0.0; NB]; NB];
        let mut jtr = [0.0; NB];
        for p in 0..NP {
            let mut row = [0.0; NB];
            let mut quad = 0.0;
            for kk in 0..NB {
                let mut gb = 0.0;
                for ll in 0..NB {
                    gb += gram[p][kk][ll] * beta[ll];
                }
                row[kk] = 2.0 * gb;
                quad += beta[kk] * gb;
            }
            let res = rho[p] - quad;
            for kk in 0..NB {
                for ll in 0..NB {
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
        for o in known {
            let (mut minus, mut plus, mut norm) = (0.0, 0.0, 0.0);
            for kk in 0..NB {
                minus += (beta[kk] - o[kk]) * (beta[kk] - o[kk]);
                plus += (beta[kk] + o[kk]) * (beta[kk] + o[kk]);
                norm += o[kk] * o[kk];
            }
            if minus.min(plus) <= 1e-6 * norm {
                return None;
            }
        }
    }
    Some(beta)
}

/// Sum of squared reprojection errors (pixels²), `None` when a point is not in front.
fn squared_reprojection(
    k: &Intrinsics,
    pose: &Pose,
    object_points: &[Point3<f64>],
    image_points: &[Point2<f64>],
) -> Option<f64> {
    let r = pose.rotation.to_rotation_matrix();
    let t = pose.translation.vector;
    let mut sum = 0.0;
    for (p, m) in object_points.iter().zip(image_points) {
        let pc = r * p.coords + t;
        if !(pc.z > 0.0) {
            return None;
        }
        let iz = 1.0 / pc.z;
        let du = k.fx * pc.x * iz + k.cx - m.x;
        let dv = k.fy * pc.y * iz + k.cy - m.y;
        sum += du * du + dv * dv;
    }
    Some(sum)
}

/// The reprojection error and its Gauss–Newton normal equations `JᵀJ`, `Jᵀr` at a pose,
/// for the perturbation `p_c ← p_c + v + ω × p_c`. `None` when a point is not in front.
fn normal_equations(
    k: &Intrinsics,
    pose: &Pose,
    object_points: &[Point3<f64>],
    image_points: &[Point2<f64>],
) -> Option<(f64, [[f64; 6]; 6], [f64; 6])> {
    let r = pose.rotation.to_rotation_matrix();
    let t = pose.translation.vector;
    let mut cost = 0.0;
    let mut jtj = [[0.0; 6]; 6];
    let mut jtr = [0.0; 6];
    for (p, m) in object_points.iter().zip(image_points) {
        let pc = r * p.coords + t;
        if !(pc.z > 0.0) {
            return None;
        }
        let iz = 1.0 / pc.z;
        let (x, y) = (pc.x * iz, pc.y * iz);
        let ru = k.fx * x + k.cx - m.x;
        let rv = k.fy * y + k.cy - m.y;
        cost += ru * ru + rv * rv;
        // d(u, v)/d(v, ω) for p_c ← p_c + v + ω × p_c
        let (fx, fy) = (k.fx, k.fy);
        let ju = [fx * iz, 0.0, -fx * x * iz, -fx * x * y, fx * (1.0 + x * x), -fx * y];
        let jv = [0.0, fy * iz, -fy * y * iz, -fy * (1.0 + y * y), fy * x * y, fy * x];
        for a in 0..6 {
            for b in 0..=a {
                jtj[a][b] += ju[a] * ju[b] + jv[a] * jv[b];
            }
            jtr[a] += ju[a] * ru + jv[a] * rv;
        }
    }
    for a in 0..6 {
        for b in a + 1..6 {
            jtj[a][b] = jtj[b][a];
        }
    }
    Some((cost, jtj, jtr))
}

/// Gauss–Newton on the full pose, minimising the squared reprojection error; steps that
/// increase it are halved (at most 4 times) or refused. Returns the pose and the number
/// of accepted steps.
fn refine_pose(
    k: &Intrinsics,
    object_points: &[Point3<f64>],
    image_points: &[Point2<f64>],
    mut pose: Pose,
    max_iterations: usize,
    tolerance: f64,
) -> (Pose, usize) {
    let Some((mut cost, mut jtj, mut jtr)) = normal_equations(k, &pose, object_points, image_points) else {
        return (pose, 0);
    };
    let mut accepted = 0;
    for _ in 0..max_iterations {
        let Some(delta) = solve_spd(jtj, jtr.map(|r| -r)) else {
            break;
        };
        let mut scale = 1.0;
        let mut next = None;
        for _ in 0..5 {
            let v = Vector3::new(delta[0], delta[1], delta[2]) * scale;
            let w = Vector3::new(delta[3], delta[4], delta[5]) * scale;
            let candidate = Isometry3::from_parts(Translation3::from(v), UnitQuaternion::from_scaled_axis(w)) * pose;
            if let Some(sys) = normal_equations(k, &candidate, object_points, image_points) {
                if sys.0 <= cost {
                    next = Some((candidate, sys, v.norm(), w.norm()));
                    break;
                }
            }
            scale *= 0.5;
        }
        let Some((candidate, sys, dv, dw)) = next else {
            break;
        };
        pose = candidate;
        (cost, jtj, jtr) = sys;
        accepted += 1;
        if dw <= tolerance && dv <= tolerance * pose.translation.vector.norm() {
            break;
        }
    }
    (pose, accepted)
}

// ---------------------------------------------------------------------------------
// Small dense kernels on row-major fixed-size arrays (sizes known at compile time, so
// the loops unroll and vectorise; a block of 4 vectors is stored as D rows of 4)

/// In-place Cholesky factorisation `A = L Lᵀ`, row by row (the lower triangle receives
/// `L`). Returns the reciprocals of L's diagonal, or `None` when `A` is not
/// (numerically) positive definite.
fn cholesky<const D: usize>(a: &mut [[f64; D]; D]) -> Option<[f64; D]> {
    // right-looking: after each pivot, a rank-1 update of the trailing rows, whose
    // entries are independent of each other
    let mut inv = [0.0; D];
    for k in 0..D {
        let d = a[k][k];
        if !(d > 0.0) {
            return None;
        }
        let r = d.sqrt();
        let ir = 1.0 / r;
        a[k][k] = r;
        inv[k] = ir;
        let mut col = [0.0; D];
        for i in k + 1..D {
            a[i][k] *= ir;
            col[i] = a[i][k];
        }
        for i in k + 1..D {
            let lik = col[i];
            for j in k + 1..=i {
                a[i][j] -= lik * col[j];
            }
        }
    }
    Some(inv)
}

/// Solve `L Lᵀ X = B` in place for the K right-hand sides held in the rows of `b`;
/// `l` and `inv` from [`cholesky`].
fn cholesky_solve<const D: usize, const K: usize>(l: &[[f64; D]; D], inv: &[f64; D], b: &mut [[f64; K]; D]) {
    // column-oriented substitutions: each solved row updates the rows still to solve,
    // so the updates are independent of each other (no long dependency chains)
    for kk in 0..D {
        let mut y = b[kk];
        for c in 0..K {
            y[c] *= inv[kk];
        }
        b[kk] = y;
        for i in kk + 1..D {
            let f = l[i][kk];
            for c in 0..K {
                b[i][c] -= f * y[c];
            }
        }
    }
    for kk in (0..D).rev() {
        let mut x = b[kk];
        for c in 0..K {
            x[c] *= inv[kk];
        }
        b[kk] = x;
        for i in 0..kk {
            let f = l[kk][i];
            for c in 0..K {
                b[i][c] -= f * x[c];
            }
        }
    }
}

/// Solve the symmetric positive definite system `A x = b` by an LDLᵀ factorisation
/// (no square roots); `None` when a pivot is not positive.
fn solve_spd<const N: usize>(mut a: [[f64; N]; N], mut b: [f64; N]) -> Option<[f64; N]> {
    let scale = (0..N).fold(0.0f64, |m, i| m.max(a[i][i].abs()));
    let mut inv_d = [0.0; N];
    for k in 0..N {
        let d = a[k][k];
        if !(d > 1e-14 * scale) {
            return None;
        }
        let id = 1.0 / d;
        inv_d[k] = id;
        let mut col = [0.0; N];
        for i in k + 1..N {
            col[i] = a[i][k];
        }
        for i in k + 1..N {
            let f = col[i] * id;
            for j in k + 1..=i {
                a[i][j] -= f * col[j];
            }
            b[i] -= f * b[k];
            a[i][k] = f;
        }
    }
    for k in (0..N).rev() {
        let mut x = b[k] * inv_d[k];
        for i in k + 1..N {
            x -= a[i][k] * b[i];
        }
        b[k] = x;
    }
    b.iter().all(|x| x.is_finite()).then_some(b)
}

/// Orthonormalise the 4 columns in place (classical Gram–Schmidt, done twice).
/// Returns false when the columns are (numerically) dependent.
fn orthonormalize<const D: usize>(x: &mut [[f64; 4]; D]) -> bool {
    let n0: f64 = x.iter().map(|row| row[0] * row[0]).sum();
    if !(n0 > 0.0 && n0.is_finite()) {
        return false;
    }
    let inv = 1.0 / n0.sqrt();
    for row in x.iter_mut() {
        row[0] *= inv;
    }
    for c in 1..4 {
        let mut before = 0.0;
        let mut after = 0.0;
        for pass in 0..2 {
            // projections on the previous (orthonormal) columns, and d[c] = |x_c|²
            let mut d = [0.0; 4];
            for row in x.iter() {
                let v = row[c];
                for p in 0..4 {
                    d[p] += row[p] * v;
                }
            }
            let norm2 = d[c];
            let mut removed = 0.0;
            for p in 0..4 {
                if p >= c {
                    d[p] = 0.0;
                }
                removed += d[p] * d[p];
            }
            for row in x.iter_mut() {
                let mut s = 0.0;
                for p in 0..4 {
                    s += d[p] * row[p];
                }
                row[c] -= s;
            }
            if pass == 0 {
                before = norm2;
            } else {
                // Pythagoras: what is left after removing the projections
                after = norm2 - removed;
            }
        }
        if !(after > 1e-28 * before) {
            return false;
        }
        let inv = 1.0 / after.sqrt();
        for row in x.iter_mut() {
            row[c] *= inv;
        }
    }
    true
}

/// Eigenvalues (ascending) and eigenvectors (columns) of a symmetric 4×4 matrix by
/// cyclic Jacobi rotations.
fn jacobi4(mut a: [[f64; 4]; 4]) -> ([f64; 4], [[f64; 4]; 4]) {
    // in pairs of disjoint rotations, which the processor can overlap
    const PAIRS: [(usize, usize); 6] = [(0, 1), (2, 3), (0, 2), (1, 3), (0, 3), (1, 2)];
    let mut v = [
        [1.0, 0.0, 0.0, 0.0],
        [0.0, 1.0, 0.0, 0.0],
        [0.0, 0.0, 1.0, 0.0],
        [0.0, 0.0, 0.0, 1.0],
    ];
    let total: f64 = a.iter().flatten().map(|e| e * e).sum();
    for _ in 0..12 {
        let mut rotated = false;
        for (p, q) in PAIRS {
            let apq = a[p][q];
            let diff = a[q][q] - a[p][p];
            // a rotation by less than 1e-18 rad, or an entry at rounding level: skip
            if apq.abs() <= 1e-18 * diff.abs() || apq * apq <= 1e-34 * total {
                continue;
            }
            rotated = true;
            // tan of the rotation angle, the root of t² + 2θt − 1 = 0 (θ = diff/2apq) of
            // smaller magnitude, without forming θ
            let t = 2.0 * apq * 1.0f64.copysign(diff) / (diff.abs() + (diff * diff + 4.0 * apq * apq).sqrt());
            let c = 1.0 / (t * t + 1.0).sqrt();
            let s = t * c;
            a[p][p] -= t * apq;
            a[q][q] += t * apq;
            a[p][q] = 0.0;
            a[q][p] = 0.0;
            for r in 0..4 {
                if r != p && r != q {
                    let (arp, arq) = (a[r][p], a[r][q]);
                    let (np, nq) = (c * arp - s * arq, s * arp + c * arq);
                    a[r][p] = np;
                    a[p][r] = np;
                    a[r][q] = nq;
                    a[q][r] = nq;
                }
            }
            for row in v.iter_mut() {
                let (vp, vq) = (row[p], row[q]);
                row[p] = c * vp - s * vq;
                row[q] = s * vp + c * vq;
            }
        }
        if !rotated {
            break;
        }
    }
    // sort ascending (insertion sort of 4 values, moving the eigenvector columns along)
    let mut values = [a[0][0], a[1][1], a[2][2], a[3][3]];
    for i in 1..4 {
        let mut j = i;
        while j > 0 && values[j - 1] > values[j] {
            values.swap(j - 1, j);
            for row in v.iter_mut() {
                row.swap(j - 1, j);
            }
            j -= 1;
        }
    }
    (values, v)
}

/// Rayleigh–Ritz on the span of the orthonormal columns of `x`: replaces them by the
/// Ritz vectors (ascending Ritz values) and returns the values and the residual norms
/// `|A x_k − θ_k x_k|`.
fn rayleigh_ritz<const D: usize>(a: &[[f64; D]; D], x: &mut [[f64; 4]; D]) -> ([f64; 4], [f64; 4]) {
    let mut ax = [[0.0; 4]; D];
    for i in 0..D {
        let mut s = [0.0; 4];
        for j in 0..D {
            let f = a[i][j];
            for c in 0..4 {
                s[c] += f * x[j][c];
            }
        }
        ax[i] = s;
    }
    let mut b = [[0.0; 4]; 4];
    for i in 0..D {
        for p in 0..4 {
            for q in 0..4 {
                b[p][q] += x[i][p] * ax[i][q];
            }
        }
    }
    for p in 0..4 {
        for q in p + 1..4 {
            let m = 0.5 * (b[p][q] + b[q][p]);
            b[p][q] = m;
            b[q][p] = m;
        }
    }
    let (theta, w) = jacobi4(b);
    let mut residual = [0.0; 4];
    for i in 0..D {
        let (xi, axi) = (x[i], ax[i]);
        let mut nx = [0.0; 4];
        let mut nax = [0.0; 4];
        for kk in 0..4 {
            for c in 0..4 {
                nx[c] += xi[kk] * w[kk][c];
                nax[c] += axi[kk] * w[kk][c];
            }
        }
        x[i] = nx;
        for c in 0..4 {
            let r = nax[c] - theta[c] * nx[c];
            residual[c] += r * r;
        }
    }
    (theta, residual.map(f64::sqrt))
}

/// Relative shift σ of the inverse iteration, as a fraction of the mean eigenvalue.
const SHIFT: f64 = 1e-9;
/// Converged when the smallest Ritz pair's residual is below this fraction of the mean
/// eigenvalue…
const EIGEN_TOLERANCE_FIRST: f64 = 1e-13;
/// …and the other three's below this one.
const EIGEN_TOLERANCE_REST: f64 = 1e-3;
/// Inverse iterations at most.
const MAX_ITERATIONS: usize = 24;

/// The 4 smallest eigenvalues (ascending) and their eigenvectors (the columns of a block)
/// of `A = MᵀM` as [`solve`] builds it (D = 9 or 12, see [`BlockFactor`] for the block
/// structure it relies on), by block inverse iteration on `A + σI` with Rayleigh–Ritz
/// steps.
fn smallest_eigenvectors<const D: usize>(a: &[[f64; D]; D]) -> Option<([f64; 4], [[f64; 4]; D])> {
    let mean = (0..D).map(|i| a[i][i]).sum::<f64>() / D as f64;
    if !(mean > 0.0 && mean.is_finite()) {
        return None;
    }
    // factor A + σI, enlarging σ if rounding makes the factorisation fail
    let mut shift = SHIFT * mean;
    let mut factor = None;
    for _ in 0..4 {
        factor = BlockFactor::new(a, shift);
        if factor.is_some() {
            break;
        }
        shift *= 1e3;
    }
    let factor = factor?;
    // (the start need not be orthonormal: the first solve is linear in it)
    let mut x = factor.start::<D>();
    let rest = EIGEN_TOLERANCE_REST * mean;
    let tolerance = [EIGEN_TOLERANCE_FIRST * mean, rest, rest, rest];
    let mut values = [0.0; 4];
    let mut iterations = 0;
    // (iteration count, residuals) at the last two Rayleigh–Ritz steps
    let mut last: Option<(usize, [f64; 4])> = None;
    let mut before_last: Option<(usize, [f64; 4])> = None;
    while iterations < MAX_ITERATIONS {
        // Rayleigh–Ritz and the convergence test after the first and the second
        // iteration, then after as many iterations as the observed rates of convergence
        // predict are still needed (the orthonormalisation keeps the dominant direction
        // in the first column, so the others lose no precision to it)
        let batch = match (before_last, last) {
            (Some((i0, r0)), Some((i1, r1))) => predicted_iterations(&r0, &r1, i1 - i0, &tolerance),
            _ => 1,
        };
        let batch = batch.clamp(1, MAX_ITERATIONS - iterations);
        for _ in 0..batch {
            factor.solve(&mut x);
            if !orthonormalize(&mut x) {
                return None;
            }
        }
        iterations += batch;
        let (theta, residual) = rayleigh_ritz(a, &mut x);
        values = theta;
        if residual.iter().zip(&tolerance).all(|(r, t)| r <= t) {
            break;
        }
        before_last = last;
        last = Some((iterations, residual));
    }
    x.iter().flatten().all(|e| e.is_finite()).then_some((values, x))
}

/// A fixed, generic start block: no structure shared with MᵀM.
fn generic_start<const D: usize>() -> [[f64; 4]; D] {
    std::array::from_fn(|i| {
        std::array::from_fn(|j| {
            let h = ((i * 4 + j) as u64 + 1).wrapping_mul(0x9E37_79B9_7F4A_7C15);
            ((h >> 11) as f64 / (1u64 << 53) as f64) - 0.5
        })
    })
}

/// `MᵀM + σI` factored by blocks. With the unknowns grouped by coordinate,
/// `MᵀM = [[G, 0, −Gx], [0, G, −Gy], [−Gx, −Gy, Gr]]` (NC×NC blocks, NC = D/3 control
/// points; in `MᵀM` itself the coordinates of each control point are adjacent). Block
/// elimination needs only NC×NC Cholesky factors: of `G + σI`, and of the Schur
/// complement `S = Gr + σI − Gx·P − Gy·Q` with `P = (G + σI)⁻¹Gx`, `Q = (G + σI)⁻¹Gy`.
/// Blocks are padded to 4×4 with the identity when NC = 3.
struct BlockFactor {
    nc: usize,
    /// Cholesky factor of `G + σI` and the reciprocals of its diagonal.
    g: ([[f64; 4]; 4], [f64; 4]),
    /// `[Gx | Gy]`.
    gxy: [[f64; 8]; 4],
    /// `[P | Q]`.
    pq: [[f64; 8]; 4],
    /// Cholesky factor of `S` and the reciprocals of its diagonal.
    s: ([[f64; 4]; 4], [f64; 4]),
}

impl BlockFactor {
    /// Factor `A + σI`; `None` when a factor is not positive definite.
    fn new<const D: usize>(a: &[[f64; D]; D], shift: f64) -> Option<BlockFactor> {
        let nc = D / 3;
        let mut g = [[0.0; 4]; 4];
        let mut gxy = [[0.0; 8]; 4];
        let mut s = [[0.0; 4]; 4];
        for j in 0..4 {
            for l in 0..4 {
                if j < nc && l < nc {
                    g[j][l] = a[3 * j][3 * l];
                    gxy[j][l] = -a[3 * j][3 * l + 2];
                    gxy[j][4 + l] = -a[3 * j + 1][3 * l + 2];
                    s[j][l] = a[3 * j + 2][3 * l + 2];
                }
            }
            if j < nc {
                g[j][j] += shift;
                s[j][j] += shift;
            } else {
                g[j][j] = 1.0;
                s[j][j] = 1.0;
            }
        }
        let ig = cholesky(&mut g)?;
        let mut pq = gxy;
        cholesky_solve(&g, &ig, &mut pq);
        for j in 0..nc {
            for l in 0..nc {
                for m in 0..nc {
                    s[j][l] -= gxy[j][m] * pq[m][l] + gxy[j][4 + m] * pq[m][4 + l];
                }
            }
        }
        // S is symmetric up to rounding: use its lower triangle
        let is = cholesky(&mut s)?;
        Some(BlockFactor {
            nc,
            g: (g, ig),
            gxy,
            pq,
            s: (s, is),
        })
    }

    /// Solve `(A + σI) Y = X` in place for the 4 columns of `x`.
    fn solve<const D: usize>(&self, x: &mut [[f64; 4]; D]) {
        let nc = self.nc;
        let mut hx = [[0.0; 4]; 4];
        let mut hy = [[0.0; 4]; 4];
        let mut w = [[0.0; 4]; 4];
        for j in 0..nc {
            hx[j] = x[3 * j];
            hy[j] = x[3 * j + 1];
            w[j] = x[3 * j + 2];
        }
        cholesky_solve(&self.g.0, &self.g.1, &mut hx);
        cholesky_solve(&self.g.0, &self.g.1, &mut hy);
        // w = bz + Gx hx + Gy hy, z = S⁻¹ w
        for j in 0..nc {
            for m in 0..nc {
                let (fx, fy) = (self.gxy[j][m], self.gxy[j][4 + m]);
                for c in 0..4 {
                    w[j][c] += fx * hx[m][c] + fy * hy[m][c];
                }
            }
        }
        cholesky_solve(&self.s.0, &self.s.1, &mut w);
        // x = hx + P z, y = hy + Q z
        for j in 0..nc {
            let (mut px, mut py) = (hx[j], hy[j]);
            for m in 0..nc {
                let (fp, fq) = (self.pq[j][m], self.pq[j][4 + m]);
                for c in 0..4 {
                    px[c] += fp * w[m][c];
                    py[c] += fq * w[m][c];
                }
            }
            x[3 * j] = px;
            x[3 * j + 1] = py;
            x[3 * j + 2] = w[j];
        }
    }

    /// A start block close to the wanted eigenvectors: an eigenvector `(p, q, r)` of
    /// `MᵀM` with a small eigenvalue λ has `p = (G − λ)⁻¹Gx r` and `q = (G − λ)⁻¹Gy r`,
    /// so the span of `(P r, Q r, r)` holds every such eigenvector up to a relative error
    /// of the order of λ over the smallest eigenvalue of G (for 3 control points, a
    /// generic fourth column completes the block).
    fn start<const D: usize>(&self) -> [[f64; 4]; D] {
        let mut x = generic_start::<D>();
        for j in 0..self.nc {
            for k in 0..self.nc {
                x[3 * j][k] = self.pq[j][k];
                x[3 * j + 1][k] = self.pq[j][4 + k];
                x[3 * j + 2][k] = if j == k { 1.0 } else { 0.0 };
            }
        }
        x
    }
}

/// Iterations still needed for every residual to reach its tolerance, extrapolating the
/// geometric decrease observed from `r0` to `r1` over `span` iterations (1 to 8).
fn predicted_iterations(r0: &[f64; 4], r1: &[f64; 4], span: usize, tolerance: &[f64; 4]) -> usize {
    let mut needed = 1.0f64;
    for k in 0..4 {
        if r1[k] <= tolerance[k] {
            continue;
        }
        let rate = (r1[k] / r0[k]).powf(1.0 / span as f64);
        let m = if rate > 0.0 && rate < 0.9 {
            (tolerance[k] / r1[k]).ln() / rate.ln()
        } else {
            4.0
        };
        needed = needed.max(m.ceil());
    }
    needed.min(8.0) as usize
}

/// Least-squares solution of `A s = b` (R ≥ C) from the normal equations, for the small
/// well-conditioned systems that only start Gauss–Newton; `None` when `AᵀA` is singular.
fn normal_least_squares<const R: usize, const C: usize>(rows: &[[f64; C]; R], rhs: &[f64; R]) -> Option<[f64; C]> {
    if R < C {
        return None;
    }
    let mut ata = [[0.0; C]; C];
    let mut atb = [0.0; C];
    for (row, b) in rows.iter().zip(rhs) {
        for i in 0..C {
            for j in 0..C {
                ata[i][j] += row[i] * row[j];
            }
            atb[i] += row[i] * b;
        }
    }
    solve_spd(ata, atb)
}

/// Least-squares solution of `A s = b` (R ≥ C) by Householder QR; `None` when `A` is
/// (numerically) rank deficient.
fn least_squares<const R: usize, const C: usize>(rows: &[[f64; C]; R], rhs: &[f64; R]) -> Option<[f64; C]> {
    if R < C {
        return None;
    }
    let mut a = *rows;
    let mut b = *rhs;
    let scale = a.iter().flatten().fold(0.0f64, |m, x| m.max(x.abs()));
    if !(scale > 0.0 && scale.is_finite()) {
        return None;
    }
    for j in 0..C {
        let norm = (j..R).map(|i| a[i][j] * a[i][j]).sum::<f64>().sqrt();
        if !(norm > 1e-13 * scale) {
            return None;
        }
        let alpha = -norm.copysign(a[j][j]);
        // v = a[j..][j] − α e_j, H = I − 2 v vᵀ / vᵀv
        let v0 = a[j][j] - alpha;
        let vtv = v0 * v0 + (j + 1..R).map(|i| a[i][j] * a[i][j]).sum::<f64>();
        a[j][j] = v0;
        for c in j + 1..C {
            let dot: f64 = (j..R).map(|i| a[i][j] * a[i][c]).sum();
            let f = 2.0 * dot / vtv;
            for i in j..R {
                a[i][c] -= f * a[i][j];
            }
        }
        let dot: f64 = (j..R).map(|i| a[i][j] * b[i]).sum();
        let f = 2.0 * dot / vtv;
        for i in j..R {
            b[i] -= f * a[i][j];
        }
        a[j][j] = alpha;
    }
    let mut s = [0.0; C];
    for j in (0..C).rev() {
        let mut t = b[j];
        for c in j + 1..C {
            t -= a[j][c] * s[c];
        }
        s[j] = t / a[j][j];
    }
    s.iter().all(|x| x.is_finite()).then_some(s)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::{Camera, PixelNoise};
    use crate::geometry::{pose_distance, pose_from_vector, PoseVector};
    use crate::target::Target;
    use nalgebra::{Matrix4, Matrix6, SMatrix, SVector, SymmetricEigen, Vector6};
    use proptest::prelude::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;
    use std::f64::consts::{FRAC_PI_2, PI};

    fn intrinsics() -> Intrinsics {
        Camera::default().intrinsics()
    }

    fn epnp() -> Epnp {
        Epnp::new(EpnpParams::default())
    }

    fn epnp_gn() -> Epnp {
        Epnp::new(EpnpParams {
            gauss_newton: true,
            ..EpnpParams::default()
        })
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

    fn assert_recovers(est: &mut Epnp, truth: &Pose, object: &[Point3<f64>], tol: f64) {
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

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(3000))]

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
            assert_recovers(&mut epnp(), &truth, &cube, 1e-6);
            assert_recovers(&mut epnp_gn(), &truth, &cube, 1e-6);
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(1000))]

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
            assert_recovers(&mut epnp(), &truth, &object, 1e-6);
            assert_recovers(&mut epnp_gn(), &truth, &object, 1e-6);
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
                assert_recovers(&mut epnp(), &truth, object, 1e-6);
                assert_recovers(&mut epnp_gn(), &truth, object, 1e-6);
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
            assert_recovers(&mut epnp(), &truth, &object, 1e-6);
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
            assert_recovers(&mut epnp(), &truth, &cube, 1e-6);
            assert_recovers(&mut epnp_gn(), &truth, &cube, 1e-6);
        }
    }

    /// 1 px noise, cube 0.5 m away, 500 trials: the refinement is not worse on average.
    #[test]
    fn gauss_newton_is_not_worse_under_noise() {
        let k = intrinsics();
        let cube = Target::cube(0.1).points3();
        let noise = PixelNoise { sigma: 1.0 };
        let mut rng = ChaCha8Rng::seed_from_u64(2016);
        // mean and mean-square translation (m) and rotation (rad) errors
        let (mut plain, mut refined) = ([0.0; 4], [0.0; 4]);
        let (mut iterations, trials) = (0, 500);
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
        println!("{:.2} Gauss–Newton steps on average", iterations as f64 / trials as f64);
        assert!(refined[0] <= plain[0] && refined[1] <= plain[1]);
        // and both are of the order of the Cramér–Rao bound (2.04 mm, 9.30 mrad)
        assert!(plain[0] < 3.0 * 2.04e-3 && plain[1] < 3.0 * 9.30e-3);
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
        for est in [&mut epnp(), &mut epnp_gn()] {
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
        for est in [&mut epnp(), &mut epnp_gn()] {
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
            for est in [&mut epnp(), &mut epnp_gn()] {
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
        let p: EpnpParams = serde_json::from_str(r#"{"gauss_newton": true}"#).unwrap();
        assert_eq!(
            p,
            EpnpParams {
                gauss_newton: true,
                ..EpnpParams::default()
            }
        );
        assert!(serde_json::from_str::<EpnpParams>(r#"{"gn_iters": 3}"#).is_err());
        let json = serde_json::to_string(&EpnpParams::default()).unwrap();
        assert_eq!(
            serde_json::from_str::<EpnpParams>(&json).unwrap(),
            EpnpParams::default()
        );
    }

    #[test]
    fn subspace_iteration_matches_a_full_eigendecomposition() {
        let k = intrinsics();
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let noise = PixelNoise { sigma: 1.0 };
        let cube = Target::cube(0.1).points3();
        for trial in 0..300 {
            let depth = rng.random_range(0.3..3.0);
            let truth = random_pose(&mut rng, depth);
            let sigma = if trial % 2 == 0 {
                noise
            } else {
                PixelNoise { sigma: 0.0 }
            };
            let image: Vec<_> = project(&k, &truth, &cube)
                .into_iter()
                .map(|p| sigma.apply(p, &mut rng))
                .collect();
            let mtm = build_mtm(&k, &cube, &image);
            let (values, v) = smallest_eigenvectors(&to_array(&mtm)).unwrap();
            let v = SMatrix::<f64, 12, 4>::from_fn(|r, c| v[r][c]);
            let full = SymmetricEigen::new(mtm);
            let mut order: Vec<usize> = (0..12).collect();
            order.sort_by(|&a, &b| full.eigenvalues[a].total_cmp(&full.eigenvalues[b]));
            let mean = mtm.trace() / 12.0;
            // the contract: residuals below 1e-13 (smallest pair) and 1e-3 (the others)
            // of the mean eigenvalue
            let a = mtm;
            for i in 0..4 {
                let residual = (a * v.column(i) - v.column(i) * values[i]).norm();
                let tol = if i == 0 {
                    EIGEN_TOLERANCE_FIRST
                } else {
                    EIGEN_TOLERANCE_REST
                };
                assert!(residual <= tol * mean, "{i}: residual {residual:e}");
            }
            // Ritz values: the smallest exact, the others upper bounds close to the truth
            assert!((values[0] - full.eigenvalues[order[0]]).abs() < 1e-12 * mean);
            for i in 1..4 {
                let reference = full.eigenvalues[order[i]];
                assert!(values[i] >= reference - 1e-12 * mean && values[i] - reference < 1e-4 * mean);
            }
            // the smallest eigenvector, up to sign, when it is separated from the next
            let v0 = full.eigenvectors.column(order[0]);
            if full.eigenvalues[order[1]] - full.eigenvalues[order[0]] > 1e-3 * mean {
                let off = (v.column(0) - v0).norm().min((v.column(0) + v0).norm());
                assert!(off < 1e-9, "smallest eigenvector off by {off:e}");
            }
            // the 4-D subspace, when it is separated from the fifth eigenvalue
            if full.eigenvalues[order[4]] - full.eigenvalues[order[3]] > 0.05 * mean {
                let basis = SMatrix::<f64, 12, 4>::from_fn(|r, c| full.eigenvectors[(r, order[c])]);
                let overlap = (basis.transpose() * v).norm_squared();
                assert!(4.0 - overlap < 2e-3, "subspace overlap {overlap}");
            }
        }
    }

    /// With the fast eigensolver EPnP gives the poses a full eigendecomposition gives.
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
                let b = epnp_pose(&k, object, &image, full_eigen::<9>, full_eigen::<12>).unwrap();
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
            // (Gauss–Newton on the betas stops at steps of 1e-5: differences of that order)
            assert!(
                median < 1e-5 && p99 < 1e-3,
                "median {median:e}, 99th percentile {p99:e}"
            );
            assert!((fast / full - 1.0).abs() < 0.01, "squared errors {fast} vs {full}");
        }
    }

    #[test]
    fn polar_rotation_matches_the_svd() {
        let mut rng = ChaCha8Rng::seed_from_u64(21);
        for i in 0..2000 {
            let mut h = Matrix3::from_fn(|_, _| rng.random_range(-1.0..1.0));
            if i % 4 == 0 {
                // near a rotation, as for good EPnP candidates
                let r = UnitQuaternion::from_euler_angles(1.0, -0.5, 2.0).to_rotation_matrix();
                h = r.matrix() * 3.0 + h * 0.1;
            } else if i % 4 == 1 {
                // rank 2, as for planar objects
                let c = h.column(0) + h.column(1) * 0.5;
                h.set_column(2, &c);
            }
            let a = rotation_from_cross_covariance(&h);
            let b = nearest_rotation(&h);
            assert_eq!(a.is_some(), b.is_some());
            if let (Some(a), Some(b)) = (a, b) {
                assert!((a.matrix() - b.matrix()).norm() < 1e-9, "{h}");
                assert!((a.matrix().determinant() - 1.0).abs() < 1e-12);
            }
        }
        assert!(rotation_from_cross_covariance(&Matrix3::zeros()).is_none());
    }

    /// A target straddling the camera plane: the pose that fits puts points behind it.
    #[test]
    fn points_behind_the_camera_are_refused() {
        let k = intrinsics();
        let cube = Target::cube(0.1).points3();
        let truth = pose_from_vector(&PoseVector::new(0.01, -0.02, 0.02, 0.3, 0.2, 0.1));
        let image = project(&k, &truth, &cube);
        for est in [&mut epnp(), &mut epnp_gn()] {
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
            for est in [&mut epnp(), &mut epnp_gn()] {
                if let Ok(e) = est.estimate(&k, object, pixels) {
                    assert!(crate::geometry::pose_is_finite(&e.camera_from_target));
                    assert!(e.reprojection_rms_px.is_some_and(f64::is_finite));
                }
            }
        }
    }

    #[test]
    fn spd_solver() {
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        for _ in 0..100 {
            let g = Matrix6::from_fn(|_, _| rng.random_range(-1.0..1.0));
            let m = g * g.transpose() + Matrix6::identity() * 0.1;
            let b = Vector6::from_fn(|_, _| rng.random_range(-1.0..1.0));
            let x = solve_spd(to_array(&m), std::array::from_fn(|i| b[i])).unwrap();
            assert!((m * Vector6::from(x) - b).norm() < 1e-10);
        }
        let not_pd = [[1.0, 2.0], [2.0, 1.0]];
        assert!(solve_spd(not_pd, [1.0, 1.0]).is_none());
    }

    /// The reference eigensolver: nalgebra's full symmetric eigendecomposition.
    fn full_eigen<const D: usize>(a: &[[f64; D]; D]) -> Option<([f64; 4], [[f64; 4]; D])> {
        let full = nalgebra::DMatrix::from_fn(D, D, |i, j| a[i][j]).symmetric_eigen();
        let mut order: Vec<usize> = (0..D).collect();
        order.sort_by(|&x, &y| full.eigenvalues[x].total_cmp(&full.eigenvalues[y]));
        Some((
            std::array::from_fn(|c| full.eigenvalues[order[c]]),
            std::array::from_fn(|r| std::array::from_fn(|c| full.eigenvectors[(r, order[c])])),
        ))
    }

    fn to_array<const R: usize, const C: usize>(m: &SMatrix<f64, R, C>) -> [[f64; C]; R] {
        std::array::from_fn(|i| std::array::from_fn(|j| m[(i, j)]))
    }

    /// MᵀM of the cube seen in `image`, built from M itself (not as [`solve`] does).
    fn build_mtm(k: &Intrinsics, object: &[Point3<f64>], image: &[Point2<f64>]) -> SMatrix<f64, 12, 12> {
        let frame = principal_frame(object).unwrap();
        // M itself, row by row, from the barycentric coordinates
        let mut mtm = SMatrix::<f64, 12, 12>::zeros();
        for (p, m) in object.iter().zip(image) {
            let d = p.coords - frame.centroid;
            let mut a = [1.0, 0.0, 0.0, 0.0];
            for j in 1..4 {
                a[j] = frame.axes[j - 1].dot(&d) / frame.spread[j - 1];
                a[0] -= a[j];
            }
            let n = k.normalize(m);
            let mut r1 = SVector::<f64, 12>::zeros();
            let mut r2 = SVector::<f64, 12>::zeros();
            for j in 0..4 {
                r1[3 * j] = a[j];
                r1[3 * j + 2] = -a[j] * n.x;
                r2[3 * j + 1] = a[j];
                r2[3 * j + 2] = -a[j] * n.y;
            }
            mtm += r1 * r1.transpose() + r2 * r2.transpose();
        }
        mtm
    }

    #[test]
    fn jacobi_matches_nalgebra() {
        let mut rng = ChaCha8Rng::seed_from_u64(8);
        for _ in 0..100 {
            let g = Matrix4::from_fn(|_, _| rng.random_range(-1.0..1.0));
            let a = g * g.transpose();
            let (values, v) = jacobi4(to_array(&a));
            let v = Matrix4::from_fn(|r, c| v[r][c]);
            let values = nalgebra::Vector4::from(values);
            let mut reference: Vec<f64> = a.symmetric_eigenvalues().iter().copied().collect();
            reference.sort_by(f64::total_cmp);
            for i in 0..4 {
                assert!((values[i] - reference[i]).abs() < 1e-12);
            }
            assert!((v * Matrix4::from_diagonal(&values) * v.transpose() - a).norm() < 1e-12);
            assert!((v.transpose() * v - Matrix4::identity()).norm() < 1e-12);
        }
    }

    #[test]
    fn least_squares_solves_small_systems() {
        let rows = [[1.0, 2.0], [3.0, 4.0], [5.0, 7.0]];
        let s = [0.5, -1.5];
        let rhs: [f64; 3] = std::array::from_fn(|i| rows[i][0] * s[0] + rows[i][1] * s[1]);
        let x = least_squares(&rows, &rhs).unwrap();
        assert!((x[0] - s[0]).abs() < 1e-12 && (x[1] - s[1]).abs() < 1e-12);
        assert!(least_squares(&[[1.0, 2.0], [2.0, 4.0], [3.0, 6.0]], &rhs).is_none());
        let mut m = Matrix6::<f64>::identity() * 2.0;
        m[(0, 5)] = 0.5;
        m[(5, 0)] = 0.5;
        m[(2, 3)] = -0.7;
        m[(3, 2)] = -0.7;
        let mut l = to_array(&m);
        let inv = cholesky(&mut l).unwrap();
        let rhs = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0];
        let mut b = rhs.map(|e| [e, -e]);
        cholesky_solve(&l, &inv, &mut b);
        for c in 0..2 {
            let x = Vector6::from_fn(|i, _| b[i][c]);
            let sign = if c == 0 { 1.0 } else { -1.0 };
            assert!((m * x - Vector6::from(rhs) * sign).norm() < 1e-12);
        }
        assert!(cholesky(&mut to_array(&(-m))).is_none());
    }
}
