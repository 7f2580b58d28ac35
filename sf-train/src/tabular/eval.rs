//! Exact planning on a known MDP: policy evaluation (scalar rewards and successor features),
//! greedy improvement and policy iteration.
//!
//! **Solver.** Gauss–Seidel sweeps over the sparse transitions, each a γ-contraction in the sup
//! norm, stopped by the a-posteriori bound `‖v_k − v^π‖∞ ≤ γ/(1−γ)·‖v_k − v_{k−1}‖∞`. Each sweep
//! costs O(nonzeros of P), memory is O(S) (O(S·d) for SFs), and the stopping rule *proves* the
//! accuracy instead of assuming it, which a dense direct solve (O(S³), O(S²) memory) cannot offer
//! at S·A = 10⁴ on a 2-core VM.

/// Evaluation stops once its proven error is below `EVAL_TOL · max(1, |r|_max/(1−γ))`.
pub const EVAL_TOL: f64 = 1e-12;
/// Values within `TIE_TOL · max(1, |r|_max/(1−γ))` count as tied; ties go to the lowest action.
pub const TIE_TOL: f64 = 1e-12;
const MAX_SWEEPS: usize = 10_000_000;

use super::mdp::Mdp;

/// A deterministic policy: one action per state.
pub type Policy = Vec<usize>;

/// The evaluation did not reach the promised accuracy.
#[derive(Debug, thiserror::Error)]
#[error("policy evaluation stopped at a proven error of {bound:.3e} after {sweeps} sweeps")]
pub struct NotConverged {
    /// The proven bound reached.
    pub bound: f64,
    /// Sweeps done.
    pub sweeps: usize,
}

/// The value scale `max(1, |r|_max / (1 − γ))` that tolerances are relative to.
pub fn value_scale(mdp: &Mdp, r: &[f64]) -> f64 {
    let rmax = r.iter().fold(0.0f64, |m, x| m.max(x.abs()));
    (rmax / (1.0 - mdp.gamma)).max(1.0)
}

/// `V^π` for per-pair rewards `r` (indexed `s·A + a`), with a proven sup-norm error below
/// `EVAL_TOL · value_scale`.
pub fn evaluate_v(mdp: &Mdp, policy: &[usize], r: &[f64]) -> Result<Vec<f64>, NotConverged> {
    let mut v = vec![0.0; mdp.states];
    let tol = EVAL_TOL * value_scale(mdp, r);
    let g = mdp.gamma;
    let factor = if g == 0.0 { 0.0 } else { g / (1.0 - g) };
    let mut bound = f64::INFINITY;
    for sweep in 1..=MAX_SWEEPS {
        let mut delta = 0.0f64;
        for s in 0..mdp.states {
            let a = policy[s];
            let next: f64 = mdp.successors(s, a).iter().map(|&(t, p)| p * v[t]).sum();
            let new = r[s * mdp.actions + a] + g * next;
            delta = delta.max((new - v[s]).abs());
            v[s] = new;
        }
        bound = factor * delta;
        if bound <= tol || delta == 0.0 {
            return Ok(v);
        }
        if sweep == MAX_SWEEPS {
            break;
        }
    }
    Err(NotConverged { bound, sweeps: MAX_SWEEPS })
}

/// `Q(s, a) = r(s, a) + γ Σ_s' P(s'|s,a) V(s')` for every pair.
pub fn q_from_v(mdp: &Mdp, r: &[f64], v: &[f64]) -> Vec<f64> {
    (0..mdp.pairs())
        .map(|i| {
            let (s, a) = (i / mdp.actions, i % mdp.actions);
            r[i] + mdp.gamma * mdp.successors(s, a).iter().map(|&(t, p)| p * v[t]).sum::<f64>()
        })
        .collect()
}

