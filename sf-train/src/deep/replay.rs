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

use super::config::ActionSpace;
use super::method::Action;
use crate::reacher::config::OBS_DIM;

/// Ring buffer of `(s, a, φ, s')`. Reacher episodes end only by the time limit, so every
/// transition bootstraps (a truncation is not a termination).
///
/// A buffer holds one kind of action, fixed at [`Replay::new`]: discrete indices in `action`
/// (u32), or continuous torques in `action_box` (two f32 per transition). Only the column of its
/// kind exists, in memory and in the file, so a discrete buffer is what it was before
/// continuous actions existed, byte for byte.
pub struct Replay {
    cap: usize,
    features: usize,
    space: ActionSpace,
    len: usize,
    next: usize,
    obs: Vec<f32>,
    action: Vec<u32>,
    action_box: Vec<f32>,
    phi: Vec<f32>,
    next_obs: Vec<f32>,
}

/// An action of the other kind than the buffer's ([`Replay::push`]).
#[derive(Debug, thiserror::Error)]
#[error("a {got} action pushed into a replay buffer of {space:?} actions")]
pub struct WrongAction {
    /// "discrete" or "continuous".
    pub got: &'static str,
    /// The buffer's kind.
    pub space: ActionSpace,
}

/// A sampled minibatch, flat row-major.
pub struct Batch {
    /// `[B, OBS_DIM]`.
    pub obs: Vec<f32>,
    /// `[B]` for discrete actions, empty for continuous ones.
    pub action: Vec<u32>,
    /// `[B, 2]` for continuous actions, empty for discrete ones.
    pub action_box: Vec<f32>,
    /// `[B, d]`.
    pub phi: Vec<f32>,
    /// `[B, OBS_DIM]`.
    pub next_obs: Vec<f32>,
}

