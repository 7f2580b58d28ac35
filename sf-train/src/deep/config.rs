//! The SF-DQN training configuration, read from TOML (`configs/reacher.toml`).

use serde::{Deserialize, Serialize};

use crate::reacher::config::ReacherConfig;

/// How the policies share the network.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Layout {
    /// One trunk, one head of A×d per policy: the trunk runs once per decision on the MCU.
    Shared,
    /// One trunk and head per policy.
    PerPolicy,
}

/// How each policy's head produces `ψ̂(s, ·)`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Head {
    /// One linear layer of A×d outputs.
    #[default]
    Plain,
    /// Dueling (Wang et al. 2016): `ψ̂(s,a) = V(s) + A(s,a) − mean_a' A(s,a')`, a value part of d
    /// outputs that every sample trains, whatever its action, and an action part. Both are
    /// linear in the trunk's output, so a trained dueling head folds into an exactly equivalent
    /// plain head: the exported model and the MCU cost are unchanged.
    Dueling,
}

/// The reacher's action space.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ActionSpace {
    /// The 9 sign torques `{−1, 0, 1}²`.
    #[default]
    Discrete,
    /// Torques in the box `[−1, 1]²` (Gymnasium's `Box(−1, 1, (2,))`); the network's head
    /// gives ψ in the quadratic action basis (`docs/CONTINUOUS.md`).
    Continuous,
}

impl ActionSpace {
    /// `true` for [`ActionSpace::Discrete`], so checkpoints of discrete networks keep their
    /// metadata bytes.
    pub fn is_discrete(&self) -> bool {
        *self == ActionSpace::Discrete
    }
}

/// Which code computes the gradient updates.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Backend {
    /// The hand-written update of `deep::fastmlp` (same math, several times faster); networks it
    /// does not implement (dueling heads, double targets) fall back to candle by themselves.
    #[default]
    Fast,
    /// The candle autograd path: the reference the fast one is tested against.
    Candle,
}

/// What the network learns.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Method {
    /// SF-DQN: one ψ̂_j per training task (Barreto et al. 2017).
    #[default]
    Sfdqn,
    /// Universal successor features ψ̂(s, a, z) (Borsa et al. 2019): one network for every task
    /// vector z, trained on z drawn from `usfa.dz` (see [`crate::deep::usfa`]).
    Usfa,
}

/// σ of the continuous behaviour's Gaussian exploration noise when `action_noise` is omitted:
/// a tenth of the box's half-width.
pub const DEFAULT_ACTION_NOISE: f64 = 0.1;

fn is_fast(b: &Backend) -> bool {
    *b == Backend::Fast
}

/// Hyper-parameters of SF-DQN (and of the DQN baseline, which uses the same budget and width).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainConfig {
    /// Seed of everything: network init, replay sampling, exploration, episodes.
    pub seed: u64,
    /// Discount γ.
    pub gamma: f64,
    /// Adam learning rate at the start of each task.
    pub lr: f64,
    /// Learning rate at the end of each task. The rate falls linearly from `lr` to this over
    /// every task's steps and is back at `lr` when the next task begins, so every policy's SFs
    /// end on small steps (less target noise in ψ̂, whose action gaps are small). Omitted:
    /// constant `lr`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lr_final: Option<f64>,
    /// Minibatch size.
    pub batch: usize,
    /// Replay capacity (transitions).
    pub replay: usize,
    /// Hard target-network sync every this many updates.
    pub target_sync: usize,
    /// ε of the ε-greedy GPI behaviour while training.
    pub epsilon_train: f64,
    /// ε used by evaluation.
    pub epsilon_test: f64,
    /// Environment steps per training task.
    pub steps_per_task: usize,
    /// Environment steps before the first update of each task.
    pub warmup: usize,
    /// Gradient updates per environment step.
    pub updates_per_step: usize,
    /// Hidden widths of the trunk.
    pub hidden: Vec<usize>,
    /// Shared or per-policy trunk.
    pub layout: Layout,
    /// Plain or dueling heads (training only; both export as plain heads). Omitted: plain.
    #[serde(default, skip_serializing_if = "is_plain")]
    pub head: Head,
    /// Double-DQN targets (van Hasselt et al. 2016): the bootstrap action
    /// `a'_j = argmax_a ψ̂_j(s', a)ᵀ w_j` is chosen by the online network and its ψ read from the
    /// target network, so the noise that makes one action look best is not also the value
    /// bootstrapped from it. Omitted: both from the target network, as SFDQN.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub double_target: bool,
    /// SF-DQN or universal SFs. Omitted: SF-DQN.
    #[serde(default, skip_serializing_if = "is_sfdqn")]
    pub method: Method,
    /// The 9 sign torques, or the torque box `[−1, 1]²` (trained by [`crate::deep::continuous`],
    /// with `method = "sfdqn"`). Omitted: discrete.
    #[serde(default, skip_serializing_if = "ActionSpace::is_discrete")]
    pub action_space: ActionSpace,
    /// Continuous actions only: the standard deviation σ of the Gaussian noise added to each
    /// component of the greedy torque while training, before the policy clips it to the box.
    /// Omitted: [`DEFAULT_ACTION_NOISE`].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub action_noise: Option<f64>,
    /// The universal network's task distribution (read when `method = "usfa"`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub usfa: Option<crate::deep::usfa::UsfaConfig>,
    /// The update's implementation. Omitted: fast (with its own fallback to candle).
    #[serde(default, skip_serializing_if = "is_fast")]
    pub backend: Backend,
    /// Evaluate every this many environment steps.
    pub eval_every: usize,
    /// Episodes per evaluation.
    pub eval_episodes: usize,
    /// Checkpoint every this many environment steps.
    pub checkpoint_every: usize,
    /// The environment.
    #[serde(default)]
    pub reacher: ReacherConfig,
}

