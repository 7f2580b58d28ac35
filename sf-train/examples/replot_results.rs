//! Redraws a results folder's `reacher-zero-shot.png` from its committed
//! `reacher-transfer.json`, without the training runs that `sf-train reacher results` evaluates:
//! `cargo run -p sf-train --example replot_results [RESULTS_DIR [CHECKPOINT]]` (default
//! `results/fast-5seeds`, the README's headline). Given CHECKPOINT, a checkpoint of the table's
//! seed 0 (`models/reacher-ckpt` for `results/probes/candle-3seeds`), it redraws
//! `reacher-learning-curves.png` from its history too, the curve `reacher results` draws for
//! seed 0.

use std::path::PathBuf;

fn main() -> anyhow::Result<()> {
    let mut args = std::env::args().skip(1);
    let dir = PathBuf::from(args.next().unwrap_or_else(|| "results/fast-5seeds".into()));
    let json = dir.join("reacher-transfer.json");
    let text =
        std::fs::read_to_string(&json).map_err(|e| anyhow::anyhow!("reading {}: {e}", json.display()))?;
    let r: sf_train::deep::results::TransferResults =
        serde_json::from_str(&text).map_err(|e| anyhow::anyhow!("{}: {e}", json.display()))?;
    match args.next().map(PathBuf::from) {
        Some(ckpt) => {
            let meta = sf_train::deep::checkpoint::read_meta(&sf_train::deep::checkpoint::resolve(&ckpt)?)?;
            sf_train::deep::results::plot(&r, &meta.history, meta.tasks.len(), &dir)?;
            println!("wrote {0}/reacher-zero-shot.png and {0}/reacher-learning-curves.png", dir.display());
        }
        None => {
            sf_train::deep::results::plot_zero_shot(&r, &dir)?;
            println!("wrote {}/reacher-zero-shot.png", dir.display());
        }
    }
    Ok(())
}
