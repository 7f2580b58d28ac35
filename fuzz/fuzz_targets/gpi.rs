//! GPI on valid models with fuzzed observations, states and tasks: `gpi`, `q_values`,
//! `fold_task`, `gpi_folded` and `q_values_folded` must never panic, must succeed on arguments
//! that fit the model, must reject the ones that do not with their documented error, and must
//! agree with each other: the decision is the argmax of the Q values with the documented
//! tie-break, folded and unfolded, and each folded Q lies within the `fold` module's error
//! bound of the unfolded one (see `sf_infer_fuzz::check_model`).
//!
//! The first byte picks the model: the shipped reacher MLP, the shipped tabular seed example,
//! or one generated from the rest of the input (any dims up to capacity, any weights,
//! multipliers, shifts, biases and zero points in their documented ranges): an MLP, a tabular
//! model or a continuous one, whose decisions are checked against the box maxima of the
//! coefficients it reports.
#![no_main]

use arbitrary::Unstructured;
use libfuzzer_sys::fuzz_target;
use sf_infer::capacity::{MAX_FEATURES, MAX_INPUTS};
use sf_infer::Model;
use sf_infer_fuzz::{
    arbitrary_continuous, arbitrary_mlp, arbitrary_tabular, check_model, pick, REACHER, SEED_EXAMPLE,
};

fn run(u: &mut Unstructured<'_>) -> arbitrary::Result<()> {
    let generated;
    let blob: &[u8] = match u.int_in_range(0u8..=4)? {
        0 => REACHER,
        1 => SEED_EXAMPLE,
        2 => match arbitrary_mlp(u)? {
            Some(b) => {
                generated = b;
                &generated
            }
            None => return Ok(()),
        },
        3 => match arbitrary_continuous(u)? {
            Some(b) => {
                generated = b;
                &generated
            }
            None => return Ok(()),
        },
        _ => match arbitrary_tabular(u)? {
            Some(b) => {
                generated = b;
                &generated
            }
            None => return Ok(()),
        },
    };
    let model = Model::from_bytes(blob).expect("a written blob parses");
    let mut w = Vec::new();
    for _ in 0..MAX_FEATURES {
        w.push(pick(u, i16::MIN, i16::MAX)?);
    }
    let mut obs = Vec::new();
    for _ in 0..MAX_INPUTS {
        obs.push(pick(u, i16::MIN, i16::MAX)?);
    }
    let state = u.arbitrary()?;
    check_model(&model, &w, &obs, state);
    Ok(())
}

fuzz_target!(|data: &[u8]| {
    let _ = run(&mut Unstructured::new(data));
});
