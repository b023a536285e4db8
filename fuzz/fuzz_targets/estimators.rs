//! Every estimator, with arbitrary parameters, on arbitrary correspondences and an
//! arbitrary camera: the result is an error, or a finite pose with a finite reprojection
//! error and every point in front of the camera — never a panic, never a NaN.
//!
//! Half the inputs are raw numbers (anything, NaN and infinities included); the other
//! half are the projections of arbitrary points through an arbitrary pose, then
//! perturbed, which reaches the estimators' numerical code far more often.
#![no_main]

#[path = "common/estimators.rs"]
mod common;

libfuzzer_sys::fuzz_target!(|data: &[u8]| common::run(data));
