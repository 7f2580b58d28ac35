//! The environment interface shared by the tabular and the deep trainers.
//!
//! An environment keeps its own state and randomness: `reset(seed)` starts an episode
//! deterministically from a seed, `step(action)` advances it and writes the features
//! `φ(s, a, s')` of the transition. The reward of a task w is `φᵀw`, computed by the learner.

/// A task family `R = φᵀw` with discrete actions.
pub trait Env {
    /// What the learner observes: a state index for tabular problems, a vector for the reacher.
    type Obs;
    /// Number of discrete actions.
    fn actions(&self) -> usize;
    /// Number of features d.
    fn features(&self) -> usize;
    /// Starts an episode; the same seed gives the same episode.
    fn reset(&mut self, seed: u64) -> Self::Obs;
    /// Takes `action`, writes φ of the transition into `phi[..d]`, and returns the next
    /// observation and whether the episode has ended.
    fn step(&mut self, action: usize, phi: &mut [f64]) -> (Self::Obs, bool);
}
