//! The SF network in candle: observation → Ψ̂ ∈ R^{P×A×d}, one A×d head per policy on a shared
//! trunk (or one trunk per policy).

use candle_core::{DType, Device, Module, Result, Tensor};
use candle_nn::{linear, Linear, VarBuilder, VarMap};

use super::config::{ActionSpace, Head, Layout};

/// Shapes of an SF network.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct NetShape {
    /// Observation length.
    pub inputs: usize,
    /// Hidden widths of each trunk.
    pub hidden: Vec<usize>,
    /// Number of policies P.
    pub policies: usize,
    /// Actions A.
    pub actions: usize,
    /// Features d.
    pub features: usize,
    /// Shared or per-policy trunk.
    pub layout: Layout,
    /// Plain or dueling heads (checkpoints written before heads had a choice are plain).
    #[serde(default)]
    pub head: Head,
    /// Of the `inputs`, how many at the end are a task vector z rather than the observation: 0
    /// for SF-DQN, the feature count for a universal network ψ(s, a, z) (USFA), which has one
    /// policy and takes `[observation; z]`.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub task_inputs: usize,
    /// Discrete, or continuous: then `actions` counts the basis functions of the action box
    /// (6, the quadratic basis) and each head's `actions × d` outputs are ψ's coefficients.
    #[serde(default, skip_serializing_if = "ActionSpace::is_discrete")]
    pub action_space: ActionSpace,
}

fn is_zero(n: &usize) -> bool {
    *n == 0
}

impl NetShape {
    /// A continuous reacher network: the 6 observation inputs, one shared trunk of `hidden`,
    /// `policies` plain heads of ψ's coefficients in the quadratic action basis (6 × 12).
    pub fn continuous_reacher(hidden: Vec<usize>, policies: usize) -> NetShape {
        use crate::reacher::config::{FEATURES, OBS_DIM};
        NetShape {
            inputs: OBS_DIM,
            hidden,
            policies,
            actions: sf_infer::action_box::COEFFICIENTS,
            features: FEATURES,
            layout: Layout::Shared,
            head: Head::Plain,
            task_inputs: 0,
            action_space: ActionSpace::Continuous,
        }
    }

    /// Number of trunks: 1 shared or one per policy.
    pub fn trunks(&self) -> usize {
        match self.layout {
            Layout::Shared => 1,
            Layout::PerPolicy => self.policies,
        }
    }

    /// True for a universal network ψ(s, a, z).
    pub fn is_universal(&self) -> bool {
        self.task_inputs > 0
    }

    /// The observation's length: the inputs that are not the task vector.
    pub fn obs_inputs(&self) -> usize {
        self.inputs - self.task_inputs
    }
}

/// The network; its variables live in a [`VarMap`] named `trunk{t}.{l}`, `head{j}` and, for
/// dueling heads, `value{j}`.
pub struct SfNet {
    /// Its shape.
    pub shape: NetShape,
    trunks: Vec<Vec<Linear>>,
    heads: Vec<Linear>,
    values: Vec<Linear>,
}

impl SfNet {
    /// A freshly initialised network whose variables are registered in `vars`.
    pub fn new(vars: &VarMap, shape: NetShape) -> Result<SfNet> {
        let vb = VarBuilder::from_varmap(vars, DType::F32, &Device::Cpu);
        let mut trunks = Vec::new();
        for t in 0..shape.trunks() {
            let mut layers = Vec::new();
            let mut width = shape.inputs;
            for (l, &h) in shape.hidden.iter().enumerate() {
                layers.push(linear(width, h, vb.pp(format!("trunk{t}.{l}")))?);
                width = h;
            }
            trunks.push(layers);
        }
        let h = shape.hidden.last().copied().unwrap_or(shape.inputs);
        let heads = (0..shape.policies)
            .map(|j| linear(h, shape.actions * shape.features, vb.pp(format!("head{j}"))))
            .collect::<Result<_>>()?;
        let values = match shape.head {
            Head::Plain => Vec::new(),
            Head::Dueling => (0..shape.policies)
                .map(|j| linear(h, shape.features, vb.pp(format!("value{j}"))))
                .collect::<Result<_>>()?,
        };
        Ok(SfNet { shape, trunks, heads, values })
    }

    fn trunk(&self, t: usize, x: &Tensor) -> Result<Tensor> {
        self.trunks[t].iter().try_fold(x.clone(), |h, l| l.forward(&h)?.relu())
    }

    /// `[B, inputs] → [B, P, A, d]`.
    pub fn forward(&self, obs: &Tensor) -> Result<Tensor> {
        let b = obs.dim(0)?;
        let s = &self.shape;
        let shared = match s.layout {
            Layout::Shared => Some(self.trunk(0, obs)?),
            Layout::PerPolicy => None,
        };
        let outs = (0..s.policies)
            .map(|j| {
                let own;
                let h = match &shared {
                    Some(h) => h,
                    None => {
                        own = self.trunk(j, obs)?;
                        &own
                    }
                };
                let adv = self.heads[j].forward(h)?.reshape((b, s.actions, s.features))?;
                match self.values.get(j) {
                    None => Ok(adv),
                    Some(v) => {
                        let v = v.forward(h)?.reshape((b, 1, s.features))?;
                        adv.broadcast_sub(&adv.mean_keepdim(1)?)?.broadcast_add(&v)
                    }
                }
            })
            .collect::<Result<Vec<_>>>()?;
        Tensor::stack(&outs, 1)
    }
}

/// Copies every variable of `from` into the same-named variable of `to` (a hard target sync).
pub fn copy_vars(from: &VarMap, to: &VarMap) -> Result<()> {
    let src = from.data().lock().map_err(|_| candle_core::Error::Msg("poisoned var map".into()))?;
    let dst = to.data().lock().map_err(|_| candle_core::Error::Msg("poisoned var map".into()))?;
    for (name, var) in src.iter() {
        match dst.get(name) {
            Some(t) => t.set(var.as_tensor())?,
            None => return Err(candle_core::Error::Msg(format!("target network lacks {name}"))),
        }
    }
    Ok(())
}

/// Re-initialises every variable from `seed` (candle's CPU initialisers use an unseedable
/// thread RNG): PyTorch's `Linear` default, `U(−1/√fan_in, 1/√fan_in)` for weights and biases,
/// variables visited in name order so the result depends only on the seed.
pub fn seeded_init(vars: &VarMap, seed: u64) -> Result<()> {
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let data = vars.data().lock().map_err(|_| candle_core::Error::Msg("poisoned var map".into()))?;
    let mut names: Vec<&String> = data.keys().collect();
    names.sort();
    for name in names {
        let base = name.trim_end_matches(".weight").trim_end_matches(".bias");
        let weight = data.get(&format!("{base}.weight")).unwrap_or(&data[name]);
        let fan_in = weight.as_tensor().dims().get(1).copied().unwrap_or(1).max(1);
        let bound = 1.0 / (fan_in as f64).sqrt();
        let var = &data[name];
        let n = var.as_tensor().elem_count();
        let values: Vec<f32> = (0..n).map(|_| rng.random_range(-bound..bound) as f32).collect();
        var.set(&Tensor::from_vec(values, var.as_tensor().shape(), &Device::Cpu)?)?;
    }
    Ok(())
}

/// True if every weight is finite.
pub fn all_finite(vars: &VarMap) -> Result<bool> {
    for v in vars.all_vars() {
        let s = v.as_tensor().abs()?.sum_all()?.to_scalar::<f32>()?;
        if !s.is_finite() {
            return Ok(false);
        }
    }
    Ok(true)
}
