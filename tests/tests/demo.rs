//! The README's main job, end to end as far as it exists today.

#[test]
fn demo_reproduces_the_seed_q_within_the_documented_bound() -> Result<(), sf_infer::Error> {
    let r = sf_train::demo::seed_one_hot()?;
    assert!((r.q_f64 - 11.64).abs() < 1e-12, "f64 Q = {}", r.q_f64);
    assert!((r.q_fixed - 11.64).abs() <= r.bound, "fixed Q = {}, bound {}", r.q_fixed, r.bound);
    assert!(r.bound < 1e-3);
    Ok(())
}
