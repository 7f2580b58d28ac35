//! Tabular successor features on a known finite MDP: exact planning, SF learning (TD, SFQL,
//! Monte-Carlo), GPI transfer with its bound, reward and feature regression, export to an
//! `sf-infer` blob, and the four-room demo.

pub mod env;
pub mod eval;
pub mod export;
pub mod fourroom;
pub mod fourroom_ktd;
pub mod ktd;
pub mod learn;
pub mod mdp;
pub mod regress;
pub mod report;
pub mod revaluation;
pub mod rlstd;
pub mod transfer;
