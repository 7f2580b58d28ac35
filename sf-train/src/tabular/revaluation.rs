//! The two-stage revaluation task of Momennejad et al. (2017), with TD-SF, KTD-SF and a
//! model-based reference, after Geerts, Stachenfeld & Burgess (2019).
//!
//! Six states in two chains, `1 → 3 → 5` and `2 → 4 → 6`, each ending after 5 or 6. The
//! features are one-hot over the six states (`φ(s) = e_s`, so ψ is the successor
//! representation) and the reward is `φᵀw`.
//!
//! - **Learning phase:** episodes from 1 or 2 (uniformly at random), reward 10 at 5 and 1 at 6,
//!   so start state 1 is preferred.
//! - **Revaluation phase,** episodes from the middle states 3 or 4 only: either the rewards
//!   swap (5 pays 1, 6 pays 10; *reward revaluation*) or the transitions swap to `3 → 6` and
//!   `4 → 5` (*transition revaluation*). Either way start state 2 should now be preferred.
//! - **Test:** the preference `V(1) − V(2)`, with `V(s) = ψ̂(s)ᵀŵ`. The score is the fall of
//!   the preference over the revaluation phase, in units of the full reversal a planner with
//!   the true model makes, `(pref_before − pref_after) / (2·9γ²)`: 1 when the agent reverses
//!   completely, 0 when it does not move, positive when it moves the way the revaluation asks.
//!
//! TD-SF updates ψ̂ only at states it visits, so after the revaluation phase ψ̂(1) still
//! predicts 5 and its transition score is exactly 0; a reward change reaches it through ŵ.
//! KTD-SF's posterior covariance couples state 1 with state 3 (its observations
//! `h = e₁ − γ e₃` tie them), so an update at 3 also moves ψ̂(1).
//!
//! Every parameter below was fixed before the first run, from the papers' set-up; none was
//! chosen by looking at the scores.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use super::ktd::{Ktd, KtdParams};

/// States 1..6 as indices 0..5.
pub const STATES: usize = 6;
/// Discount.
pub const GAMMA: f64 = 0.9;
/// Episodes of the learning phase (each from state 1 or 2).
pub const LEARN_EPISODES: usize = 20;
/// Episodes of the revaluation phase (each from state 3 or 4).
pub const REVAL_EPISODES: usize = 20;
/// Constant step size of TD-SF and of the model-based agent's transition estimates.
pub const ALPHA: f64 = 0.3;
/// Rewards at states 5 and 6 in the learning phase.
pub const REWARDS: [f64; 2] = [10.0, 1.0];

/// Which revaluation the second phase makes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Revaluation {
    /// The rewards at 5 and 6 swap.
    Reward,
    /// The middle states' successors swap: 3 → 6, 4 → 5.
    Transition,
}

/// The environment in one phase: the successor of each state (None: the episode ends) and
/// the reward earned at each state.
#[derive(Debug, Clone, Copy)]
struct World {
    next: [Option<usize>; STATES],
    reward: [f64; STATES],
}

impl World {
    fn learning() -> World {
        World {
            next: [Some(2), Some(3), Some(4), Some(5), None, None],
            reward: [0.0, 0.0, 0.0, 0.0, REWARDS[0], REWARDS[1]],
        }
    }

    fn revalued(r: Revaluation) -> World {
        let mut w = World::learning();
        match r {
            Revaluation::Reward => w.reward.swap(4, 5),
            Revaluation::Transition => {
                w.next[2] = Some(5);
                w.next[3] = Some(4);
            }
        }
        w
    }

    /// The visits of one episode from `start`: `(s, s')`.
    fn episode(&self, start: usize) -> Vec<(usize, Option<usize>)> {
        let mut out = Vec::new();
        let mut s = Some(start);
        while let Some(cur) = s {
            out.push((cur, self.next[cur]));
            s = self.next[cur];
        }
        out
    }
}

/// A learner of the task: sees `(s, r, s')` and values a state.
trait Agent {
    fn observe(&mut self, s: usize, r: f64, next: Option<usize>);
    fn value(&self, s: usize) -> f64;
}

/// Reward weights ŵ, one per state (φ is one-hot). Each takes the reward last observed at its
/// state: the rewards are deterministic, so that is the exact regression, and ŵ does not
/// drift during a transition revaluation, which would confound the SFs' score (a delta rule
/// with α = 0.3, the first design, gave TD-SF a transition score of −0.009 from ŵ alone).
#[derive(Debug, Clone)]
struct RewardWeights([f64; STATES]);

impl RewardWeights {
    fn observe(&mut self, s: usize, r: f64) {
        self.0[s] = r;
    }
}

/// TD-SF (TD-SR): `ψ̂(s) += α (e_s + γ ψ̂(s') − ψ̂(s))`.
struct TdSf {
    psi: [[f64; STATES]; STATES],
    w: RewardWeights,
}

