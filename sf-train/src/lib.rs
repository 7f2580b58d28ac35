//! `sf-train`: the workstation side of the toolkit.
//!
//! - [`tabular`]: exact, TD and Monte-Carlo SFs, value iteration, GPI and its bound, w and φ
//!   regression, export to `sf-infer` tabular blobs, the four-room demo.
//! - [`lq`]: the exact linear–quadratic reference for continuous actions: ψ by Stein
//!   equations, LQR optima, the boxed and unboxed GPI step, the transfer bound.
//! - [`demo`]: the main job on built-in defaults.
//! - [`setup`]: what the hardware-in-the-loop step needs beyond Rust, checked or installed first.
//! - [`sweep`]: many training runs from one spec, on this machine or as a Slurm job array.

pub mod baselines;
pub mod deep;
pub mod demo;
pub mod env;
pub mod hil;
pub mod inspect;
pub mod lq;
pub mod outfile;
pub mod plot;
pub mod quant;
pub mod reacher;
pub mod report;
pub mod setup;
pub mod signing;
pub mod sweep;
pub mod tabular;
