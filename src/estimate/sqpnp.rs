//! SQPnP — G. Terzakis & M. Lourakis, "A Consistently Fast and Globally Optimal
//! Solution to the Perspective-n-Point Problem", ECCV 2020 (LNCS 12346, pp. 478–494).
//!
//! # The method
//!
//! - **The error.** For a correspondence of object point `M_i` (target frame) and
//!   normalised image point `(x_i, y_i)`, the camera-frame point `R·M_i + t` is off its
//!   line of sight by `e_i = A_i·(R·M_i + t)`, `A_i = [[1, 0, −x_i], [0, 1, −y_i]]`: the
//!   offset measured parallel to the image plane at the point's depth (`Z_i` times its
//!   reprojection error in normalised coordinates). SQPnP minimises `Σ_i |e_i|²` over
//!   rotations — a squared object-space error.
//! - **Eliminating t.** With `r` the 9 entries of `R` row by row, `R·M_i = B_i·r`; the
//!   optimal `t` for a given `r` is linear, `t = P·r`,
//!   `P = −(Σ Q_i)⁻¹·Σ Q_i·B_i`, `Q_i = A_iᵀA_i`, and the error is the quadratic form
//!   `rᵀ·Ω·r` with `Ω = Σ B_iᵀQ_iB_i + (Σ Q_i·B_i)ᵀ·P` (9 × 9, positive semi-definite).
//! - **The starting points** (§4 of the paper). The global minimum over SO(3) lies in the
//!   basin of the rotation nearest to `±√3·e` for an eigenvector `e` of `Ω` with one of
//!   the smallest eigenvalues: those of its near-null space (all of them when it has
//!   several dimensions — 4 points, or noise-free data — else the smallest), and then
//!   the next ones for as long as the best error found exceeds `3·λ` of the next
//!   eigenvalue `λ` (no rotation in the span of the remaining ones can do better). The
//!   near-null space and the eigenvalue estimates come from a column-pivoted QR of `Ω`
//!   (the rank-revealing route of the authors' code), not a full eigendecomposition.
//!   Not in the paper: every eigenvector whose eigenvalue estimate is within 10× of the
//!   smallest starts SQP too — a cluster of small eigenvalues (a planar or distant target)
//!   can hide the global minimum in the basin of the second or third, which the `3·λ`
//!   rule on the estimates then skips (a test found such a view of a planar grid).
//! - **SQP** (§4.1). From each start, sequential quadratic programming on
//!   `min rᵀΩr` subject to the six orthonormality constraints `R·Rᵀ = I`: each step
//!   minimises the quadratic objective exactly under the constraints linearised at the
//!   current `r` (see [`sqp_step`] for how the affine set of admissible steps is
//!   parametrised). It stops when `|δ|² < 10⁻¹⁰` (at most 15 steps); the result is
//!   projected onto SO(3). (Not in the paper: a run whose steps are already small while
//!   its error is still above twice the best found so far is abandoned, as it can no
//!   longer end below it; the starts nearer a rotation run first.)
//! - **The answer**: of the solutions that put every point in front of the camera, the
//!   one of smallest error (the authors' code asks this of the centroid, or of most
//!   points).
//!
//! # Planar targets
//!
//! For coplanar points the object frame is first turned so that the plane is `z = 0`:
//! the third column of `R` then drops out of the error and `Ω` has three zero
//! eigenvalues that say nothing about the pose. The starting points come from the
//! 6 × 6 block of `Ω` on the first two columns (scaled to `|c1|² + |c2|² = 2`, the third
//! column completed as `c1 × c2`, both signs, and `2·λ` in the stopping rule); SQP then
//! runs on the full problem as above. Non-planar points are only centred.
//!
//! SQPnP needs 3 points at least (with 3, P3P's up to four poses all have zero error and
//! the one found first among them is returned). [`PoseEstimate::iterations`] is the
//! number of SQP steps of the solution returned.
#![allow(clippy::needless_range_loop)]

