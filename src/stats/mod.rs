//! Statistics a researcher can cite, as pure functions: no I/O, no Rerun, no threads.
//! One file per family, each citing its source at its top and tested against values
//! computed outside vservo (SciPy 1.17.1; the call that produced each value is written
//! beside it).
//!
//! - [`distributions`]: the normal and binomial distributions the others need.
//! - [`wilson`]: the Wilson score interval of a rate.
//! - [`order`]: distribution-free intervals for a quantile from order statistics.
//! - [`rms`]: intervals for an RMS error and for its ratio to a bound (CLT on the mean of
//!   the squares).
//! - [`mcnemar`]: McNemar's exact test of paired successes.
//! - [`signed_rank`]: Wilcoxon's signed-rank test and the Hodges–Lehmann estimate with its
//!   distribution-free interval.
//! - [`holm`]: Holm's step-down adjusted p-values.
//! - [`tost`]: two one-sided signed-rank tests for equivalence within a margin.
//! - [`spearman`]: Spearman's rank correlation with a permutation p-value.
//!
//! Every 95 % interval uses [`Z95`].

pub mod distributions;
pub mod holm;
pub mod mcnemar;
pub mod order;
pub mod rms;
pub mod signed_rank;
pub mod spearman;
pub mod tost;
pub mod wilson;

pub use holm::holm_adjusted;
pub use mcnemar::{mcnemar_exact, McNemar};
pub use order::{quantile_interval_ranks, OrderInterval};
pub use rms::{MeanSquare, MeanSquareRatio};
pub use signed_rank::{hodges_lehmann, signed_rank_test, Alternative, HodgesLehmann, SignedRank, ZeroMethod};
pub use spearman::{spearman_permutation, spearman_rho, SpearmanTest};
pub use tost::{tost_signed_rank, Tost};
pub use wilson::{wilson_ci95, wilson_interval};

/// The standard normal's 97.5 % quantile, Φ⁻¹(0.975) (`scipy.stats.norm.ppf(0.975)` =
/// 1.959963984540054): the half-width, in standard errors, of a two-sided 95 % interval.
pub const Z95: f64 = 1.959963984540054;

/// The level of every interval here: 95 %.
pub const LEVEL95: f64 = 0.95;
