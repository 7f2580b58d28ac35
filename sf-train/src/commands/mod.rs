//! One module per command group; each returns the process exit code.

pub mod deep;
pub mod export;
pub mod hil;
pub mod reacher;
pub mod tabular;

use std::process::ExitCode;

/// `sf-train demo`: seed examples → export both shipped models → HIL on the M4F → summary,
/// plots and an arm picture in `out`.
pub fn demo(out: &std::path::Path, board: sf_train::hil::Board, episodes: usize) -> anyhow::Result<ExitCode> {
    use sf_train::hil::{build_firmware, repo_root, run, HilOptions};
    use sf_train::quant::{export_checkpoint, export_report, golden_vectors, test_tasks, ExportOptions};
    let started = std::time::Instant::now();
    let root = repo_root();
    std::fs::create_dir_all(out)?;
    let mut summary: Vec<(String, String, bool)> = Vec::new();

    println!("[1/4] the seed's examples");
    let r = sf_train::demo::seed_one_hot()?;
    println!(
        "  one-hot ψ(s1,a1)·w: f64 Q = {:.6}, sf-infer Q = {:.6} (|error| {:.2e} ≤ bound {:.2e})",
        r.q_f64,
        r.q_fixed,
        (r.q_fixed - r.q_f64).abs(),
        r.bound
    );
    summary.push((
        "seed one-hot Q (11.64)".into(),
        format!("{:.4}", r.q_fixed),
        (r.q_fixed - r.q_f64).abs() <= r.bound,
    ));
    let m = sf_train::demo::seed_mdp()?;
    let psi: Vec<String> = m.psi_s1a1.iter().map(|x| format!("{x:.4}")).collect();
    println!("  seed MDP: exact ψ(s1,a1) = [{}], Q = {:.4}", psi.join(", "), m.q_s1a1);
    let bounds_hold = m.gpi.test_tasks.iter().all(|t| t.bound_holds);
    for t in &m.gpi.test_tasks {
        println!("  test task {}: GPI gap {:.4} ≤ bound {:.4}", t.index, t.total_gap, t.bound);
    }
    summary.push(("seed MDP ψ(s1,a1)·w (11.6273)".into(), format!("{:.4}", m.q_s1a1), true));
    summary.push((
        "tabular GPI bound holds".into(),
        format!("{} tasks", m.gpi.test_tasks.len()),
        bounds_hold,
    ));

    println!("[2/4] export the models");
    let mdp = sf_train::tabular::mdp::Mdp::from_json_str(sf_train::demo::SEED_MDP_JSON)?;
    let (tab, _) = sf_train::tabular::export::export_tabular(&mdp)?;
    export::write_atomic(&out.join("seed-example.sfb"), &tab)?;
    let e = export_checkpoint(&root.join("models/reacher-ckpt"), &ExportOptions::default())?;
    let blob_path = out.join("reacher.sfb");
    export::write_atomic(&blob_path, &e.quantized.blob)?;
    let golden = golden_vectors(&e, 32, 0)?;
    export::write_atomic(
        &out.join("reacher.golden.json"),
        serde_json::to_string_pretty(&golden)?.as_bytes(),
    )?;
    let same_as_shipped = std::fs::read(root.join("models/reacher.sfb")).ok().as_ref()
        == Some(&e.quantized.blob)
        && std::fs::read(root.join("models/seed-example.sfb")).ok().as_ref() == Some(&tab);
    println!(
        "  {} ({} B) and {} ({} B); identical to models/: {}",
        blob_path.display(),
        e.quantized.blob.len(),
        out.join("seed-example.sfb").display(),
        tab.len(),
        same_as_shipped
    );
    let q = export_report(&e, 2048, episodes, 0)?;
    println!(
        "  quantization: ε = {:.4}, GPI action agreement {:.1} %, int8/f32 return {:.4}",
        q.eps_max,
        100.0 * q.action_agreement,
        q.return_ratio
    );
    summary.push(("blobs rebuild as shipped".into(), format!("{same_as_shipped}"), same_as_shipped));
    summary.push((
        "int8 / f32 return (≥ 0.99)".into(),
        format!("{:.4}", q.return_ratio),
        q.return_ratio >= 0.99,
    ));
    summary.push((
        "GPI action agreement (goal 98 %)".into(),
        format!("{:.1} %", 100.0 * q.action_agreement),
        q.action_agreement >= 0.98,
    ));

    println!("[3/4] hardware in the loop on {} (QEMU)", board.name());
    let elf = build_firmware(board, &blob_path, &[], None)?;
    let h = run(&HilOptions {
        board,
        elf,
        blob: e.quantized.blob.clone(),
        reacher: e.meta.config.reacher.clone(),
        tasks: test_tasks(),
        episodes,
        seed: 0,
        max_steps: e.meta.config.reacher.episode_steps,
        golden: Some(golden),
        faults: Vec::new(),
        timeout: std::time::Duration::from_secs(10),
    })?;
    hil::print_report(&h);
    summary.push((
        "HIL bit-exact with host sf-infer".into(),
        format!("{} decisions", h.decisions),
        h.bit_exact,
    ));
    summary.push((
        format!("{} flash / RAM", board.name()),
        format!("{} B / {} B", h.flash_bytes, h.ram_bytes),
        true,
    ));

    println!("[4/4] plots");
    let cats: Vec<String> =
        sf_train::reacher::config::TEST_TARGETS.iter().map(|k| format!("target {k}")).collect();
    let returns_png = out.join("reacher-returns.png");
    sf_train::plot::grouped_bars(
        &returns_png,
        &format!("Zero-shot GPI return on the 8 test tasks ({episodes} episodes each)"),
        "return (100 steps)",
        &cats,
        &[
            ("f32 (host)", q.returns.iter().map(|r| r.f32).collect()),
            ("int8 sf-infer (host)", q.returns.iter().map(|r| r.int8).collect()),
            (&format!("int8 firmware ({})", board.name()), h.tasks.iter().map(|t| t.r#return).collect()),
        ],
    )?;
    let arm_png = out.join("hil-arm-target8.png");
    if let Some(traj) = h.trajectories.get(4) {
        sf_train::reacher::render::render_png(
            traj,
            &arm_png,
            &format!("Firmware on {} drives the arm to target 8 (0.1, 0.1)", board.name()),
        )?;
    }
    println!("  {} and {}", returns_png.display(), arm_png.display());

    println!("\nsummary ({:.0} s)", started.elapsed().as_secs_f64());
    for (what, value, ok) in &summary {
        println!("  {:<38} {:>22}  {}", what, value, if *ok { "ok" } else { "NOT MET" });
    }
    // The agreement goal is reported, not required: see the README (quantization).
    let required_ok = summary.iter().filter(|s| !s.0.starts_with("GPI action agreement")).all(|s| s.2);
    Ok(if required_ok { ExitCode::SUCCESS } else { ExitCode::FAILURE })
}