use super::linalg::{nearest_rotation_of_any, polar_rotation, solve_spd, PivotedQr};
use super::{check_input, finish, principal_frame, EstimateError, PoseEstimate, PoseEstimator, Refine};
use crate::camera::Intrinsics;
use crate::geometry::Pose;
use nalgebra::{Isometry3, Matrix3, Point2, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

/// SQPnP's parameters.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SqpnpParams {
    /// Refine the pose afterwards on the reprojection error (`"lm"`).
    pub refine: Refine,
}

/// The SQPnP estimator (stateless).
#[derive(Debug, Clone, Default)]
pub struct Sqpnp;

impl Sqpnp {
    /// A new estimator.
    ///
    /// ```
    /// use vservo::estimate::{Sqpnp, PoseEstimator};
    /// use vservo::camera::Camera;
    /// use vservo::geometry::{pose_from_vector, pose_distance, PoseVector};
    /// let k = Camera::default().intrinsics();
    /// let object = vservo::target::Target::cube(0.1).points3();
    /// let truth = pose_from_vector(&PoseVector::new(0.02, -0.01, 0.5, 0.3, 0.2, -0.1));
    /// let image: Vec<_> = object.iter().map(|p| k.project(&(truth * p))).collect();
    /// let est = Sqpnp::new().estimate(&k, &object, &image).unwrap();
    /// let (dt, dr) = pose_distance(&est.camera_from_target, &truth);
    /// assert!(dt < 1e-9 && dr < 1e-9);
    /// ```
    pub fn new() -> Self {
        Sqpnp
    }
}

const MIN_POINTS: usize = 3;
/// SQP steps at most per start.
const SQP_MAX_ITERATIONS: usize = 15;
/// SQP stops when `|δ|²` falls below this.
const SQP_SQUARED_TOLERANCE: f64 = 1e-10;
/// A `|R_kk|` of the pivoted QR below this fraction of `trace Ω` counts as zero.
const NULL_TOLERANCE: f64 = 1e-10;
/// Eigenvectors whose eigenvalue estimate is within this factor of the smallest start
/// SQP runs too.
const CLUSTER: f64 = 10.0;
/// An eigenvector this close to orthonormality (squared error) is a solution as it is.
const ORTHOGONALITY_SQUARED_ERROR: f64 = 1e-8;

/// Entries of `r` (row-major `R`) on the first two columns: the planar problem's.
const PLANAR_INDEX: [usize; 6] = [0, 1, 3, 4, 6, 7];

impl PoseEstimator for Sqpnp {
    fn name(&self) -> &'static str {
        "sqpnp"
    }

    fn estimate(
        &mut self,
        intrinsics: &Intrinsics,
        object_points: &[Point3<f64>],
        image_points: &[Point2<f64>],
    ) -> Result<PoseEstimate, EstimateError> {
        check_input(self.name(), MIN_POINTS, intrinsics, object_points, image_points)?;
        let (pose, steps) = sqpnp_pose(intrinsics, object_points, image_points)?;
        finish(intrinsics, pose, object_points, image_points, steps)
    }
}

/// The quadratic form of the problem and what is needed to undo its frame.
struct Problem {
    omega: [[f64; 9]; 9],
    /// `t = P·r`.
    p: [[f64; 9]; 3],
    /// The object points in the problem's frame.
    points: Vec<Vector3<f64>>,
    planar: bool,
}

/// SQPnP on checked input: the pose and the SQP steps of its solution.
fn sqpnp_pose(
    k: &Intrinsics,
    object_points: &[Point3<f64>],
    image_points: &[Point2<f64>],
) -> Result<(Pose, usize), EstimateError> {
    let frame = principal_frame(object_points)?;
    // object frame → problem frame: centred, and for a plane turned so that it is z = 0
    let basis = if frame.planar {
        Matrix3::from_columns(&frame.axes)
    } else {
        Matrix3::identity()
    };
    let to_problem = basis.transpose();
    let points: Vec<Vector3<f64>> = object_points
        .iter()
        .map(|p| to_problem * (p.coords - frame.centroid))
        .collect();
    let problem = build(k, points, image_points, frame.planar)?;
    let best = search(&problem)?;
    // p_c = R·Bᵀ(p − c) + t
    let rotation = best.rotation * to_problem;
    let translation = best.translation - rotation * frame.centroid;
    let pose = Isometry3::from_parts(
        Translation3::from(translation),
        UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(rotation)),
    );
    Ok((pose, best.steps))
}

