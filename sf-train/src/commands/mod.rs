//! One module per command group; each returns the process exit code.

pub mod adapt;
pub mod baseline;
pub mod deep;
pub mod export;
pub mod hil;
pub mod image;
pub mod lq;
pub mod progress;
pub mod qbox;
pub mod reacher;
pub mod references;
pub mod report;
pub mod sign;
pub mod sweep;
pub mod tabular;
pub mod update;

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::Context;

/// The exit status of a command that ran but whose reported check failed (a GPI bound, a
/// device decision that differs from the host's); distinct from errors (1) and usage (2).
pub const CHECK_FAILED: u8 = 3;

/// `0` when `ok`, else [`CHECK_FAILED`].
pub fn exit_for(ok: bool) -> ExitCode {
    if ok {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(CHECK_FAILED)
    }
}

/// A clap value parser for counts that must be at least 1.
pub fn positive(s: &str) -> Result<usize, String> {
    match s.parse::<usize>() {
        Ok(0) => Err("must be at least 1".into()),
        Ok(n) => Ok(n),
        Err(e) => Err(format!("{e}")),
    }
}

/// An input file or directory given as `flag`: as given if it exists, else (a relative path)
/// the same path in the workspace this binary was built from, so that the defaults
/// (`configs/reacher.toml`, `models/reacher.sfb`) work from any directory. A relative path in
/// neither place fails naming both places it looked.
pub fn resolve_input(path: &Path, flag: &str) -> anyhow::Result<PathBuf> {
    if path.exists() {
        return Ok(path.to_path_buf());
    }
    if path.is_relative() {
        let root = sf_train::hil::repo_root();
        let in_root = root.join(path);
        if in_root.exists() {
            return Ok(in_root);
        }
        let cwd = std::env::current_dir().map(|d| d.display().to_string()).unwrap_or_else(|_| ".".into());
        anyhow::bail!(
            "{flag} {}: not found in the current directory ({cwd}) nor in the workspace ({})",
            path.display(),
            std::fs::canonicalize(&root).unwrap_or(root).display()
        );
    }
    // An absolute path is the user's own: its reader names it with the OS error.
    Ok(path.to_path_buf())
}

/// The greedy f32 return of USFA-GPI over C = {w} ∪ sources on each test task, from the
/// episode starts of the export report's returns (seed 0, ε = 0).
fn usfa_returns(checkpoint: &Path, episodes: usize) -> anyhow::Result<Vec<f64>> {
    use sf_train::deep::{eval::mean_return, policy::gpi_argmax, usfa::candidates};
    let (policy, meta) = sf_train::deep::results::load_policy(checkpoint)?;
    anyhow::ensure!(meta.kind == "usfa", "{} is a {} checkpoint, not USFA", checkpoint.display(), meta.kind);
    let (a, d) = (meta.shape.actions, meta.shape.features);
    sf_train::quant::test_tasks()
        .iter()
        .map(|w| {
            let view = policy.with_candidates(&candidates(w, &meta.tasks))?;
            let c = view.blocks();
            Ok(mean_return(&view, &meta.config.reacher, w, episodes, 0, 0.0, |psi| {
                gpi_argmax(psi, a, d, w, 0..c).1
            }))
        })
        .collect()
}

