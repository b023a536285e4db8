//! Small dense kernels shared by the estimators, on row-major fixed-size arrays (sizes
//! known at compile time, so the loops unroll and vectorise; a block of K vectors is
//! stored as D rows of K): Cholesky and LDLᵀ solves, least squares by Householder QR,
//! cyclic Jacobi for 4 × 4 symmetric matrices, column-pivoted QR for near-null spaces,
//! and the rotation nearest to a 3 × 3 matrix (polar iteration; Markley's FOAM and
//! Davenport's quaternion method for any matrix).
//!
//! References: G. H. Golub & C. F. Van Loan, *Matrix Computations* (4th ed., 2013) for
//! the factorisations and Jacobi's method (§4.2, §5.2, §5.4.2, §8.5); N. J. Higham,
//! "Computing the polar decomposition — with applications", SIAM J. Sci. Stat. Comput.
//! 7(4), 1986, for the scaled Newton iteration; F. L. Markley's FOAM (1993) and
//! P. B. Davenport's q-method as in B. K. P. Horn, "Closed-form solution of absolute
//! orientation using unit quaternions", JOSA A 4(4), 1987, for the nearest rotation of
//! any matrix.
#![allow(clippy::needless_range_loop)]

use crate::geometry::nearest_rotation;
use nalgebra::{Matrix3, Quaternion, Rotation3, UnitQuaternion};

