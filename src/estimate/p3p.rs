//! The minimal solver: P3P by Lambda Twist — M. Persson & K. Nordberg, "Lambda Twist:
//! An Accurate Fast Robust Perspective Three Point (P3P) Solver", ECCV 2018
//! (LNCS 11208, pp. 334–349).
//!
//! Three object points `X_i` seen along unit rays `y_i` lie at depths `λ_i`,
//! `λ_i·y_i = R·X_i + t`. Rigidity gives three quadrics in `Λ = (λ1, λ2, λ3)`,
//! `λ_i² − 2λ_iλ_j·b_ij + λ_j² = a_ij` (`b_ij = y_i·y_j`, `a_ij = |X_i − X_j|²`).
//! Eliminating the constants pairwise gives two homogeneous conics `ΛᵀD1Λ = 0`,
//! `ΛᵀD2Λ = 0`; a real root `γ` of the cubic `det(D1 + γD2) = 0` makes
//! `D0 = D1 + γD2` degenerate, a pair of lines `(e1 ± s·e2)·Λ = 0` from its two non-zero
//! eigenpairs (`s = √(−σ2/σ1)`). On each line one depth is a combination of the other
//! two, and one of the quadrics becomes a quadratic in their ratio `τ`; each positive
//! root gives the depths, which a few Gauss–Newton steps on the three quadrics polish.
//! The pose follows without SVD: `R = [v1, v2, v1 × v2]·[d12, d13,
//! d12 × d13]⁻¹` with `v1 = λ1y1 − λ2y2`, `v2 = λ1y1 − λ3y3` and `d1j = X1 − Xj`,
//! `t = λ1y1 − R·X1`.
//!
//! Up to four solutions; collinear object points, or rays that make the problem
//! degenerate, give none. The rotations are orthonormal to the accuracy of the polished
//! depths (about 10⁻⁹; the test states what was measured).
#![allow(clippy::needless_range_loop)]

use crate::geometry::Pose;
use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion, Vector3};

/// Up to four poses `camera_from_target`.
#[derive(Debug, Clone, Copy)]
pub struct P3pSolutions {
    poses: [Pose; 4],
    len: usize,
}

impl P3pSolutions {
    fn new() -> Self {
        P3pSolutions {
            poses: [Pose::identity(); 4],
            len: 0,
        }
    }

    fn push(&mut self, pose: Pose) {
        if self.len < 4 {
            self.poses[self.len] = pose;
            self.len += 1;
        }
    }

    /// The solutions found.
    pub fn as_slice(&self) -> &[Pose] {
        &self.poses[..self.len]
    }
}