/// Ω and P from the correspondences (points already in the problem's frame).
fn build(
    k: &Intrinsics,
    points: Vec<Vector3<f64>>,
    image_points: &[Point2<f64>],
    planar: bool,
) -> Result<Problem, EstimateError> {
    let mut omega = [[0.0; 9]; 9];
    let mut qa = [[0.0; 9]; 3];
    let (mut sx, mut sy, mut ss) = (0.0, 0.0, 0.0);
    let (ifx, ify) = (1.0 / k.fx, 1.0 / k.fy);
    for (m, px) in points.iter().zip(image_points) {
        let x = (px.x - k.cx) * ifx;
        let y = (px.y - k.cy) * ify;
        let s = x * x + y * y;
        sx += x;
        sy += y;
        ss += s;
        let mm = m * m.transpose();
        for a in 0..3 {
            for b in a..3 {
                let v = mm[(a, b)];
                omega[a][b] += v;
                omega[a][6 + b] -= x * v;
                omega[3 + a][6 + b] -= y * v;
                omega[6 + a][6 + b] += s * v;
            }
            qa[0][a] += m[a];
            qa[0][6 + a] -= x * m[a];
            qa[1][6 + a] -= y * m[a];
            qa[2][6 + a] += s * m[a];
        }
    }
    // the remaining entries by symmetry and repetition
    for a in 0..3 {
        for b in a..3 {
            omega[3 + a][3 + b] = omega[a][b];
            // lower triangles of the off-diagonal 3×3 blocks equal their transposes'
            omega[b][6 + a] = omega[a][6 + b];
            omega[3 + b][6 + a] = omega[3 + a][6 + b];
        }
    }
    for a in 0..3 {
        qa[1][3 + a] = qa[0][a];
        qa[2][a] = qa[0][6 + a];
        qa[2][3 + a] = qa[1][6 + a];
    }
    for i in 0..9 {
        for j in 0..i {
            omega[i][j] = omega[j][i];
        }
    }
    // ΣQ_i = [[n, 0, −Σx], [0, n, −Σy], [−Σx, −Σy, Σ(x² + y²)]]
    let n = points.len() as f64;
    let q = Matrix3::new(n, 0.0, -sx, 0.0, n, -sy, -sx, -sy, ss);
    let q_inv = q
        .try_inverse()
        .filter(|m| m.iter().all(|v| v.is_finite()))
        .filter(|_| q.determinant() > 1e-12 * n * n * n)
        .ok_or(EstimateError::Degenerate {
            what: "the image points coincide",
        })?;
    // P = −Q⁻¹·QA, Ω += QAᵀ·P
    let mut p = [[0.0; 9]; 3];
    for i in 0..3 {
        for j in 0..9 {
            p[i][j] = -(q_inv[(i, 0)] * qa[0][j] + q_inv[(i, 1)] * qa[1][j] + q_inv[(i, 2)] * qa[2][j]);
        }
    }
    for i in 0..9 {
        for j in 0..9 {
            omega[i][j] += qa[0][i] * p[0][j] + qa[1][i] * p[1][j] + qa[2][i] * p[2][j];
        }
    }
    // symmetric up to rounding: make it exactly so
    for i in 0..9 {
        for j in 0..i {
            let m = 0.5 * (omega[i][j] + omega[j][i]);
            omega[i][j] = m;
            omega[j][i] = m;
        }
    }
    if !omega.iter().flatten().chain(p.iter().flatten()).all(|v| v.is_finite()) {
        return Err(EstimateError::InvalidInput {
            what: "numbers too large: the error matrix overflows",
        });
    }
    Ok(Problem {
        omega,
        p,
        points,
        planar,
    })
}