/// In-place Cholesky factorisation `A = L Lᵀ`, row by row (the lower triangle receives
/// `L`). Returns the reciprocals of L's diagonal, or `None` when `A` is not
/// (numerically) positive definite.
pub(crate) fn cholesky<const D: usize>(a: &mut [[f64; D]; D]) -> Option<[f64; D]> {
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
pub(crate) fn cholesky_solve<const D: usize, const K: usize>(l: &[[f64; D]; D], inv: &[f64; D], b: &mut [[f64; K]; D]) {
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
/// (no square roots); `None` when a pivot is not positive. Reads only the diagonal and
/// the lower triangle of `a`.
pub(crate) fn solve_spd<const N: usize>(mut a: [[f64; N]; N], mut b: [f64; N]) -> Option<[f64; N]> {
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

/// Eigenvalues (ascending) and eigenvectors (columns) of a symmetric 4×4 matrix by
/// cyclic Jacobi rotations (Golub & Van Loan §8.5.3).
pub(crate) fn jacobi4(mut a: [[f64; 4]; 4]) -> ([f64; 4], [[f64; 4]; 4]) {
    const N: usize = 4;
    let mut v = [[0.0; N]; N];
    for i in 0..N {
        v[i][i] = 1.0;
    }
    let total: f64 = a.iter().flatten().map(|e| e * e).sum();
    for _ in 0..12 {
        // in pairs of disjoint rotations, which the processor can overlap (the indices
        // are constants, so that each rotation compiles to straight-line code)
        let mut rotated = jacobi_rotation::<0, 1>(&mut a, &mut v, total);
        rotated |= jacobi_rotation::<2, 3>(&mut a, &mut v, total);
        rotated |= jacobi_rotation::<0, 2>(&mut a, &mut v, total);
        rotated |= jacobi_rotation::<1, 3>(&mut a, &mut v, total);
        rotated |= jacobi_rotation::<0, 3>(&mut a, &mut v, total);
        rotated |= jacobi_rotation::<1, 2>(&mut a, &mut v, total);
        if !rotated {
            break;
        }
    }
    // sort ascending (insertion sort, moving the eigenvector columns along)
    let mut values: [f64; N] = std::array::from_fn(|i| a[i][i]);
    for i in 1..N {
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

/// One Jacobi rotation of [`jacobi4`] in the plane (P, Q), applied to `a` and accumulated
/// in `v`; false when it is skipped (`total`: the squared Frobenius norm of the input).
#[inline(always)]
fn jacobi_rotation<const P: usize, const Q: usize>(a: &mut [[f64; 4]; 4], v: &mut [[f64; 4]; 4], total: f64) -> bool {
    let (p, q) = (P, Q);
    let apq = a[p][q];
    let diff = a[q][q] - a[p][p];
    // a rotation by less than 1e-16 rad, or an entry at rounding level: skip
    if apq.abs() <= 1e-16 * diff.abs() || apq * apq <= 1e-32 * total {
        return false;
    }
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
    true
}

/// Least-squares solution of `A s = b` (R ≥ C) from the normal equations, for the small
/// well-conditioned systems that only start Gauss–Newton; `None` when `AᵀA` is singular.
pub(crate) fn normal_least_squares<const R: usize, const C: usize>(
    rows: &[[f64; C]; R],
    rhs: &[f64; R],
) -> Option<[f64; C]> {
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

/// The solution of a square system `A s = b` (R = C) by Gaussian elimination with
/// partial pivoting; `None` when a pivot is below 10⁻¹³ of the largest entry.
fn solve_square<const R: usize, const C: usize>(rows: &[[f64; C]; R], rhs: &[f64; R]) -> Option<[f64; C]> {
    let mut a = *rows;
    let mut b = *rhs;
    let scale = a.iter().flatten().fold(0.0f64, |m, x| m.max(x.abs()));
    if !(scale > 0.0 && scale.is_finite()) {
        return None;
    }
    for k in 0..C {
        let mut pivot = k;
        for i in k + 1..R {
            if a[i][k].abs() > a[pivot][k].abs() {
                pivot = i;
            }
        }
        if !(a[pivot][k].abs() > 1e-13 * scale) {
            return None;
        }
        a.swap(k, pivot);
        b.swap(k, pivot);
        let inv = 1.0 / a[k][k];
        for i in k + 1..R {
            let f = a[i][k] * inv;
            for j in k + 1..C {
                a[i][j] -= f * a[k][j];
            }
            b[i] -= f * b[k];
        }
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

/// Least-squares solution of `A s = b` (R ≥ C) by Householder QR (by elimination when
/// square); `None` when `A` is (numerically) rank deficient.
pub(crate) fn least_squares<const R: usize, const C: usize>(rows: &[[f64; C]; R], rhs: &[f64; R]) -> Option<[f64; C]> {
    if R < C {
        return None;
    }
    if R == C {
        return solve_square(rows, rhs);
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

/// The rotation nearest to a cross-covariance matrix `H` (absolute orientation, the
/// `U·diag(1, 1, det)·Vᵀ` of its SVD). When `det H > 0` and `H` is well conditioned this
/// is the orthogonal polar factor of `H`, found by scaled Newton iteration
/// `R ← (γR + R⁻ᵀ/γ)/2` (Higham), which converges quadratically; otherwise (planar
/// objects, reflections, near-singular `H`) by [`nearest_rotation`]'s SVD.
pub(crate) fn polar_rotation(h: &Matrix3<f64>) -> Option<Rotation3<f64>> {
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

/// The rotation `R` maximising `tr(Rᵀ B)`, i.e. nearest to `B` in the Frobenius norm over
/// SO(3), for any finite `B` (also when `det B ≤ 0` or `B` is rank-deficient: the
/// `U·diag(1, 1, det(UVᵀ))·Vᵀ` of its SVD, unique when rank B ≥ 2). `None` for non-finite
/// input.
///
/// In closed form as in Markley's FOAM (F. L. Markley, "Attitude determination using
/// vector observations: a fast optimal matrix algorithm", J. Astronaut. Sci. 41(2),
/// 1993): the largest root `λ = σ1 + σ2 ± σ3` of
/// `(λ² − |B|²)² − 8λ·det B − 4|adj B|² = 0` (Newton from the upper bound `√3·|B|`),
/// then `R = ((λ² + |B|²)·B + 2λ·adj(B)ᵀ − 2·B·Bᵀ·B) / (λ(λ² − |B|²) − 2·det B)`,
/// polished by one Newton–Schulz step. When
/// the denominator vanishes (the nearest rotation is not unique), Davenport's q-method
/// decides instead.
pub(crate) fn nearest_rotation_of_any(b: &Matrix3<f64>) -> Option<Rotation3<f64>> {
    if !b.iter().all(|x| x.is_finite()) {
        return None;
    }
    foam(b).or_else(|| davenport(b))
}

/// FOAM's closed form of [`nearest_rotation_of_any`]; `None` when the nearest rotation
/// is not unique (the second and third singular values cancel: rank ≤ 1, or
/// `σ2 = σ3` with `det B < 0`) or the input is not finite.
pub(crate) fn foam(b: &Matrix3<f64>) -> Option<Rotation3<f64>> {
    let b2 = b.norm_squared();
    if !(b2 > 0.0 && b2.is_finite()) {
        return None;
    }
    let det = b.determinant();
    let adj_t = Matrix3::from_columns(&[
        b.column(1).cross(&b.column(2)),
        b.column(2).cross(&b.column(0)),
        b.column(0).cross(&b.column(1)),
    ]);
    let adj2 = adj_t.norm_squared();
    let mut lambda = (3.0 * b2).sqrt();
    for _ in 0..30 {
        let u = lambda * lambda - b2;
        let p = u * u - 8.0 * lambda * det - 4.0 * adj2;
        let dp = 4.0 * lambda * u - 8.0 * det;
        if !(dp > 0.0) {
            break;
        }
        let step = p / dp;
        lambda -= step;
        if step.abs() <= 1e-15 * lambda.abs() {
            break;
        }
    }
    // = 2(σ1 + σ2)(σ1 ± σ3)(σ2 ± σ3)
    let denominator = lambda * (lambda * lambda - b2) - 2.0 * det;
    if !(denominator.abs() > 1e-8 * b2 * b2.sqrt() && lambda.is_finite()) {
        return None;
    }
    let r = (b * (lambda * lambda + b2) + adj_t * (2.0 * lambda) - b * b.transpose() * b * 2.0) / denominator;
    if !((r.transpose() * r - Matrix3::identity()).norm() < 1e-6 && r.determinant() > 0.0) {
        return None;
    }
    // one Newton–Schulz step R(3I − RᵀR)/2 squares the remaining error
    let r = r * (Matrix3::identity() * 3.0 - r.transpose() * r) * 0.5;
    Some(Rotation3::from_matrix_unchecked(r))
}

/// Davenport's q-method: the unit quaternion of the rotation maximising `tr(Rᵀ B)` is
/// the eigenvector of the largest eigenvalue of Horn's symmetric 4 × 4 matrix built from
/// `S = Bᵀ` (B. K. P. Horn, JOSA A 4(4), 1987).
fn davenport(b: &Matrix3<f64>) -> Option<Rotation3<f64>> {
    // S_xy = B_yx; Horn's N for max Σ b·(R a) = tr(R S)
    let s = |x: usize, y: usize| b[(y, x)];
    let (sxx, sxy, sxz) = (s(0, 0), s(0, 1), s(0, 2));
    let (syx, syy, syz) = (s(1, 0), s(1, 1), s(1, 2));
    let (szx, szy, szz) = (s(2, 0), s(2, 1), s(2, 2));
    let n = [
        [sxx + syy + szz, syz - szy, szx - sxz, sxy - syx],
        [syz - szy, sxx - syy - szz, sxy + syx, szx + sxz],
        [szx - sxz, sxy + syx, -sxx + syy - szz, syz + szy],
        [sxy - syx, szx + sxz, syz + szy, -sxx - syy + szz],
    ];
    let (_, v) = jacobi4(n);
    let q = Quaternion::new(v[0][3], v[1][3], v[2][3], v[3][3]);
    if !(q.norm() > 0.5) {
        return None;
    }
    Some(UnitQuaternion::from_quaternion(q).to_rotation_matrix())
}

/// Column-pivoted Householder QR `A·Π = Q·R` of a D × D matrix (Golub & Van Loan
/// §5.4.2). For a symmetric positive semi-definite `A` the last columns of `Q` span its
/// near-null space, and the `|R_kk|` estimate the eigenvalues they belong to.
pub(crate) struct PivotedQr<const D: usize> {
    /// `|R_kk|`, non-increasing up to rounding.
    pub diag: [f64; D],
    /// Householder vectors: `v_k` in row `k` (zero above entry `k`).
    reflectors: [[f64; D]; D],
    /// `2 / v_kᵀv_k` (0: no reflection at step k).
    betas: [f64; D],
}

impl<const D: usize> PivotedQr<D> {
    /// Factor `a`.
    pub fn new(a: &[[f64; D]; D]) -> Self {
        // work on the transpose, so that a column of A is a contiguous row; rows above
        // the current step are left in place and masked out, so every loop runs over the
        // whole (compile-time) length
        let mut c = [[0.0; D]; D];
        for i in 0..D {
            for j in 0..D {
                c[j][i] = a[i][j];
            }
        }
        let mut reflectors = [[0.0; D]; D];
        let mut betas = [0.0; D];
        let mut diag = [0.0; D];
        let mut mask = [1.0; D];
        for k in 0..D {
            // pivot: the remaining column of largest norm below row k
            let mut pivot = k;
            let mut largest = -1.0;
            for (j, col) in c.iter().enumerate().skip(k) {
                let mut n2 = 0.0;
                for i in 0..D {
                    n2 += mask[i] * col[i] * col[i];
                }
                if n2 > largest {
                    largest = n2;
                    pivot = j;
                }
            }
            c.swap(k, pivot);
            let norm = largest.max(0.0).sqrt();
            diag[k] = norm;
            let mut v = [0.0; D];
            for i in 0..D {
                v[i] = mask[i] * c[k][i];
            }
            mask[k] = 0.0;
            if !(norm > 0.0) {
                continue;
            }
            let alpha = -norm.copysign(c[k][k]);
            v[k] -= alpha;
            let vtv: f64 = v.iter().map(|x| x * x).sum();
            if !(vtv > 0.0) {
                continue;
            }
            let beta = 2.0 / vtv;
            betas[k] = beta;
            reflectors[k] = v;
            for col in c.iter_mut().skip(k + 1) {
                let mut dot = 0.0;
                for i in 0..D {
                    dot += v[i] * col[i];
                }
                let f = beta * dot;
                for i in 0..D {
                    col[i] -= f * v[i];
                }
            }
        }
        PivotedQr {
            diag,
            reflectors,
            betas,
        }
    }

    /// Column `j` of `Q = H_0·H_1 ⋯ H_{D−1}` (each column costs O(D²)).
    pub fn q_column(&self, j: usize) -> [f64; D] {
        let mut x = [0.0; D];
        x[j] = 1.0;
        for k in (0..D).rev() {
            let beta = self.betas[k];
            if beta == 0.0 {
                continue;
            }
            let v = &self.reflectors[k];
            let mut dot = 0.0;
            for i in 0..D {
                dot += v[i] * x[i];
            }
            let f = beta * dot;
            for i in 0..D {
                x[i] -= f * v[i];
            }
        }
        x
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Matrix4, Matrix6, SMatrix, Vector6};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn to_array<const R: usize, const C: usize>(m: &SMatrix<f64, R, C>) -> [[f64; C]; R] {
        std::array::from_fn(|i| std::array::from_fn(|j| m[(i, j)]))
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

    /// The skip of rotations at rounding level is relative to the matrix's own norm:
    /// scaled by 1e-20 or 1e20, the eigenvalues scale with it and the eigenvectors stay.
    /// (A threshold against an absolute number instead skipped every rotation of the
    /// small matrix: a surviving mutant, the norm's e·e replaced by e/e.)
    #[test]
    fn jacobi_is_scale_invariant() {
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        for _ in 0..20 {
            let g = Matrix4::from_fn(|_, _| rng.random_range(-1.0..1.0));
            let a = g * g.transpose();
            let mut reference: Vec<f64> = a.symmetric_eigenvalues().iter().copied().collect();
            reference.sort_by(f64::total_cmp);
            for scale in [1e-20, 1e20] {
                let (values, v) = jacobi4(to_array(&(a * scale)));
                for i in 0..4 {
                    assert!(
                        (values[i] / scale - reference[i]).abs() < 1e-12,
                        "scale {scale}: {} against {}",
                        values[i] / scale,
                        reference[i]
                    );
                }
                let v = Matrix4::from_fn(|r, c| v[r][c]);
                let d = Matrix4::from_diagonal(&nalgebra::Vector4::from(values)) / scale;
                assert!((v * d * v.transpose() - a).norm() < 1e-12, "scale {scale}");
            }
        }
    }

    #[test]
    fn normal_least_squares_fits_an_overdetermined_system() {
        // y = 2 − 3x + 0.5x², sampled at five points without noise: the exact coefficients
        let rows: [[f64; 3]; 5] = std::array::from_fn(|i| {
            let x = i as f64 - 1.5;
            [1.0, x, x * x]
        });
        let rhs: [f64; 5] = std::array::from_fn(|i| 2.0 - 3.0 * rows[i][1] + 0.5 * rows[i][2]);
        let s = normal_least_squares(&rows, &rhs).unwrap();
        for (got, want) in s.iter().zip([2.0, -3.0, 0.5]) {
            assert!((got - want).abs() < 1e-12, "{s:?}");
        }
        // with an inconsistent right-hand side, the residual is orthogonal to the columns
        let mut noisy = rhs;
        noisy[2] += 0.3;
        let s = normal_least_squares(&rows, &noisy).unwrap();
        for c in 0..3 {
            let dot: f64 = (0..5)
                .map(|i| rows[i][c] * (noisy[i] - (0..3).map(|k| rows[i][k] * s[k]).sum::<f64>()))
                .sum();
            assert!(dot.abs() < 1e-12, "column {c}: {dot}");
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
        // square: elimination with pivoting (a zero leading entry), and singular
        let square = [[0.0, 2.0, 1.0], [1.0, 1.0, 0.0], [4.0, -1.0, 3.0]];
        let x = [0.3, -1.2, 2.5];
        let b: [f64; 3] = std::array::from_fn(|i| (0..3).map(|j| square[i][j] * x[j]).sum());
        let got = least_squares(&square, &b).unwrap();
        assert!((0..3).all(|i| (got[i] - x[i]).abs() < 1e-12), "{got:?}");
        assert!(least_squares(&[[1.0, 2.0], [2.0, 4.0]], &[1.0, 2.0]).is_none());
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
            let a = polar_rotation(&h);
            let b = nearest_rotation(&h);
            assert_eq!(a.is_some(), b.is_some());
            if let (Some(a), Some(b)) = (a, b) {
                assert!((a.matrix() - b.matrix()).norm() < 1e-9, "{h}");
                assert!((a.matrix().determinant() - 1.0).abs() < 1e-12);
            }
        }
        assert!(polar_rotation(&Matrix3::zeros()).is_none());
    }

    /// FOAM and Davenport's q-method against the SVD solution, for matrices near
    /// rotations, with negative determinants, of rank 2, and arbitrary ones.
    #[test]
    fn nearest_rotation_of_any_matrix_matches_the_svd() {
        let mut rng = ChaCha8Rng::seed_from_u64(22);
        for i in 0..2000 {
            let mut b: Matrix3<f64> = Matrix3::from_fn(|_, _| rng.random_range(-1.0..1.0));
            match i % 4 {
                0 => {
                    let r = UnitQuaternion::from_euler_angles(0.3, -1.1, 2.5).to_rotation_matrix();
                    b = r.matrix() * 2.0 + b * 0.1;
                }
                1 => {
                    // a reflection of a rotation: det < 0
                    let r = UnitQuaternion::from_euler_angles(1.0, 0.2, -0.7).to_rotation_matrix();
                    b = -r.matrix() + b * 0.05;
                }
                2 => {
                    let c = b.column(0) * 0.3 - b.column(1);
                    b.set_column(2, &c);
                }
                _ => {}
            }
            let svd = b.svd(true, true);
            let (u, v_t) = (svd.u.unwrap(), svd.v_t.unwrap());
            let mut d = Matrix3::identity();
            d[(2, 2)] = f64::signum((u * v_t).determinant());
            let reference = u * d * v_t;
            let r = nearest_rotation_of_any(&b).unwrap();
            assert!((davenport(&b).unwrap().matrix() - reference).norm() < 1e-7, "{b}");
            // the same maximum of tr(RᵀB) (the maximiser is unique here)
            let best = (reference.transpose() * b).trace();
            assert!(
                ((r.matrix().transpose() * b).trace() - best).abs() < 1e-10 * (1.0 + best.abs()),
                "{b}"
            );
            assert!((r.matrix() - reference).norm() < 1e-7, "{b}");
            assert!((r.matrix().determinant() - 1.0).abs() < 1e-12);
        }
        assert!(nearest_rotation_of_any(&Matrix3::from_element(f64::NAN)).is_none());
        // rank 0: any rotation is nearest; a rotation is returned
        assert!(nearest_rotation_of_any(&Matrix3::zeros()).is_some());
    }

    /// Pivoted QR: `Q` orthonormal, `Qᵀ A Π` upper triangular with the returned diagonal,
    /// and for a rank-deficient PSD matrix the last columns of `Q` span its null space.
    #[test]
    fn pivoted_qr_reveals_the_null_space() {
        let mut rng = ChaCha8Rng::seed_from_u64(23);
        for rank in [9usize, 8, 6, 3] {
            for _ in 0..50 {
                let g = SMatrix::<f64, 9, 9>::from_fn(|_, c| if c < rank { rng.random_range(-1.0..1.0) } else { 0.0 });
                let a = g * g.transpose();
                let qr = PivotedQr::new(&to_array(&a));
                let diag = qr.diag;
                let columns: Vec<[f64; 9]> = (0..9).map(|c| qr.q_column(c)).collect();
                let q = SMatrix::<f64, 9, 9>::from_fn(|r, c| columns[c][r]);
                assert!((q.transpose() * q - SMatrix::<f64, 9, 9>::identity()).norm() < 1e-12);
                let qta = q.transpose() * a;
                // each row of QᵀA has norm ≥ its diagonal entry's; rows past the rank vanish
                for k in 0..9 {
                    if k >= rank {
                        assert!(qta.row(k).norm() < 1e-12, "rank {rank}, row {k}");
                        assert!(diag[k] < 1e-12, "rank {rank}, diag {k} = {}", diag[k]);
                        assert!((a * q.column(k)).norm() < 1e-12, "null vector {k}");
                    } else {
                        assert!(diag[k] > 1e-9, "rank {rank}, diag {k} = {}", diag[k]);
                    }
                }
                // |det A| = Π |R_kk| for full rank
                if rank == 9 {
                    let product: f64 = diag.iter().product();
                    assert!((product - a.determinant().abs()).abs() < 1e-9 * product);
                }
            }
        }
    }
}
