//! KTD-SF against independent batch solves (nalgebra LU of the normal equations and of LSTD),
//! and against the exact SFs of `tabular gpi`.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::indexing_slicing)]

mod common;

use common::random_mdp;
use nalgebra::DMatrix;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use sf_train::tabular::env::MdpEnv;
use sf_train::tabular::eval::evaluate_sf;
use sf_train::tabular::ktd::{ktd_sf_on, normal_two_sided, sample_transitions, tabular_h, KtdParams};
use sf_train::tabular::mdp::Mdp;
use sf_train::tabular::revaluation::{score, student_t_975, Interval, Revaluation};
use sf_train::tabular::transfer::train_sources;

fn seed_mdp() -> Mdp {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../examples/seed.json");
    Mdp::from_file(std::path::Path::new(path)).unwrap()
}

/// The design matrices of the samples: rows `hᵀ` (D wide), `x(s, a)ᵀ`, and `φ(s, a)ᵀ`.
fn design(
    mdp: &Mdp,
    policy: &[usize],
    tr: &[(usize, usize, usize)],
) -> (DMatrix<f64>, DMatrix<f64>, DMatrix<f64>) {
    let env = MdpEnv::new(mdp);
    let (n, dim, d) = (tr.len(), mdp.pairs(), mdp.features);
    let (mut h, mut x, mut phi) = (DMatrix::zeros(n, dim), DMatrix::zeros(n, dim), DMatrix::zeros(n, d));
    for (t, &(s, a, s2)) in tr.iter().enumerate() {
        let i = s * mdp.actions + a;
        x[(t, i)] = 1.0;
        h[(t, i)] += 1.0;
        if !env.is_absorbing(s2) {
            h[(t, s2 * mdp.actions + policy[s2])] -= mdp.gamma;
        }
        for k in 0..d {
            phi[(t, k)] = mdp.phi(s, a)[k];
        }
    }
    (h, x, phi)
}

fn max_abs_diff(a: &[f64], b: &[f64]) -> f64 {
    assert_eq!(a.len(), b.len());
    a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max)
}

/// Row-major copy of a matrix.
fn rows(m: &DMatrix<f64>) -> Vec<f64> {
    (0..m.nrows()).flat_map(|i| (0..m.ncols()).map(move |j| m[(i, j)])).collect()
}

/// A random MDP made deterministic: each pair keeps only its likeliest successor, so every
/// sampled TD equation is consistent with the exact ψ.
fn deterministic_mdp(seed: u64) -> Mdp {
    let m = random_mdp(seed);
    let rows = (0..m.pairs())
        .map(|i| {
            let succ = m.successors(i / m.actions, i % m.actions);
            let best = succ.iter().fold(succ[0], |b, &x| if x.1 > b.1 { x } else { b });
            vec![(best.0, 1.0)]
        })
        .collect();
    let phi = (0..m.pairs()).flat_map(|i| m.phi(i / m.actions, i % m.actions).to_vec()).collect();
    Mdp::from_parts(
        m.gamma,
        m.states,
        m.actions,
        rows,
        m.features,
        phi,
        m.train_tasks.clone(),
        m.test_tasks.clone(),
    )
    .unwrap()
}

