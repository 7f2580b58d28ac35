//! Redraws `results/reacher-zero-shot.png` and `results/reacher-learning-curves.png` from the
//! committed table and checkpoint, without the training runs that `sf-train reacher results`
//! evaluates: `cargo run -p sf-train --example replot_results [RESULTS_DIR [CHECKPOINT]]`
//! (defaults `results` and `models/reacher-ckpt`, seed 0's final checkpoint, whose history is
//! the learning curve `reacher results` draws for seed 0).

use std::path::PathBuf;

fn main() -> anyhow::Result<()> {
    let mut args = std::env::args().skip(1);
    let dir = PathBuf::from(args.next().unwrap_or_else(|| "results".into()));
    let ckpt = PathBuf::from(args.next().unwrap_or_else(|| "models/reacher-ckpt".into()));
    let json = dir.join("reacher-transfer.json");
    let text =
        std::fs::read_to_string(&json).map_err(|e| anyhow::anyhow!("reading {}: {e}", json.display()))?;
    let r: sf_train::deep::results::TransferResults =
        serde_json::from_str(&text).map_err(|e| anyhow::anyhow!("{}: {e}", json.display()))?;
    let meta = sf_train::deep::checkpoint::read_meta(&sf_train::deep::checkpoint::resolve(&ckpt)?)?;
    sf_train::deep::results::plot(&r, &meta.history, meta.tasks.len(), &dir)?;
    println!("wrote {0}/reacher-zero-shot.png and {0}/reacher-learning-curves.png", dir.display());
    Ok(())
}
