//! Learning successor features from samples: SF-TD for a fixed policy, SF Q-learning (SFQL,
//! Barreto et al. 2017) over a sequence of tasks, and Monte-Carlo, plus the seed's
//! Monte-Carlo ψ of one trajectory.

use rand::Rng;

use super::env::{MdpEnv, TabularEnv};
use super::mdp::{dot, Mdp};

/// A tabular ψ̂(s, a) ∈ R^d with per-pair visit counts for the step size.
#[derive(Debug, Clone)]
pub struct SfTable {
    /// ψ̂ flattened `(s·A + a)·d + k`.
    pub psi: Vec<f64>,
    visits: Vec<u32>,
    actions: usize,
    features: usize,
}

/// Step size after `n` visits of a pair: `n^-0.6`, which satisfies Robbins–Monro
/// (Σα = ∞, Σα² < ∞) yet forgets early, poor targets faster than `1/n`.
pub fn step_size(n: u32) -> f64 {
    f64::from(n).powf(-0.6)
}

impl SfTable {
    /// ψ̂ = 0 for `states × actions` pairs of `features` each.
    pub fn zeros(states: usize, actions: usize, features: usize) -> SfTable {
        SfTable {
            psi: vec![0.0; states * actions * features],
            visits: vec![0; states * actions],
            actions,
            features,
        }
    }

    /// A table holding the given ψ̂ (flattened `(s·A + a)·d + k`), with no visits yet: the
    /// mean of another learner (KTD-SF), so GPI and the reports treat it like TD's.
    pub fn from_psi(states: usize, actions: usize, features: usize, psi: Vec<f64>) -> SfTable {
        assert_eq!(psi.len(), states * actions * features, "ψ̂ of the wrong size");
        SfTable { psi, visits: vec![0; states * actions], actions, features }
    }

    /// ψ̂(s, a).
    pub fn psi(&self, s: usize, a: usize) -> &[f64] {
        let i = (s * self.actions + a) * self.features;
        &self.psi[i..i + self.features]
    }

    /// `ψ̂(s, a)ᵀ w`.
    pub fn q(&self, s: usize, a: usize, w: &[f64]) -> f64 {
        dot(self.psi(s, a), w)
    }

    /// `argmax_a ψ̂(s, a)ᵀ w`, ties to the lowest action.
    pub fn greedy(&self, s: usize, w: &[f64]) -> usize {
        (0..self.actions).fold(0, |b, a| if self.q(s, a, w) > self.q(s, b, w) { a } else { b })
    }

    /// One TD step `ψ̂(s,a) += α (φ + γ ψ̂(s', a') − ψ̂(s,a))`; `next = None` at a terminal.
    pub fn td_update(&mut self, s: usize, a: usize, phi: &[f64], gamma: f64, next: Option<(usize, usize)>) {
        let pair = s * self.actions + a;
        self.visits[pair] += 1;
        let alpha = step_size(self.visits[pair]);
        let d = self.features;
        for (k, &phi_k) in phi.iter().enumerate().take(d) {
            let boot = next.map_or(0.0, |(s2, a2)| self.psi[(s2 * self.actions + a2) * d + k]);
            let i = pair * d + k;
            self.psi[i] += alpha * (phi_k + gamma * boot - self.psi[i]);
        }
    }

    /// Moves ψ̂(s, a) toward a Monte-Carlo sample by its running mean.
    fn mc_update(&mut self, s: usize, a: usize, sample: &[f64]) {
        let pair = s * self.actions + a;
        self.visits[pair] += 1;
        let alpha = 1.0 / f64::from(self.visits[pair]);
        for (x, y) in self.psi[pair * self.features..][..self.features].iter_mut().zip(sample) {
            *x += alpha * (y - *x);
        }
    }
}

/// The discounted feature sum `Σ_t γ^t φ_t` of one trajectory: the seed's Monte-Carlo ψ.
pub fn mc_trajectory_psi(phis: &[&[f64]], gamma: f64) -> Vec<f64> {
    let d = phis.first().map_or(0, |p| p.len());
    let mut psi = vec![0.0; d];
    let mut g = 1.0;
    for phi in phis {
        for (p, x) in psi.iter_mut().zip(phi.iter()) {
            *p += g * x;
        }
        g *= gamma;
    }
    psi
}