/// A solution in the problem's frame.
#[derive(Debug, Clone, Copy)]
struct Solution {
    rotation: Matrix3<f64>,
    translation: Vector3<f64>,
    cost: f64,
    steps: usize,
}

/// The pivoted QR of Ω, or of its 6 × 6 block on the first two columns of `R` (on the
/// stack, for one call).
#[allow(clippy::large_enum_variant)]
enum NullSpace {
    Planar(PivotedQr<6>),
    General(PivotedQr<9>),
}

/// The starting points, SQP from each, and the best solution in front of the camera.
fn search(problem: &Problem) -> Result<Solution, EstimateError> {
    let trace: f64 = (0..9).map(|i| problem.omega[i][i]).sum();
    if !(trace > 0.0) {
        return Err(EstimateError::Degenerate {
            what: "the correspondences do not determine a pose",
        });
    }
    // near-null vectors of Ω (or of its 6×6 block for a plane), smallest last
    let qr = if problem.planar {
        let block: [[f64; 6]; 6] =
            std::array::from_fn(|i| std::array::from_fn(|j| problem.omega[PLANAR_INDEX[i]][PLANAR_INDEX[j]]));
        NullSpace::Planar(PivotedQr::new(&block))
    } else {
        NullSpace::General(PivotedQr::new(&problem.omega))
    };
    let (values, dim, scale2): (&[f64], usize, f64) = match &qr {
        NullSpace::Planar(q) => (&q.diag, 6, 2.0),
        NullSpace::General(q) => (&q.diag, 9, 3.0),
    };
    let vector = |c: usize| -> [f64; 9] {
        match &qr {
            NullSpace::Planar(q) => {
                let column = q.q_column(c);
                let mut e = [0.0; 9];
                for (k, &i) in PLANAR_INDEX.iter().enumerate() {
                    e[i] = column[k];
                }
                e
            }
            NullSpace::General(q) => q.q_column(c),
        }
    };
    let tolerance = NULL_TOLERANCE * trace;
    let mut null = 1;
    while null < dim && values[dim - 1 - null] < tolerance {
        null += 1;
    }
    if null > dim - 3 {
        return Err(EstimateError::Degenerate {
            what: "the correspondences do not determine a pose",
        });
    }
    let mut best: Option<Solution> = None;
    for c in dim - null..dim {
        try_eigenvector(problem, &vector(c), scale2, &mut best);
    }
    // the next eigenvectors, while the best error found does not rule them out, and
    // every one whose eigenvalue is close to the smallest (a cluster of small
    // eigenvalues: a planar or distant target, whose poses the error hardly tells apart)
    let smallest = values[dim - null];
    let mut c = dim - null;
    while c > 1 {
        c -= 1;
        let cost = best.map_or(f64::INFINITY, |b| b.cost);
        if !(cost > scale2 * values[c] || values[c] <= CLUSTER * smallest) {
            break;
        }
        try_eigenvector(problem, &vector(c), scale2, &mut best);
    }
    best.ok_or(EstimateError::BehindCamera)
}