#[test]
fn ktd_mean_and_covariance_equal_the_ridge_least_squares_solve() {
    // With q = 0 and P₀ = c·I, KTD is recursive least squares on the rows hᵀ: its mean is
    // (HᵀH + (r/c) I)⁻¹ HᵀΦ and its covariance (HᵀH/r + I/c)⁻¹, after any samples, on
    // stochastic MDPs too. Checked against nalgebra's LU solve of the batch normal equations.
    for seed in 0..6 {
        let mdp = random_mdp(seed);
        let policy = train_sources(&mdp).unwrap().remove(0).policy;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let n = rng.random_range(5..300);
        let tr = sample_transitions(&mdp, n, &mut rng);
        let (h, _, phi) = design(&mdp, &policy, &tr);
        let p = KtdParams { prior_var: 10.0, obs_noise: 0.5, process_noise: 0.0 };
        let k = ktd_sf_on(&mdp, &policy, &tr, p).unwrap();
        let dim = mdp.pairs();
        let eye = DMatrix::<f64>::identity(dim, dim);
        let normal = h.transpose() * &h + &eye * (p.obs_noise / p.prior_var);
        let mean = normal.clone().lu().solve(&(h.transpose() * &phi)).unwrap();
        let cov = (normal / p.obs_noise).lu().try_inverse().unwrap();
        let (dm, dc) =
            (max_abs_diff(&rows(&mean), k.filter.mean()), max_abs_diff(&rows(&cov), k.filter.cov()));
        assert!(dm < 1e-9 && dc < 1e-9, "seed {seed}, {n} samples: mean off by {dm:e}, covariance by {dc:e}");
    }
}

#[test]
fn flat_prior_ktd_mean_equals_an_independent_lstd_solve_on_consistent_samples() {
    // The flat prior as c = 1e12 (r = 1: a ridge of 1e-12). On deterministic dynamics every
    // sampled equation holds at the exact ψ, so the least-squares residual solution the filter
    // computes and LSTD's (Σ x hᵀ)⁻¹ Σ x φᵀ (LU, no ridge) coincide up to the ridge's pull,
    // which is O(1e-12·κ): measured at most 6e-11 over these seeds.
    for seed in 0..6 {
        let mdp = deterministic_mdp(seed);
        let policy = train_sources(&mdp).unwrap().remove(0).policy;
        let mut rng = ChaCha8Rng::seed_from_u64(100 + seed);
        let tr = sample_transitions(&mdp, 40 * mdp.pairs(), &mut rng);
        let (h, x, phi) = design(&mdp, &policy, &tr);
        let lstd = (x.transpose() * &h).lu().solve(&(x.transpose() * &phi)).expect("every pair sampled");
        let p = KtdParams { prior_var: 1e12, obs_noise: 1.0, process_noise: 0.0 };
        let k = ktd_sf_on(&mdp, &policy, &tr, p).unwrap();
        let diff = max_abs_diff(&rows(&lstd), k.filter.mean());
        assert!(diff < 1e-9, "seed {seed}: |KTD − LSTD| = {diff:e}");
        // And both are the exact ψ of the policy (`tabular gpi`'s evaluation).
        let exact = evaluate_sf(&mdp, &policy).unwrap();
        let err = max_abs_diff(&exact, &k.psi);
        assert!(err < 1e-9, "seed {seed}: |KTD − ψ| = {err:e}");
    }
}

#[test]
fn on_stochastic_transitions_the_ktd_mean_keeps_the_residual_bias_that_lstd_lacks() {
    // The seed MDP's pair (2, 1) goes to state 0 or ends: the TD equations it samples disagree,
    // and least squares on h then penalises the variance γ²·Var[ψ(s')], shrinking ψ̂ of the
    // successor. LSTD (an independent LU solve on the same samples) converges; KTD does not.
    // This pins the limit stated in docs/KTD.md: if the bias ever vanished, this would fail.
    let mdp = seed_mdp();
    for src in train_sources(&mdp).unwrap() {
        let exact = evaluate_sf(&mdp, &src.policy).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let tr = sample_transitions(&mdp, 20_000, &mut rng);
        let k = ktd_sf_on(&mdp, &src.policy, &tr, KtdParams::default()).unwrap();
        let (h, x, phi) = design(&mdp, &src.policy, &tr);
        let lstd = (x.transpose() * &h).lu().solve(&(x.transpose() * &phi)).unwrap();
        let (e_ktd, e_lstd) = (max_abs_diff(&exact, &k.psi), max_abs_diff(&exact, &rows(&lstd)));
        assert!(e_lstd < 0.05, "LSTD error {e_lstd}");
        assert!(e_ktd > 0.5, "KTD error {e_ktd}: the residual bias is gone?");
    }
}