impl Agent for TdSf {
    fn observe(&mut self, s: usize, r: f64, next: Option<usize>) {
        self.w.observe(s, r);
        let boot = next.map_or([0.0; STATES], |t| self.psi[t]);
        for (k, (p, b)) in self.psi[s].iter_mut().zip(boot).enumerate() {
            let target = f64::from(u8::from(k == s)) + GAMMA * b;
            *p += ALPHA * (target - *p);
        }
    }
    fn value(&self, s: usize) -> f64 {
        self.psi[s].iter().zip(&self.w.0).map(|(p, w)| p * w).sum()
    }
}

/// KTD-SF over one-hot state features with the default [`KtdParams`].
struct KtdAgent {
    filter: Ktd,
    w: RewardWeights,
}

impl Agent for KtdAgent {
    fn observe(&mut self, s: usize, r: f64, next: Option<usize>) {
        self.w.observe(s, r);
        let h: Vec<(usize, f64)> = match next {
            Some(t) => vec![(s, 1.0), (t, -GAMMA)],
            None => vec![(s, 1.0)],
        };
        let mut phi = [0.0; STATES];
        phi[s] = 1.0;
        self.filter.update(&h, &phi);
    }
    fn value(&self, s: usize) -> f64 {
        let mut psi = [0.0; STATES];
        self.filter.predict(&[(s, 1.0)], &mut psi);
        psi.iter().zip(&self.w.0).map(|(p, w)| p * w).sum()
    }
}

/// Model-based: transition probabilities by the delta rule, valued by value
/// iteration (policy evaluation: one action per state) on the learned model.
struct ModelBased {
    /// `t[s][s']`, with `s' = STATES` the end of the episode.
    t: [[f64; STATES + 1]; STATES],
    w: RewardWeights,
}

impl Agent for ModelBased {
    fn observe(&mut self, s: usize, r: f64, next: Option<usize>) {
        self.w.observe(s, r);
        let j = next.unwrap_or(STATES);
        for (k, p) in self.t[s].iter_mut().enumerate() {
            *p += ALPHA * (f64::from(u8::from(k == j)) - *p);
        }
    }
    fn value(&self, s: usize) -> f64 {
        // The chain is acyclic with depth 3; 50 sweeps are exact to rounding.
        let mut v = [0.0; STATES + 1];
        for _ in 0..50 {
            for i in 0..STATES {
                v[i] = self.w.0[i] + GAMMA * (0..STATES).map(|k| self.t[i][k] * v[k]).sum::<f64>();
            }
        }
        v[s]
    }
}

/// The three agents, by their JSON names.
pub const AGENTS: [&str; 3] = ["td", "ktd", "model"];

fn new_agent(name: &str) -> Box<dyn Agent> {
    let w = RewardWeights([0.0; STATES]);
    match name {
        "td" => Box::new(TdSf { psi: [[0.0; STATES]; STATES], w }),
        "ktd" => Box::new(KtdAgent {
            filter: Ktd::new(STATES, STATES, KtdParams::default()).expect("the defaults are valid"),
            w,
        }),
        _ => Box::new(ModelBased { t: [[0.0; STATES + 1]; STATES], w }),
    }
}

fn run_phase(
    agent: &mut dyn Agent,
    world: &World,
    starts: [usize; 2],
    episodes: usize,
    rng: &mut ChaCha8Rng,
) {
    for _ in 0..episodes {
        let start = starts[rng.random_range(0..2)];
        for (s, next) in world.episode(start) {
            agent.observe(s, world.reward[s], next);
        }
    }
}

/// The revaluation score of one agent on one seed (see the module docs).
pub fn score(agent: &str, revaluation: Revaluation, seed: u64) -> f64 {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut a = new_agent(agent);
    run_phase(a.as_mut(), &World::learning(), [0, 1], LEARN_EPISODES, &mut rng);
    let before = a.value(0) - a.value(1);
    run_phase(a.as_mut(), &World::revalued(revaluation), [2, 3], REVAL_EPISODES, &mut rng);
    let after = a.value(0) - a.value(1);
    let full = 2.0 * (REWARDS[0] - REWARDS[1]) * GAMMA * GAMMA;
    (before - after) / full
}

/// A mean with its 95 % Student-t interval over seeds.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Interval {
    /// Mean over seeds.
    pub mean: f64,
    /// Lower end of the 95 % interval.
    pub lo: f64,
    /// Upper end of the 95 % interval.
    pub hi: f64,
}

