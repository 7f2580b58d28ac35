//! TD3 against hand computations: the critics' target by an f64 forward pass of the target
//! networks' weights, the delayed actor step and the Polyak step by their formulas.

use super::*;

/// `name → (rows, values)` of every variable, read out of candle.
fn weights(vars: &VarMap) -> std::collections::BTreeMap<String, Vec<Vec<f64>>> {
    let data = vars.data().lock().unwrap_or_else(|e| panic!("{e}"));
    data.iter()
        .map(|(name, v)| {
            let t = v.as_tensor();
            let rows: Vec<Vec<f64>> = if t.rank() == 2 {
                t.to_vec2::<f32>().unwrap_or_else(|e| panic!("{e}"))
            } else {
                vec![t.to_vec1::<f32>().unwrap_or_else(|e| panic!("{e}"))]
            }
            .into_iter()
            .map(|r| r.into_iter().map(f64::from).collect())
            .collect();
            (name.clone(), rows)
        })
        .collect()
}

/// An f64 forward pass of the MLP `name` (ReLU hidden layers, tanh out for the actor).
fn mlp(
    w: &std::collections::BTreeMap<String, Vec<Vec<f64>>>,
    name: &str,
    layers: usize,
    x: &[f64],
) -> Vec<f64> {
    let mut h = x.to_vec();
    for l in 0..layers {
        let (wt, b) = (&w[&format!("{name}.{l}.weight")], &w[&format!("{name}.{l}.bias")][0]);
        let mut out: Vec<f64> = wt
            .iter()
            .zip(b)
            .map(|(row, b)| b + row.iter().zip(&h).map(|(a, x)| a * x).sum::<f64>())
            .collect();
        if l + 1 < layers {
            out.iter_mut().for_each(|v| *v = v.max(0.0));
        } else if name == "actor" {
            out.iter_mut().for_each(|v| *v = v.tanh());
        }
        h = out;
    }
    h
}

fn tiny() -> Td3Settings {
    Td3Settings { hidden: vec![5, 4], batch: 3, seed: 3, ..Td3Settings::default() }
}

fn batch(rows: usize, seed: u64) -> Batch {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut u = |n: usize, s: f32| (0..n).map(|_| rng.random_range(-s..s)).collect::<Vec<f32>>();
    Batch {
        obs: u(rows * OBS_DIM, 2.0),
        act: u(rows * ACT_DIM, 1.0),
        rew: u(rows, 1.0),
        next: u(rows * OBS_DIM, 2.0),
    }
}

#[test]
fn the_critic_target_is_computed_by_hand() {
    let mut td3 = Td3::new(tiny()).unwrap_or_else(|e| panic!("{e}"));
    // Make the target networks differ from the online ones, so reading the wrong ones fails.
    td3.update(&batch(3, 1)).unwrap_or_else(|e| panic!("{e}"));
    td3.update(&batch(3, 2)).unwrap_or_else(|e| panic!("{e}"));
    let b = batch(3, 9);
    // Noise of ±2 on row 0 pushes μ' + noise out of the box: the clip must act there.
    let noise = [2.0f32, -2.0, 0.1, 0.2, -0.3, 0.0];
    let y: Vec<f32> = td3
        .critic_target(&b, &noise)
        .and_then(|t| t.flatten_all()?.to_vec1())
        .unwrap_or_else(|e| panic!("{e}"));
    let w = weights(td3.target_vars());
    let mut clipped = 0;
    for r in 0..3 {
        let next: Vec<f64> = b.next[r * OBS_DIM..(r + 1) * OBS_DIM].iter().map(|&v| f64::from(v)).collect();
        let mu = mlp(&w, "actor", 3, &next);
        let a: Vec<f64> = mu
            .iter()
            .zip(&noise[r * 2..r * 2 + 2])
            .map(|(m, n)| {
                let v = m + f64::from(*n);
                clipped += usize::from(v.abs() > 1.0);
                v.clamp(-1.0, 1.0)
            })
            .collect();
        let x: Vec<f64> = next.iter().chain(&a).copied().collect();
        let q = mlp(&w, "critic1", 3, &x)[0].min(mlp(&w, "critic2", 3, &x)[0]);
        let want = f64::from(b.rew[r]) + 0.9 * q;
        assert!((f64::from(y[r]) - want).abs() < 1e-5, "row {r}: code {} vs hand {want}", y[r]);
    }
    assert!(clipped >= 2, "row 0's actions are clipped");
}