fn is_sfdqn(m: &Method) -> bool {
    *m == Method::Sfdqn
}

fn is_plain(h: &Head) -> bool {
    *h == Head::Plain
}

impl Default for TrainConfig {
    fn default() -> Self {
        TrainConfig {
            seed: 0,
            gamma: 0.9,
            lr: 1e-3,
            lr_final: None,
            batch: 32,
            replay: 1_000_000,
            target_sync: 1000,
            epsilon_train: 0.1,
            epsilon_test: 0.03,
            steps_per_task: 100_000,
            warmup: 1000,
            updates_per_step: 1,
            hidden: vec![64, 64],
            layout: Layout::Shared,
            head: Head::Plain,
            double_target: false,
            method: Method::Sfdqn,
            action_space: ActionSpace::Discrete,
            action_noise: None,
            usfa: None,
            backend: Backend::Fast,
            eval_every: 10_000,
            eval_episodes: 8,
            checkpoint_every: 10_000,
            reacher: ReacherConfig::default(),
        }
    }
}

/// A config file that could not be used.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error("cannot read {path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The OS error.
        source: std::io::Error,
    },
    /// TOML syntax or a field of the wrong type or name (the message names it).
    #[error("{path}: {message}")]
    Parse {
        /// The file.
        path: String,
        /// The parser's message, which names the field and line.
        message: String,
    },
    /// A value out of its range.
    #[error("{path}: {message}")]
    Invalid {
        /// The file.
        path: String,
        /// What is wrong, naming the field.
        message: String,
    },
}

impl TrainConfig {
    /// Reads and validates a TOML config.
    pub fn from_file(path: &std::path::Path) -> Result<TrainConfig, ConfigError> {
        let p = path.display().to_string();
        let text =
            std::fs::read_to_string(path).map_err(|source| ConfigError::Io { path: p.clone(), source })?;
        Self::from_toml(&text).map_err(|e| match e {
            ConfigError::Parse { message, .. } => ConfigError::Parse { path: p.clone(), message },
            ConfigError::Invalid { message, .. } => ConfigError::Invalid { path: p.clone(), message },
            other => other,
        })
    }

    /// Parses and validates TOML text.
    pub fn from_toml(text: &str) -> Result<TrainConfig, ConfigError> {
        let cfg: TrainConfig = toml::from_str(text)
            .map_err(|e| ConfigError::Parse { path: "<toml>".into(), message: e.to_string() })?;
        cfg.validate().map_err(|message| ConfigError::Invalid { path: "<toml>".into(), message })?;
        Ok(cfg)
    }

    /// Checks every field, naming the first bad one.
    pub fn validate(&self) -> Result<(), String> {
        if !(0.0..1.0).contains(&self.gamma) {
            return Err(format!("gamma = {} is outside [0, 1)", self.gamma));
        }
        if !(self.lr.is_finite() && self.lr > 0.0) {
            return Err(format!("lr = {} must be positive", self.lr));
        }
        if let Some(lr) = self.lr_final {
            if !(lr.is_finite() && lr > 0.0) {
                return Err(format!("lr_final = {lr} must be positive"));
            }
        }
        for (name, v) in [
            ("batch", self.batch),
            ("replay", self.replay),
            ("target_sync", self.target_sync),
            ("steps_per_task", self.steps_per_task),
            ("updates_per_step", self.updates_per_step),
            ("eval_every", self.eval_every),
            ("eval_episodes", self.eval_episodes),
            ("checkpoint_every", self.checkpoint_every),
        ] {
            if v == 0 {
                return Err(format!("{name} must be at least 1"));
            }
        }
        for (name, e) in [("epsilon_train", self.epsilon_train), ("epsilon_test", self.epsilon_test)] {
            check_epsilon(name, e)?;
        }
        if self.hidden.is_empty() || self.hidden.contains(&0) {
            return Err("hidden must list at least one positive width".into());
        }
        if self.method == Method::Usfa {
            if self.head != Head::Plain || self.layout != Layout::Shared || self.double_target {
                return Err("method = \"usfa\" takes one plain head on one trunk: drop head, layout \
                            and double_target"
                    .into());
            }
            if let Some(u) = &self.usfa {
                u.validate()?;
            }
        } else if self.usfa.is_some() {
            return Err("[usfa] is read only with method = \"usfa\"".into());
        }
        self.validate_action_space()?;
        if self.batch > self.replay {
            return Err(format!("batch = {} exceeds replay = {}", self.batch, self.replay));
        }
        self.reacher.validate()
    }

