//! The tabular SF machinery against the theory: exact SFs, the seed's numbers, the GPI theorem
//! and the transfer bound on random MDPs, and policy evaluation against a direct solve.

mod common;

use common::random_mdp;
use nalgebra::{DMatrix, DVector};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use sf_train::tabular::eval::{evaluate_q, evaluate_sf, evaluate_v, optimal};
use sf_train::tabular::learn::mc_trajectory_psi;
use sf_train::tabular::mdp::{dot, Mdp};
use sf_train::tabular::transfer::{gpi_exact, source_values, train_sources};

fn seed_mdp() -> Mdp {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../examples/seed.json");
    Mdp::from_file(std::path::Path::new(path)).expect("examples/seed.json loads")
}

const SEED_PSI: [f64; 6] = [1.0, 0.729, 0.9, 0.0, 0.0, 1.4661];
const SEED_W: [f64; 6] = [2.0, 1.0, 5.0, 0.0, 0.0, 3.0];

#[test]
fn seed_trajectory_monte_carlo_psi() {
    // (s1,a1), (s2,a1), (s3,a2), (s1,a2), (s3,a2) in the lexicographic one-hot order.
    let one_hot = |i: usize| {
        let mut v = [0.0; 6];
        v[i] = 1.0;
        v
    };
    let traj = [one_hot(0), one_hot(2), one_hot(5), one_hot(1), one_hot(5)];
    let phis: Vec<&[f64]> = traj.iter().map(|v| &v[..]).collect();
    let psi = mc_trajectory_psi(&phis, 0.9);
    for (a, b) in psi.iter().zip(SEED_PSI) {
        assert!((a - b).abs() < 1e-12, "{psi:?}");
    }
    assert!((dot(&psi, &SEED_W) - 11.6273).abs() < 1e-12);
}

#[test]
fn seed_mdp_exact_sfs_equal_the_trajectory() {
    let mdp = seed_mdp();
    let sources = train_sources(&mdp).unwrap();
    // The first training task's optimal policy is the trajectory's: s1→a2, s2→a1, s3→a2.
    assert_eq!(sources[0].policy, vec![1, 0, 1, 0]);
    let psi = evaluate_sf(&mdp, &sources[0].policy).unwrap();
    // ψ(s1, a1) is pair 0.
    for (a, b) in psi[..6].iter().zip(SEED_PSI) {
        assert!((a - b).abs() < 1e-9, "ψ(s1,a1) = {:?}", &psi[..6]);
    }
    assert!((dot(&psi[..6], &SEED_W) - 11.6273).abs() < 1e-9);
}

#[test]
fn sf_dot_w_equals_evaluating_the_reward() {
    // Q^π_w = ψ^π·w: the linearity that lets `source_values` evaluate rewards directly.
    for seed in 0..20 {
        let mdp = random_mdp(seed);
        let sources = train_sources(&mdp).unwrap();
        for w in &mdp.test_tasks {
            let q = source_values(&mdp, &sources, w).unwrap();
            for (j, src) in sources.iter().enumerate() {
                let psi = evaluate_sf(&mdp, &src.policy).unwrap();
                for (i, p) in psi.chunks_exact(mdp.features).enumerate() {
                    assert!((dot(p, w) - q[j][i]).abs() < 1e-9);
                }
            }
        }
    }
}

/// Dense reference `V = (I − γ P_π)⁻¹ r_π` by LU.
fn direct_v(mdp: &Mdp, policy: &[usize], r: &[f64]) -> Vec<f64> {
    let n = mdp.states;
    let mut m = DMatrix::<f64>::identity(n, n);
    let mut b = DVector::<f64>::zeros(n);
    for s in 0..n {
        let a = policy[s];
        b[s] = r[s * mdp.actions + a];
        for &(t, p) in mdp.successors(s, a) {
            m[(s, t)] -= mdp.gamma * p;
        }
    }
    m.lu().solve(&b).expect("I − γP is invertible").iter().copied().collect()
}