/// The solutions started from one eigenvector (both signs).
fn try_eigenvector(problem: &Problem, e: &[f64; 9], scale2: f64, best: &mut Option<Solution>) {
    let s = scale2.sqrt();
    let mut r: [f64; 9] = e.map(|v| v * s);
    if problem.planar {
        // complete the third column as c1 × c2
        let c1 = Vector3::new(r[0], r[3], r[6]);
        let c2 = Vector3::new(r[1], r[4], r[7]);
        let c3 = c1.cross(&c2);
        r[2] = c3.x;
        r[5] = c3.y;
        r[8] = c3.z;
    }
    let orthogonal = orthogonality_error(&r) < ORTHOGONALITY_SQUARED_ERROR;
    // the sign nearer a rotation first: its solution bounds the other run
    let signs = if det(&r) >= 0.0 { [1.0, -1.0] } else { [-1.0, 1.0] };
    for sign in signs {
        let bound = best.map_or(f64::INFINITY, |b| b.cost);
        let start: [f64; 9] = if problem.planar && sign < 0.0 {
            // (−c1, −c2, c1 × c2): a rotation again when the first is
            std::array::from_fn(|i| if i % 3 == 2 { r[i] } else { -r[i] })
        } else {
            r.map(|v| v * sign)
        };
        let candidate = if orthogonal {
            // already a rotation (noise-free data): one SQP step polishes it; of ±R in
            // 3-D only one is a rotation
            if det(&start) > 0.0 {
                polar_rotation(&to_matrix(&start)).and_then(|m| run_sqp(&problem.omega, m.matrix(), bound))
            } else {
                None
            }
        } else {
            let b = if problem.planar {
                // fit the first two columns only
                let mut m = to_matrix(&start);
                m.set_column(2, &Vector3::zeros());
                m
            } else {
                to_matrix(&start)
            };
            nearest_rotation_of_any(&b).and_then(|r0| run_sqp(&problem.omega, r0.matrix(), bound))
        };
        if let Some((rotation, steps)) = candidate {
            consider(problem, rotation, steps, best);
        }
    }
}

/// Keep a solution if it is in front of the camera and better than the best so far.
fn consider(problem: &Problem, rotation: Matrix3<f64>, steps: usize, best: &mut Option<Solution>) {
    let r = from_matrix(&rotation);
    let mut translation = Vector3::zeros();
    for i in 0..3 {
        translation[i] = (0..9).map(|j| problem.p[i][j] * r[j]).sum();
    }
    // cheirality: every point in front of the camera (the line of sight of the error
    // extends behind it too, where the image is the same)
    let in_front = problem.points.iter().all(|m| (rotation * m).z + translation.z > 0.0);
    if !in_front {
        return;
    }
    let cost = quadratic(&problem.omega, &r);
    if !cost.is_finite() {
        return;
    }
    if best.is_none_or(|b| cost < b.cost) {
        *best = Some(Solution {
            rotation,
            translation,
            cost,
            steps,
        });
    }
}

/// SQP from the rotation `r0`: the rotation it converges to and the steps taken. A run
/// whose steps have become small (|δ|² < 10⁻⁴: near a local minimum) while its error is
/// still above twice `bound` (the best solution's so far) is abandoned (`None`): it can
/// no longer come below the best.
fn run_sqp(omega: &[[f64; 9]; 9], r0: &Matrix3<f64>, bound: f64) -> Option<(Matrix3<f64>, usize)> {
    let mut r = from_matrix(r0);
    let mut steps = 0;
    while steps < SQP_MAX_ITERATIONS {
        steps += 1;
        let delta = sqp_step(omega, &r)?;
        let mut norm2 = 0.0;
        for i in 0..9 {
            r[i] += delta[i];
            norm2 += delta[i] * delta[i];
        }
        if norm2 < SQP_SQUARED_TOLERANCE {
            break;
        }
        if norm2 < 1e-4 && quadratic(omega, &r) > 2.0 * bound {
            return None;
        }
    }
    if det(&r) < 0.0 {
        r = r.map(|v| -v);
    }
    let m = to_matrix(&r);
    polar_rotation(&m)
        .or_else(|| nearest_rotation_of_any(&m))
        .map(|rot| (*rot.matrix(), steps))
}

