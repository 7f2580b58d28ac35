//! `sf-train`: the workstation side of the toolkit.
//!
//! Today it holds the [`demo`], which runs the seed's one-hot example through `sf-infer`.
//! The tabular trainer, the reacher, SF-DQN, export and HIL arrive with their issues.

pub mod demo;