#[test]
fn policy_evaluation_matches_a_direct_solve() {
    for seed in 0..50 {
        let mdp = random_mdp(seed);
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let policy: Vec<usize> = (0..mdp.states).map(|_| rng.random_range(0..mdp.actions)).collect();
        let r = mdp.reward(&mdp.test_tasks[0]);
        let v = evaluate_v(&mdp, &policy, &r).unwrap();
        for (a, b) in v.iter().zip(direct_v(&mdp, &policy, &r)) {
            assert!((a - b).abs() < 1e-9, "seed {seed}: {a} vs {b}");
        }
    }
}

#[test]
fn policy_evaluation_at_ten_thousand_pairs_with_sparse_p() {
    // S = 2500, A = 4: S·A = 10⁴ pairs, 3 successors each, γ = 0.95.
    let (states, actions) = (2500, 4);
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let rows: Vec<Vec<(usize, f64)>> = (0..states * actions)
        .map(|i| {
            let s = i / actions;
            vec![
                (s, 0.2),
                ((s + 1 + rng.random_range(0..50)) % states, 0.5),
                (rng.random_range(0..states), 0.3),
            ]
        })
        .map(|mut row| {
            row.sort_by_key(|x| x.0);
            row.dedup_by(|a, b| {
                if a.0 == b.0 {
                    b.1 += a.1;
                    true
                } else {
                    false
                }
            });
            row
        })
        .collect();
    let phi: Vec<f64> = (0..states * actions).map(|_| rng.random_range(-1.0..1.0)).collect();
    let mdp = Mdp::from_parts(0.95, states, actions, rows, 1, phi, vec![vec![1.0]], vec![]).unwrap();
    let r = mdp.reward(&[1.0]);
    let (policy, q) = optimal(&mdp, &r).unwrap();
    // Independent check: the Bellman optimality residual. ‖T*Q − Q‖ ≤ δ implies ‖Q − Q*‖ ≤ δ/(1−γ).
    let v: Vec<f64> =
        q.chunks_exact(actions).map(|row| row.iter().copied().fold(f64::MIN, f64::max)).collect();
    let mut residual = 0.0f64;
    for s in 0..states {
        for a in 0..actions {
            let next: f64 = mdp.successors(s, a).iter().map(|&(t, p)| p * v[t]).sum();
            residual = residual.max((r[s * actions + a] + 0.95 * next - q[s * actions + a]).abs());
        }
    }
    assert!(residual / (1.0 - 0.95) < 1e-9, "residual {residual}");
    // The greedy policy of Q is the returned one.
    let q2 = evaluate_q(&mdp, &policy, &r).unwrap();
    assert!(q.iter().zip(&q2).all(|(a, b)| (a - b).abs() < 1e-9));
}

#[test]
fn gpi_theorem_and_bound_on_a_hundred_random_mdps() {
    let mut checked = 0;
    for seed in 0..100 {
        let mdp = random_mdp(seed);
        let out = gpi_exact(&mdp).unwrap();
        for t in &out.test_tasks {
            assert!(t.bound_holds, "seed {seed} task {}: gap {} > bound {}", t.index, t.total_gap, t.bound);
            for s in 0..mdp.states {
                for a in 0..mdp.actions {
                    let (star, best, gpi) = (t.q_star[s][a], t.q_best_source[s][a], t.q_gpi[s][a]);
                    assert!(gpi >= best - 1e-9, "GPI theorem, seed {seed} ({s},{a}): {gpi} < {best}");
                    assert!(star >= gpi - 1e-9, "optimality, seed {seed} ({s},{a}): {star} < {gpi}");
                }
            }
            checked += 1;
        }
    }
    assert_eq!(checked, 300);
}

#[test]
fn gpi_strictly_improves_on_the_best_source_somewhere() {
    // The theorem is an inequality; on random MDPs GPI should beat every single source at
    // some pairs, or the test above would be checking a triviality.
    let improved = (0..100)
        .filter(|&seed| {
            let mdp = random_mdp(seed);
            gpi_exact(&mdp).unwrap().test_tasks.iter().any(|t| {
                t.q_gpi.iter().flatten().zip(t.q_best_source.iter().flatten()).any(|(g, b)| g > &(b + 1e-6))
            })
        })
        .count();
    assert!(improved >= 10, "GPI beat the best source on only {improved} of 100 MDPs");
}
