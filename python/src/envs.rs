//! The simulators behind `sf_gpi.envs`: sf-train's reacher (rapier2d) and tabular MDPs, stepped
//! in Rust. The Gymnasium classes (`sf_gpi/envs.py`) only wrap these; the physics, the
//! features φ and the episode seeds are sf-train's, so a seed gives the same episode as
//! `sf-train reacher rollout`.

use std::path::PathBuf;

use numpy::ndarray::{Array1, Array2};
use numpy::{IntoPyArray, PyArray1, PyArray2, PyReadonlyArray1, PyReadonlyArray2};
use pyo3::prelude::*;
use sf_train::env::Env;
use sf_train::reacher::config::{ReacherConfig, ACTIONS, FEATURES, OBS_DIM};
use sf_train::reacher::env::Reacher;
use sf_train::tabular::env::MdpEnv;
use sf_train::tabular::mdp::Mdp;

use crate::errors;

/// One control step's outcome: observation, features φ, and whether the time limit was reached.
type StepOut<'py> = (Bound<'py, PyArray1<f64>>, Bound<'py, PyArray1<f64>>, bool);

fn reacher() -> PyResult<Reacher> {
    Reacher::new(ReacherConfig::default()).map_err(errors::value)
}

/// A discrete action index, checked (sf-train's `Env::step` treats ≥ 9 as 8 for trusted
/// callers; a Python caller gets an error instead).
fn discrete(action: i64) -> PyResult<usize> {
    usize::try_from(action)
        .ok()
        .filter(|&a| a < ACTIONS)
        .ok_or_else(|| errors::value(format!("action {action}: the reacher has {ACTIONS} actions, 0..=8")))
}

/// sf-train's reacher with its default constants (those of every shipped checkpoint).
#[pyclass(module = "sf_gpi")]
pub struct ReacherSim {
    env: Reacher,
}

#[pymethods]
impl ReacherSim {
    #[new]
    fn new() -> PyResult<Self> {
        Ok(ReacherSim { env: reacher()? })
    }

    /// Starts an episode from `seed` (sf-train's ChaCha8 stream); the observation
    /// `[cos θ1, sin θ1, cos θ2, sin θ2, θ̇1, θ̇2]`.
    fn reset<'py>(&mut self, py: Python<'py>, seed: u64) -> Bound<'py, PyArray1<f64>> {
        self.env.reset(seed).to_vec().into_pyarray(py)
    }

    /// One control step with discrete action 0..=8: `(observation, phi, time_limit)`.
    fn step<'py>(&mut self, py: Python<'py>, action: i64) -> PyResult<StepOut<'py>> {
        let a = discrete(action)?;
        let mut phi = [0.0; FEATURES];
        let (obs, done) = self.env.step(a, &mut phi);
        Ok((obs.to_vec().into_pyarray(py), phi.to_vec().into_pyarray(py), done))
    }

    /// One control step with a continuous action in `[-1, 1]²` (outside it: `ValueError`,
    /// and nothing moves).
    fn step_continuous<'py>(&mut self, py: Python<'py>, action: [f64; 2]) -> PyResult<StepOut<'py>> {
        let mut phi = [0.0; FEATURES];
        let (obs, done) =
            self.env.step_continuous(action, &mut phi).map_err(|e| errors::value(e.to_string()))?;
        Ok((obs.to_vec().into_pyarray(py), phi.to_vec().into_pyarray(py), done))
    }

    /// The raw state `[θ1, θ2, θ̇1, θ̇2]`, angles wrapped to (−π, π].
    #[getter]
    fn state(&self) -> [f64; 4] {
        self.env.state()
    }

    /// The fingertip position (m).
    #[getter]
    fn tip(&self) -> [f64; 2] {
        self.env.tip()
    }

    /// Control steps per episode.
    #[getter]
    fn episode_steps(&self) -> usize {
        self.env.config().episode_steps
    }
}

/// A batched step: observations, φ, time limits, restarts.
type BatchStep<'py> = (
    Bound<'py, PyArray2<f64>>,
    Bound<'py, PyArray2<f64>>,
    Bound<'py, PyArray1<bool>>,
    Bound<'py, PyArray1<bool>>,
);

