//! A uniform replay buffer of reacher transitions, stored flat in f32, and its safetensors file.
//!
//! The buffer is saved with each checkpoint so that `--resume` continues SF-DQN on the same data:
//! a fresh buffer would hold only the current task's transitions, and every earlier policy's SFs
//! would then be trained on that task's state distribution alone until the run ends.

use std::collections::HashMap;
use std::path::Path;

use anyhow::Context;
use candle_core::{DType, Device, Tensor};
use rand::Rng;

use super::method::Action;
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
    pub fn push(&mut self, obs: &[f64; OBS_DIM], action: Action, phi: &[f64], next_obs: &[f64; OBS_DIM]) {
        let Action::Index(action) = action;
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

    /// Writes the buffer as safetensors: `obs [n, 6]`, `action [n]` (u32), `phi [n, d]`,
    /// `next_obs [n, 6]` in storage order, and `next [1]` (u32), the ring's write position.
    pub fn save(&self, path: &Path) -> anyhow::Result<()> {
        let (n, d) = (self.len, self.features);
        let dev = Device::Cpu;
        let tensors: HashMap<String, Tensor> = [
            ("obs", Tensor::from_slice(&self.obs, (n, OBS_DIM), &dev)?),
            ("action", Tensor::from_slice(&self.action, n, &dev)?),
            ("phi", Tensor::from_slice(&self.phi, (n, d), &dev)?),
            ("next_obs", Tensor::from_slice(&self.next_obs, (n, OBS_DIM), &dev)?),
            ("next", Tensor::from_slice(&[self.next as u32], 1, &dev)?),
        ]
        .into_iter()
        .map(|(k, v)| (k.to_string(), v))
        .collect();
        candle_core::safetensors::save(&tensors, path).with_context(|| format!("writing {}", path.display()))
    }

    /// Reads a buffer written by [`Replay::save`] into one of capacity `cap` with `features`
    /// features, checking every tensor's dtype and shape against them.
    pub fn load(path: &Path, cap: usize, features: usize) -> anyhow::Result<Replay> {
        let what = || format!("replay buffer {}", path.display());
        let mut t = candle_core::safetensors::load(path, &Device::Cpu).with_context(what)?;
        let mut take = |name: &str, dtype: DType, cols: Option<usize>| -> anyhow::Result<Tensor> {
            let x = t.remove(name).ok_or_else(|| anyhow::anyhow!("{}: no tensor `{name}`", what()))?;
            let ok = x.dtype() == dtype
                && match cols {
                    Some(c) => x.dims().len() == 2 && x.dims()[1] == c,
                    None => x.dims().len() == 1,
                };
            anyhow::ensure!(
                ok,
                "{}: `{name}` is {:?} {:?}, expected {dtype:?} with {}",
                what(),
                x.dtype(),
                x.dims(),
                cols.map_or("one dimension".to_string(), |c| format!("{c} columns"))
            );
            Ok(x)
        };
        let obs = take("obs", DType::F32, Some(OBS_DIM))?;
        let action = take("action", DType::U32, None)?;
        let phi = take("phi", DType::F32, Some(features))?;
        let next_obs = take("next_obs", DType::F32, Some(OBS_DIM))?;
        let next = take("next", DType::U32, None)?.to_vec1::<u32>()?;
        let len = obs.dims()[0];
        anyhow::ensure!(
            action.dims()[0] == len && phi.dims()[0] == len && next_obs.dims()[0] == len,
            "{}: tensors hold different numbers of transitions",
            what()
        );
        anyhow::ensure!(len <= cap, "{}: {len} transitions exceed the configured replay of {cap}", what());
        let next = match next.as_slice() {
            [n] if (*n as usize) < cap && (len == cap || *n as usize == len) => *n as usize,
            _ => anyhow::bail!("{}: write position {next:?} is inconsistent with {len} of {cap}", what()),
        };
        Ok(Replay {
            cap,
            features,
            len,
            next,
            obs: obs.flatten_all()?.to_vec1()?,
            action: action.to_vec1()?,
            phi: phi.flatten_all()?.to_vec1()?,
            next_obs: next_obs.flatten_all()?.to_vec1()?,
        })
    }

    /// `n` transitions uniformly with replacement.
    pub fn sample(&self, n: usize, rng: &mut impl Rng) -> Batch {
        self.gather(&self.sample_indices(n, rng))
    }

    /// `n` storage indices uniformly with replacement.
    pub fn sample_indices(&self, n: usize, rng: &mut impl Rng) -> Vec<usize> {
        (0..n).map(|_| rng.random_range(0..self.len)).collect()
    }

    /// The transitions at these storage indices (each `< len`).
    pub fn gather(&self, indices: &[usize]) -> Batch {
        let n = indices.len();
        let mut b = Batch {
            obs: Vec::with_capacity(n * OBS_DIM),
            action: Vec::with_capacity(n),
            phi: Vec::with_capacity(n * self.features),
            next_obs: Vec::with_capacity(n * OBS_DIM),
        };
        for &i in indices {
            b.obs.extend_from_slice(&self.obs[i * OBS_DIM..(i + 1) * OBS_DIM]);
            b.action.push(self.action[i]);
            b.phi.extend_from_slice(&self.phi[i * self.features..(i + 1) * self.features]);
            b.next_obs.extend_from_slice(&self.next_obs[i * OBS_DIM..(i + 1) * OBS_DIM]);
        }
        b
    }

    /// Every stored next observation, `[len, OBS_DIM]` row-major in storage order.
    pub fn next_observations(&self) -> &[f32] {
        &self.next_obs
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn filled(cap: usize, n: usize) -> Replay {
        let mut r = Replay::new(cap, 3);
        for i in 0..n {
            let x = i as f64;
            r.push(&[x; OBS_DIM], Action::Index(i % 9), &[x, -x, 0.5 * x], &[x + 1.0; OBS_DIM]);
        }
        r
    }

    fn same(a: &Replay, b: &Replay) {
        assert_eq!((a.len, a.next, a.cap, a.features), (b.len, b.next, b.cap, b.features));
        assert_eq!((&a.obs, &a.action, &a.phi, &a.next_obs), (&b.obs, &b.action, &b.phi, &b.next_obs));
    }

    #[test]
    fn a_saved_buffer_loads_identically_partly_full_and_wrapped() {
        let dir = std::env::temp_dir().join(format!("sf-replay-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        for (n, name) in [(0usize, "empty"), (7, "partial"), (23, "wrapped")] {
            let r = filled(10, n);
            let p = dir.join(format!("{name}.safetensors"));
            r.save(&p).unwrap();
            let back = Replay::load(&p, 10, 3).unwrap();
            same(&r, &back);
            assert_eq!(back.next, n % 10);
        }
    }

    #[test]
    fn a_mismatched_or_corrupt_buffer_is_refused_by_name() {
        let dir = std::env::temp_dir().join(format!("sf-replay-bad-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("r.safetensors");
        filled(10, 7).save(&p).unwrap();
        let refused = |cap, d| match Replay::load(&p, cap, d) {
            Ok(_) => panic!("a bad buffer was accepted"),
            Err(e) => format!("{e:#}"),
        };
        let err = refused(10, 12);
        assert!(err.contains("`phi`") && err.contains("12 columns"), "{err}");
        let err = refused(5, 3);
        assert!(err.contains("exceed the configured replay of 5"), "{err}");
        let mut bytes = std::fs::read(&p).unwrap();
        bytes.truncate(bytes.len() / 2);
        std::fs::write(&p, bytes).unwrap();
        let err = refused(10, 3);
        assert!(err.contains("replay buffer") && err.contains("r.safetensors"), "{err}");
    }
}