/// SF-TD for a fixed policy π from `steps` transitions at uniformly sampled pairs
/// (a generative model): `ψ̂(s,a) += α (φ(s,a) + γ ψ̂(s', π(s')) − ψ̂(s,a))`.
pub fn sf_td(mdp: &Mdp, policy: &[usize], steps: usize, rng: &mut impl Rng) -> SfTable {
    let env = MdpEnv::new(mdp);
    let mut t = SfTable::zeros(mdp.states, mdp.actions, mdp.features);
    for _ in 0..steps {
        let (s, a) = (rng.random_range(0..mdp.states), rng.random_range(0..mdp.actions));
        let s2 = mdp.sample_next(s, a, rng);
        let next = (!env.is_absorbing(s2)).then(|| (s2, policy[s2]));
        t.td_update(s, a, mdp.phi(s, a), mdp.gamma, next);
    }
    t
}

/// Every-visit Monte-Carlo with exploring starts: each episode starts at a uniformly random pair,
/// follows π, and stops at an absorbing state or after `2H` steps, where `γ^H ≤ 1e-6`. Pairs
/// visited in the first `H` steps get the (truncated) discounted feature sum that follows them,
/// so truncation biases each sample by at most `1e-6·φ_max/(1−γ)`.
pub fn sf_mc(mdp: &Mdp, policy: &[usize], steps: usize, rng: &mut impl Rng) -> SfTable {
    let env = MdpEnv::new(mdp);
    let d = mdp.features;
    let horizon = if mdp.gamma == 0.0 { 1 } else { (1e-6f64.ln() / mdp.gamma.ln()).ceil() as usize };
    let mut t = SfTable::zeros(mdp.states, mdp.actions, d);
    let mut used = 0;
    let mut pairs: Vec<(usize, usize)> = Vec::with_capacity(2 * horizon);
    let mut tail = vec![0.0; d];
    while used < steps {
        pairs.clear();
        let (mut s, mut a) = (rng.random_range(0..mdp.states), rng.random_range(0..mdp.actions));
        let mut terminated = false;
        for _ in 0..2 * horizon {
            pairs.push((s, a));
            let s2 = mdp.sample_next(s, a, rng);
            if env.is_absorbing(s2) {
                terminated = true;
                break;
            }
            s = s2;
            a = policy[s];
        }
        used += pairs.len();
        // Backward pass: tail_t = φ_t + γ tail_{t+1}.
        tail.iter_mut().for_each(|x| *x = 0.0);
        // An episode that reached an absorbing state has exact tails; a truncated one only for
        // its first H steps.
        let keep = if terminated { pairs.len() } else { horizon };
        for (i, &(s, a)) in pairs.iter().enumerate().rev() {
            for (x, p) in tail.iter_mut().zip(mdp.phi(s, a)) {
                *x = p + mdp.gamma * *x;
            }
            if i < keep {
                let sample = tail.clone();
                t.mc_update(s, a, &sample);
            }
        }
    }
    t
}

/// What SFQL measured on one task of its sequence.
#[derive(Debug, Clone)]
pub struct TaskRun {
    /// Sum of rewards `φᵀw` collected during the task's steps.
    pub total_reward: f64,
    /// Episodes completed.
    pub episodes: usize,
}