/// One SQP step at `r`: the `δ` minimising `(r + δ)ᵀΩ(r + δ)` under the orthonormality
/// constraints linearised at `r`, `δR·Rᵀ + R·δRᵀ = I − R·Rᵀ`. With `M = R⁻ᵀ` their
/// solutions are `δp + null`: the particular solution `δp = (M − R)/2` and the null
/// space `{[ω]×·M}` (so `R·δRᵀ` is skew), whose basis `N = (vec([e_k]×·M))_k` needs no
/// orthonormalisation; then `NᵀΩN·y = −NᵀΩ(r + δp)` and `δ = δp + N·y` — the same step
/// as the paper's, which builds orthonormal bases of the constraint Jacobian's row and
/// null spaces by Gram–Schmidt instead. `None` when `R` is (nearly) singular.
fn sqp_step(omega: &[[f64; 9]; 9], r: &[f64; 9]) -> Option<[f64; 9]> {
    // M = R⁻ᵀ = cof(R)/det R: its rows are r2 × r3, r3 × r1, r1 × r2 over det R
    let (r1, r2, r3) = (
        Vector3::new(r[0], r[1], r[2]),
        Vector3::new(r[3], r[4], r[5]),
        Vector3::new(r[6], r[7], r[8]),
    );
    let c1 = r2.cross(&r3);
    let det = r1.dot(&c1);
    let size = r1.norm_squared() + r2.norm_squared() + r3.norm_squared();
    if !(det.abs() > 1e-6 * size * size.sqrt()) {
        return None;
    }
    let inv = 1.0 / det;
    let (m1, m2, m3) = (c1 * inv, r3.cross(&r1) * inv, r1.cross(&r2) * inv);
    let m: [f64; 9] = [m1.x, m1.y, m1.z, m2.x, m2.y, m2.z, m3.x, m3.y, m3.z];
    let dp: [f64; 9] = std::array::from_fn(|i| 0.5 * (m[i] - r[i]));
    // [e_x]×M has rows (0, −m3, m2), [e_y]×M (m3, 0, −m1), [e_z]×M (−m2, m1, 0)
    let n: [[f64; 9]; 3] = [
        [0.0, 0.0, 0.0, -m[6], -m[7], -m[8], m[3], m[4], m[5]],
        [m[6], m[7], m[8], 0.0, 0.0, 0.0, -m[0], -m[1], -m[2]],
        [-m[3], -m[4], -m[5], m[0], m[1], m[2], 0.0, 0.0, 0.0],
    ];
    // ΩN (9 × 3), W = NᵀΩN, rhs = −(ΩN)ᵀ(r + δp)
    // (n[c] is zero on block c of r: the sums skip it)
    let mut omega_n = [[0.0; 3]; 9];
    for (i, row) in omega.iter().enumerate() {
        let (mut s0, mut s1, mut s2) = (0.0, 0.0, 0.0);
        for j in 0..3 {
            s1 += row[j] * n[1][j];
            s2 += row[j] * n[2][j];
        }
        for j in 3..6 {
            s0 += row[j] * n[0][j];
            s2 += row[j] * n[2][j];
        }
        for j in 6..9 {
            s0 += row[j] * n[0][j];
            s1 += row[j] * n[1][j];
        }
        omega_n[i] = [s0, s1, s2];
    }
    let mut w = [[0.0; 3]; 3];
    let mut rhs = [0.0; 3];
    for i in 0..9 {
        let x = r[i] + dp[i];
        let on = omega_n[i];
        for c in 0..3 {
            let nc = n[c][i];
            w[c][0] += nc * on[0];
            w[c][1] += nc * on[1];
            w[c][2] += nc * on[2];
            rhs[c] -= on[c] * x;
        }
    }
    let y = solve_spd(w, rhs)?;
    let delta: [f64; 9] = std::array::from_fn(|i| dp[i] + n[0][i] * y[0] + n[1][i] * y[1] + n[2][i] * y[2]);
    delta.iter().all(|v| v.is_finite()).then_some(delta)
}

/// `rᵀΩr`.
fn quadratic(omega: &[[f64; 9]; 9], r: &[f64; 9]) -> f64 {
    let mut s = 0.0;
    for i in 0..9 {
        let mut row = 0.0;
        for j in 0..9 {
            row += omega[i][j] * r[j];
        }
        s += r[i] * row;
    }
    s
}

/// Squared distance of `r` (row-major) from the orthonormality constraints.
fn orthogonality_error(r: &[f64; 9]) -> f64 {
    let m = to_matrix(r);
    (m * m.transpose() - Matrix3::identity()).norm_squared()
}

fn det(r: &[f64; 9]) -> f64 {
    to_matrix(r).determinant()
}

