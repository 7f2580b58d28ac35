use crate::deep::config::Backend;
use crate::deep::fastmlp::FastSf;
use crate::deep::sfdqn::tests::{learner_diff, online_diff, Bench};
use crate::reacher::config::FEATURES;
use rand::SeedableRng;

use super::*;

fn bench(backend: Backend, p_train: f64) -> Bench<Usfa> {
    let cfg = TrainConfig {
        target_sync: 100,
        backend,
        method: crate::deep::config::Method::Usfa,
        usfa: Some(UsfaConfig { z_per_sample: 3, p_train, ..UsfaConfig::default() }),
        ..TrainConfig::default()
    };
    Bench::new(Usfa::new(&cfg, Objective::train_targets()).unwrap(), cfg)
}

/// The universal network's fast loss and gradient against candle's autograd on one expanded
/// minibatch of the headline D_z (per-row z, each bootstrapped greedily for its own z), at
/// weights moved off their start and a target network off the online one.
#[test]
fn the_fast_usfa_gradient_equals_candles_autograd() {
    let mut c = bench(Backend::Candle, 0.5);
    let s = &c.m.spec.shape;
    assert_eq!((s.inputs, s.policies, s.task_inputs), (18, 1, 12));
    for _ in 0..150 {
        c.update_once(0);
    }
    let batch = c.replay.sample(c.cfg.batch, &mut c.rng);
    let zs = c.m.draw(batch.action.len(), &mut c.rng);
    let (rows, z) = expand(&batch, &zs);
    let n = rows.action.len();
    let l = &c.m.learner;
    let next = Tensor::from_slice(&rows.next_obs, (n, 18), &Device::Cpu).unwrap();
    let next_psi = l.target_psi(&next).unwrap();
    let wz = Tensor::from_vec(z.clone(), (n, 1, 1, 12), &Device::Cpu).unwrap();
    let boot = bootstrap(&next_psi, &next_psi, &wz).unwrap();
    let loss = l.candle_loss(&rows, &boot, 1).unwrap();
    let grads = loss.backward().unwrap();
    let want_loss = loss.to_scalar::<f32>().unwrap();
    let data = l.online.data().lock().unwrap().clone();
    for fma in [true, false] {
        let mut fast = FastSf::from_vars(&l.shape, &c.m.spec.tasks, &l.online, &l.target).unwrap();
        if !fma {
            fast = fast.without_fma();
        }
        let got_loss = fast.loss(&rows, 1, c.cfg.gamma, Bootstrap::PerRow(&z));
        assert!((got_loss - want_loss).abs() <= 1e-6 * want_loss.abs(), "loss {got_loss} vs {want_loss}");
        let (mut gmax, mut worst) = (0.0f32, 0.0f32);
        for (name, g) in fast.gradient() {
            let want: Vec<f32> =
                grads.get(data[&name].as_tensor()).unwrap().flatten_all().unwrap().to_vec1().unwrap();
            for (x, y) in g.iter().zip(&want) {
                gmax = gmax.max(y.abs());
                worst = worst.max((x - y).abs());
            }
        }
        assert!(gmax > 0.0 && worst <= 1e-5 * gmax, "fma {fma}: |Δg| {worst} of {gmax}");
    }
}

/// 1000 fast updates against 1000 candle updates, target syncs every 100, with z drawn from
/// the training one-hots only: their greedy scores are exact copies of ψ̂ entries in both,
/// so the two runs take the same bootstrap actions and agree to rounding. (With the
/// continuous half of D_z a near-tie's argmax flips under rounding now and then and the two
/// trajectories part, as any chaotic training does: measured 8e-4 after 1000 updates. The
/// per-update math is what the gradient test above pins.)
#[test]
fn the_fast_usfa_update_follows_the_candle_update_for_1000_updates() {
    let mut c = bench(Backend::Candle, 1.0);
    let mut f = bench(Backend::Fast, 1.0);
    assert_eq!((c.m.learner.backend(), f.m.learner.backend()), ("candle", "fast"));
    let mut loss_diff = 0.0f64;
    for _ in 0..1000 {
        let (lc, lf) = (c.update_once(0), f.update_once(0));
        loss_diff = loss_diff.max((lc - lf).abs() / lc.abs().max(1e-6));
    }
    let w = learner_diff(&c.m.learner, &f.m.learner);
    let fresh = bench(Backend::Candle, 1.0);
    let moved = online_diff(&c.m.learner, &fresh.m.learner);
    eprintln!("usfa: max |Δθ| = {w:.3e} (moved {moved:.3}), max relative |Δloss| = {loss_diff:.3e}");
    assert!(moved > 0.05, "1000 updates moved the weights by only {moved}");
    assert!(w < 2e-5, "weights differ by {w} after 1000 updates");
    assert!(loss_diff < 1e-5, "losses differ by {loss_diff} (relative)");
}

/// With its own behaviour, an episode acts greedily on a drawn z by GPI over {z} ∪ the
/// training tasks so far, evaluated at z: the action equals a brute-force argmax over those
/// candidates' ψ̂ read one by one from the network, and it differs from the training task's
/// action on some state (so the behaviour does change what is collected).
#[test]
fn an_own_z_episode_acts_by_gpi_over_z_and_the_training_tasks_at_z() {
    use crate::deep::usfa::behaviour::Behaviour;
    let cfg = TrainConfig {
        method: crate::deep::config::Method::Usfa,
        usfa: Some(UsfaConfig { behaviour: Behaviour::Dz, p_behaviour_train: 0.0, ..UsfaConfig::default() }),
        ..TrainConfig::default()
    };
    let mut m = Usfa::new(&cfg, Objective::train_targets()).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let i = 2;
    let trained_action = |m: &mut Usfa, obs: &Observation, rng: &mut ChaCha8Rng| {
        let own = m.episode_z.take();
        let a = m.act(obs, i, 0.0, rng).unwrap();
        m.episode_z = own;
        a
    };
    let mut differ = 0;
    for k in 0..40 {
        m.begin_episode(i, &mut rng);
        let z = m.episode_z.clone().expect("p_behaviour_train = 0 draws a z every episode");
        let obs: Observation = std::array::from_fn(|j| ((k * 7 + j * 3) % 11) as f64 / 5.0 - 1.0);
        let got = m.act(&obs, i, 0.0, &mut rng).unwrap();
        let mut best = (f64::NEG_INFINITY, usize::MAX);
        for c in std::iter::once(&z).chain(&m.spec.tasks[..=i]) {
            let x: Vec<f32> = obs.iter().map(|&v| v as f32).chain(c.iter().map(|&v| v as f32)).collect();
            let psi = m.learner.psi(x, 0).unwrap();
            for a in 0..ACTIONS {
                let q: f64 = (0..FEATURES).map(|f| f64::from(psi[a * FEATURES + f]) * z[f]).sum();
                if q > best.0 {
                    best = (q, a);
                }
            }
        }
        assert_eq!(got, Action::Index(best.1), "episode {k}, z {z:?}");
        if trained_action(&mut m, &obs, &mut rng) != got {
            differ += 1;
        }
    }
    assert!(differ > 0, "the drawn z never changed the action");
}