/// `Q^π` for per-pair rewards `r`.
pub fn evaluate_q(mdp: &Mdp, policy: &[usize], r: &[f64]) -> Result<Vec<f64>, NotConverged> {
    let v = evaluate_v(mdp, policy, r)?;
    Ok(q_from_v(mdp, r, &v))
}

/// The successor features `ψ^π(s, a) = φ(s, a) + γ E[ψ^π(s', π(s'))]`, flattened
/// `(s·A + a)·d + k`, each component with a proven error below `EVAL_TOL · max(1, φ_max/(1−γ))`.
pub fn evaluate_sf(mdp: &Mdp, policy: &[usize]) -> Result<Vec<f64>, NotConverged> {
    let (d, g) = (mdp.features, mdp.gamma);
    let tol = EVAL_TOL * (mdp.phi_max() / (1.0 - g)).max(1.0);
    let factor = if g == 0.0 { 0.0 } else { g / (1.0 - g) };
    // ψ_V(s) = ψ(s, π(s)), S × d.
    let mut psi_v = vec![0.0; mdp.states * d];
    let mut new = vec![0.0; d];
    let mut bound = f64::INFINITY;
    let mut converged = false;
    for _ in 0..MAX_SWEEPS {
        let mut delta = 0.0f64;
        for s in 0..mdp.states {
            let a = policy[s];
            new.copy_from_slice(mdp.phi(s, a));
            for &(t, p) in mdp.successors(s, a) {
                for k in 0..d {
                    new[k] += g * p * psi_v[t * d + k];
                }
            }
            for k in 0..d {
                delta = delta.max((new[k] - psi_v[s * d + k]).abs());
                psi_v[s * d + k] = new[k];
            }
        }
        bound = factor * delta;
        if bound <= tol || delta == 0.0 {
            converged = true;
            break;
        }
    }
    if !converged {
        return Err(NotConverged { bound, sweeps: MAX_SWEEPS });
    }
    let mut psi = vec![0.0; mdp.pairs() * d];
    for s in 0..mdp.states {
        for a in 0..mdp.actions {
            let out = &mut psi[(s * mdp.actions + a) * d..][..d];
            out.copy_from_slice(mdp.phi(s, a));
            for &(t, p) in mdp.successors(s, a) {
                for k in 0..d {
                    out[k] += g * p * psi_v[t * d + k];
                }
            }
        }
    }
    Ok(psi)
}

/// The lowest action whose value is within `tie` of the best, for each state.
pub fn greedy(q: &[f64], actions: usize, tie: f64) -> Policy {
    q.chunks_exact(actions)
        .map(|row| {
            let best = row.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            row.iter().position(|&x| x >= best - tie).unwrap_or(0)
        })
        .collect()
}

/// An optimal policy for rewards `r` and its `Q*`: value iteration to warm-start, then policy
/// iteration until the greedy policy (ties to the lowest action) is stable.
pub fn optimal(mdp: &Mdp, r: &[f64]) -> Result<(Policy, Vec<f64>), NotConverged> {
    let tie = TIE_TOL * value_scale(mdp, r);
    // A few sweeps of value iteration give a good first policy.
    let mut v = vec![0.0; mdp.states];
    for _ in 0..50 {
        let q = q_from_v(mdp, r, &v);
        v = q
            .chunks_exact(mdp.actions)
            .map(|row| row.iter().copied().fold(f64::NEG_INFINITY, f64::max))
            .collect();
    }
    let mut policy = greedy(&q_from_v(mdp, r, &v), mdp.actions, tie);
    // Policy iteration terminates in finitely many steps; the cap only guards against a bug.
    for _ in 0..10_000 {
        let q = evaluate_q(mdp, &policy, r)?;
        // Ties (within `tie`) go to the lowest action, so the rule is deterministic and stable.
        let next = greedy(&q, mdp.actions, tie);
        if next == policy {
            return Ok((policy, q));
        }
        policy = next;
    }
    let q = evaluate_q(mdp, &policy, r)?;
    Ok((policy, q))
}
