//! The 4 eigenvectors of EPnP's `MᵀM` with the smallest eigenvalues, without a full
//! 12 × 12 (or 9 × 9) eigendecomposition: block inverse (subspace) iteration on
//! `MᵀM + σI` with Rayleigh–Ritz steps (Golub & Van Loan, *Matrix Computations*, 4th
//! ed., §8.2.4 "orthogonal iteration" and §8.1.1), factored by blocks (see
//! [`BlockFactor`]) and started from a subspace that already nearly holds the wanted
//! vectors ([`BlockFactor::start`]).
//!
//! # What it delivers, exactly
//!
//! The first convergence test comes after two iterations. The iteration stops when the
//! smallest Ritz pair's residual `|A v − θ v|` is below 10⁻¹³ of the mean eigenvalue
//! and the other wanted pairs' (3 of them, or 2 for a planar object's 9 × 9 matrix)
//! below 10⁻³ of it. So the first eigenvector is as accurate as a
//! full decomposition's, while v2…v4 are accurate only to about 10⁻³ (their residual
//! bound over the gap to the neighbouring eigenvalues); the span of the first four is
//! much more accurate than the vectors in it. EPnP's poses with these vectors differ
//! from those with a full eigendecomposition (relative translation plus rotation, the
//! cube at 1 px, 1000 trials) by a median of 2·10⁻⁷ and at most 4·10⁻⁵, and the sums
//! of squared pose errors agree to about 10⁻⁶ — close, not identical
//! (`same_poses_as_with_a_full_eigendecomposition` in `epnp/mod.rs` measures it).
//!
//! When the wanted pairs have not converged after 24 iterations (nearly equal
//! eigenvalues), the result comes from a full eigendecomposition instead, so an
//! unconverged block is never used; [`eigen_fallbacks`] counts how often that happens.
#![allow(clippy::needless_range_loop)]

use crate::estimate::linalg::{cholesky, cholesky_solve, jacobi4};
use std::sync::atomic::{AtomicUsize, Ordering};

/// Orthonormalise the 4 columns in place (classical Gram–Schmidt, repeated once for a
/// column that lost more than half its length to the projections).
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
    orthonormalize_column::<D, 1>(x) && orthonormalize_column::<D, 2>(x) && orthonormalize_column::<D, 3>(x)
}

/// Column `C` of [`orthonormalize`], against the orthonormal columns before it (`C` a
/// constant, so that the loops over those columns have fixed lengths).
fn orthonormalize_column<const D: usize, const C: usize>(x: &mut [[f64; 4]; D]) -> bool {
    let mut before = 0.0;
    let mut after = 0.0;
    for pass in 0..2 {
        // projections on the previous (orthonormal) columns, and d[C] = |x_C|²
        let mut d = [0.0; 4];
        for row in x.iter() {
            let v = row[C];
            for p in 0..=C {
                d[p] += row[p] * v;
            }
        }
        let norm2 = d[C];
        let mut removed = 0.0;
        for p in 0..C {
            removed += d[p] * d[p];
        }
        for row in x.iter_mut() {
            let mut s = 0.0;
            for p in 0..C {
                s += d[p] * row[p];
            }
            row[C] -= s;
        }
        // Pythagoras: what is left after removing the projections
        after = norm2 - removed;
        if pass == 0 {
            before = norm2;
            // little was removed: one pass is enough ("twice is enough", Parlett)
            if after >= 0.5 * norm2 {
                break;
            }
        }
    }
    if !(after > 1e-28 * before) {
        return false;
    }
    let inv = 1.0 / after.sqrt();
    for row in x.iter_mut() {
        row[C] *= inv;
    }
    true
}

