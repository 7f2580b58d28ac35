//! One module per command group; each returns the process exit code.

pub mod deep;
pub mod export;
pub mod hil;
pub mod reacher;
pub mod tabular;

use std::process::ExitCode;

pub fn demo() -> anyhow::Result<ExitCode> {
    let r = sf_train::demo::seed_one_hot()?;
    println!("seed one-hot example: psi(s1,a1)·w");
    println!("  f64          Q = {:.6}", r.q_f64);
    println!(
        "  sf-infer     Q = {:.6}  (|error| {:.2e} ≤ bound {:.2e})",
        r.q_fixed,
        (r.q_fixed - r.q_f64).abs(),
        r.bound
    );
    println!("  blob         {} bytes", r.blob_bytes);
    let m = sf_train::demo::seed_mdp()?;
    println!("\nseed MDP (examples/seed.json): exact SFs of the trajectory's policy");
    let psi: Vec<String> = m.psi_s1a1.iter().map(|x| format!("{x:.4}")).collect();
    println!("  psi(s1,a1) = [{}], Q = {:.4}", psi.join(", "), m.q_s1a1);
    for t in &m.gpi.test_tasks {
        println!(
            "  test task {}: total gap {:.4} ≤ bound {:.4}: {}",
            t.index,
            t.total_gap,
            t.bound,
            if t.bound_holds { "holds" } else { "FAILS" }
        );
    }
    println!(
        "  export: {} bytes, ε_quant {:.2e}, sf-infer GPI agrees with f64: {}",
        m.export.bytes, m.export.eps_quant, m.export.all_agree
    );
    println!("\nThe reacher, SF-DQN, MLP export and the HIL loop are not built yet (see the open issues).");
    let ok = m.gpi.test_tasks.iter().all(|t| t.bound_holds) && m.export.all_agree;
    Ok(if ok { ExitCode::SUCCESS } else { ExitCode::FAILURE })
}