fn to_matrix(r: &[f64; 9]) -> Matrix3<f64> {
    Matrix3::new(r[0], r[1], r[2], r[3], r[4], r[5], r[6], r[7], r[8])
}

fn from_matrix(m: &Matrix3<f64>) -> [f64; 9] {
    std::array::from_fn(|i| m[(i / 3, i % 3)])
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::PixelNoise;
    use crate::geometry::{pose_distance, pose_from_vector, PoseVector};
    use crate::target::Target;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;
    use std::f64::consts::PI;

    /// fx ≠ fy and an off-centre principal point, so swapped intrinsics would show.
    fn intrinsics() -> Intrinsics {
        Intrinsics {
            fx: 610.0,
            fy: 580.0,
            cx: 655.0,
            cy: 498.0,
        }
    }

    fn random_pose(rng: &mut ChaCha8Rng, depth: f64, tilt: f64) -> Pose {
        pose_from_vector(&PoseVector::new(
            rng.random_range(-0.2..0.2) * depth,
            rng.random_range(-0.2..0.2) * depth,
            depth,
            rng.random_range(-PI..PI),
            rng.random_range(-tilt..tilt),
            rng.random_range(-tilt..tilt),
        ))
    }

    fn grid() -> Vec<Point3<f64>> {
        (0..9)
            .map(|i| Point3::new(0.05 * (i % 3) as f64 - 0.05, 0.05 * (i / 3) as f64 - 0.05, 0.0))
            .collect()
    }

    /// Noise-free, with fx ≠ fy and an off-centre principal point: the cube, random
    /// clouds of 4–30 points and planar grids (within 57° of face-on) give the truth;
    /// measured worst over 3000 views 3.8e-12 m, 8.9e-12 rad (the null vector is then a
    /// rotation already, polished by one SQP step).
    #[test]
    fn noise_free_is_exact() {
        let k = intrinsics();
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let (mut worst_t, mut worst_r) = (0.0f64, 0.0f64);
        for case in 0..3000 {
            let (object, tilt) = match case % 3 {
                0 => (Target::cube(0.1).points3(), 1.5),
                1 => {
                    let n = rng.random_range(4..=30);
                    let cloud: Vec<Point3<f64>> = (0..n)
                        .map(|_| {
                            Point3::new(
                                rng.random_range(-0.1..0.1) + 0.2,
                                rng.random_range(-0.1..0.1),
                                rng.random_range(-0.1..0.1) - 0.1,
                            )
                        })
                        .collect();
                    (cloud, 1.5)
                }
                _ => (grid(), 1.0),
            };
            let depth = rng.random_range(0.4..1.5);
            let mut truth = random_pose(&mut rng, depth, tilt);
            let centre = object.iter().fold(Vector3::zeros(), |s, p| s + p.coords) / object.len() as f64;
            truth.translation.vector -= truth.rotation * centre;
            let image: Vec<Point2<f64>> = object.iter().map(|p| k.project(&(truth * p))).collect();
            let est = Sqpnp::new()
                .estimate(&k, &object, &image)
                .unwrap_or_else(|e| panic!("case {case}: {e}"));
            let (dt, dr) = pose_distance(&est.camera_from_target, &truth);
            worst_t = worst_t.max(dt);
            worst_r = worst_r.max(dr);
        }
        println!("worst {worst_t:e} m {worst_r:e} rad");
        assert!(worst_t < 5e-11 && worst_r < 5e-11);
    }

    /// Three points: a pose with zero error (one of P3P's), or none in front.
    #[test]
    fn three_points_give_a_zero_error_pose() {
        let k = intrinsics();
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        for _ in 0..500 {
            let object: Vec<Point3<f64>> = (0..3)
                .map(|_| {
                    Point3::new(
                        rng.random_range(-0.1..0.1),
                        rng.random_range(-0.1..0.1),
                        rng.random_range(-0.1..0.1),
                    )
                })
                .collect();
            let depth = rng.random_range(0.4..1.5);
            let truth = random_pose(&mut rng, depth, 1.0);
            let image: Vec<Point2<f64>> = object.iter().map(|p| k.project(&(truth * p))).collect();
            let est = Sqpnp::new().estimate(&k, &object, &image).unwrap();
            assert!(est.reprojection_rms_px.unwrap() < 1e-6, "{est:?}");
        }
    }

    /// The global minimum: with 1 px noise, no SQP run from 100 random rotations ends
    /// lower than SQPnP's answer (to 1e-4 relative: SQP stops at |δ|² < 1e-10), among
    /// solutions in front, on 200 views each of the cube and the planar grid (run once with
    /// 5000 each: none lower; before the cluster rule, one grid view 1.2 m away was 12 %
    /// above the best).
    #[test]
    fn no_random_start_finds_a_lower_error() {
        let k = intrinsics();
        let noise = PixelNoise { sigma: 1.0 };
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        for (object, tilt) in [(Target::cube(0.1).points3(), 1.5), (grid(), 1.0)] {
            for _ in 0..200 {
                let depth = rng.random_range(0.4..1.5);
                let truth = random_pose(&mut rng, depth, tilt);
                let image: Vec<Point2<f64>> = object
                    .iter()
                    .map(|p| noise.apply(k.project(&(truth * p)), &mut rng))
                    .collect();
                let frame = principal_frame(&object).unwrap();
                let basis = if frame.planar {
                    Matrix3::from_columns(&frame.axes)
                } else {
                    Matrix3::identity()
                };
                let points = object
                    .iter()
                    .map(|p| basis.transpose() * (p.coords - frame.centroid))
                    .collect();
                let problem = build(&k, points, &image, frame.planar).unwrap();
                let answer = search(&problem).unwrap();
                let mut brute: Option<Solution> = None;
                for _ in 0..100 {
                    let start = UnitQuaternion::from_euler_angles(
                        rng.random_range(-PI..PI),
                        rng.random_range(-PI..PI),
                        rng.random_range(-PI..PI),
                    )
                    .to_rotation_matrix();
                    if let Some((rotation, steps)) = run_sqp(&problem.omega, start.matrix(), f64::INFINITY) {
                        consider(&problem, rotation, steps, &mut brute);
                    }
                }
                let brute = brute.unwrap();
                assert!(
                    answer.cost <= brute.cost * (1.0 + 1e-4) + 1e-18,
                    "SQPnP {} > random starts {}",
                    answer.cost,
                    brute.cost
                );
            }
        }
    }

    #[test]
    fn degenerate_input_is_refused() {
        let k = intrinsics();
        let cube = Target::cube(0.1).points3();
        let truth = pose_from_vector(&PoseVector::new(0.0, 0.0, 0.5, 0.1, 0.2, 0.3));
        let image: Vec<Point2<f64>> = cube.iter().map(|p| k.project(&(truth * p))).collect();
        let mut s = Sqpnp::new();
        assert!(matches!(
            s.estimate(&k, &cube[..2], &image[..2]),
            Err(EstimateError::InsufficientCorrespondences {
                method: "sqpnp",
                required: 3,
                ..
            })
        ));
        let line: Vec<Point3<f64>> = (0..6).map(|i| Point3::new(0.02 * i as f64, 0.01, 0.0)).collect();
        assert!(matches!(
            s.estimate(&k, &line, &image[..6]),
            Err(EstimateError::Degenerate { .. })
        ));
        let same = vec![Point2::new(640.0, 512.0); 8];
        assert!(s.estimate(&k, &cube, &same).is_err());
        let mut nan = image.clone();
        nan[3].y = f64::NAN;
        assert!(matches!(
            s.estimate(&k, &cube, &nan),
            Err(EstimateError::InvalidInput { .. })
        ));
        // a cube straddling the camera plane
        let straddle = pose_from_vector(&PoseVector::new(0.01, -0.02, 0.02, 0.3, 0.2, 0.1));
        let image: Vec<Point2<f64>> = cube.iter().map(|p| k.project(&(straddle * p))).collect();
        assert!(s.estimate(&k, &cube, &image).is_err());
    }
}