/// Rayleigh–Ritz on the span of the orthonormal columns of `x`: replaces them by the
/// Ritz vectors (ascending Ritz values) and returns the values and the residual norms
/// `|A x_k − θ_k x_k|`.
pub(super) fn rayleigh_ritz<const D: usize>(a: &[[f64; D]; D], x: &mut [[f64; 4]; D]) -> ([f64; 4], [f64; 4]) {
    // A x, skipping the entries that couple an x with a y coordinate: exact zeros in
    // EPnP's MᵀM (see [`BlockFactor`]), whose products would add nothing to the sums
    // (the sums run over the columns in ascending order, as a plain product's would)
    let mut ax = [[0.0; 4]; D];
    for r in 0..D / 3 {
        let (ix, iy, iz) = (3 * r, 3 * r + 1, 3 * r + 2);
        let (mut sx, mut sy, mut sz) = ([0.0; 4], [0.0; 4], [0.0; 4]);
        for l in 0..D / 3 {
            let (jx, jy, jz) = (3 * l, 3 * l + 1, 3 * l + 2);
            for c in 0..4 {
                sx[c] += a[ix][jx] * x[jx][c];
                sz[c] += a[iz][jx] * x[jx][c];
                sy[c] += a[iy][jy] * x[jy][c];
                sz[c] += a[iz][jy] * x[jy][c];
                sx[c] += a[ix][jz] * x[jz][c];
                sy[c] += a[iy][jz] * x[jz][c];
                sz[c] += a[iz][jz] * x[jz][c];
            }
        }
        ax[ix] = sx;
        ax[iy] = sy;
        ax[iz] = sz;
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
pub(super) const EIGEN_TOLERANCE_FIRST: f64 = 1e-13;
/// …and the other wanted ones' below this one (see the module documentation for what
/// that means for their accuracy).
pub(super) const EIGEN_TOLERANCE_REST: f64 = 1e-3;
/// Inverse iterations at most; then a full eigendecomposition is done instead.
const MAX_ITERATIONS: usize = 24;

/// The 4 smallest eigenvalues (ascending) and their eigenvectors (the columns of a block)
/// of `A = MᵀM` as EPnP builds it (D = 9 or 12, see [`BlockFactor`] for the block
/// structure it relies on), by block inverse iteration on `A + σI` with Rayleigh–Ritz
/// steps. Only the first `D/3` pairs are wanted (EPnP combines that many eigenvectors:
/// 4, or 3 for planar objects) and tested for convergence; with D = 9 the fourth column
/// only guards the third. If the wanted pairs have not converged after
/// [`MAX_ITERATIONS`], the result is that of a full eigendecomposition.
pub(crate) fn smallest_eigenvectors<const D: usize>(a: &[[f64; D]; D]) -> Option<([f64; 4], [[f64; 4]; D])> {
    smallest_eigenvectors_within(a, MAX_ITERATIONS)
}

/// [`smallest_eigenvectors`] with a limit on the inverse iterations.
fn smallest_eigenvectors_within<const D: usize>(
    a: &[[f64; D]; D],
    max_iterations: usize,
) -> Option<([f64; 4], [[f64; 4]; D])> {
    match subspace_iteration(a, max_iterations)? {
        Subspace::Converged { values, vectors, .. } => Some((values, vectors)),
        Subspace::NotConverged => {
            FALLBACKS.fetch_add(1, Ordering::Relaxed);
            full_eigenpairs(a)
        }
    }
}

/// Calls whose subspace iteration did not converge (they used a full decomposition).
static FALLBACKS: AtomicUsize = AtomicUsize::new(0);

/// How many EPnP calls in this process found the block iteration unconverged after 24
/// iterations and used a full eigendecomposition instead (rare: never in 20 000 random
/// 4–8-point clouds at 1 px nor in 2000 views of the cube 0.3–3 m away).
pub fn eigen_fallbacks() -> usize {
    FALLBACKS.load(Ordering::Relaxed)
}

/// The outcome of the block inverse iteration.
pub(super) enum Subspace<const D: usize> {
    /// The wanted Ritz pairs met their tolerances after `iterations` solves.
    Converged {
        values: [f64; 4],
        vectors: [[f64; 4]; D],
        /// (read by the tests)
        #[allow(dead_code)]
        iterations: usize,
    },
    /// They had not after the limit on the iterations.
    NotConverged,
}

/// Block inverse iteration on `A + σI`; `None` when `A` is not positive semi-definite
/// with a positive trace, or the block collapses.
pub(super) fn subspace_iteration<const D: usize>(a: &[[f64; D]; D], max_iterations: usize) -> Option<Subspace<D>> {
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
    let wanted = D / 3;
    let tolerance: [f64; 4] = std::array::from_fn(|k| match k {
        0 => EIGEN_TOLERANCE_FIRST * mean,
        k if k < wanted => rest,
        _ => f64::INFINITY,
    });
    let mut iterations = 0;
    // (iteration count, residuals) at the last two Rayleigh–Ritz steps
    let mut last: Option<(usize, [f64; 4])> = None;
    let mut before_last: Option<(usize, [f64; 4])> = None;
    while iterations < max_iterations {
        // Rayleigh–Ritz and the convergence test after two iterations (most calls have
        // converged by then), after the third, then after as many iterations as the
        // observed rates of convergence predict are still needed (the orthonormalisation
        // keeps the dominant direction in the first column, so the others lose no
        // precision to it)
        let batch = match (before_last, last) {
            (Some((i0, r0)), Some((i1, r1))) => predicted_iterations(&r0, &r1, i1 - i0, &tolerance),
            (None, None) => 2,
            _ => 1,
        };
        let batch = batch.clamp(1, max_iterations - iterations);
        for _ in 0..batch {
            factor.solve(&mut x);
            if !orthonormalize(&mut x) {
                return None;
            }
        }
        iterations += batch;
        let (values, residual) = rayleigh_ritz(a, &mut x);
        if !x.iter().flatten().all(|e| e.is_finite()) {
            return None;
        }
        if residual.iter().zip(&tolerance).all(|(r, t)| r <= t) {
            return Some(Subspace::Converged {
                values,
                vectors: x,
                iterations,
            });
        }
        before_last = last;
        last = Some((iterations, residual));
    }
    Some(Subspace::NotConverged)
}

/// The 4 smallest eigenpairs from nalgebra's full symmetric eigendecomposition (the
/// fallback, and the reference the tests compare with).
pub(crate) fn full_eigenpairs<const D: usize>(a: &[[f64; D]; D]) -> Option<([f64; 4], [[f64; 4]; D])> {
    let m = nalgebra::DMatrix::from_fn(D, D, |i, j| a[i][j]);
    let full = nalgebra::SymmetricEigen::try_new(m, f64::EPSILON, 1000)?;
    let mut order: Vec<usize> = (0..D).collect();
    order.sort_by(|&x, &y| full.eigenvalues[x].total_cmp(&full.eigenvalues[y]));
    let vectors: [[f64; 4]; D] = std::array::from_fn(|r| std::array::from_fn(|c| full.eigenvectors[(r, order[c])]));
    vectors
        .iter()
        .flatten()
        .all(|e| e.is_finite())
        .then(|| (std::array::from_fn(|c| full.eigenvalues[order[c]]), vectors))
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::{Camera, Intrinsics, PixelNoise};
    use crate::estimate::principal_frame;
    use crate::geometry::{pose_from_vector, Pose, PoseVector};
    use crate::target::Target;
    use nalgebra::{Point2, Point3, SMatrix, SVector, SymmetricEigen};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;
    use std::f64::consts::{FRAC_PI_2, PI};

    fn project(k: &Intrinsics, pose: &Pose, points: &[Point3<f64>]) -> Vec<Point2<f64>> {
        points.iter().map(|p| k.project(&(pose * p))).collect()
    }

    fn random_pose(rng: &mut ChaCha8Rng, depth: f64, tilt: f64) -> Pose {
        pose_from_vector(&PoseVector::new(
            rng.random_range(-0.3..0.3) * depth,
            rng.random_range(-0.3..0.3) * depth,
            depth,
            rng.random_range(-PI..PI),
            rng.random_range(-tilt..tilt),
            rng.random_range(-tilt..tilt),
        ))
    }

    fn to_array<const D: usize>(m: &SMatrix<f64, D, D>) -> [[f64; D]; D] {
        std::array::from_fn(|i| std::array::from_fn(|j| m[(i, j)]))
    }

    /// EPnP's MᵀM (D = 3 × the number of control points) built from M itself, row by
    /// row from the barycentric coordinates (not as EPnP accumulates it).
    fn build_mtm<const D: usize>(k: &Intrinsics, object: &[Point3<f64>], image: &[Point2<f64>]) -> SMatrix<f64, D, D> {
        let nc = D / 3;
        let frame = principal_frame(object).unwrap();
        let mut mtm = SMatrix::<f64, D, D>::zeros();
        for (p, m) in object.iter().zip(image) {
            let d = p.coords - frame.centroid;
            let mut a = [1.0, 0.0, 0.0, 0.0];
            for j in 1..nc {
                a[j] = frame.axes[j - 1].dot(&d) / frame.spread[j - 1];
                a[0] -= a[j];
            }
            let n = k.normalize(m);
            let mut r1 = SVector::<f64, D>::zeros();
            let mut r2 = SVector::<f64, D>::zeros();
            for j in 0..nc {
                r1[3 * j] = a[j];
                r1[3 * j + 2] = -a[j] * n.x;
                r2[3 * j + 1] = a[j];
                r2[3 * j + 2] = -a[j] * n.y;
            }
            mtm += r1 * r1.transpose() + r2 * r2.transpose();
        }
        mtm
    }

    /// The subspace iteration's contract, against nalgebra's full decomposition, on the
    /// cube 0.3–3 m away (every other frame with 1 px noise).
    #[test]
    fn subspace_iteration_matches_a_full_eigendecomposition() {
        let k = Camera::default().intrinsics();
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let cube = Target::cube(0.1).points3();
        for trial in 0..300 {
            let depth = rng.random_range(0.3..3.0);
            let truth = random_pose(&mut rng, depth, FRAC_PI_2);
            let noise = PixelNoise {
                sigma: if trial % 2 == 0 { 1.0 } else { 0.0 },
            };
            let image: Vec<_> = project(&k, &truth, &cube)
                .into_iter()
                .map(|p| noise.apply(p, &mut rng))
                .collect();
            let mtm = build_mtm::<12>(&k, &cube, &image);
            let Some(Subspace::Converged { values, vectors, .. }) = subspace_iteration(&to_array(&mtm), MAX_ITERATIONS)
            else {
                panic!("trial {trial}: not converged");
            };
            let v = SMatrix::<f64, 12, 4>::from_fn(|r, c| vectors[r][c]);
            let full = SymmetricEigen::new(mtm);
            let mut order: Vec<usize> = (0..12).collect();
            order.sort_by(|&a, &b| full.eigenvalues[a].total_cmp(&full.eigenvalues[b]));
            let mean = mtm.trace() / 12.0;
            // the contract: residuals below 1e-13 (smallest pair) and 1e-3 (the others)
            // of the mean eigenvalue
            for i in 0..4 {
                let residual = (mtm * v.column(i) - v.column(i) * values[i]).norm();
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

    /// Planar targets (3 control points, 9 × 9): the stopping test waits only for the 3
    /// wanted Ritz pairs, not for the padding fourth. Measured on the 4-point square and
    /// the 9-point grid within 57° of face-on, 0.3–1.5 m, 1 px noise: every one of the
    /// 1000 calls converged in 2 iterations; when the test also waited for the fourth
    /// vector, 693 of them ran into the limit of 24.
    #[test]
    fn planar_iteration_waits_only_for_the_wanted_vectors() {
        let k = Camera::default().intrinsics();
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let noise = PixelNoise { sigma: 1.0 };
        let square: Vec<Point3<f64>> = [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)]
            .iter()
            .map(|&(u, v)| Point3::new(0.05 * u, 0.05 * v, 0.0))
            .collect();
        let grid: Vec<Point3<f64>> = (0..9)
            .map(|i| Point3::new(0.05 * (i % 3) as f64 - 0.05, 0.05 * (i / 3) as f64 - 0.05, 0.0))
            .collect();
        let mut counts = Vec::new();
        for object in [&square, &grid] {
            for _ in 0..500 {
                let depth = rng.random_range(0.3..1.5);
                let truth = random_pose(&mut rng, depth, 1.0);
                let image: Vec<_> = project(&k, &truth, object)
                    .into_iter()
                    .map(|p| noise.apply(p, &mut rng))
                    .collect();
                let mtm = build_mtm::<9>(&k, object, &image);
                match subspace_iteration(&to_array(&mtm), MAX_ITERATIONS) {
                    Some(Subspace::Converged { iterations, .. }) => counts.push(iterations),
                    Some(Subspace::NotConverged) => counts.push(MAX_ITERATIONS + 1),
                    None => panic!("no factorisation"),
                }
            }
        }
        counts.sort_unstable();
        let median = counts[counts.len() / 2];
        let max = counts[counts.len() - 1];
        let limit = counts.iter().filter(|&&c| c > MAX_ITERATIONS).count();
        println!(
            "planar: median {median}, max {max}, {limit} of {} not converged",
            counts.len()
        );
        assert!(
            median <= 2 && limit == 0,
            "median {median}, max {max}, {limit} not converged"
        );
    }

    /// When the block iteration does not converge, the result is the full
    /// decomposition's, and it is counted. Unconverged calls are too rare to meet in a
    /// test (none in 20 000 random 4–8-point clouds, flat or not, at 1 px): the limit is
    /// lowered to one iteration, which most views of the cube need more than.
    #[test]
    fn unconverged_iterations_fall_back_to_a_full_decomposition() {
        let k = Camera::default().intrinsics();
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let noise = PixelNoise { sigma: 1.0 };
        let cube = Target::cube(0.1).points3();
        let (mut found, before) = (0, eigen_fallbacks());
        for _ in 0..200 {
            let depth = rng.random_range(0.3..2.0);
            let truth = random_pose(&mut rng, depth, FRAC_PI_2);
            let image: Vec<_> = project(&k, &truth, &cube)
                .into_iter()
                .map(|p| noise.apply(p, &mut rng))
                .collect();
            let a = to_array(&build_mtm::<12>(&k, &cube, &image));
            if let Some(Subspace::NotConverged) = subspace_iteration(&a, 1) {
                found += 1;
                assert_eq!(smallest_eigenvectors_within(&a, 1), full_eigenpairs(&a));
            }
        }
        assert!(found > 10, "only {found} of 200 views need more than one iteration");
        assert!(eigen_fallbacks() >= before + found);
    }
}
