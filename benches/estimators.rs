//! The estimators other than EPnP (`benches/epnp.rs`), each benchmark named after its
//! method: POSIT and SQPnP on the paper's 8-point cube with 1 px noise
//! (`cube-1px/posit`, `cube-1px/sqpnp`), IPPE on a 4-point square
//! (`square-1px/ippe`), one minimal P3P solve (`minimal/p3p`), RANSAC on 40 random
//! points with 30 % outliers (`outliers-40-30pc/ransac`), and one EKF predict + update
//! (`cube-1px/ekf-predict-update`). Inputs are pre-generated from seeded RNGs; each
//! benchmark cycles through them.

use criterion::{black_box, criterion_group, criterion_main, Criterion};
use nalgebra::{Point2, Point3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use std::f64::consts::PI;
use vservo::camera::{Camera, Intrinsics, PixelNoise};
use vservo::estimate::p3p::p3p;
use vservo::estimate::{make_estimator, Ekf, EkfParams, EstimatorParams, Method, PoseEstimator};
use vservo::geometry::{pose_from_vector, Pose, PoseVector};
use vservo::target::Target;

/// Inputs cycled through by each benchmark.
const CASES: usize = 256;

type Case = (Vec<Point3<f64>>, Vec<Point2<f64>>);

/// Three rays and their object points.
type Triple = ([Vector3<f64>; 3], [Vector3<f64>; 3]);

/// Noisy images of the cube at seeded random poses 0.35–0.9 m away.
fn cube_cases(k: &Intrinsics) -> Vec<Case> {
    let cube = Target::cube(0.1).points3();
    let mut rng = ChaCha8Rng::seed_from_u64(42);
    let noise = PixelNoise { sigma: 1.0 };
    (0..CASES)
        .map(|_| {
            let w = PoseVector::new(
                rng.random_range(-0.1..0.1),
                rng.random_range(-0.1..0.1),
                rng.random_range(0.35..0.9),
                rng.random_range(-3.0..3.0),
                rng.random_range(-1.2..1.2),
                rng.random_range(-3.0..3.0),
            );
            let pose = pose_from_vector(&w);
            let image = cube
                .iter()
                .map(|p| noise.apply(k.project(&(pose * p)), &mut rng))
                .collect();
            (cube.clone(), image)
        })
        .collect()
}

/// A 10 cm square seen within 45° of face-on, 0.35–0.9 m away, 1 px noise.
fn square_cases(k: &Intrinsics) -> Vec<Case> {
    let square: Vec<Point3<f64>> = [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)]
        .iter()
        .map(|&(u, v)| Point3::new(0.05 * u, 0.05 * v, 0.0))
        .collect();
    let mut rng = ChaCha8Rng::seed_from_u64(43);
    let noise = PixelNoise { sigma: 1.0 };
    (0..CASES)
        .map(|_| {
            let w = PoseVector::new(
                rng.random_range(-0.1..0.1),
                rng.random_range(-0.1..0.1),
                rng.random_range(0.35..0.9),
                rng.random_range(-PI..PI),
                rng.random_range(-0.8..0.8),
                rng.random_range(-0.8..0.8),
            );
            let pose = pose_from_vector(&w);
            let image = square
                .iter()
                .map(|p| noise.apply(k.project(&(pose * p)), &mut rng))
                .collect();
            (square.clone(), image)
        })
        .collect()
}