impl Replay {
    /// An empty buffer of `cap` transitions with `features` features each and actions of kind
    /// `space`. Memory grows with use, up to `cap · (13 + d) · 4` bytes (`(14 + d) · 4` per
    /// transition for continuous actions).
    pub fn new(cap: usize, features: usize, space: ActionSpace) -> Replay {
        Replay {
            cap,
            features,
            space,
            len: 0,
            next: 0,
            obs: Vec::new(),
            action: Vec::new(),
            action_box: Vec::new(),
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

    /// The kind of action the buffer holds.
    pub fn action_space(&self) -> ActionSpace {
        self.space
    }

    /// Adds a transition, overwriting the oldest when full. An action of the other kind than the
    /// buffer's is refused and nothing is stored.
    pub fn push(
        &mut self,
        obs: &[f64; OBS_DIM],
        action: Action,
        phi: &[f64],
        next_obs: &[f64; OBS_DIM],
    ) -> Result<(), WrongAction> {
        let space = self.space;
        match (action, space) {
            (Action::Index(_), ActionSpace::Discrete) | (Action::Box(_), ActionSpace::Continuous) => {}
            (Action::Index(_), _) => return Err(WrongAction { got: "discrete", space }),
            (Action::Box(_), _) => return Err(WrongAction { got: "continuous", space }),
        }
        let d = self.features;
        let f = |v: &[f64]| v.iter().map(|&x| x as f32).collect::<Vec<f32>>();
        if self.len < self.cap {
            self.obs.extend(f(obs));
            match action {
                Action::Index(a) => self.action.push(a as u32),
                Action::Box(a) => self.action_box.extend(f(&a)),
            }
            self.phi.extend(f(&phi[..d]));
            self.next_obs.extend(f(next_obs));
            self.len += 1;
        } else {
            let i = self.next;
            self.obs[i * OBS_DIM..(i + 1) * OBS_DIM].copy_from_slice(&f(obs));
            match action {
                Action::Index(a) => self.action[i] = a as u32,
                Action::Box(a) => self.action_box[i * 2..(i + 1) * 2].copy_from_slice(&f(&a)),
            }
            self.phi[i * d..(i + 1) * d].copy_from_slice(&f(&phi[..d]));
            self.next_obs[i * OBS_DIM..(i + 1) * OBS_DIM].copy_from_slice(&f(next_obs));
        }
        self.next = (self.next + 1) % self.cap;
        Ok(())
    }

    /// Writes the buffer as safetensors: `obs [n, 6]`, `action [n]` (u32; continuous buffers
    /// hold `action_box [n, 2]` (f32) instead), `phi [n, d]`, `next_obs [n, 6]` in storage order,
    /// and `next [1]` (u32), the ring's write position.
    pub fn save(&self, path: &Path) -> anyhow::Result<()> {
        let (n, d) = (self.len, self.features);
        let dev = Device::Cpu;
        let action = match self.space {
            ActionSpace::Discrete => ("action", Tensor::from_slice(&self.action, n, &dev)?),
            ActionSpace::Continuous => ("action_box", Tensor::from_slice(&self.action_box, (n, 2), &dev)?),
        };
        let tensors: HashMap<String, Tensor> = [
            ("obs", Tensor::from_slice(&self.obs, (n, OBS_DIM), &dev)?),
            action,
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
    /// features and actions of kind `space`, checking every tensor's dtype and shape against
    /// them.
    pub fn load(path: &Path, cap: usize, features: usize, space: ActionSpace) -> anyhow::Result<Replay> {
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
        let action = match space {
            ActionSpace::Discrete => take("action", DType::U32, None)?,
            ActionSpace::Continuous => take("action_box", DType::F32, Some(2))?,
        };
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
        let (action, action_box) = match space {
            ActionSpace::Discrete => (action.to_vec1()?, Vec::new()),
            ActionSpace::Continuous => (Vec::new(), action.flatten_all()?.to_vec1()?),
        };
        Ok(Replay {
            cap,
            features,
            space,
            len,
            next,
            obs: obs.flatten_all()?.to_vec1()?,
            action,
            action_box,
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
            action: Vec::new(),
            action_box: Vec::new(),
            phi: Vec::with_capacity(n * self.features),
            next_obs: Vec::with_capacity(n * OBS_DIM),
        };
        for &i in indices {
            b.obs.extend_from_slice(&self.obs[i * OBS_DIM..(i + 1) * OBS_DIM]);
            match self.space {
                ActionSpace::Discrete => b.action.push(self.action[i]),
                ActionSpace::Continuous => {
                    b.action_box.extend_from_slice(&self.action_box[i * 2..(i + 1) * 2])
                }
            }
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

    fn filled_with(cap: usize, n: usize, space: ActionSpace) -> Replay {
        let mut r = Replay::new(cap, 3, space);
        for i in 0..n {
            let x = i as f64;
            let a = match space {
                ActionSpace::Discrete => Action::Index(i % 9),
                ActionSpace::Continuous => Action::Box([(x * 0.37).sin(), -(x * 0.11).cos()]),
            };
            r.push(&[x; OBS_DIM], a, &[x, -x, 0.5 * x], &[x + 1.0; OBS_DIM]).unwrap();
        }
        r
    }

    fn filled(cap: usize, n: usize) -> Replay {
        filled_with(cap, n, ActionSpace::Discrete)
    }

    fn same(a: &Replay, b: &Replay) {
        assert_eq!((a.len, a.next, a.cap, a.features, a.space), (b.len, b.next, b.cap, b.features, b.space));
        assert_eq!((&a.obs, &a.action, &a.phi, &a.next_obs), (&b.obs, &b.action, &b.phi, &b.next_obs));
        assert_eq!(a.action_box, b.action_box);
    }

    /// A continuous buffer keeps its torques as two f32 columns through a save and a load, and
    /// its file holds `action_box` where a discrete one holds `action`, never both.
    #[test]
    fn a_continuous_buffer_saves_its_torques_and_only_them() {
        let dir = std::env::temp_dir().join(format!("sf-replay-box-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let r = filled_with(10, 13, ActionSpace::Continuous);
        let batch = r.gather(&[3, 0]);
        assert!(batch.action.is_empty());
        assert_eq!(
            batch.action_box,
            vec![(3f64 * 0.37).sin() as f32, -(3f64 * 0.11).cos() as f32, r.action_box[0], r.action_box[1]]
        );
        let p = dir.join("box.safetensors");
        r.save(&p).unwrap();
        same(&r, &Replay::load(&p, 10, 3, ActionSpace::Continuous).unwrap());
        let names: Vec<String> =
            candle_core::safetensors::load(&p, &Device::Cpu).unwrap().into_keys().collect();
        assert!(
            names.contains(&"action_box".to_string()) && !names.contains(&"action".to_string()),
            "{names:?}"
        );
        let err = format!("{:#}", Replay::load(&p, 10, 3, ActionSpace::Discrete).err().unwrap());
        assert!(err.contains("no tensor `action`"), "{err}");
        let mut d = Replay::new(4, 3, ActionSpace::Discrete);
        let err = d.push(&[0.0; OBS_DIM], Action::Box([0.0, 0.0]), &[0.0; 3], &[0.0; OBS_DIM]).unwrap_err();
        assert!(
            err.to_string().contains("a continuous action pushed into a replay buffer of Discrete"),
            "{err}"
        );
        assert!(d.is_empty());
    }

    #[test]
    fn a_saved_buffer_loads_identically_partly_full_and_wrapped() {
        let dir = std::env::temp_dir().join(format!("sf-replay-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        for (n, name) in [(0usize, "empty"), (7, "partial"), (23, "wrapped")] {
            let r = filled(10, n);
            let p = dir.join(format!("{name}.safetensors"));
            r.save(&p).unwrap();
            let back = Replay::load(&p, 10, 3, ActionSpace::Discrete).unwrap();
            same(&r, &back);
            // A discrete file holds the five tensors it held before continuous actions existed.
            let mut names: Vec<String> =
                candle_core::safetensors::load(&p, &Device::Cpu).unwrap().into_keys().collect();
            names.sort();
            assert_eq!(names, ["action", "next", "next_obs", "obs", "phi"]);
            assert_eq!(back.next, n % 10);
        }
    }

    #[test]
    fn a_mismatched_or_corrupt_buffer_is_refused_by_name() {
        let dir = std::env::temp_dir().join(format!("sf-replay-bad-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("r.safetensors");
        filled(10, 7).save(&p).unwrap();
        let refused = |cap, d| match Replay::load(&p, cap, d, ActionSpace::Discrete) {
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