/// `n` reachers stepped together: one Python call per step of all of them. An episode that
/// ended is restarted on the next step (Gymnasium's "next-step" autoreset), from the next seed
/// of its own stream `seed, seed + n, seed + 2n, …`.
#[pyclass(module = "sf_gpi")]
pub struct ReacherBatch {
    envs: Vec<Reacher>,
    next_seed: Vec<u64>,
    ended: Vec<bool>,
}

#[pymethods]
impl ReacherBatch {
    #[new]
    fn new(n: usize) -> PyResult<Self> {
        if n == 0 {
            return Err(errors::value("a batch needs at least one environment"));
        }
        let envs = (0..n).map(|_| reacher()).collect::<PyResult<Vec<_>>>()?;
        Ok(ReacherBatch { envs, next_seed: vec![0; n], ended: vec![false; n] })
    }

    /// Number of environments.
    fn __len__(&self) -> usize {
        self.envs.len()
    }

    /// Resets every environment, `i` from `seed + i`: observations `[n, 6]`.
    fn reset<'py>(&mut self, py: Python<'py>, seed: u64) -> Bound<'py, PyArray2<f64>> {
        let n = self.envs.len() as u64;
        let mut out = Array2::zeros((self.envs.len(), OBS_DIM));
        for (i, env) in self.envs.iter_mut().enumerate() {
            let s = seed.wrapping_add(i as u64);
            out.row_mut(i).iter_mut().zip(env.reset(s)).for_each(|(o, x)| *o = x);
            self.next_seed[i] = s.wrapping_add(n);
            self.ended[i] = false;
        }
        out.into_pyarray(py)
    }

    /// Steps every environment with discrete actions `[n]`: `(observations [n, 6], phi [n, 12],
    /// time_limit [n], restarted [n])`; a restarted environment's row is its new episode's
    /// first observation and its φ is zero (no transition happened).
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        actions: PyReadonlyArray1<'py, i64>,
    ) -> PyResult<BatchStep<'py>> {
        let a = actions.as_array();
        self.check_len(a.len())?;
        let acts = a.iter().map(|&x| discrete(x)).collect::<PyResult<Vec<_>>>()?;
        self.step_all(py, |env, i, phi| Ok(env.step(acts[i], phi)))
    }

    /// [`ReacherBatch::step`] with continuous actions `[n, 2]` in `[-1, 1]²`; a component
    /// outside is a `ValueError` naming the environment, and no environment moves.
    fn step_continuous<'py>(
        &mut self,
        py: Python<'py>,
        actions: PyReadonlyArray2<'py, f64>,
    ) -> PyResult<BatchStep<'py>> {
        let a = actions.as_array();
        self.check_len(a.nrows())?;
        if a.ncols() != 2 {
            return Err(errors::value(format!(
                "actions have {} columns; the reacher's box has 2",
                a.ncols()
            )));
        }
        let acts: Vec<[f64; 2]> = a.outer_iter().map(|r| [r[0], r[1]]).collect();
        // Checked before anything moves, so an error leaves every environment as it was.
        for (i, (env, &u)) in self.envs.iter().zip(&acts).enumerate() {
            env.torque_continuous(u).map_err(|e| errors::value(format!("actions[{i}]: {e}")))?;
        }
        self.step_all(py, |env, i, phi| {
            env.step_continuous(acts[i], phi).map_err(|e| errors::value(format!("actions[{i}]: {e}")))
        })
    }
}

impl ReacherBatch {
    fn check_len(&self, n: usize) -> PyResult<()> {
        if n != self.envs.len() {
            return Err(errors::value(format!("{n} actions for {} environments", self.envs.len())));
        }
        Ok(())
    }