#[test]
fn the_actor_and_the_targets_move_every_second_update_by_polyak() {
    let mut td3 = Td3::new(tiny()).unwrap_or_else(|e| panic!("{e}"));
    let before = weights(td3.vars());
    let target_before = weights(td3.target_vars());
    assert_eq!(before, target_before, "the targets start as copies");
    td3.update(&batch(3, 4)).unwrap_or_else(|e| panic!("{e}"));
    let after1 = weights(td3.vars());
    let t1 = weights(td3.target_vars());
    for (name, v) in &after1 {
        let moved = v != &before[name];
        assert_eq!(moved, name.starts_with("critic"), "{name} after the first update");
    }
    assert_eq!(t1, target_before, "no target step on the first update");
    let s = td3.update(&batch(3, 5)).unwrap_or_else(|e| panic!("{e}"));
    assert!(s.actor_loss.is_some());
    let after2 = weights(td3.vars());
    let t2 = weights(td3.target_vars());
    let tau = 0.005;
    for (name, v) in &after2 {
        assert_ne!(v, &after1[name], "{name} after the second update");
        for (i, row) in v.iter().enumerate() {
            for (j, x) in row.iter().enumerate() {
                let want = tau * x + (1.0 - tau) * t1[name][i][j];
                assert!((t2[name][i][j] - want).abs() < 1e-6, "{name}[{i}][{j}]");
            }
        }
    }
}

#[test]
fn critic_updates_on_one_batch_lower_its_loss() {
    let mut td3 = Td3::new(Td3Settings { policy_delay: 1000, ..tiny() }).unwrap_or_else(|e| panic!("{e}"));
    let b = batch(3, 6);
    let first = td3.update(&b).unwrap_or_else(|e| panic!("{e}")).critic_loss;
    let mut last = first;
    for _ in 0..200 {
        last = td3.update(&b).unwrap_or_else(|e| panic!("{e}")).critic_loss;
    }
    assert!(last < 0.1 * first, "{first} → {last}");
}

#[test]
fn a_run_repeats_bit_for_bit_and_depends_on_the_seed() {
    let cfg = ReacherConfig::default();
    let w = crate::deep::method::one_hot(8);
    let run = |seed: u64| {
        let s = Td3Settings {
            steps: 300,
            start_steps: 100,
            batch: 16,
            hidden: vec![8],
            seed,
            ..Td3Settings::default()
        };
        let t = train(&cfg, &w, s, 150, 1, &mut |_, _| {}).unwrap_or_else(|e| panic!("{e}"));
        (weights(t.td3.vars()), t.curve.iter().map(|c| c.mean_return).collect::<Vec<_>>(), t.td3.updates)
    };
    let (a, b) = (run(1), run(1));
    assert_eq!(a, b);
    assert_eq!(a.2, 201, "one update per step from the last uniform step on");
    assert_eq!(a.1.len(), 2);
    assert_ne!(run(2).0, a.0);
}

#[test]
fn bad_settings_are_named() {
    let e = Td3Settings { tau: -1.0, ..Td3Settings::default() }.validate().unwrap_err();
    assert!(e.contains("td3.tau"), "{e}");
    let e = Td3Settings { hidden: vec![], ..Td3Settings::default() }.validate().unwrap_err();
    assert!(e.contains("td3.hidden"), "{e}");
}
