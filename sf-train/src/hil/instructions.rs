//! Ticks as instructions: under QEMU `-icount shift=0` a SysTick tick is a fixed number of
//! guest instructions per board (`firmware-example/src/board/ticks.rs`), so the HIL report
//! gives its medians in instructions too, beside the MACs they buy.

use serde::Serialize;
use sf_infer::Model;

use super::{Board, Spread};

impl Board {
    /// Guest instructions per SysTick tick under `-icount shift=0`: 1 instruction per virtual
    /// ns against the modelled core clock (25 MHz, 12.5 MHz, 16 MHz), as measured in
    /// `firmware-example/src/board/ticks.rs`.
    pub fn instructions_per_tick(self) -> f64 {
        match self {
            Board::Mps2An386 => 40.0,
            Board::Lm3s6965evb => 80.0,
            Board::Microbit => 62.5,
        }
    }
}

/// Median instructions per folded decision, unfolded decision and fold (`SetTask`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct Instructions {
    /// Per folded decision (`gpi_folded`).
    pub decision_folded: f64,
    /// Per unfolded decision (`gpi`, golden replay).
    pub decision_unfolded: f64,
    /// Per fold of a task (`SetTask`).
    pub fold: f64,
}

impl Instructions {
    /// The medians of the three tick spreads, in `board`'s instructions.
    pub fn of(board: Board, folded: &Spread, unfolded: &Spread, fold: &Spread) -> Instructions {
        let ipt = board.instructions_per_tick();
        Instructions {
            decision_folded: f64::from(folded.median) * ipt,
            decision_unfolded: f64::from(unfolded.median) * ipt,
            fold: f64::from(fold.median) * ipt,
        }
    }
}

/// Integer multiply-accumulates per decision, folded and unfolded.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct Macs {
    /// Per folded decision.
    pub folded: usize,
    /// Per unfolded decision.
    pub unfolded: usize,
}

impl Macs {
    /// The model's MACs per decision.
    pub fn of(model: &Model<'_>) -> Macs {
        Macs { folded: model.macs_per_decision_folded(), unfolded: model.macs_per_decision() }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The factors are the ones ticks.rs documents, so the two cannot drift apart.
    #[test]
    fn instructions_per_tick_match_ticks_rs() {
        let doc =
            std::fs::read_to_string(super::super::repo_root().join("firmware-example/src/board/ticks.rs"))
                .expect("firmware-example/src/board/ticks.rs");
        let doc = doc.split_whitespace().filter(|w| *w != "//!").collect::<Vec<_>>().join(" ");
        let clocks =
            [(Board::Mps2An386, "25 MHz"), (Board::Lm3s6965evb, "12.5 MHz"), (Board::Microbit, "16 MHz")];
        for (board, clock) in clocks {
            let ipt = board.instructions_per_tick();
            let want = format!("{} {clock} = {ipt}", board.name());
            assert!(doc.contains(&want), "ticks.rs does not say `{want}`");
        }
        let s = Spread { min: 1, median: 3, max: 5 };
        let i = Instructions::of(Board::Microbit, &s, &s, &Spread { min: 2, median: 2, max: 2 });
        assert_eq!((i.decision_folded, i.decision_unfolded, i.fold), (187.5, 187.5, 125.0));
    }
}