/// SF Q-learning over a sequence of tasks (Barreto et al. 2017, SFQL).
///
/// On task i it learns ψ̂_i with the Q-learning target `a' = argmax_b ψ̂_i(s', b)ᵀw_i` while
/// acting ε-greedily with GPI over all ψ̂_j learned so far, `a = argmax_b max_{j≤i} ψ̂_j(s,b)ᵀw_i`.
/// When the GPI action comes from an earlier ψ̂_c, ψ̂_c is updated too, with its own task's
/// greedy target. Episodes also end after `max_episode_steps`.
pub fn sfql(
    env: &mut dyn TabularEnv,
    tasks: &[Vec<f64>],
    steps_per_task: usize,
    epsilon: f64,
    max_episode_steps: usize,
    rng: &mut dyn rand::RngCore,
) -> (Vec<SfTable>, Vec<TaskRun>) {
    let (na, d, g) = (env.actions(), env.features(), env.gamma());
    let mut tables: Vec<SfTable> = Vec::new();
    let mut runs = Vec::new();
    let mut phi = vec![0.0; d];
    for w in tasks {
        tables.push(SfTable::zeros(env.states(), na, d));
        let i = tables.len() - 1;
        let mut run = TaskRun { total_reward: 0.0, episodes: 0 };
        let mut s = env.reset(rng.next_u64());
        let mut clock = EpisodeClock { t: 0, cap: max_episode_steps };
        for _ in 0..steps_per_task {
            let (c, a) = if rng.random::<f64>() < epsilon {
                (i, rng.random_range(0..na))
            } else {
                gpi_choice(&tables, s, w)
            };
            let (s2, done) = env.step(a, &mut phi);
            run.total_reward += dot(&phi, w);
            let next_i = (!done).then(|| (s2, tables[i].greedy(s2, w)));
            tables[i].td_update(s, a, &phi, g, next_i);
            if c != i {
                let wc = &tasks[c];
                let next_c = (!done).then(|| (s2, tables[c].greedy(s2, wc)));
                tables[c].td_update(s, a, &phi, g, next_c);
            }
            s = clock.advance(env, rng, &mut run, s2, done);
        }
        runs.push(run);
    }
    (tables, runs)
}

/// Episode bookkeeping shared by [`sfql`] and [`q_learning`]: an episode ends in a terminal
/// state or after `cap` steps, and the next one starts from a fresh reset.
struct EpisodeClock {
    t: usize,
    cap: usize,
}

impl EpisodeClock {
    /// The state to act from after a step that reached `next`.
    fn advance(
        &mut self,
        env: &mut dyn TabularEnv,
        rng: &mut dyn rand::RngCore,
        run: &mut TaskRun,
        next: usize,
        done: bool,
    ) -> usize {
        self.t += 1;
        if done || self.t >= self.cap {
            run.episodes += usize::from(done);
            self.t = 0;
            env.reset(rng.next_u64())
        } else {
            next
        }
    }
}

/// `(policy, action) = argmax_{j, b} ψ̂_j(s, b)ᵀ w`, ties to the lowest action then policy.
pub fn gpi_choice(tables: &[SfTable], s: usize, w: &[f64]) -> (usize, usize) {
    let mut best = (0, 0, f64::NEG_INFINITY);
    for (j, t) in tables.iter().enumerate() {
        for a in 0..t.actions {
            let q = t.q(s, a, w);
            if q > best.2 || (q == best.2 && a < best.1) {
                best = (j, a, q);
            }
        }
    }
    (best.0, best.1)
}

/// Q-learning from scratch on each task in turn: the baseline SFQL is compared with. Same
/// ε-greedy exploration, step sizes and episode cap as [`sfql`].
pub fn q_learning(
    env: &mut dyn TabularEnv,
    tasks: &[Vec<f64>],
    steps_per_task: usize,
    epsilon: f64,
    max_episode_steps: usize,
    rng: &mut dyn rand::RngCore,
) -> Vec<TaskRun> {
    let (ns, na, g) = (env.states(), env.actions(), env.gamma());
    let mut phi = vec![0.0; env.features()];
    let mut runs = Vec::new();
    for w in tasks {
        let mut q = vec![0.0; ns * na];
        let mut visits = vec![0u32; ns * na];
        let mut run = TaskRun { total_reward: 0.0, episodes: 0 };
        let mut s = env.reset(rng.next_u64());
        let mut clock = EpisodeClock { t: 0, cap: max_episode_steps };
        let best =
            |q: &[f64], s: usize| (0..na).fold(0, |b, a| if q[s * na + a] > q[s * na + b] { a } else { b });
        for _ in 0..steps_per_task {
            let a = if rng.random::<f64>() < epsilon { rng.random_range(0..na) } else { best(&q, s) };
            let (s2, done) = env.step(a, &mut phi);
            let r = dot(&phi, w);
            run.total_reward += r;
            let i = s * na + a;
            visits[i] += 1;
            let target = r + if done { 0.0 } else { g * q[s2 * na + best(&q, s2)] };
            q[i] += step_size(visits[i]) * (target - q[i]);
            s = clock.advance(env, rng, &mut run, s2, done);
        }
        runs.push(run);
    }
    runs
}