    fn step_all<'py>(
        &mut self,
        py: Python<'py>,
        mut f: impl FnMut(&mut Reacher, usize, &mut [f64]) -> PyResult<([f64; OBS_DIM], bool)>,
    ) -> PyResult<BatchStep<'py>> {
        let n = self.envs.len();
        let mut obs = Array2::zeros((n, OBS_DIM));
        let mut phis = Array2::zeros((n, FEATURES));
        let mut done = Array1::from_elem(n, false);
        let mut restarted = Array1::from_elem(n, false);
        for i in 0..n {
            let env = &mut self.envs[i];
            let o = if self.ended[i] {
                let s = self.next_seed[i];
                self.next_seed[i] = s.wrapping_add(n as u64);
                self.ended[i] = false;
                restarted[i] = true;
                env.reset(s)
            } else {
                let mut phi = [0.0; FEATURES];
                let (o, d) = f(env, i, &mut phi)?;
                phis.row_mut(i).iter_mut().zip(phi).for_each(|(p, x)| *p = x);
                self.ended[i] = d;
                done[i] = d;
                o
            };
            obs.row_mut(i).iter_mut().zip(o).for_each(|(p, x)| *p = x);
        }
        Ok((obs.into_pyarray(py), phis.into_pyarray(py), done.into_pyarray(py), restarted.into_pyarray(py)))
    }
}

/// A tabular MDP in the project's JSON format (`sf-train tabular`), as sf-train's `MdpEnv`:
/// episodes start in a uniformly random non-absorbing state and end in an absorbing one.
#[pyclass(module = "sf_gpi")]
pub struct TabularSim {
    // `env` borrows `mdp`; see `TabularSim::new`.
    env: MdpEnv<'static>,
    mdp: Box<Mdp>,
}

impl TabularSim {
    fn from_mdp(mdp: Mdp) -> TabularSim {
        let mdp = Box::new(mdp);
        // SAFETY: `mdp` is on the heap, owned by this struct, never mutated or moved out of;
        // `env` is declared first, so it is dropped before `mdp`, and it is never handed out
        // beyond `&mut self`. The borrow is valid for as long as `env` exists.
        #[allow(unsafe_code)]
        let view: &'static Mdp = unsafe { &*(mdp.as_ref() as *const Mdp) };
        TabularSim { env: MdpEnv::new(view), mdp }
    }
}

#[pymethods]
impl TabularSim {
    /// Reads and validates an MDP JSON file (`OSError` if unreadable, `ValueError` naming the
    /// field that breaks the format).
    #[staticmethod]
    fn load(path: PathBuf) -> PyResult<TabularSim> {
        if let Err(e) = std::fs::metadata(&path) {
            return Err(errors::io(&path, &e));
        }
        let mdp = Mdp::from_file(&path).map_err(|e| errors::value(e.to_string()))?;
        Ok(TabularSim::from_mdp(mdp))
    }

    /// Parses and validates MDP JSON text.
    #[staticmethod]
    fn from_json(text: &str) -> PyResult<TabularSim> {
        let mdp = Mdp::from_json_str(text).map_err(|e| errors::value(e.to_string()))?;
        Ok(TabularSim::from_mdp(mdp))
    }

    /// Number of states.
    #[getter]
    fn states(&self) -> usize {
        self.mdp.states
    }

    /// Number of actions.
    #[getter]
    fn actions(&self) -> usize {
        self.mdp.actions
    }

    /// Number of features d.
    #[getter]
    fn features(&self) -> usize {
        self.mdp.features
    }

    /// Discount γ.
    #[getter]
    fn gamma(&self) -> f64 {
        self.mdp.gamma
    }

    /// The training tasks of the file.
    #[getter]
    fn train_tasks(&self) -> Vec<Vec<f64>> {
        self.mdp.train_tasks.clone()
    }

    /// The test tasks of the file.
    #[getter]
    fn test_tasks(&self) -> Vec<Vec<f64>> {
        self.mdp.test_tasks.clone()
    }

    /// Starts an episode from `seed`: the start state.
    fn reset(&mut self, seed: u64) -> usize {
        self.env.reset(seed)
    }

    /// Takes `action`: `(next_state, phi, absorbed)`.
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        action: i64,
    ) -> PyResult<(usize, Bound<'py, PyArray1<f64>>, bool)> {
        let a = usize::try_from(action).ok().filter(|&a| a < self.mdp.actions).ok_or_else(|| {
            errors::value(format!("action {action}: this MDP has {} actions", self.mdp.actions))
        })?;
        let mut phi = vec![0.0; self.mdp.features];
        let (s, done) = self.env.step(a, &mut phi);
        Ok((s, phi.into_pyarray(py), done))
    }
}
