//! `sf_gpi.Model`: a blob, validated once by `sf-infer`, and its decisions on the same
//! integers as the device. Nothing numeric happens here: every call is `sf_infer::Model`'s.

use std::path::PathBuf;

use numpy::ndarray::{Array1, Array2};
use numpy::{IntoPyArray, PyArray1, PyArray2, PyReadonlyArray1, PyReadonlyArray2};
use pyo3::prelude::*;
use pyo3::types::PyBytes;
use sf_infer::{Input, ModelKind};
use sf_train::quant::report::{HostFolded, HostScratch};

use crate::errors;

/// A validated sf-infer blob (`.sfb`): its dimensions, costs and integer decisions.
///
/// Load one with `Model.load(path)` or `Model.from_bytes(b)`. Every decision is computed by
/// the Rust crate `sf-infer`, the same code the firmware runs, on the same int16 inputs, so
/// the integers equal the device's. Tasks are int16 `w` in the blob's `w_frac_bits`
/// (`Model.task`, or `Model.task_from_f64` for floats); observations int16 in its
/// `obs_frac_bits` (`Model.observation_from_f64` for floats); a tabular model takes a state
/// index instead. Q values are raw integers with `q_frac_bits` fractional bits.
#[pyclass(module = "sf_gpi", frozen)]
pub struct Model {
    // `model` borrows `bytes`; see `Model::parse`.
    model: sf_infer::Model<'static>,
    bytes: Box<[u8]>,
}

/// A task `w` checked against a model's number of features (`Model.task`).
#[pyclass(module = "sf_gpi", frozen)]
#[derive(Clone)]
pub struct Task {
    pub(crate) task: sf_infer::Task,
}

/// A task folded into a model's heads (`Model.fold`): decisions from it skip ψ, as the
/// firmware's default mode does.
#[pyclass(module = "sf_gpi", frozen)]
pub struct FoldedTask {
    folded: Box<HostFolded>,
}

/// Batched decisions: actions, policies and raw Q, one entry per input.
type Decisions<'py> = (Bound<'py, PyArray1<u8>>, Bound<'py, PyArray1<u8>>, Bound<'py, PyArray1<i64>>);

impl Model {
    fn parse(bytes: Vec<u8>) -> PyResult<Model> {
        let bytes = bytes.into_boxed_slice();
        // SAFETY: the slice lives on the heap in `bytes`, which this struct owns and never
        // mutates or moves out of; the heap block does not move when the struct does, and
        // `model` (plain borrows, no Drop) is never handed out beyond `&self`. So the borrow
        // is valid for as long as anyone can reach it.
        #[allow(unsafe_code)]
        let view: &'static [u8] = unsafe { &*(bytes.as_ref() as *const [u8]) };
        let model = sf_infer::Model::from_bytes(view).map_err(errors::infer)?;
        Ok(Model { model, bytes })
    }

    /// The model's input for a Python value: a state index (tabular) or an int16 observation.
    fn with_input<T>(
        &self,
        input: &Bound<'_, PyAny>,
        f: impl FnOnce(Input<'_>) -> PyResult<T>,
    ) -> PyResult<T> {
        if self.model.kind() == ModelKind::Tabular {
            let s: u32 = input.extract().map_err(|_| {
                errors::value("a tabular model decides on a state index (a non-negative int)")
            })?;
            return f(Input::State(s));
        }
        let obs: Vec<i16> = input.extract().map_err(|_| {
            errors::value(format!(
                "the observation must be a sequence of {} int16 values (use observation_from_f64 for floats)",
                self.model.observation_len().unwrap_or(0)
            ))
        })?;
        self.check_obs_len(obs.len())?;
        f(Input::Observation(&obs))
    }

    fn check_obs_len(&self, n: usize) -> PyResult<()> {
        match self.model.observation_len() {
            Some(want) if want != n => {
                Err(errors::value(format!("observation has {n} values; this model takes {want}")))
            }
            _ => Ok(()),
        }
    }

    fn inspect_value(&self) -> serde_json::Value {
        let r = sf_train::inspect::inspect_bytes("<bytes>", &self.bytes);
        serde_json::Value::Object(r.details)
    }

    fn discrete_only(&self) -> PyResult<()> {
        if self.model.kind() == ModelKind::Continuous {
            return Err(errors::infer(sf_infer::Error::ActionSpaceMismatch));
        }
        Ok(())
    }

    /// The observations of a 2-D array, each row checked for length.
    fn rows<'a>(&self, obs: &'a PyReadonlyArray2<'_, i16>) -> PyResult<numpy::ndarray::ArrayView2<'a, i16>> {
        let a = obs.as_array();
        if self.model.kind() == ModelKind::Tabular {
            return Err(errors::value(
                "a tabular model takes a 1-D array of state indices, not observations",
            ));
        }
        self.check_obs_len(a.ncols())?;
        Ok(a)
    }
}

#[pymethods]
impl Model {
    /// Reads and validates a blob file. `OSError` if it cannot be read, `ValueError` naming the
    /// first thing wrong with its bytes otherwise.
    #[staticmethod]
    fn load(path: PathBuf) -> PyResult<Model> {
        let bytes = std::fs::read(&path).map_err(|e| errors::io(&path, &e))?;
        Model::parse(bytes)
            .map_err(|e| Python::attach(|py| errors::value(format!("{}: {}", path.display(), e.value(py)))))
    }

