//! One decision of either action space, as the host computes it and the device reports it.
//!
//! A discrete model answers with an action index; a continuous one (blob kind 4) with a point
//! of the action box and its certificate. The HIL loop, the golden vectors and the update test
//! compare these whole, so one type carries both. Serialized untagged, a discrete choice is
//! `[action, policy, q]` (the golden files' format from before continuous models) and a
//! continuous one `[[x, y], policy, q, eps_argmax]`.

use serde::{Deserialize, Serialize};
use sf_infer::wire::DeviceMsg;
use sf_infer::{FoldedTask, Input, Model, ModelKind, Scratch, Task};

/// A decision: what to do, which policy proposed it, and its raw Q.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum Choice {
    /// `(action, policy, q)` of a discrete model.
    Discrete(u8, u8, i64),
    /// `([x, y] in Q12, policy, q, eps_argmax)` of a continuous model.
    Continuous([i16; 2], u8, i64, i64),
}

impl Choice {
    /// The host's decision from the unfolded task (`Model::gpi` or `decide_continuous`).
    pub fn host<const W: usize>(
        model: &Model<'_>,
        input: Input<'_>,
        task: &Task,
        scratch: &mut Scratch<W>,
    ) -> Result<Choice, sf_infer::Error> {
        if model.kind() == ModelKind::Continuous {
            let d = model.decide_continuous(input, task, scratch)?;
            Ok(Choice::Continuous(d.action, d.policy, d.q, d.eps_argmax))
        } else {
            let d = model.gpi(input, task, scratch)?;
            Ok(Choice::Discrete(d.action, d.policy, d.q))
        }
    }

    /// The host's decision from a folded task: what the device computes in its default mode.
    pub fn host_folded<const W: usize, const V: usize, const R: usize>(
        model: &Model<'_>,
        input: Input<'_>,
        folded: &FoldedTask<V, R>,
        scratch: &mut Scratch<W>,
    ) -> Result<Choice, sf_infer::Error> {
        if model.kind() == ModelKind::Continuous {
            let d = model.decide_continuous_folded(input, folded, scratch)?;
            Ok(Choice::Continuous(d.action, d.policy, d.q, d.eps_argmax))
        } else {
            let d = model.gpi_folded(input, folded, scratch)?;
            Ok(Choice::Discrete(d.action, d.policy, d.q))
        }
    }

    /// The device's decision in an answer to `Observe`: `(seq, choice, ticks)`.
    pub fn from_device(msg: &DeviceMsg) -> Option<(u32, Choice, u32)> {
        match *msg {
            DeviceMsg::Action { seq, action, policy, q, ticks } => {
                Some((seq, Choice::Discrete(action, policy, q), ticks))
            }
            DeviceMsg::ContinuousAction { seq, action, policy, q, eps_argmax, ticks } => {
                Some((seq, Choice::Continuous(action, policy, q, eps_argmax), ticks))
            }
            _ => None,
        }
    }

    /// Whether both choose the same action (whatever their policies and Q).
    pub fn same_action(&self, other: &Choice) -> bool {
        match (*self, *other) {
            (Choice::Discrete(a, ..), Choice::Discrete(b, ..)) => a == b,
            (Choice::Continuous(a, ..), Choice::Continuous(b, ..)) => a == b,
            _ => false,
        }
    }

    /// The policy that proposed it.
    pub fn policy(&self) -> u8 {
        match *self {
            Choice::Discrete(_, p, _) | Choice::Continuous(_, p, _, _) => p,
        }
    }

    /// Its raw Q (the model's `q_frac_bits`).
    pub fn q(&self) -> i64 {
        match *self {
            Choice::Discrete(_, _, q) | Choice::Continuous(_, _, q, _) => q,
        }
    }

    /// A continuous action as reals in `[−1, 1]²`; `None` for a discrete choice.
    pub fn box_action(&self) -> Option<[f64; 2]> {
        let one = f64::from(sf_infer::action_box::ONE);
        match *self {
            Choice::Continuous([x, y], ..) => Some([f64::from(x) / one, f64::from(y) / one]),
            Choice::Discrete(..) => None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn discrete_choices_keep_the_golden_files_tuple_format() {
        let d = Choice::Discrete(8, 3, -5);
        assert_eq!(serde_json::to_string(&d).unwrap_or_default(), "[8,3,-5]");
        let c = Choice::Continuous([4096, -2048], 1, 7, 0);
        assert_eq!(serde_json::to_string(&c).unwrap_or_default(), "[[4096,-2048],1,7,0]");
        for x in [d, c] {
            let back: Choice = serde_json::from_str(&serde_json::to_string(&x).unwrap_or_default())
                .unwrap_or_else(|e| panic!("{e}"));
            assert_eq!(back, x);
        }
        assert_eq!(c.box_action(), Some([1.0, -0.5]));
        assert_eq!(d.box_action(), None);
    }
}