impl Interval {
    /// `mean ± t_{0.975, n−1}·sd/√n`; a single value gives a zero-width interval.
    pub fn t95(xs: &[f64]) -> Interval {
        let n = xs.len() as f64;
        let mean = xs.iter().sum::<f64>() / n;
        if xs.len() < 2 {
            return Interval { mean, lo: mean, hi: mean };
        }
        let sd = (xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt();
        let half = student_t_975(xs.len() - 1) * sd / n.sqrt();
        Interval { mean, lo: mean - half, hi: mean + half }
    }
}

/// The 0.975 quantile of Student's t with `df` degrees of freedom, by bisection on its CDF
/// (the density integrated by Simpson's rule; accurate to about 1e-8).
pub fn student_t_975(df: usize) -> f64 {
    let nu = df as f64;
    let ln_c = ln_gamma((nu + 1.0) / 2.0) - ln_gamma(nu / 2.0) - 0.5 * (nu * std::f64::consts::PI).ln();
    let density = |x: f64| (ln_c - (nu + 1.0) / 2.0 * (1.0 + x * x / nu).ln()).exp();
    // P(0 ≤ T ≤ t) by composite Simpson with 2000 panels.
    let half_mass = |t: f64| {
        let n = 2000;
        let h = t / n as f64;
        let mut s = density(0.0) + density(t);
        for i in 1..n {
            s += density(i as f64 * h) * if i % 2 == 1 { 4.0 } else { 2.0 };
        }
        s * h / 3.0
    };
    let (mut lo, mut hi) = (0.0, 100.0);
    for _ in 0..60 {
        let mid = 0.5 * (lo + hi);
        if half_mass(mid) < 0.475 {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi)
}

/// `ln Γ(x)` for x > 0 (Lanczos, g = 7, 9 terms; about 1e-15 relative).
fn ln_gamma(x: f64) -> f64 {
    const C: [f64; 9] = [
        0.999_999_999_999_809_9,
        676.520_368_121_885_1,
        -1_259.139_216_722_402_8,
        771.323_428_777_653_1,
        -176.615_029_162_140_6,
        12.507_343_278_686_905,
        -0.138_571_095_265_720_12,
        9.984_369_578_019_572e-6,
        1.505_632_735_149_311_6e-7,
    ];
    if x < 0.5 {
        let pi = std::f64::consts::PI;
        return (pi / (pi * x).sin()).ln() - ln_gamma(1.0 - x);
    }
    let x = x - 1.0;
    let mut a = C[0];
    let t = x + 7.5;
    for (i, &c) in C.iter().enumerate().skip(1) {
        a += c / (x + i as f64);
    }
    0.5 * (2.0 * std::f64::consts::PI).ln() + (x + 0.5) * t.ln() - t + a.ln()
}

/// One agent's scores.
#[derive(Debug, Clone, Serialize)]
pub struct AgentScores {
    /// `td`, `ktd` or `model`.
    pub name: &'static str,
    /// Reward revaluation score.
    pub reward: Interval,
    /// Transition revaluation score.
    pub transition: Interval,
}

/// `tabular revaluation --json`.
#[derive(Debug, Clone, Serialize)]
pub struct RevaluationReport {
    /// One entry per agent.
    pub agents: Vec<AgentScores>,
    /// Seeds per agent and revaluation.
    pub seeds: usize,
}

/// Every agent on both revaluations over seeds `0..seeds`.
pub fn revaluation(seeds: usize) -> RevaluationReport {
    let agents = AGENTS
        .iter()
        .map(|&name| {
            let scores = |r| (0..seeds as u64).map(|seed| score(name, r, seed)).collect::<Vec<f64>>();
            AgentScores {
                name,
                reward: Interval::t95(&scores(Revaluation::Reward)),
                transition: Interval::t95(&scores(Revaluation::Transition)),
            }
        })
        .collect();
    RevaluationReport { agents, seeds }
}

/// The bar plot of the paper's figure: one group per revaluation, one bar per agent, the
/// 95 % t-interval as the error bar.
pub fn plot(report: &RevaluationReport, path: &std::path::Path) -> anyhow::Result<()> {
    let label = |n: &str| match n {
        "td" => "TD-SF",
        "ktd" => "KTD-SF",
        _ => "model-based",
    };
    let series: Vec<crate::plot::Bars<'_>> = report
        .agents
        .iter()
        .map(|a| crate::plot::Bars {
            label: label(a.name),
            values: vec![a.reward.mean, a.transition.mean],
            errors: Some(vec![(a.reward.hi - a.reward.lo) / 2.0, (a.transition.hi - a.transition.lo) / 2.0]),
        })
        .collect();
    crate::plot::grouped_bars_with_error_label(
        path,
        &format!("Revaluation from the middle states only, {} seeds", report.seeds),
        "revaluation score (1: full reversal)",
        &["reward revaluation".to_string(), "transition revaluation".to_string()],
        &series,
        "95 % t-interval",
    )
}