    /// Validates a blob held in memory (`bytes`); `ValueError` naming what is wrong.
    #[staticmethod]
    fn from_bytes(b: &[u8]) -> PyResult<Model> {
        Model::parse(b.to_vec())
    }

    /// The blob's bytes.
    fn to_bytes<'py>(&self, py: Python<'py>) -> Bound<'py, PyBytes> {
        PyBytes::new(py, &self.bytes)
    }

    /// The model kind: "tabular", "mlp", "mlp16", "universal" or "continuous".
    #[getter]
    fn kind(&self) -> String {
        format!("{:?}", self.model.kind()).to_lowercase()
    }

    /// Number of source policies P (for a universal model its GPI candidates, J + 1).
    #[getter]
    fn policies(&self) -> usize {
        self.model.policies()
    }

    /// Number of discrete actions A; `None` for a continuous model (its actions are a box).
    #[getter]
    fn actions(&self) -> Option<usize> {
        (self.model.kind() != ModelKind::Continuous).then(|| self.model.actions())
    }

    /// Number of features d: the length of w.
    #[getter]
    fn features(&self) -> usize {
        self.model.features()
    }

    /// Number of states of a tabular model; `None` otherwise.
    #[getter]
    fn states(&self) -> Option<usize> {
        match &self.model {
            sf_infer::Model::Tabular(m) => Some(m.states()),
            _ => None,
        }
    }

    /// The length of an observation; `None` for a tabular model (it takes a state index).
    #[getter]
    fn observation_len(&self) -> Option<usize> {
        self.model.observation_len()
    }

    /// Fractional bits of an observation; `None` for a tabular model.
    #[getter]
    fn obs_frac_bits(&self) -> Option<u8> {
        self.model.obs_frac_bits()
    }

    /// Fractional bits of the task weights w.
    #[getter]
    fn w_frac_bits(&self) -> u8 {
        self.model.w_frac_bits()
    }

    /// Fractional bits of ψ.
    #[getter]
    fn psi_frac_bits(&self) -> u8 {
        self.model.psi_frac_bits()
    }

    /// Fractional bits of a raw Q value: `psi_frac_bits + w_frac_bits`.
    #[getter]
    fn q_frac_bits(&self) -> u8 {
        self.model.q_frac_bits()
    }

    /// Integer multiply-accumulates per `gpi` call (unfolded task).
    #[getter]
    fn macs_per_decision(&self) -> usize {
        self.model.macs_per_decision()
    }

    /// Integer multiply-accumulates per `gpi_folded` call.
    #[getter]
    fn macs_per_decision_folded(&self) -> usize {
        self.model.macs_per_decision_folded()
    }

    /// Flash the blob takes on a device, in bytes (its length), as `sf-train inspect` reports.
    #[getter]
    fn flash_bytes(&self) -> usize {
        self.bytes.len()
    }

    /// RAM buffers a decision needs, as `sf-train inspect` reports them: a dict with
    /// `scratch`, `task`, `folded_task`, `unfolded_total`, `folded_total` (bytes).
    #[getter]
    fn ram_bytes(&self, py: Python<'_>) -> PyResult<Py<PyAny>> {
        crate::json::to_py(py, &self.inspect_value()["ram_bytes"])
    }

    /// Everything `sf-train inspect --json` reports on this blob, as a dict.
    fn inspect(&self, py: Python<'_>) -> PyResult<Py<PyAny>> {
        crate::json::to_py(py, &self.inspect_value())
    }

    /// A task from raw int16 weights in the blob's `w_frac_bits`, as `Model::task`:
    /// `ValueError` if its length is not `features`.
    fn task(&self, w: Vec<i16>) -> PyResult<Task> {
        if w.len() != self.model.features() {
            return Err(errors::value(format!(
                "task has {} weights; this model has {} features",
                w.len(),
                self.model.features()
            )));
        }
        self.model.task(&w).map(|task| Task { task }).map_err(errors::infer)
    }

    /// A task from float weights, quantized as the host does (round to nearest in
    /// `w_frac_bits`); a weight that is not finite or does not fit is a `ValueError`, never
    /// saturated (it would be another task).
    fn task_from_f64(&self, w: Vec<f64>) -> PyResult<Task> {
        let raw = sf_train::quant::w_fixed(&w, self.model.w_frac_bits()).map_err(errors::train)?;
        self.task(raw)
    }

    /// An int16 observation from floats, quantized as the host does before it sends one to
    /// the device (round to nearest in `obs_frac_bits`, saturating at the int16 range as
    /// `docs/PROTOCOL.md` documents); NaN or ±inf is a `ValueError` naming the entry.
    fn observation_from_f64(&self, obs: Vec<f64>) -> PyResult<Vec<i16>> {
        let Some(frac) = self.model.obs_frac_bits() else {
            return Err(errors::value("a tabular model takes a state index, not an observation"));
        };
        self.check_obs_len(obs.len())?;
        obs.iter()
            .enumerate()
            .map(|(i, &x)| {
                sf_infer::quantize::to_fixed_i16(x, frac)
                    .map_err(|e| errors::infer_at(&format!("observation[{i}] = {x}"), e))
            })
            .collect()
    }

    /// Folds `task` into the heads (`Model::fold_task`) for `gpi_folded`.
    fn fold(&self, task: &Task) -> PyResult<FoldedTask> {
        let mut folded = Box::new(HostFolded::new());
        self.model.fold_task(&task.task, &mut *folded).map_err(errors::infer)?;
        Ok(FoldedTask { folded })
    }

    /// GPI on one input: `(action, policy, q)` with `action = argmax_a max_j ψ_j(s, a)ᵀ w`,
    /// ties to the lowest action then policy, `q` raw with `q_frac_bits`. The input is an int16
    /// observation (a state index for a tabular model).
    fn gpi(&self, obs: &Bound<'_, PyAny>, task: &Task) -> PyResult<(u8, u8, i64)> {
        self.discrete_only()?;
        let mut scratch = HostScratch::new();
        let d =
            self.with_input(obs, |i| self.model.gpi(i, &task.task, &mut scratch).map_err(errors::infer))?;
        Ok((d.action, d.policy, d.q))
    }

    /// `gpi` from a folded task: what the firmware computes in its default mode.
    fn gpi_folded(&self, obs: &Bound<'_, PyAny>, folded: &FoldedTask) -> PyResult<(u8, u8, i64)> {
        self.discrete_only()?;
        let mut scratch = HostScratch::new();
        let d = self.with_input(obs, |i| {
            self.model.gpi_folded(i, &*folded.folded, &mut scratch).map_err(errors::infer)
        })?;
        Ok((d.action, d.policy, d.q))
    }

    /// The continuous greedy step of a continuous model: `((x, y), policy, q, eps_argmax)`,
    /// the action in Q12 (4096 is 1.0) inside `[-1, 1]²`.
    fn decide_continuous(&self, obs: &Bound<'_, PyAny>, task: &Task) -> PyResult<((i16, i16), u8, i64, i64)> {
        let mut scratch = HostScratch::new();
        let d = self.with_input(obs, |i| {
            self.model.decide_continuous(i, &task.task, &mut scratch).map_err(errors::infer)
        })?;
        Ok(((d.action[0], d.action[1]), d.policy, d.q, d.eps_argmax))
    }

    /// `decide_continuous` from a folded task.
    fn decide_continuous_folded(
        &self,
        obs: &Bound<'_, PyAny>,
        folded: &FoldedTask,
    ) -> PyResult<((i16, i16), u8, i64, i64)> {
        let mut scratch = HostScratch::new();
        let d = self.with_input(obs, |i| {
            self.model.decide_continuous_folded(i, &*folded.folded, &mut scratch).map_err(errors::infer)
        })?;
        Ok(((d.action[0], d.action[1]), d.policy, d.q, d.eps_argmax))
    }

    /// `Q_policy(s, a) = ψ_policy(s, a)ᵀ w` for every action, raw with `q_frac_bits`, for a 2-D
    /// int16 array of observations (one per row): an int64 array `[N, A]`, computed in Rust
    /// with no Python loop. (For a continuous model, the rows are its basis coefficients.)
    fn q_values<'py>(
        &self,
        py: Python<'py>,
        policy: usize,
        observations: PyReadonlyArray2<'py, i16>,
        task: &Task,
    ) -> PyResult<Bound<'py, PyArray2<i64>>> {
        let obs = self.rows(&observations)?;
        let a = self.model.actions();
        let mut out = Array2::<i64>::zeros((obs.nrows(), a));
        let mut scratch = HostScratch::new();
        let mut buf = vec![0i64; a];
        for (r, row) in obs.outer_iter().enumerate() {
            let row = row.to_vec();
            self.model
                .q_values(policy, Input::Observation(&row), &task.task, &mut scratch, &mut buf)
                .map_err(|e| errors::infer_at(&format!("observations[{r}]"), e))?;
            out.row_mut(r).iter_mut().zip(&buf).for_each(|(o, &q)| *o = q);
        }
        Ok(out.into_pyarray(py))
    }

    /// Batched `gpi` over a 2-D int16 array of observations `[N, inputs]`: three arrays
    /// `(actions uint8[N], policies uint8[N], q int64[N])`, computed in Rust with no Python
    /// loop. `task` is a `Task`, or a `FoldedTask` for the firmware's folded decisions.
    fn gpi_batch<'py>(
        &self,
        py: Python<'py>,
        observations: PyReadonlyArray2<'py, i16>,
        task: &Bound<'py, PyAny>,
    ) -> PyResult<Decisions<'py>> {
        self.discrete_only()?;
        let obs = self.rows(&observations)?;
        let plain = task.downcast::<Task>().ok().map(|t| t.get().task);
        let folded = task.downcast::<FoldedTask>().ok();
        if plain.is_none() && folded.is_none() {
            return Err(errors::value("task must be a Task (Model.task) or a FoldedTask (Model.fold)"));
        }
        let n = obs.nrows();
        let (mut actions, mut policies, mut qs) = (Array1::zeros(n), Array1::zeros(n), Array1::zeros(n));
        let mut scratch = HostScratch::new();
        for (r, row) in obs.outer_iter().enumerate() {
            let row = row.to_vec();
            let input = Input::Observation(&row);
            let d = match (&plain, &folded) {
                (Some(t), _) => self.model.gpi(input, t, &mut scratch),
                (None, Some(f)) => self.model.gpi_folded(input, &*f.get().folded, &mut scratch),
                (None, None) => Err(sf_infer::Error::NoTask),
            }
            .map_err(|e| errors::infer_at(&format!("observations[{r}]"), e))?;
            actions[r] = d.action;
            policies[r] = d.policy;
            qs[r] = d.q;
        }
        Ok((actions.into_pyarray(py), policies.into_pyarray(py), qs.into_pyarray(py)))
    }

    /// Batched `gpi` of a tabular model over a 1-D array of state indices.
    fn gpi_states<'py>(
        &self,
        py: Python<'py>,
        states: PyReadonlyArray1<'py, u32>,
        task: &Task,
    ) -> PyResult<Decisions<'py>> {
        if self.model.kind() != ModelKind::Tabular {
            return Err(errors::value("gpi_states is for tabular models; use gpi_batch with observations"));
        }
        let s = states.as_array();
        let n = s.len();
        let (mut actions, mut policies, mut qs) = (Array1::zeros(n), Array1::zeros(n), Array1::zeros(n));
        let mut scratch = HostScratch::new();
        for (r, &state) in s.iter().enumerate() {
            let d = self
                .model
                .gpi(Input::State(state), &task.task, &mut scratch)
                .map_err(|e| errors::infer_at(&format!("states[{r}]"), e))?;
            actions[r] = d.action;
            policies[r] = d.policy;
            qs[r] = d.q;
        }
        Ok((actions.into_pyarray(py), policies.into_pyarray(py), qs.into_pyarray(py)))
    }

    fn __repr__(&self) -> String {
        format!(
            "Model(kind={:?}, policies={}, actions={}, features={}, flash_bytes={})",
            self.kind(),
            self.policies(),
            self.actions().map_or("None".into(), |a| a.to_string()),
            self.features(),
            self.bytes.len()
        )
    }
}

#[pymethods]
impl Task {
    /// The raw int16 weights.
    #[getter]
    fn w(&self) -> Vec<i16> {
        self.task.w().to_vec()
    }

    fn __len__(&self) -> usize {
        self.task.len()
    }

    fn __repr__(&self) -> String {
        format!("Task(w={:?})", self.task.w())
    }
}

#[pymethods]
impl FoldedTask {
    /// The raw int16 weights this was folded from.
    #[getter]
    fn w(&self) -> Vec<i16> {
        self.folded.task().map(|t| t.w().to_vec()).unwrap_or_default()
    }

    fn __repr__(&self) -> String {
        format!("FoldedTask(w={:?})", self.w())
    }
}
