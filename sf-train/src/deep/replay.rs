//! A uniform replay buffer of reacher transitions, stored flat in f32.

use rand::Rng;

use crate::reacher::config::OBS_DIM;

/// Ring buffer of `(s, a, φ, s')`. Reacher episodes end only by the time limit, so every
/// transition bootstraps (a truncation is not a termination).
pub struct Replay {
    cap: usize,
    features: usize,
    len: usize,
    next: usize,
    obs: Vec<f32>,
    action: Vec<u32>,
    phi: Vec<f32>,
    next_obs: Vec<f32>,
}

/// A sampled minibatch, flat row-major.
pub struct Batch {
    /// `[B, OBS_DIM]`.
    pub obs: Vec<f32>,
    /// `[B]`.
    pub action: Vec<u32>,
    /// `[B, d]`.
    pub phi: Vec<f32>,
    /// `[B, OBS_DIM]`.
    pub next_obs: Vec<f32>,
}

impl Replay {
    /// An empty buffer of `cap` transitions with `features` features each. Memory grows with
    /// use, up to `cap · (13 + d) · 4` bytes.
    pub fn new(cap: usize, features: usize) -> Replay {
        Replay {
            cap,
            features,
            len: 0,
            next: 0,
            obs: Vec::new(),
            action: Vec::new(),
            phi: Vec::new(),
            next_obs: Vec::new(),
        }
    }

    /// Transitions stored.
    pub fn len(&self) -> usize {
        self.len
    }

    /// True when empty.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Adds a transition, overwriting the oldest when full.
    pub fn push(&mut self, obs: &[f64; OBS_DIM], action: usize, phi: &[f64], next_obs: &[f64; OBS_DIM]) {
        let d = self.features;
        let f = |v: &[f64]| v.iter().map(|&x| x as f32).collect::<Vec<f32>>();
        if self.len < self.cap {
            self.obs.extend(f(obs));
            self.action.push(action as u32);
            self.phi.extend(f(&phi[..d]));
            self.next_obs.extend(f(next_obs));
            self.len += 1;
        } else {
            let i = self.next;
            self.obs[i * OBS_DIM..(i + 1) * OBS_DIM].copy_from_slice(&f(obs));
            self.action[i] = action as u32;
            self.phi[i * d..(i + 1) * d].copy_from_slice(&f(&phi[..d]));
            self.next_obs[i * OBS_DIM..(i + 1) * OBS_DIM].copy_from_slice(&f(next_obs));
        }
        self.next = (self.next + 1) % self.cap;
    }

    /// `n` transitions uniformly with replacement.
    pub fn sample(&self, n: usize, rng: &mut impl Rng) -> Batch {
        let mut b = Batch {
            obs: Vec::with_capacity(n * OBS_DIM),
            action: Vec::with_capacity(n),
            phi: Vec::with_capacity(n * self.features),
            next_obs: Vec::with_capacity(n * OBS_DIM),
        };
        for _ in 0..n {
            let i = rng.random_range(0..self.len);
            b.obs.extend_from_slice(&self.obs[i * OBS_DIM..(i + 1) * OBS_DIM]);
            b.action.push(self.action[i]);
            b.phi.extend_from_slice(&self.phi[i * self.features..(i + 1) * self.features]);
            b.next_obs.extend_from_slice(&self.next_obs[i * OBS_DIM..(i + 1) * OBS_DIM]);
        }
        b
    }
}
