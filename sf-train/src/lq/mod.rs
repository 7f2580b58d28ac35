//! An exact reference for continuous actions: a linear–quadratic (LQ) system on which GPI with
//! exact successor features, and the seed's transfer bound, can be checked without learning.
//!
//! The `tabular` module is the exact reference for discrete actions; this is its continuous
//! twin. Everything is closed form except the value of the GPI policy itself, which is
//! nonlinear and is estimated by Monte-Carlo rollouts with confidence intervals.
//!
//! - [`quad`]: the features φ(s, a) (every monomial of degree ≤ 2 of x = [s; a]), a task `w` as
//!   a quadratic form over x, and a quadratic form restricted to the action at a fixed state.
//! - [`psi`]: the system `s' = A s + B a + ε`, the Stein equation `P = M + γ FᵀPF`, and the exact
//!   ψ of a linear policy `a = −K s`.
//! - [`riccati`]: the discounted Riccati equation, so `Q*` is exact for LQR-cost tasks and the
//!   source policies are optimal for theirs.
//! - [`greedy`]: the GPI step, `argmax_a max_j ψ_j(s,a)ᵀw`, in closed form without a box and
//!   by a fixed set of at most 9 candidates on the box `[−1, 1]²`.
//! - [`rollout`]: Monte-Carlo values of any of these policies, with 95 % intervals.
//! - [`spec`]: the TOML spec of `sf-train lq gpi`, validated.
//! - [`report`]: what `sf-train lq gpi` computes and checks.
//!
//! The derivations, the spec format and what is checked are in `docs/LQ.md`.

pub mod greedy;
pub mod psi;
pub mod quad;
pub mod report;
pub mod riccati;
pub mod rollout;
pub mod spec;
