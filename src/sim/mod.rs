//! The experiments: time loops that produce plain per-step state (no Rerun here).
//!
//! [`pose_estimation`] is the paper's first experiment (Figures 5–10): the camera
//! follows a path relative to the target and every estimator sees the same frames.
//! [`metrics`] turns the steps into the summary tables; [`sweep`] repeats either
//! experiment over a grid of estimators, laws, noise and random starts.

pub mod metrics;
pub mod pbvs;
pub mod pose_estimation;
pub mod sweep;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// The deterministic random number generator of every run, from the scenario's seed.
pub fn rng_from_seed(seed: u64) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(seed)
}
