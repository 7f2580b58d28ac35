//! The README's main job, end to end as far as it exists today.

#[test]
fn demo_reproduces_the_seed_q_within_the_documented_bound() -> Result<(), sf_infer::Error> {
    let r = sf_train::demo::seed_one_hot()?;
    assert!((r.q_f64 - 11.64).abs() < 1e-12, "f64 Q = {}", r.q_f64);
    assert!((r.q_fixed - 11.64).abs() <= r.bound, "fixed Q = {}, bound {}", r.q_fixed, r.bound);
    assert!(r.bound < 1e-3);
    Ok(())
}

#[test]
fn demo_reproduces_the_seed_trajectory_through_the_mdp() -> anyhow::Result<()> {
    let m = sf_train::demo::seed_mdp()?;
    let want = [1.0, 0.729, 0.9, 0.0, 0.0, 1.4661];
    for (a, b) in m.psi_s1a1.iter().zip(want) {
        assert!((a - b).abs() < 1e-9, "{:?}", m.psi_s1a1);
    }
    assert!((m.q_s1a1 - 11.6273).abs() < 1e-9);
    assert!(m.gpi.test_tasks.iter().all(|t| t.bound_holds));
    assert!(m.export.all_agree && m.export.eps_quant < 1e-3);
    Ok(())
}
