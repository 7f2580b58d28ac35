//! Random MDPs for the tabular tests.
#![allow(dead_code)]

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use sf_train::tabular::mdp::Mdp;

/// A random MDP: each pair has 1–3 successors, features uniform in [0, 1], tasks uniform in
/// [−1, 1]. `seed` fixes everything.
pub fn random_mdp(seed: u64) -> Mdp {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let states = rng.random_range(2..9);
    let actions = rng.random_range(2..5);
    let d = rng.random_range(2..6);
    let gamma = rng.random_range(0.5..0.95);
    let rows = (0..states * actions)
        .map(|_| {
            let k = rng.random_range(1..4);
            let raw: Vec<(usize, f64)> =
                (0..k).map(|_| (rng.random_range(0..states), rng.random_range(0.1..1.0))).collect();
            let sum: f64 = raw.iter().map(|x| x.1).sum();
            // Merge duplicate successors so each (s, a, s') appears once.
            let mut row: Vec<(usize, f64)> = Vec::new();
            for (t, p) in raw {
                match row.iter_mut().find(|x| x.0 == t) {
                    Some(x) => x.1 += p / sum,
                    None => row.push((t, p / sum)),
                }
            }
            row
        })
        .collect();
    let phi = (0..states * actions * d).map(|_| rng.random_range(0.0..1.0)).collect();
    let task = |rng: &mut ChaCha8Rng| (0..d).map(|_| rng.random_range(-1.0..1.0)).collect::<Vec<f64>>();
    let train = (0..3).map(|_| task(&mut rng)).collect();
    let test = (0..3).map(|_| task(&mut rng)).collect();
    Mdp::from_parts(gamma, states, actions, rows, d, phi, train, test).expect("valid random MDP")
}
