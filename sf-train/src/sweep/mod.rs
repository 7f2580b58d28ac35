//! Sweeps: many `sf-train reacher train` runs from one spec, on this machine or on Slurm.
//!
//! A spec (`sweeps/NAME.toml`, format in `docs/SWEEPS.md`) names base configs, the keys to
//! vary with their values, and seeds. [`spec::Sweep::load`] expands it, checking every value
//! against [`crate::deep::config::TrainConfig`], into one [`spec::Job`] per (config, seed):
//! every base config × every combination of the varied values × every seed. Each job is one
//! `sf-train reacher train` process with its own run directory.
//!
//! Layout of a sweep folder (the spec's `out`, shared by every node on a cluster):
//! ```text
//! OUT/
//!   sweep.json                    the manifest: every job's index, variant, seed, config, run
//!   configs/VARIANT.toml          the config each of the variant's jobs trains with
//!   VARIANT/sfdqn-sSEED/          the job's run directory (latest, ckpt-*)
//!   logs/                         one log per job (local) or per array task (Slurm)
//!   sweep.sbatch                  the array script (Slurm)
//!   results/                      the merged results (`sf-train reacher results --runs OUT`)
//! ```
//! A job's state is read from its run directory alone ([`spec::Job::state`]): finished jobs
//! are skipped, interrupted ones resumed from their newest checkpoint, so resubmitting a sweep
//! is always safe. [`slurm`] writes the `sbatch --array` script and reads what `squeue`,
//! `sacct` and `scontrol` say about it.

pub mod slurm;
pub mod spec;