/// The poses that put the object points `points[i]` (target frame) on the rays
/// `rays[i]` (camera frame, any length) at positive depth.
///
/// ```
/// use nalgebra::{Point3, Vector3};
/// use vservo::estimate::p3p::p3p;
/// use vservo::geometry::{pose_distance, pose_from_vector, PoseVector};
/// let truth = pose_from_vector(&PoseVector::new(0.1, -0.05, 0.8, 0.4, -0.3, 1.0));
/// let points = [Vector3::new(0.1, 0.0, 0.0), Vector3::new(0.0, 0.1, 0.05), Vector3::new(-0.1, 0.02, 0.0)];
/// let rays = points.map(|p| (truth * Point3::from(p)).coords);
/// let solutions = p3p(&rays, &points);
/// assert!(solutions.as_slice().iter().any(|s| {
///     let (dt, dr) = pose_distance(s, &truth);
///     dt < 1e-9 && dr < 1e-9
/// }));
/// ```
pub fn p3p(rays: &[Vector3<f64>; 3], points: &[Vector3<f64>; 3]) -> P3pSolutions {
    let mut out = P3pSolutions::new();
    let mut y = [Vector3::zeros(); 3];
    for i in 0..3 {
        let n = rays[i].norm();
        if !(n > 0.0 && n.is_finite()) {
            return out;
        }
        y[i] = rays[i] / n;
    }
    let d12 = points[0] - points[1];
    let d13 = points[0] - points[2];
    let d23 = points[1] - points[2];
    let (a12, a13, a23) = (d12.norm_squared(), d13.norm_squared(), d23.norm_squared());
    let (b12, b13, b23) = (y[0].dot(&y[1]), y[0].dot(&y[2]), y[1].dot(&y[2]));
    let normal = d12.cross(&d13);
    // collinear (or coincident) object points: no pose
    let spread = a12 > 0.0 && a13 > 0.0 && a23 > 0.0 && normal.norm_squared() > 1e-20 * a12 * a13;
    if !spread {
        return out;
    }
    let Some(x_inv) = Matrix3::from_columns(&[d12, d13, normal]).try_inverse() else {
        return out;
    };
    // the two conics: a23·(quadric 12) − a12·(quadric 23) and a23·(13) − a13·(23)
    let d1 = Matrix3::new(
        a23,
        -a23 * b12,
        0.0,
        -a23 * b12,
        a23 - a12,
        a12 * b23,
        0.0,
        a12 * b23,
        -a12,
    );
    let d2 = Matrix3::new(
        a23,
        0.0,
        -a23 * b13,
        0.0,
        -a13,
        a13 * b23,
        -a23 * b13,
        a13 * b23,
        a23 - a13,
    );
    let Some(d0) = degenerate_conic(&d1, &d2) else {
        return out;
    };
    let Some((e1, sigma1, e2, sigma2)) = eigen_known_zero(&d0) else {
        return out;
    };
    let ratio = -sigma2 / sigma1;
    if !(ratio >= 0.0) {
        // the degenerate conic has no real lines
        return out;
    }
    let s = ratio.sqrt();
    for sign in [1.0, -1.0] {
        let u = e1 - e2 * (s * sign);
        // on the line u·Λ = 0, write the depth with the largest coefficient in terms of
        // the other two (λ1 ≈ 0 or λ2 ≈ 0 lines are degenerate and ignored)
        if u.x.abs() >= u.y.abs() {
            if !(u.x.abs() > 0.0) {
                continue;
            }
            // λ1 = w0·λ2 + w1·λ3, τ = λ3/λ2; a13·(eq. 12) − a12·(eq. 13) = 0
            let (w0, w1) = (-u.y / u.x, -u.z / u.x);
            let qa = (a13 - a12) * w1 * w1 + 2.0 * a12 * b13 * w1 - a12;
            let qb = 2.0 * (a13 - a12) * w0 * w1 - 2.0 * a13 * b12 * w1 + 2.0 * a12 * b13 * w0;
            let qc = (a13 - a12) * w0 * w0 - 2.0 * a13 * b12 * w0 + a13;
            for tau in quadratic_roots(qa, qb, qc).into_iter().flatten() {
                if !(tau > 0.0) {
                    continue;
                }
                // quadric 23: λ2² (τ² − 2b23τ + 1) = a23
                let den = tau * (tau - 2.0 * b23) + 1.0;
                if !(den > 0.0) {
                    continue;
                }
                let l2 = (a23 / den).sqrt();
                let l3 = tau * l2;
                let l1 = w0 * l2 + w1 * l3;
                if l1 > 0.0 {
                    add_solution(
                        &mut out,
                        [l1, l2, l3],
                        &y,
                        points,
                        &x_inv,
                        [a12, a13, a23],
                        [b12, b13, b23],
                    );
                }
            }
        } else {
            // λ2 = w0·λ1 + w1·λ3, τ = λ3/λ1; a23·(eq. 13) − a13·(eq. 23) = 0
            let (w0, w1) = (-u.x / u.y, -u.z / u.y);
            let qa = a23 - a13 - a13 * w1 * w1 + 2.0 * a13 * b23 * w1;
            let qb = -2.0 * a23 * b13 - 2.0 * a13 * w0 * w1 + 2.0 * a13 * b23 * w0;
            let qc = a23 - a13 * w0 * w0;
            for tau in quadratic_roots(qa, qb, qc).into_iter().flatten() {
                if !(tau > 0.0) {
                    continue;
                }
                // quadric 13: λ1² (τ² − 2b13τ + 1) = a13
                let den = tau * (tau - 2.0 * b13) + 1.0;
                if !(den > 0.0) {
                    continue;
                }
                let l1 = (a13 / den).sqrt();
                let l3 = tau * l1;
                let l2 = w0 * l1 + w1 * l3;
                if l2 > 0.0 {
                    add_solution(
                        &mut out,
                        [l1, l2, l3],
                        &y,
                        points,
                        &x_inv,
                        [a12, a13, a23],
                        [b12, b13, b23],
                    );
                }
            }
        }
    }
    out
}