#[test]
fn a_self_loop_gives_one_entry_and_a_terminal_none() {
    assert_eq!(tabular_h(2, 0.9, 1, 0, Some((1, 0))), vec![(2, 1.0 - 0.9)]);
    assert_eq!(tabular_h(2, 0.9, 1, 0, Some((0, 1))), vec![(2, 1.0), (1, -0.9)]);
    assert_eq!(tabular_h(2, 0.9, 1, 1, None), vec![(3, 1.0)]);
}

#[test]
fn the_normal_quantile_matches_published_values() {
    for (delta, z) in
        [(0.05, 1.959_963_984_540_054), (0.01, 2.575_829_303_548_901), (0.3173105078629141, 1.0)]
    {
        assert!((normal_two_sided(delta) - z).abs() < 1e-9, "δ = {delta}: {}", normal_two_sided(delta));
    }
}

#[test]
fn noise_parameters_out_of_range_are_refused_by_name() {
    let ok = KtdParams::default();
    for (p, name) in [
        (KtdParams { prior_var: 0.0, ..ok }, "--prior-var"),
        (KtdParams { prior_var: f64::INFINITY, ..ok }, "--prior-var"),
        (KtdParams { obs_noise: -1.0, ..ok }, "--obs-noise"),
        (KtdParams { process_noise: f64::NAN, ..ok }, "--process-noise"),
        (KtdParams { process_noise: -1e-3, ..ok }, "--process-noise"),
    ] {
        let e = p.validate().unwrap_err();
        assert_eq!(e.name, name, "{p:?}");
    }
    assert!(KtdParams { process_noise: 0.0, ..ok }.validate().is_ok());
}

#[test]
fn td_sf_cannot_revalue_transitions_and_ktd_sf_partly_can() {
    for seed in 0..5 {
        // TD-SF never updates ψ̂(1) or ψ̂(2) in the revaluation phase, and ŵ is unchanged: the
        // preference cannot move at all.
        assert_eq!(score("td", Revaluation::Transition, seed), 0.0, "seed {seed}");
        let (ktd, model) =
            (score("ktd", Revaluation::Transition, seed), score("model", Revaluation::Transition, seed));
        assert!(ktd > 0.1 && ktd < model, "seed {seed}: KTD {ktd}, model {model}");
        for agent in ["td", "ktd", "model"] {
            let r = score(agent, Revaluation::Reward, seed);
            assert!(r > 0.3 && r <= 1.0 + 1e-12, "{agent}, seed {seed}: reward score {r}");
        }
    }
}

#[test]
fn the_t_interval_uses_published_quantiles() {
    for (df, t) in [(1, 12.706_204_736), (4, 2.776_445_105), (19, 2.093_024_054), (100, 1.983_971_519)] {
        assert!((student_t_975(df) - t).abs() < 1e-6, "df {df}: {}", student_t_975(df));
    }
    let i = Interval::t95(&[1.0, 2.0, 3.0]);
    // mean 2, sd 1, t_{0.975,2} = 4.302652730.
    assert!((i.mean - 2.0).abs() < 1e-12 && (i.hi - 2.0 - 4.302_652_730 / 3f64.sqrt()).abs() < 1e-6);
}

