//! `host-count BLOB MODE N`: N folded decisions, N unfolded decisions or N task folds of the
//! reacher blob, for callgrind to count (`bench/host_instructions.sh`). The observations vary with
//! the step, so no call can be hoisted out of the loop.

use sf_infer::{FoldedTask, Input, Model, Scratch};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let [_, blob, mode, n] = args.as_slice() else {
        return Err("usage: host-count BLOB folded|unfolded|fold N".into());
    };
    let blob = std::fs::read(blob)?;
    let n: usize = n.parse()?;
    let model = Model::from_bytes(&blob).map_err(|e| format!("{e}"))?;
    let mut w = vec![0i16; model.features()];
    if let Some(x) = w.get_mut(5) {
        *x = 1 << model.w_frac_bits();
    }
    let task = model.task(&w).map_err(|e| format!("{e}"))?;
    let mut folded: Box<FoldedTask<4096, 144>> = Box::new(FoldedTask::new());
    let mut scratch = Scratch::<256>::new();
    let mut acc = 0i64;
    if mode == "fold" {
        for _ in 0..n {
            model.fold_task(&task, &mut folded).map_err(|e| format!("{e}"))?;
        }
    } else {
        model.fold_task(&task, &mut folded).map_err(|e| format!("{e}"))?;
        for i in 0..n {
            let t = i as i16;
            let obs = [4096i16, t.wrapping_mul(7), -1000, 2000, t.wrapping_mul(13) - 500, 300];
            let input = Input::Observation(&obs);
            let d = match mode.as_str() {
                "folded" => model.gpi_folded(input, &folded, &mut scratch),
                "unfolded" => model.gpi(input, &task, &mut scratch),
                other => return Err(format!("unknown mode {other}").into()),
            }
            .map_err(|e| format!("{e}"))?;
            acc = acc.wrapping_add(d.q);
        }
    }
    println!("{acc}");
    Ok(())
}