/// `D1 + γ·D2` for a real root `γ` of `det(D1 + γ·D2)`, a cubic whose coefficients are
/// `det D2`, `Σ cof(D2)∘D1`, `Σ cof(D1)∘D2` and `det D1`; `D2` itself when the cubic
/// degenerates (`det D2 ≈ 0`: the root is at infinity).
fn degenerate_conic(d1: &Matrix3<f64>, d2: &Matrix3<f64>) -> Option<Matrix3<f64>> {
    let cof = |d: &Matrix3<f64>| {
        Matrix3::from_columns(&[
            d.column(1).cross(&d.column(2)),
            d.column(2).cross(&d.column(0)),
            d.column(0).cross(&d.column(1)),
        ])
    };
    let (c1m, c2m) = (cof(d1), cof(d2));
    let c3 = d2.column(0).dot(&c2m.column(0));
    let c2 = d1.component_mul(&c2m).sum();
    let c1 = d2.component_mul(&c1m).sum();
    let c0 = d1.column(0).dot(&c1m.column(0));
    let size = c3.abs() + c2.abs() + c1.abs() + c0.abs();
    if !(size > 0.0 && size.is_finite()) {
        return None;
    }
    if c3.abs() <= 1e-14 * size {
        return Some(*d2);
    }
    // monic γ³ + aγ² + bγ + c, depressed with γ = z − a/3: z³ + pz + q
    let (a, b, c) = (c2 / c3, c1 / c3, c0 / c3);
    let p = b - a * a / 3.0;
    let q = 2.0 * a * a * a / 27.0 - a * b / 3.0 + c;
    let disc = q * q / 4.0 + p * p * p / 27.0;
    let z = if disc > 0.0 {
        let root = disc.sqrt();
        (-q / 2.0 + root).cbrt() + (-q / 2.0 - root).cbrt()
    } else {
        // three real roots (p < 0): the largest, by the trigonometric formula
        let m = 2.0 * (-p / 3.0).sqrt();
        let arg = if m > 0.0 {
            (3.0 * q / (p * m)).clamp(-1.0, 1.0)
        } else {
            0.0
        };
        m * (arg.acos() / 3.0).cos()
    };
    let mut gamma = z - a / 3.0;
    // one Newton step on the cubic polishes the closed form
    let f = ((gamma + a) * gamma + b) * gamma + c;
    let df = (3.0 * gamma + 2.0 * a) * gamma + b;
    if df != 0.0 {
        let next = gamma - f / df;
        if next.is_finite() {
            gamma = next;
        }
    }
    gamma.is_finite().then(|| d1 + d2 * gamma)
}

/// The two eigenpairs of a symmetric 3 × 3 matrix known to be singular, the larger
/// eigenvalue (in magnitude) first: `(e1, σ1, e2, σ2)`.
fn eigen_known_zero(m: &Matrix3<f64>) -> Option<(Vector3<f64>, f64, Vector3<f64>, f64)> {
    // λ² − tr(M)·λ + (sum of the principal 2×2 minors) = 0
    let trace = m.trace();
    let minors = m[(0, 0)] * m[(1, 1)] - m[(0, 1)] * m[(1, 0)] + m[(0, 0)] * m[(2, 2)] - m[(0, 2)] * m[(2, 0)]
        + m[(1, 1)] * m[(2, 2)]
        - m[(1, 2)] * m[(2, 1)];
    let disc = trace * trace / 4.0 - minors;
    if !(disc >= 0.0) {
        return None;
    }
    let root = disc.sqrt();
    let (mut s1, mut s2) = (trace / 2.0 + root, trace / 2.0 - root);
    if s1.abs() < s2.abs() {
        std::mem::swap(&mut s1, &mut s2);
    }
    if !(s1.abs() > 0.0) {
        return None;
    }
    let vector = |sigma: f64| -> Option<Vector3<f64>> {
        // the null vector of M − σI: the largest cross product of two of its rows
        let a = m - Matrix3::identity() * sigma;
        let (r0, r1, r2) = (a.row(0).transpose(), a.row(1).transpose(), a.row(2).transpose());
        let candidates = [r0.cross(&r1), r0.cross(&r2), r1.cross(&r2)];
        let best = candidates
            .iter()
            .max_by(|x, y| x.norm_squared().total_cmp(&y.norm_squared()))?;
        let n = best.norm();
        (n > 0.0 && n.is_finite()).then(|| best / n)
    };
    Some((vector(s1)?, s1, vector(s2)?, s2))
}

