//! Finite environments whose observation is a state index, for the tabular learners.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::mdp::Mdp;
use crate::env::Env;

/// An [`Env`] with finitely many states, observed as their index.
pub trait TabularEnv: Env<Obs = usize> {
    /// Number of states.
    fn states(&self) -> usize;
    /// Discount γ.
    fn gamma(&self) -> f64;
}

/// An [`Mdp`] as an environment: episodes start in a uniformly random non-absorbing state and
/// end on reaching an absorbing one. Sampling uses a ChaCha8 stream seeded by `reset`.
pub struct MdpEnv<'m> {
    mdp: &'m Mdp,
    starts: Vec<usize>,
    absorbing: Vec<bool>,
    state: usize,
    rng: ChaCha8Rng,
}

impl<'m> MdpEnv<'m> {
    /// Wraps an MDP.
    pub fn new(mdp: &'m Mdp) -> MdpEnv<'m> {
        let absorbing: Vec<bool> = (0..mdp.states).map(|s| mdp.is_absorbing(s)).collect();
        let mut starts: Vec<usize> = (0..mdp.states).filter(|&s| !absorbing[s]).collect();
        if starts.is_empty() {
            starts = (0..mdp.states).collect();
        }
        MdpEnv { mdp, starts, absorbing, state: 0, rng: ChaCha8Rng::seed_from_u64(0) }
    }

    /// True if `s` is absorbing.
    pub fn is_absorbing(&self, s: usize) -> bool {
        self.absorbing[s]
    }
}

impl Env for MdpEnv<'_> {
    type Obs = usize;
    fn actions(&self) -> usize {
        self.mdp.actions
    }
    fn features(&self) -> usize {
        self.mdp.features
    }
    fn reset(&mut self, seed: u64) -> usize {
        self.rng = ChaCha8Rng::seed_from_u64(seed);
        self.state = self.starts[self.rng.random_range(0..self.starts.len())];
        self.state
    }
    fn step(&mut self, action: usize, phi: &mut [f64]) -> (usize, bool) {
        phi[..self.mdp.features].copy_from_slice(self.mdp.phi(self.state, action));
        self.state = self.mdp.sample_next(self.state, action, &mut self.rng);
        (self.state, self.absorbing[self.state])
    }
}

impl TabularEnv for MdpEnv<'_> {
    fn states(&self) -> usize {
        self.mdp.states
    }
    fn gamma(&self) -> f64 {
        self.mdp.gamma
    }
}
