//! # vservo — visual-servoing simulator for the CRS Catalyst-5T
//!
//! vservo implements the system of Abdelhameed et al., *Simulation of Visual Servo
//! Control on CRS Catalyst-5t Robot System* (Sci. J. of Oct. 6 Univ. 3(1), 2016): a
//! pinhole camera, a cube target, three pose estimators (POSIT, a 12-state EKF, EPnP),
//! the CRS Catalyst-5T arm with an eye-in-hand camera and a position-based visual
//! servoing (PBVS) loop, and streams every step to Rerun.
//!
//! The simulation core (`geometry`, `camera`, `target`, `estimate`, `robot`,
//! `control`, `sim`, `scenario`, `study`) never touches Rerun; it produces plain per-step
//! state which [`record`] alone turns into Rerun calls. See `ARCHITECTURE.md`.
//! Frame names follow one convention, written down in [`geometry`].
//!
//! Cargo feature `record` (default): the Rerun recorder (`record`), the command-line
//! plumbing (`app`, `live`) and the `vservo` binary. Without it
//! (`default-features = false`) the crate is the Rerun-free simulation core; the fuzz
//! crate in `fuzz/` builds it that way. Output files go through [`files`] (written
//! under a temporary name, renamed when complete).
#![deny(missing_docs)]
// `!(x > 0.0)` is how the code rejects NaN along with non-positive numbers: keep it.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

#[cfg(feature = "record")]
pub mod app;
pub mod camera;
pub mod control;
pub mod correspondences;
pub mod crlb;
pub mod doc_tables;
pub mod estimate;
pub mod files;
pub mod geometry;
#[cfg(feature = "record")]
pub mod live;
#[cfg(feature = "record")]
pub mod record;
pub mod robot;
pub mod scenario;
pub mod sim;
pub mod stats;
pub mod study;
pub mod target;
pub mod trace;
