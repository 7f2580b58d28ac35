//! Progress of long runs: a bar on a terminal, plain lines in a log.
//!
//! indicatif draws nothing when stderr is not a terminal, so a run logged to a file showed
//! nothing until it ended. [`Progress`] draws the bar on a terminal and otherwise prints one
//! plain line to stderr every `every` steps and at the end.

use std::io::IsTerminal;
use std::time::Instant;

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};

/// A loss that is not yet known (warm-up, no update so far) is shown as `–`, not `NaN`.
pub fn loss(l: f64) -> String {
    if l.is_finite() {
        format!("{l:.2e}")
    } else {
        "–".into()
    }
}

enum Mode {
    /// The bar, redrawn every `stride` units.
    Bar(ProgressBar, usize),
    Lines {
        every: usize,
        next: usize,
    },
    Quiet,
}

/// Reports `pos` out of `total` with a message.
pub struct Progress {
    mode: Mode,
    total: usize,
    unit: &'static str,
    started: Instant,
}

impl Progress {
    /// A bar on a terminal; else a plain line every `every` units (`unit`: "steps", "updates").
    pub fn new(total: usize, every: usize, unit: &'static str, quiet: bool) -> Progress {
        let mode = if quiet {
            Mode::Quiet
        } else if std::io::stderr().is_terminal() {
            let pb = ProgressBar::with_draw_target(Some(total as u64), ProgressDrawTarget::stderr())
                .with_style(
                    ProgressStyle::with_template(
                        "{bar:30} {pos}/{len} [{elapsed_precise}<{eta_precise}] {msg}",
                    )
                    .unwrap_or_else(|_| ProgressStyle::default_bar()),
                );
            Mode::Bar(pb, (total / 1000).clamp(1, 100))
        } else {
            Mode::Lines { every: every.max(1), next: every.max(1) }
        };
        Progress { mode, total, unit, started: Instant::now() }
    }

    /// Starts counting at `pos` (a resumed run).
    pub fn start_at(&mut self, pos: usize) {
        match &mut self.mode {
            Mode::Bar(pb, _) => pb.set_position(pos as u64),
            Mode::Lines { every, next } => *next = (pos / *every + 1) * *every,
            Mode::Quiet => {}
        }
    }

    /// Whether `update` at `pos` would show anything; lets callers skip formatting.
    pub fn wants(&self, pos: usize) -> bool {
        match &self.mode {
            Mode::Bar(_, stride) => pos.is_multiple_of(*stride) || pos == self.total,
            Mode::Lines { next, .. } => pos >= *next || pos == self.total,
            Mode::Quiet => false,
        }
    }

    /// Shows `pos` and `msg` (a line only at multiples of `every` and at the end).
    pub fn update(&mut self, pos: usize, msg: impl FnOnce() -> String) {
        if !self.wants(pos) {
            return;
        }
        match &mut self.mode {
            Mode::Bar(pb, _) => {
                pb.set_position(pos as u64);
                pb.set_message(msg());
            }
            Mode::Lines { every, next } => {
                let secs = self.started.elapsed().as_secs_f64();
                eprintln!(
                    "{} {pos}/{} ({:.0} %, {secs:.0} s): {}",
                    self.unit,
                    self.total,
                    100.0 * pos as f64 / self.total.max(1) as f64,
                    msg()
                );
                *next = (pos / *every + 1) * *every;
            }
            Mode::Quiet => {}
        }
    }

    /// Removes the bar.
    pub fn finish(&self) {
        if let Mode::Bar(pb, _) = &self.mode {
            pb.finish_and_clear();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_unknown_loss_is_a_dash() {
        assert_eq!(loss(f64::NAN), "–");
        assert_eq!(loss(f64::INFINITY), "–");
        assert_eq!(loss(0.00125), "1.25e-3");
    }

    #[test]
    fn lines_come_every_n_units_and_at_the_end() {
        let mut p = Progress {
            mode: Mode::Lines { every: 10, next: 10 },
            total: 25,
            unit: "steps",
            started: Instant::now(),
        };
        let shown: Vec<usize> = (1..=25)
            .filter(|&i| {
                let w = p.wants(i);
                p.update(i, String::new);
                w
            })
            .collect();
        assert_eq!(shown, vec![10, 20, 25]);
        p.start_at(13);
        assert!(!p.wants(19) && p.wants(20));
    }
}