#[test]
fn four_rooms_as_an_mdp_gives_the_sfs_of_a_rollout_in_the_environment() {
    // The coverage in four rooms is measured against evaluate_sf on fourroom_mdp; check that
    // MDP against the environment itself: ψ(start, a) of a fixed policy as the discounted
    // feature sum of the (deterministic) rollout.
    use sf_train::env::Env;
    use sf_train::tabular::env::TabularEnv;
    use sf_train::tabular::fourroom::{FourRoom, FEATURES};
    use sf_train::tabular::fourroom_ktd::fourroom_mdp;
    let mut env = FourRoom::new();
    let mdp = fourroom_mdp(&env);
    // A policy that wanders but reaches the goal: right, then down, by state parity.
    let policy: Vec<usize> = (0..mdp.states).map(|s| [1, 2, 2, 1, 0, 3][s % 6]).collect();
    let psi = evaluate_sf(&mdp, &policy).unwrap();
    let start = env.reset(0);
    for a in 0..4 {
        env.reset(0);
        let (mut sum, mut g, mut act) = ([0.0; FEATURES], 1.0, a);
        let mut phi = [0.0; FEATURES];
        for _ in 0..2000 {
            let (s2, done) = env.step(act, &mut phi);
            for k in 0..FEATURES {
                sum[k] += g * phi[k];
            }
            g *= env.gamma();
            if done {
                break;
            }
            act = policy[s2];
        }
        let exact = &psi[(start * 4 + a) * FEATURES..][..FEATURES];
        assert!(max_abs_diff(exact, &sum) < 1e-9, "action {a}: {exact:?} vs rollout {sum:?}");
    }
    assert_eq!(mdp.states, env.states() + 1);
}

#[test]
fn ktd_refuses_an_mdp_whose_dense_covariance_would_not_fit_naming_the_size() {
    use sf_train::tabular::report::{learn_report, Algo, KTD_MAX_PAIRS};
    let (states, actions) = (KTD_MAX_PAIRS / 4 + 1, 4);
    let rows = (0..states * actions).map(|i| vec![((i / actions + 1) % states, 1.0)]).collect();
    let phi = vec![1.0; states * actions];
    let mdp = Mdp::from_parts(0.9, states, actions, rows, 1, phi, vec![vec![1.0]], vec![vec![1.0]]).unwrap();
    let e = learn_report(&mdp, Algo::Ktd, 10, 0).unwrap_err().to_string();
    assert!(e.contains("--algo ktd: 4100 state-action pairs") && e.contains("at most 4096"), "{e}");
}

/// Recursive LSTD on the transitions, with the KTD samples' one-hot x and h.
fn rlstd_on(mdp: &Mdp, policy: &[usize], tr: &[(usize, usize, usize)], p: KtdParams) -> Vec<f64> {
    use sf_train::tabular::rlstd::Rlstd;
    let env = MdpEnv::new(mdp);
    let mut r = Rlstd::new(mdp.pairs(), mdp.features, p).unwrap();
    for &(s, a, s2) in tr {
        let next = (!env.is_absorbing(s2)).then(|| (s2, policy[s2]));
        r.update(
            &[(s * mdp.actions + a, 1.0)],
            &tabular_h(mdp.actions, mdp.gamma, s, a, next),
            mdp.phi(s, a),
        );
    }
    r.mean().to_vec()
}

#[test]
fn recursive_lstd_equals_an_independent_ridge_lstd_solve_on_stochastic_mdps() {
    // The instrumental form of the same recursion: M = (Σ x hᵀ + (r/c) I)⁻¹ Σ x φᵀ exactly,
    // where KTD's residual form is not LSTD (the seed MDP included, seed = 99).
    for seed in (0..6).chain([99]) {
        let mdp = if seed == 99 { seed_mdp() } else { random_mdp(seed) };
        let policy = train_sources(&mdp).unwrap().remove(0).policy;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let tr = sample_transitions(&mdp, 300, &mut rng);
        let p = KtdParams { prior_var: 10.0, obs_noise: 0.5, process_noise: 0.0 };
        let (h, x, phi) = design(&mdp, &policy, &tr);
        let dim = mdp.pairs();
        let a = x.transpose() * &h + DMatrix::<f64>::identity(dim, dim) * (p.obs_noise / p.prior_var);
        let lstd = a.lu().solve(&(x.transpose() * &phi)).unwrap();
        let diff = max_abs_diff(&rows(&lstd), &rlstd_on(&mdp, &policy, &tr, p));
        assert!(diff < 1e-9, "seed {seed}: |RLSTD − LSTD| = {diff:e}");
    }
}
