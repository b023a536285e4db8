//! Monte-Carlo sweeps: (a) one closed-loop step as a sweep runs it — the real PBVS loop
//! with the sweep's metrics-only observer, one thread — for EPnP at 1 px and the true
//! pose (target ≤ 5 µs); (b) a 400-trial slice of `scenarios/sweep_paper.json` on every
//! core, whose time × 25 is the full 10 000-trial sweep (target ≤ 10 s on 2 cores);
//! (c) one pose-estimation trial of `scenarios/sweep_estimators.json`.
//!
//! Per-step figures come from `iter_custom`: whole trials are run until the requested
//! number of steps is reached, and the elapsed time is scaled to that number.

use criterion::{criterion_group, criterion_main, Criterion};
use serde_json::Value;
use std::path::PathBuf;
use std::time::{Duration, Instant};
use vservo::sim::sweep::{self, Sweep, SweepSpec, TrialOutcome};

fn scenarios() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("scenarios")
}

/// `scenarios/sweep_paper.json` with some fields replaced.
fn paper_sweep(edit: &dyn Fn(&mut Value)) -> Sweep {
    let text = std::fs::read_to_string(scenarios().join("sweep_paper.json")).expect("the shipped sweep");
    let mut v: Value = serde_json::from_str(&text).expect("JSON");
    edit(&mut v);
    let spec = SweepSpec::from_json(&v.to_string(), "sweep_paper.json").expect("a valid sweep");
    Sweep::from_spec(spec, "sweep_paper.json", &scenarios()).expect("a valid sweep")
}

fn steps_of(s: &Sweep, index: u64) -> u64 {
    match s.run_trial(index).expect("a trial").outcome {
        TrialOutcome::ClosedLoop(t) => t.steps as u64,
        TrialOutcome::Pose(_) => 1,
    }
}

fn bench(c: &mut Criterion) {
    let mut group = c.benchmark_group("sweep");
    group.sample_size(20);
    for (name, estimator, noise) in [
        ("closed_loop_step/epnp_1px", "epnp", 1.0),
        ("closed_loop_step/truth_1px", "truth", 1.0),
    ] {
        let s = paper_sweep(&|v| {
            v["estimators"] = serde_json::json!([estimator]);
            v["noise_px"] = serde_json::json!([noise]);
            v["outlier_fraction"] = serde_json::json!([0.0]);
            v["starts"]["count"] = serde_json::json!(50);
        });
        group.bench_function(name, |b| {
            b.iter_custom(|iters| {
                let mut steps = 0u64;
                let mut trial = 0u64;
                let clock = Instant::now();
                while steps < iters {
                    steps += steps_of(&s, trial % s.trials());
                    trial += 1;
                }
                clock.elapsed().mul_f64(iters as f64 / steps as f64)
            })
        });
    }
    // a slice of the paper sweep: every estimator, noise level and outlier fraction,
    // 10 of its 250 starts (400 trials), on every core
    let slice = paper_sweep(&|v| v["starts"]["count"] = serde_json::json!(10));
    assert_eq!(slice.trials(), 400);
    group.sample_size(10).measurement_time(Duration::from_secs(8));
    group.bench_function("paper_sweep_400_trials_all_cores", |b| {
        b.iter(|| sweep::run(&slice, None, &mut |_| Ok(()), &mut |_, _| {}).expect("the sweep runs"))
    });
    let estimators = Sweep::load(&scenarios().join("sweep_estimators.json")).expect("the shipped sweep");
    group.sample_size(20);
    group.bench_function("pose_trial/epnp", |b| {
        let first_epnp = estimators
            .cells
            .iter()
            .position(|c| c.source.name() == "epnp" && c.noise_px == 1.0)
            .expect("epnp at 1 px in the sweep") as u64
            * estimators.replicates() as u64;
        let mut i = 0u64;
        b.iter(|| {
            i = (i + 1) % estimators.replicates() as u64;
            estimators.run_trial(first_epnp + i).expect("a trial")
        })
    });
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
