//! Deep successor features on the reacher with candle: configuration, network, replay,
//! training with checkpoints, and evaluation.
//!
//! Training is one loop and a method per module, joined by one trait:
//!
//! - [`trainer`]: the loop — collect, replay, update, evaluate, checkpoint, resume, progress —
//!   and settling; it never names a method.
//! - [`method`]: the [`method::Method`] trait the loop calls, the [`method::Action`] it hands
//!   from a method to the environment and the replay, and [`method::build`], the one place a
//!   config's `method` key is read.
//! - [`sfdqn`] (with its DQN baseline), [`continuous`] (SF-DQN over the torque box) and
//!   [`usfa`] (with its task distribution, `usfa::dz`): each method's network shape,
//!   behaviour, targets and evaluation.
//! - [`learner`]: the online and target networks, Adam and the fast update that every method
//!   descends with, on candle or on [`fastmlp`].

pub mod average;
pub mod checkpoint;
pub mod config;
pub mod continuous;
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
