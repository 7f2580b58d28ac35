//! Deep SF-DQN on the reacher with candle: configuration, network, replay, training with
//! checkpoints, and evaluation.

pub mod average;
pub mod checkpoint;
pub mod config;
pub mod eval;
pub mod fastmlp;
pub mod learner;
pub mod method;
pub mod net;
pub mod policy;
pub mod replay;
pub mod results;
pub mod sfdqn;
pub mod trainer;
pub mod usfa;