/// The real roots of `a·τ² + b·τ + c` (a double root once), computed without
/// cancellation.
fn quadratic_roots(a: f64, b: f64, c: f64) -> [Option<f64>; 2] {
    if !(a.abs() > 0.0) {
        return [(b != 0.0).then(|| -c / b).filter(|x| x.is_finite()), None];
    }
    let disc = b * b - 4.0 * a * c;
    // a slightly negative discriminant is a double root lost to rounding
    if disc < -1e-12 * b * b {
        return [None, None];
    }
    let root = disc.max(0.0).sqrt();
    let q = -0.5 * (b + root.copysign(b));
    if q == 0.0 {
        return [Some(0.0), None];
    }
    let (t1, t2) = (q / a, c / q);
    let first = t1.is_finite().then_some(t1);
    let second = (t2.is_finite() && disc > 0.0).then_some(t2);
    [first, second]
}

/// Polish the depths by Gauss–Newton on the three quadrics, then add the pose.
#[allow(clippy::too_many_arguments)]
fn add_solution(
    out: &mut P3pSolutions,
    mut l: [f64; 3],
    y: &[Vector3<f64>; 3],
    points: &[Vector3<f64>; 3],
    x_inv: &Matrix3<f64>,
    a: [f64; 3],
    b: [f64; 3],
) {
    let [a12, a13, a23] = a;
    let [b12, b13, b23] = b;
    let scale = a12 + a13 + a23;
    for _ in 0..5 {
        let r = Vector3::new(
            l[0] * l[0] - 2.0 * l[0] * l[1] * b12 + l[1] * l[1] - a12,
            l[0] * l[0] - 2.0 * l[0] * l[2] * b13 + l[2] * l[2] - a13,
            l[1] * l[1] - 2.0 * l[1] * l[2] * b23 + l[2] * l[2] - a23,
        );
        if r.abs().sum() <= 1e-14 * scale {
            break;
        }
        let j = Matrix3::new(
            2.0 * (l[0] - l[1] * b12),
            2.0 * (l[1] - l[0] * b12),
            0.0,
            2.0 * (l[0] - l[2] * b13),
            0.0,
            2.0 * (l[2] - l[0] * b13),
            0.0,
            2.0 * (l[1] - l[2] * b23),
            2.0 * (l[2] - l[1] * b23),
        );
        let Some(step) = j.try_inverse().map(|ji| ji * r) else {
            break;
        };
        let next = [l[0] - step.x, l[1] - step.y, l[2] - step.z];
        if !next.iter().all(|v| v.is_finite() && *v > 0.0) {
            break;
        }
        l = next;
    }
    let v1 = y[0] * l[0] - y[1] * l[1];
    let v2 = y[0] * l[0] - y[2] * l[2];
    let r = Matrix3::from_columns(&[v1, v2, v1.cross(&v2)]) * x_inv;
    if !r.iter().all(|v| v.is_finite()) || !(r.determinant() > 0.0) {
        return;
    }
    let t = y[0] * l[0] - r * points[0];
    let rotation = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r));
    let pose = Isometry3::from_parts(Translation3::from(t), rotation);
    if t.iter().all(|v| v.is_finite()) {
        out.push(pose);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::{pose_distance, pose_from_vector, PoseVector};
    use nalgebra::Point3;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;
    use std::f64::consts::PI;

    fn random_case(rng: &mut ChaCha8Rng) -> (Pose, [Vector3<f64>; 3], [Vector3<f64>; 3]) {
        let truth = pose_from_vector(&PoseVector::new(
            rng.random_range(-0.3..0.3),
            rng.random_range(-0.3..0.3),
            rng.random_range(0.4..3.0),
            rng.random_range(-PI..PI),
            rng.random_range(-1.5..1.5),
            rng.random_range(-PI..PI),
        ));
        let points: [Vector3<f64>; 3] = std::array::from_fn(|_| {
            Vector3::new(
                rng.random_range(-0.2..0.2),
                rng.random_range(-0.2..0.2),
                rng.random_range(-0.2..0.2),
            )
        });
        let rays = points.map(|p| (truth * Point3::from(p)).coords);
        (truth, rays, points)
    }

    /// Noise-free triples at random poses: one solution is the truth; every solution is
    /// a rotation that puts the three points on their rays, in front of the camera.
    /// Measured over 20 000 triples: the truth recovered to 8.8e-10 at worst (relative
    /// translation plus rotation), every rotation orthonormal to 7.2e-10 and every
    /// point on its ray to 1.7e-11 rad; no triple missed the truth. Bounds about 5×.
    #[test]
    fn noise_free_triples_are_solved_exactly() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let (mut worst_truth, mut worst_ortho, mut worst_ray) = (0.0f64, 0.0f64, 0.0f64);
        let mut counts = [0usize; 5];
        let mut missed = 0;
        for _ in 0..20_000 {
            let (truth, rays, points) = random_case(&mut rng);
            if truth.translation.vector.z < 0.0 || rays.iter().any(|r| r.z <= 0.0) {
                continue;
            }
            let solutions = p3p(&rays, &points);
            counts[solutions.as_slice().len()] += 1;
            let depth = truth.translation.vector.norm();
            let best = solutions
                .as_slice()
                .iter()
                .map(|s| {
                    let (dt, dr) = pose_distance(s, &truth);
                    dt / depth + dr
                })
                .fold(f64::INFINITY, f64::min);
            if best > 1e-6 {
                missed += 1;
            } else {
                worst_truth = worst_truth.max(best);
            }
            for s in solutions.as_slice() {
                let r = s.rotation.to_rotation_matrix();
                worst_ortho = worst_ortho.max((r.matrix().transpose() * r.matrix() - Matrix3::identity()).norm());
                for (p, ray) in points.iter().zip(&rays) {
                    let pc = s * Point3::from(*p);
                    assert!(pc.z > 0.0);
                    worst_ray = worst_ray.max(pc.coords.normalize().cross(&ray.normalize()).norm());
                }
            }
        }
        println!(
            "solutions {counts:?}; missed {missed}; worst: truth {worst_truth:e}, orthonormality {worst_ortho:e}, ray {worst_ray:e}"
        );
        assert_eq!(missed, 0, "triples that missed the truth");
        assert!(worst_truth < 5e-9 && worst_ortho < 5e-9 && worst_ray < 1e-10);
        assert_eq!(counts[0], 0, "every triple has a solution");
    }

    #[test]
    fn degenerate_triples_have_no_solution() {
        let rays = [
            Vector3::new(0.0, 0.0, 1.0),
            Vector3::new(0.1, 0.0, 1.0),
            Vector3::new(0.0, 0.1, 1.0),
        ];
        // collinear and coincident object points
        let collinear = [
            Vector3::new(0.0, 0.0, 0.0),
            Vector3::new(0.1, 0.0, 0.0),
            Vector3::new(0.2, 0.0, 0.0),
        ];
        assert!(p3p(&rays, &collinear).as_slice().is_empty());
        let same = [Vector3::new(0.1, 0.2, 0.3); 3];
        assert!(p3p(&rays, &same).as_slice().is_empty());
        let points = [
            Vector3::new(0.0, 0.0, 0.0),
            Vector3::new(0.1, 0.0, 0.0),
            Vector3::new(0.0, 0.1, 0.0),
        ];
        // a zero or non-finite ray
        let mut bad = rays;
        bad[1] = Vector3::zeros();
        assert!(p3p(&bad, &points).as_slice().is_empty());
        bad[1] = Vector3::new(f64::NAN, 0.0, 1.0);
        assert!(p3p(&bad, &points).as_slice().is_empty());
        // all rays equal: whatever comes out is finite
        let equal = [Vector3::new(0.0, 0.0, 1.0); 3];
        for s in p3p(&equal, &points).as_slice() {
            assert!(crate::geometry::pose_is_finite(s));
        }
    }
}