/// `sf-train demo`: seed examples → export both shipped models → HIL on the M4F → summary,
/// plots and an arm picture in `out`.
pub fn demo(
    out: &Path,
    board: sf_train::hil::Board,
    episodes: usize,
    no_install: bool,
) -> anyhow::Result<ExitCode> {
    use sf_train::hil::{build_firmware, repo_root, run, HilOptions};
    use sf_train::quant::{
        export_checkpoint, export_report, export_report_continuous, golden_vectors, test_tasks, ExportOptions,
    };
    let started = std::time::Instant::now();
    let root = repo_root();
    // Step 3 builds the firmware and runs QEMU: check (or install) what it needs first, so a
    // fresh machine learns it in the first second, not after steps 1–2.
    if no_install {
        sf_train::setup::require(board, true)?;
    } else {
        sf_train::setup::install_missing(board, true)?;
    }
    std::fs::create_dir_all(out).with_context(|| format!("creating --out {}", out.display()))?;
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
    sf_train::outfile::write(&out.join("seed-example.sfb"), "--out", &tab)?;
    let e = export_checkpoint(&root.join("models/reacher-ckpt"), &ExportOptions::default())?;
    let blob_path = out.join("reacher.sfb");
    sf_train::outfile::write(&blob_path, "--out", &e.quantized.blob)?;
    let golden = golden_vectors(&e, 32, 0)?;
    sf_train::outfile::write(
        &out.join("reacher.golden.json"),
        "--out",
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
    // The universal network beside SF-DQN, both f32 on the host from the same episode starts:
    // GPI over the 4 sources against GPI over C = {w} ∪ sources.
    let usfa = usfa_returns(&root.join("models/usfa-ckpt"), episodes)?;
    let sf_mean = q.returns.iter().map(|r| r.f32).sum::<f64>() / q.returns.len() as f64;
    let usfa_mean = usfa.iter().sum::<f64>() / usfa.len() as f64;
    println!("  zero-shot f32 return on the test tasks: SF-GPI {sf_mean:.2}, USFA-GPI {usfa_mean:.2}");
    summary.push(("f32 return: SF-GPI / USFA-GPI".into(), format!("{sf_mean:.2} / {usfa_mean:.2}"), true));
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
    // Required: where the f32 margin exceeds twice the calibration states' worst error, the int8
    // action must be the f32 one.
    let certified = (q.certified_fraction * (q.held_out_states * test_tasks().len()) as f64).round();
    summary.push((
        "certified decisions agree (2·ε_calib)".into(),
        format!("{certified:.0} certified"),
        q.certified_agreement.is_none_or(|a| a == 1.0)
            && q.certified_agreement_unfolded.is_none_or(|a| a == 1.0),
    ));

    // The continuous network (torques in the box, blob kind 4) beside the discrete one: its
    // blob as shipped, its certificate and its returns on the same episode starts.
    let c = export_checkpoint(&root.join("models/continuous-ckpt"), &ExportOptions::default())?;
    sf_train::outfile::write(&out.join("reacher-continuous.sfb"), "--out", &c.quantized.blob)?;
    let continuous_as_shipped =
        std::fs::read(root.join("models/reacher-continuous.sfb")).ok().as_ref() == Some(&c.quantized.blob);
    let cq = export_report_continuous(&c, 2048, episodes, 0)?;
    let cont_mean = cq.return_f32;
    println!(
        "  continuous: {} ({} B, identical to models/: {continuous_as_shipped}); ε_quant {:.4}, ε_argmax ≤ {:.5}, \
         certificate on {:.2} % of decisions, int8/f32 return {:.4}",
        out.join("reacher-continuous.sfb").display(),
        c.quantized.blob.len(),
        cq.eps_quant_max,
        cq.eps_argmax_max,
        100.0 * cq.certified_fraction_per_state,
        cq.return_ratio
    );
    println!("  zero-shot f32 return on the test tasks: discrete SF-GPI {sf_mean:.2}, continuous SF-GPI {cont_mean:.2}");
    summary.push((
        "continuous blob rebuilds as shipped".into(),
        format!("{continuous_as_shipped}"),
        continuous_as_shipped,
    ));
    summary.push((
        "f32 return: discrete / continuous".into(),
        format!("{sf_mean:.2} / {cont_mean:.2}"),
        true,
    ));
    summary.push((
        "continuous certificate holds".into(),
        format!("{:.2} %", 100.0 * cq.certified_fraction_per_state),
        cq.certified_fraction_per_state == 1.0,
    ));

    println!("[3/4] hardware in the loop on {} (QEMU)", board.name());
    // The model-less firmware, with the exported blob put in slot A as a flasher would.
    let elf = build_firmware(board, None, &[], None)?;
    let h = run(&HilOptions {
        board,
        elf,
        blob: e.quantized.blob.clone(),
        slot: Some((sf_train::hil::image::Slot::A, 1)),
        reacher: e.meta.config.reacher.clone(),
        tasks: test_tasks(),
        episodes,
        seed: 0,
        max_steps: e.meta.config.reacher.episode_steps,
        golden: Some(golden),
        faults: Vec::new(),
        timeout: std::time::Duration::from_secs(10),
        update: None,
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
    use sf_train::plot::Bars;
    // What a return means: the headline table's random and per-task DQN returns, drawn beside.
    let baselines = sf_train::deep::results::TargetBaselines::read(
        &root.join("results/fast-5seeds/reacher-transfer.json"),
    )?;
    let returns_png = out.join("reacher-returns.png");
    sf_train::deep::results::plot_returns(
        &returns_png,
        &format!("Zero-shot GPI return on the 8 test tasks ({episodes} episodes each)"),
        &[
            Bars { label: "f32 (host)", values: q.returns.iter().map(|r| r.f32).collect(), errors: None },
            Bars {
                label: "int8 sf-infer (host)",
                values: q.returns.iter().map(|r| r.int8).collect(),
                errors: None,
            },
            Bars {
                label: &format!("int8 firmware ({})", board.name()),
                values: h.tasks.iter().map(|t| t.r#return).collect(),
                errors: None,
            },
            Bars { label: "USFA-GPI f32 (host)", values: usfa.clone(), errors: None },
            Bars {
                label: "continuous SF-GPI f32 (host, torque box)",
                values: cq.returns.iter().map(|r| r.f32).collect(),
                errors: None,
            },
            Bars {
                label: "continuous int8 sf-infer (host)",
                values: cq.returns.iter().map(|r| r.int8).collect(),
                errors: None,
            },
        ],
        &baselines,
    )?;
    let arm_png = out.join("hil-arm-target8.png");
    // Test task 4 is target 8, (0.1, 0.1). The title states how close the firmware's episode
    // ends, which the picture shows with the target ringed, rather than claiming it arrives.
    if let (Some(traj), Some(&k)) = (h.trajectories.get(4), sf_train::reacher::config::TEST_TARGETS.get(4)) {
        let miss = sf_train::reacher::render::final_distance(traj, k);
        sf_train::reacher::render::render_png(
            traj,
            &arm_png,
            &format!(
                "Firmware on {}, task w = e{k}: the tip ends {:.1} cm from target {k}",
                board.name(),
                100.0 * miss
            ),
            Some(k),
        )?;
    }
    println!("  {} and {}", returns_png.display(), arm_png.display());

    println!("\nsummary ({:.0} s)", started.elapsed().as_secs_f64());
    for (what, value, ok) in &summary {
        let goal_only = what.starts_with("GPI action agreement");
        let verdict = match (*ok, goal_only) {
            (true, _) => "ok",
            (false, true) => "goal not met (reported, not an error)",
            (false, false) => "NOT MET",
        };
        println!("  {:<38} {:>22}  {}", what, value, verdict);
    }
    // The agreement goal is reported, not required: see the README (quantization).
    let required_ok = summary.iter().filter(|s| !s.0.starts_with("GPI action agreement")).all(|s| s.2);
    if !required_ok {
        eprintln!("a required line of the summary is NOT MET");
    }
    Ok(exit_for(required_ok))
}
