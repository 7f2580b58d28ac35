//! Export of the training policies' SFs to an `sf-infer` tabular blob, with the quantization
//! error ε_quant measured by `sf-infer` itself and fed into the transfer bound.

use serde::Serialize;
use sf_infer::quantize::{frac_bits_for, from_fixed, to_fixed_i16};
use sf_infer::writer::{write_tabular, TabularSpec};
use sf_infer::{Input, Model, Scratch};

use super::eval::{evaluate_sf, NotConverged};
use super::mdp::{dot, Mdp};
use super::transfer::{pointwise_max, train_sources, transfer_bound};

/// Why an export failed.
#[derive(Debug, thiserror::Error)]
pub enum ExportError {
    /// Planning did not converge.
    #[error(transparent)]
    Plan(#[from] NotConverged),
    /// `sf-infer` rejected the model (for example: more features than its capacity).
    #[error("sf-infer: {0}")]
    Infer(#[from] sf_infer::Error),
}

/// One test task's view of the quantized model.
#[derive(Debug, Clone, Serialize)]
pub struct ExportTask {
    /// Index of the test task.
    pub index: usize,
    /// `max_{j,s,a} |ψ·w_fixed − ψ·w|` for this task, computed by `sf-infer`.
    pub eps_quant: f64,
    /// The seed's bound with ε = ε_quant.
    pub bound: f64,
    /// States where the f64 GPI margin exceeds 2ε_quant, so the decision is determined.
    pub checked_states: usize,
    /// Of those, how many `sf-infer` decided exactly as f64 GPI.
    pub agreeing_states: usize,
}

/// The export report.
#[derive(Debug, Clone, Serialize)]
pub struct ExportReport {
    /// Blob size in bytes.
    pub bytes: usize,
    /// Fractional bits of ψ.
    pub psi_frac_bits: u8,
    /// Fractional bits of w.
    pub w_frac_bits: u8,
    /// `max` over test tasks of their ε_quant.
    pub eps_quant: f64,
    /// Per test task.
    pub tasks: Vec<ExportTask>,
    /// True if every determined decision agreed.
    pub all_agree: bool,
}

/// Quantizes the exact SFs of the training tasks' optimal policies into a tabular blob.
pub fn export_tabular(mdp: &Mdp) -> Result<(Vec<u8>, ExportReport), ExportError> {
    let sources = train_sources(mdp)?;
    let psis: Vec<Vec<f64>> =
        sources.iter().map(|s| evaluate_sf(mdp, &s.policy)).collect::<Result<_, _>>()?;
    let psi_max = psis.iter().flatten().fold(0.0f64, |m, x| m.max(x.abs()));
    let w_max = mdp.train_tasks.iter().chain(&mdp.test_tasks).flatten().fold(0.0f64, |m, x| m.max(x.abs()));
    let (fp, fw) = (frac_bits_for(psi_max), frac_bits_for(w_max));
    let psi = psis.iter().flatten().map(|&x| to_fixed_i16(x, fp)).collect::<Result<Vec<_>, _>>()?;
    let spec = TabularSpec {
        policies: psis.len(),
        states: mdp.states,
        actions: mdp.actions,
        features: mdp.features,
        psi_frac_bits: fp,
        w_frac_bits: fw,
        psi,
    };
    let blob = write_tabular(&spec)?;
    let model = Model::from_bytes(&blob)?;
    let ws: Vec<Vec<f64>> = sources.iter().map(|s| s.w.clone()).collect();
    let (na, d) = (mdp.actions, mdp.features);
    let mut scratch = Scratch::<0>::new();
    let mut q = vec![0i64; na];
    let mut tasks = Vec::new();
    for (index, w) in mdp.test_tasks.iter().enumerate() {
        let w_fixed = w.iter().map(|&x| to_fixed_i16(x, fw)).collect::<Result<Vec<_>, _>>()?;
        let task = model.task(&w_fixed)?;
        let mut eps = 0.0f64;
        let (mut checked, mut agreeing) = (0, 0);
        // First pass: ε_quant for this task; second: the decisions it determines.
        let mut q_f64 = vec![vec![0.0; mdp.pairs()]; psis.len()];
        for (j, psi) in psis.iter().enumerate() {
            for s in 0..mdp.states {
                model.q_values(j, Input::State(s as u32), &task, &mut scratch, &mut q)?;
                for a in 0..na {
                    let exact = dot(&psi[(s * na + a) * d..][..d], w);
                    q_f64[j][s * na + a] = exact;
                    eps = eps.max((from_fixed(q[a], model.q_frac_bits()) - exact).abs());
                }
            }
        }
        let q_max = pointwise_max(&q_f64);
        for s in 0..mdp.states {
            let per_action = &q_max[s * na..(s + 1) * na];
            let best = (0..na).fold(0, |b, a| if per_action[a] > per_action[b] { a } else { b });
            let second =
                (0..na).filter(|&a| a != best).map(|a| per_action[a]).fold(f64::NEG_INFINITY, f64::max);
            if per_action[best] - second > 2.0 * eps {
                checked += 1;
                let dec = model.gpi(Input::State(s as u32), &task, &mut scratch)?;
                agreeing += usize::from(usize::from(dec.action) == best);
            }
        }
        tasks.push(ExportTask {
            index,
            eps_quant: eps,
            bound: transfer_bound(mdp.gamma, mdp.phi_max(), w, &ws, eps),
            checked_states: checked,
            agreeing_states: agreeing,
        });
    }
    let report = ExportReport {
        bytes: blob.len(),
        psi_frac_bits: fp,
        w_frac_bits: fw,
        eps_quant: tasks.iter().map(|t| t.eps_quant).fold(0.0, f64::max),
        all_agree: tasks.iter().all(|t| t.checked_states == t.agreeing_states),
        tasks,
    };
    Ok((blob, report))
}
