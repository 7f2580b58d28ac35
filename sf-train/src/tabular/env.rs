//! A tabular environment that learners interact with by sampling, without seeing `P`.

use rand::Rng;

use super::mdp::Mdp;

/// Sampled interaction with a finite MDP whose rewards are `φᵀw`.
pub trait TabularEnv {
    /// Number of states.
    fn states(&self) -> usize;
    /// Number of actions.
    fn actions(&self) -> usize;
    /// Number of features d.
    fn features(&self) -> usize;
    /// Discount γ.
    fn gamma(&self) -> f64;
    /// A start state for a new episode.
    fn reset(&mut self, rng: &mut dyn rand::RngCore) -> usize;
    /// Takes `a` in `s`: the next state, `φ(s, a)` (written into `phi`), and whether the episode
    /// has ended (the next state is terminal).
    fn step(&mut self, s: usize, a: usize, rng: &mut dyn rand::RngCore, phi: &mut [f64]) -> (usize, bool);
}

/// An [`Mdp`] as an environment: episodes start in a uniformly random non-absorbing state and
/// end on reaching an absorbing one.
pub struct MdpEnv<'m> {
    mdp: &'m Mdp,
    starts: Vec<usize>,
    absorbing: Vec<bool>,
}

impl<'m> MdpEnv<'m> {
    /// Wraps an MDP.
    pub fn new(mdp: &'m Mdp) -> MdpEnv<'m> {
        let absorbing: Vec<bool> = (0..mdp.states).map(|s| mdp.is_absorbing(s)).collect();
        let mut starts: Vec<usize> = (0..mdp.states).filter(|&s| !absorbing[s]).collect();
        if starts.is_empty() {
            starts = (0..mdp.states).collect();
        }
        MdpEnv { mdp, starts, absorbing }
    }

    /// True if `s` is absorbing.
    pub fn is_absorbing(&self, s: usize) -> bool {
        self.absorbing[s]
    }
}

impl TabularEnv for MdpEnv<'_> {
    fn states(&self) -> usize {
        self.mdp.states
    }
    fn actions(&self) -> usize {
        self.mdp.actions
    }
    fn features(&self) -> usize {
        self.mdp.features
    }
    fn gamma(&self) -> f64 {
        self.mdp.gamma
    }
    fn reset(&mut self, rng: &mut dyn rand::RngCore) -> usize {
        self.starts[rng.random_range(0..self.starts.len())]
    }
    fn step(&mut self, s: usize, a: usize, rng: &mut dyn rand::RngCore, phi: &mut [f64]) -> (usize, bool) {
        phi.copy_from_slice(self.mdp.phi(s, a));
        let next = self.mdp.sample_next(s, a, rng);
        (next, self.absorbing[next])
    }
}
