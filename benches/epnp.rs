//! EPnP and EPnP + the Levenberg–Marquardt refinement (`epnp-gn`): the 8-corner cube with 1 px noise, and random clouds
//! of n = 8, 100, 1000 points. Inputs are pre-generated from a seeded ChaCha8 RNG; each
//! benchmark cycles through them.

use criterion::{black_box, criterion_group, criterion_main, BenchmarkId, Criterion};
use nalgebra::{Point2, Point3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::f64::consts::{FRAC_PI_2, PI};
use vservo::camera::{Camera, Intrinsics, PixelNoise};
use vservo::estimate::{make_estimator, EstimatorParams, Method};
use vservo::geometry::{pose_from_vector, Pose, PoseVector};
use vservo::target::Target;

/// Inputs cycled through by each benchmark.
const CASES: usize = 256;

fn random_pose(rng: &mut ChaCha8Rng, depth: f64) -> Pose {
    pose_from_vector(&PoseVector::new(
        rng.random_range(-0.1..0.1) * depth,
        rng.random_range(-0.1..0.1) * depth,
        depth,
        rng.random_range(-PI..PI),
        rng.random_range(-FRAC_PI_2..FRAC_PI_2),
        rng.random_range(-PI..PI),
    ))
}

type Case = (Vec<Point3<f64>>, Vec<Point2<f64>>);

fn observe(k: &Intrinsics, pose: &Pose, object: Vec<Point3<f64>>, rng: &mut ChaCha8Rng) -> Case {
    let noise = PixelNoise { sigma: 1.0 };
    let image = object
        .iter()
        .map(|p| noise.apply(k.project(&(pose * p)), rng))
        .collect();
    (object, image)
}

/// The paper's cube 0.35–0.9 m away, random rotations, 1 px noise.
fn cube_cases(k: &Intrinsics) -> Vec<Case> {
    let mut rng = ChaCha8Rng::seed_from_u64(2009);
    (0..CASES)
        .map(|_| {
            let depth = rng.random_range(0.35..0.9);
            let pose = random_pose(&mut rng, depth);
            observe(k, &pose, Target::cube(0.1).points3(), &mut rng)
        })
        .collect()
}

/// Random points in a 0.3 m box, 0.8 m away, 1 px noise.
fn cloud_cases(k: &Intrinsics, n: usize) -> Vec<Case> {
    let mut rng = ChaCha8Rng::seed_from_u64(n as u64);
    (0..CASES)
        .map(|_| {
            let object = (0..n)
                .map(|_| {
                    Point3::from(Vector3::new(
                        rng.random_range(-0.15..0.15),
                        rng.random_range(-0.15..0.15),
                        rng.random_range(-0.15..0.15),
                    ))
                })
                .collect();
            let pose = random_pose(&mut rng, 0.8);
            observe(k, &pose, object, &mut rng)
        })
        .collect()
}

fn run(c: &mut Criterion, group: &str, id: BenchmarkId, method: Method, k: &Intrinsics, cases: &[Case]) {
    let mut est = make_estimator(method, &EstimatorParams::default(), 0.04);
    let mut i = 0;
    c.benchmark_group(group).bench_function(id, |b| {
        b.iter(|| {
            let (object, image) = &cases[i % cases.len()];
            i += 1;
            black_box(est.estimate(black_box(k), black_box(object), black_box(image)))
        })
    });
}

fn bench(c: &mut Criterion) {
    let k = Camera::default().intrinsics();
    let cube = cube_cases(&k);
    run(
        c,
        "cube-1px",
        BenchmarkId::from_parameter("epnp"),
        Method::Epnp,
        &k,
        &cube,
    );
    run(
        c,
        "cube-1px",
        BenchmarkId::from_parameter("epnp-gn"),
        Method::EpnpGn,
        &k,
        &cube,
    );
    for n in [8, 100, 1000] {
        let cases = cloud_cases(&k, n);
        run(
            c,
            "epnp-points",
            BenchmarkId::from_parameter(n),
            Method::Epnp,
            &k,
            &cases,
        );
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
