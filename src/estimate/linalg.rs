//! Small dense kernels shared by the estimators, on row-major fixed-size arrays (sizes
//! known at compile time, so the loops unroll and vectorise; a block of K vectors is
//! stored as D rows of K): Cholesky and LDLᵀ solves, least squares by Householder QR,
//! cyclic Jacobi for 4 × 4 symmetric matrices, and the rotation nearest to a 3 × 3
//! matrix by polar iteration.
//!
//! References: G. H. Golub & C. F. Van Loan, *Matrix Computations* (4th ed., 2013) for
//! the factorisations and Jacobi's method (§4.2, §5.2, §5.4.2, §8.5); N. J. Higham,
//! "Computing the polar decomposition — with applications", SIAM J. Sci. Stat. Comput.
//! 7(4), 1986, for the scaled Newton iteration.
#![allow(clippy::needless_range_loop)]

use crate::geometry::nearest_rotation;
use nalgebra::{Matrix3, Rotation3};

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
/// (no square roots); `None` when a pivot is not positive.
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
/// cyclic Jacobi rotations.
pub(crate) fn jacobi4(mut a: [[f64; 4]; 4]) -> ([f64; 4], [[f64; 4]; 4]) {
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

/// Least-squares solution of `A s = b` (R ≥ C) by Householder QR; `None` when `A` is
/// (numerically) rank deficient.
pub(crate) fn least_squares<const R: usize, const C: usize>(rows: &[[f64; C]; R], rhs: &[f64; R]) -> Option<[f64; C]> {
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

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Matrix4, Matrix6, SMatrix, UnitQuaternion, Vector6};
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
}