/// 40 random points in a 0.3 m box 0.8 m away, 1 px noise, 30 % of them (12) outliers
/// displaced 20–150 px in a random direction.
fn outlier_cases(k: &Intrinsics) -> Vec<Case> {
    let mut rng = ChaCha8Rng::seed_from_u64(44);
    let noise = PixelNoise { sigma: 1.0 };
    (0..CASES)
        .map(|_| {
            let object: Vec<Point3<f64>> = (0..40)
                .map(|_| {
                    Point3::from(Vector3::new(
                        rng.random_range(-0.15..0.15),
                        rng.random_range(-0.15..0.15),
                        rng.random_range(-0.15..0.15),
                    ))
                })
                .collect();
            let pose = random_pose(&mut rng, 0.8);
            let image = object
                .iter()
                .enumerate()
                .map(|(i, p)| {
                    let px = noise.apply(k.project(&(pose * p)), &mut rng);
                    if i % 10 < 3 {
                        let (r, a) = (rng.random_range(20.0..150.0), rng.random_range(-PI..PI));
                        Point2::new(px.x + r * a.cos(), px.y + r * a.sin())
                    } else {
                        px
                    }
                })
                .collect();
            (object, image)
        })
        .collect()
}

fn random_pose(rng: &mut ChaCha8Rng, depth: f64) -> Pose {
    pose_from_vector(&PoseVector::new(
        rng.random_range(-0.1..0.1) * depth,
        rng.random_range(-0.1..0.1) * depth,
        depth,
        rng.random_range(-PI..PI),
        rng.random_range(-1.5..1.5),
        rng.random_range(-PI..PI),
    ))
}

fn run(c: &mut Criterion, group: &str, method: Method, k: &Intrinsics, cases: &[Case]) {
    let mut est = make_estimator(method, &EstimatorParams::default(), 0.04);
    let mut i = 0;
    c.benchmark_group(group).bench_function(method.as_str(), |b| {
        b.iter(|| {
            let (object, image) = &cases[i % cases.len()];
            i += 1;
            black_box(est.estimate(black_box(k), black_box(object), black_box(image)).ok())
        })
    });
}

fn bench(c: &mut Criterion) {
    let k = Camera::default().intrinsics();
    let cube = cube_cases(&k);
    run(c, "cube-1px", Method::Posit, &k, &cube);
    run(c, "cube-1px", Method::Sqpnp, &k, &cube);
    run(c, "square-1px", Method::Ippe, &k, &square_cases(&k));
    run(c, "outliers-40-30pc", Method::Ransac, &k, &outlier_cases(&k));

    // one minimal solve: three of the cube's corners, noisy rays
    let minimal: Vec<Triple> = cube
        .iter()
        .enumerate()
        .map(|(j, (object, image))| {
            let idx = [j % 8, (j + 3) % 8, (j + 5) % 8];
            let rays = idx.map(|i| {
                let n = k.normalize(&image[i]);
                Vector3::new(n.x, n.y, 1.0)
            });
            (rays, idx.map(|i| object[i].coords))
        })
        .collect();
    let mut i = 0;
    c.benchmark_group("minimal").bench_function("p3p", |b| {
        b.iter(|| {
            let (rays, points) = &minimal[i % minimal.len()];
            i += 1;
            black_box(p3p(black_box(rays), black_box(points)))
        })
    });

    // one EKF predict + update on a slowly moving target (the filter stays locked)
    let cube_points = Target::cube(0.1).points3();
    let path: Vec<Vec<Point2<f64>>> = {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let noise = Normal::new(0.0, 1.0).unwrap();
        (0..256)
            .map(|s| {
                let t = s as f64 * 0.04;
                let pose = pose_from_vector(&PoseVector::new(0.05 * t.sin(), 0.0, 0.6, 0.3 * t.sin(), 0.1, 0.2));
                cube_points
                    .iter()
                    .map(|p| {
                        let px = k.project(&(pose * p));
                        Point2::new(px.x + noise.sample(&mut rng), px.y + noise.sample(&mut rng))
                    })
                    .collect()
            })
            .collect()
    };
    let mut ekf = Ekf::new(EkfParams::default(), 0.04);
    let mut s = 0;
    ekf.estimate(&k, &cube_points, &path[0]).ok();
    c.benchmark_group("cube-1px").bench_function("ekf-predict-update", |b| {
        b.iter(|| {
            s = (s + 1) % path.len();
            ekf.predict();
            black_box(ekf.update(&k, &cube_points, &path[s]))
        })
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