    /// The keys that continuous actions constrain, each refusal naming them.
    fn validate_action_space(&self) -> Result<(), String> {
        if self.action_space.is_discrete() {
            return match self.action_noise {
                Some(_) => Err("action_noise is read only with action_space = \"continuous\"".into()),
                None => Ok(()),
            };
        }
        if self.method == Method::Usfa {
            return Err(
                "action_space = \"continuous\" is trained with method = \"sfdqn\"; method = \"usfa\" \
                        has no continuous version"
                    .into(),
            );
        }
        if self.head != Head::Plain {
            return Err("action_space = \"continuous\" takes plain heads (a dueling head's mean over \
                        actions has no meaning over basis coefficients): drop head"
                .into());
        }
        if self.backend == Backend::Fast {
            return Err("action_space = \"continuous\" is trained on candle: set backend = \"candle\" \
                        (backend = \"fast\" has no continuous update)"
                .into());
        }
        let sigma = self.action_noise();
        if !(sigma.is_finite() && sigma >= 0.0) {
            return Err(format!("action_noise = {sigma} must be finite and at least 0"));
        }
        Ok(())
    }

    /// σ of the continuous behaviour's exploration noise ([`TrainConfig::action_noise`]).
    pub fn action_noise(&self) -> f64 {
        self.action_noise.unwrap_or(DEFAULT_ACTION_NOISE)
    }

    /// The learning rate at environment step `step` (see [`TrainConfig::lr_final`]).
    pub fn lr_at(&self, step: usize) -> f64 {
        match self.lr_final {
            None => self.lr,
            Some(end) => {
                let frac = (step % self.steps_per_task) as f64 / self.steps_per_task as f64;
                self.lr + (end - self.lr) * frac
            }
        }
    }
}

/// An exploration rate must be a probability (NaN is refused too); `name` says whose it is.
pub fn check_epsilon(name: &str, e: f64) -> Result<(), String> {
    if (0.0..=1.0).contains(&e) {
        Ok(())
    } else {
        Err(format!("{name} = {e} is outside [0, 1]"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_learning_rate_falls_linearly_within_each_task_and_restarts() {
        let cfg =
            TrainConfig { lr: 1e-3, lr_final: Some(1e-4), steps_per_task: 100, ..TrainConfig::default() };
        // Hand-computed: 1e-3 + (1e-4 − 1e-3)·(step mod 100)/100.
        for (step, want) in [(0, 1e-3), (50, 5.5e-4), (99, 1.09e-4), (100, 1e-3), (375, 3.25e-4)] {
            assert!((cfg.lr_at(step) - want).abs() < 1e-15, "step {step}: {} ≠ {want}", cfg.lr_at(step));
        }
        let constant = TrainConfig { lr: 2e-3, ..TrainConfig::default() };
        assert_eq!(constant.lr_at(12_345), 2e-3);
    }

    #[test]
    fn optional_keys_default_off_and_are_checked() {
        let shipped = include_str!("../../../configs/reacher.toml");
        let shipped_cfg = TrainConfig::from_toml(shipped).unwrap();
        assert_eq!(shipped_cfg.lr_final, None);
        assert!(!shipped_cfg.double_target);
        let decay = include_str!("../../../configs/reacher-lrdecay.toml");
        assert_eq!(TrainConfig::from_toml(decay).unwrap().lr_final, Some(1e-4));
        let double = include_str!("../../../configs/reacher-dueling-double.toml");
        let double = TrainConfig::from_toml(double).unwrap();
        assert!(double.double_target && double.head == Head::Dueling);
        let err = TrainConfig::from_toml(&format!("{shipped}lr_final = -1.0")).unwrap_err().to_string();
        assert!(err.contains("lr_final = -1 must be positive"), "{err}");
    }
}
