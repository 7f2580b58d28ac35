//! The two-joint reacher: a planar arm in rapier2d, twelve targets, `φ_k = 1 − c·δ_k`.
//!
//! - [`config`]: every constant, documented; the targets; the action and observation encodings.
//! - [`sim`]: the rapier2d arm (multibody revolute joints). [`analytic`]: the independent
//!   equations of motion with RK4 that the tests hold it to.
//! - [`env`]: the [`crate::env::Env`] implementation. [`rollout`], [`render`]: recorded
//!   episodes as JSON and PNG. [`controller`]: a scripted reaching policy.

pub mod analytic;
pub mod config;
pub mod controller;
pub mod env;
pub mod render;
pub mod rollout;
pub mod sim;
