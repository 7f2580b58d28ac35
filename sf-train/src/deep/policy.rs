//! The trained SF network as plain f32 arrays: fast single-observation inference for acting and
//! evaluation, and the float reference that quantization (export) is measured against.

use candle_nn::VarMap;

use super::config::{ActionSpace, Head, Layout};
use super::method::Action;
use super::net::NetShape;

/// One dense layer, `y = W x + b`, `W` row-major `[out][in]`.
#[derive(Debug, Clone)]
pub struct DenseF32 {
    /// Weights, `out × in`.
    pub w: Vec<f32>,
    /// Biases.
    pub b: Vec<f32>,
    /// Inputs per row.
    pub cols: usize,
}

impl DenseF32 {
    /// `out = W x + b`, with a ReLU if `relu`.
    pub fn apply(&self, x: &[f32], relu: bool, out: &mut Vec<f32>) {
        out.clear();
        for (row, &b) in self.w.chunks_exact(self.cols).zip(&self.b) {
            let y = row.iter().zip(x).map(|(w, x)| w * x).sum::<f32>() + b;
            out.push(if relu { y.max(0.0) } else { y });
        }
    }
}

/// An SF network in f32.
#[derive(Debug, Clone)]
pub struct SfPolicy {
    /// Shape.
    pub shape: NetShape,
    /// `trunks[t][l]`.
    pub trunks: Vec<Vec<DenseF32>>,
    /// One head per policy, rows `a·d + k`.
    pub heads: Vec<DenseF32>,
    /// For a universal network ψ(s, a, z) ([`NetShape::is_universal`]): the task vectors z the
    /// policy is evaluated at, each appended to the observation. [`SfPolicy::psi`] then returns
    /// one block per candidate, as a network of `candidates.len()` policies would, so GPI over
    /// them is GPI over the candidate set C. Empty for SF-DQN.
    pub candidates: Vec<Vec<f32>>,
}

fn dense(vars: &VarMap, name: &str) -> anyhow::Result<DenseF32> {
    let data = vars.data().lock().map_err(|_| anyhow::anyhow!("poisoned var map"))?;
    let get = |n: String| data.get(&n).cloned().ok_or_else(|| anyhow::anyhow!("checkpoint lacks {n}"));
    let w = get(format!("{name}.weight"))?;
    let b = get(format!("{name}.bias"))?;
    let cols = w.as_tensor().dim(1)?;
    Ok(DenseF32 { w: w.as_tensor().flatten_all()?.to_vec1()?, b: b.as_tensor().to_vec1()?, cols })
}

/// The plain head equal to a dueling one: row `(a, k)` is `A[a,k] − mean_a' A[a',k] + V[k]`, for
/// the weights and the bias alike (both parts are linear in the trunk's output).
fn fold_dueling(adv: &DenseF32, value: &DenseF32, actions: usize) -> DenseF32 {
    let (cols, d) = (adv.cols, value.b.len());
    let fold = |a_part: &[f32], v_part: &[f32], width: usize| -> Vec<f32> {
        let at = |a: usize, i: usize| f64::from(a_part[a * d * width + i]);
        // offset[k·width + c] = V[k, c] − mean_a A[a, k, c]; row (a, k) is A[a, k] + offset[k].
        let offset: Vec<f64> = (0..d * width)
            .map(|i| f64::from(v_part[i]) - (0..actions).map(|a| at(a, i)).sum::<f64>() / actions as f64)
            .collect();
        (0..actions)
            .flat_map(|a| offset.iter().enumerate().map(move |(i, o)| (at(a, i) + o) as f32))
            .collect()
    };
    DenseF32 { w: fold(&adv.w, &value.w, cols), b: fold(&adv.b, &value.b, 1), cols }
}

impl SfPolicy {
    /// An untrained network of `shape`, its weights drawn from `seed` as training starts them
    /// ([`super::net::seeded_init`]): for tests of the device path that need no learning.
    pub fn untrained(shape: &NetShape, seed: u64) -> anyhow::Result<SfPolicy> {
        let vars = VarMap::new();
        super::net::SfNet::new(&vars, shape.clone())?;
        super::net::seeded_init(&vars, seed)?;
        SfPolicy::from_vars(&vars, shape)
    }

    /// Copies the weights out of a var map. Dueling heads are folded into the equivalent plain
    /// heads (see [`Head::Dueling`]), so the result is always plain.
    pub fn from_vars(vars: &VarMap, shape: &NetShape) -> anyhow::Result<SfPolicy> {
        let trunks = (0..shape.trunks())
            .map(|t| (0..shape.hidden.len()).map(|l| dense(vars, &format!("trunk{t}.{l}"))).collect())
            .collect::<anyhow::Result<_>>()?;
        let heads = (0..shape.policies)
            .map(|j| {
                let adv = dense(vars, &format!("head{j}"))?;
                Ok(match shape.head {
                    Head::Plain => adv,
                    Head::Dueling => fold_dueling(&adv, &dense(vars, &format!("value{j}"))?, shape.actions),
                })
            })
            .collect::<anyhow::Result<_>>()?;
        Ok(SfPolicy {
            shape: NetShape { head: Head::Plain, ..shape.clone() },
            trunks,
            heads,
            candidates: Vec::new(),
        })
    }

    /// A universal network evaluated at the candidate task vectors `zs` (see
    /// [`SfPolicy::candidates`]); `zs` must have the network's task width.
    pub fn with_candidates(&self, zs: &[Vec<f64>]) -> anyhow::Result<SfPolicy> {
        let width = self.shape.task_inputs;
        anyhow::ensure!(width > 0, "candidate task vectors need a universal network (USFA)");
        if let Some(z) = zs.iter().find(|z| z.len() != width) {
            anyhow::bail!("a candidate task vector has {} entries, the network takes {width}", z.len());
        }
        let candidates = zs.iter().map(|z| z.iter().map(|&v| v as f32).collect()).collect();
        Ok(SfPolicy { candidates, ..self.clone() })
    }

    /// How many ψ blocks [`SfPolicy::psi`] returns: the policies, or for a universal network the
    /// candidates.
    pub fn blocks(&self) -> usize {
        if self.shape.is_universal() {
            self.candidates.len()
        } else {
            self.heads.len()
        }
    }

    /// Ψ̂(obs) flattened `(j·A + a)·d + k`.
    pub fn psi(&self, obs: &[f64]) -> Vec<f32> {
        let x: Vec<f32> = obs.iter().map(|&v| v as f32).collect();
        if self.shape.is_universal() {
            let mut out = Vec::with_capacity(self.blocks() * self.shape.actions * self.shape.features);
            for j in 0..self.candidates.len() {
                out.extend(self.psi_of_f32(j, &x));
            }
            return out;
        }
        let shared = matches!(self.shape.layout, Layout::Shared).then(|| self.trunk_out(0, &x));
        let mut out = Vec::with_capacity(self.shape.policies * self.shape.actions * self.shape.features);
        let mut y = Vec::new();
        for (j, head) in self.heads.iter().enumerate() {
            let own;
            let h: &[f32] = match &shared {
                Some(h) => h,
                None => {
                    own = self.trunk_out(j, &x);
                    &own
                }
            };
            head.apply(h, false, &mut y);
            out.extend_from_slice(&y);
        }
        out
    }

    /// Policy `j`'s `ψ̂_j(obs, ·)` alone, flattened `a·d + k`: one trunk and one head, for callers
    /// that follow a single source policy.
    /// For a universal network, `j` indexes the candidates.
    pub fn psi_of(&self, j: usize, obs: &[f64]) -> Vec<f32> {
        let x: Vec<f32> = obs.iter().map(|&v| v as f32).collect();
        self.psi_of_f32(j, &x)
    }

    fn psi_of_f32(&self, j: usize, x: &[f32]) -> Vec<f32> {
        let mut y = Vec::new();
        if self.shape.is_universal() {
            let input: Vec<f32> = x.iter().chain(&self.candidates[j]).copied().collect();
            self.heads[0].apply(&self.trunk_out(0, &input), false, &mut y);
            return y;
        }
        let t = if matches!(self.shape.layout, Layout::Shared) { 0 } else { j };
        self.heads[j].apply(&self.trunk_out(t, x), false, &mut y);
        y
    }

    /// Trunk `t`'s output for input `x`.
    fn trunk_out(&self, t: usize, x: &[f32]) -> Vec<f32> {
        let (mut a, mut b) = (x.to_vec(), Vec::new());
        for layer in &self.trunks[t] {
            layer.apply(&a, true, &mut b);
            std::mem::swap(&mut a, &mut b);
        }
        a
    }
}

/// `ψ̂_j(a)ᵀ w` from the flat `[policy][action][feature]` ψ.
pub fn q_of(psi: &[f32], actions: usize, features: usize, w: &[f64], j: usize, a: usize) -> f64 {
    let row = &psi[(j * actions + a) * features..][..features];
    row.iter().zip(w).map(|(p, w)| f64::from(*p) * w).sum()
}

/// `max_j ψ_j(s, action)ᵀw`: the GPI value of one action over `policies`.
pub fn gpi_value(
    psi: &[f32],
    actions: usize,
    features: usize,
    w: &[f64],
    policies: impl Iterator<Item = usize>,
    action: usize,
) -> f64 {
    policies.map(|j| q_of(psi, actions, features, w, j, action)).fold(f64::NEG_INFINITY, f64::max)
}

/// The coefficients of `Q_j(s, a) = ψ̂_j(s, a)ᵀ w` in the quadratic action basis, from a
/// continuous network's flat ψ (whose "actions" are the 6 basis functions).
pub fn box_coefficients(psi: &[f32], features: usize, w: &[f64], j: usize) -> [f64; 6] {
    std::array::from_fn(|k| q_of(psi, 6, features, w, j, k))
}

/// The continuous GPI step in f64: `(policy, action, q)` of `argmax_{a ∈ [−1,1]²} max_j Q_j(s, a)`,
/// each policy's box maximum exact ([`crate::lq::greedy::box_max_quadratic_2d`]); ties to the
/// lowest policy.
pub fn gpi_box(
    psi: &[f32],
    features: usize,
    w: &[f64],
    policies: impl Iterator<Item = usize>,
) -> (usize, [f64; 2], f64) {
    let mut best = (0, [0.0; 2], f64::NEG_INFINITY);
    for j in policies {
        let (a, q) = crate::lq::greedy::box_max_quadratic_2d(box_coefficients(psi, features, w, j));
        if q > best.2 {
            best = (j, a, q);
        }
    }
    best
}

/// The GPI action of a network whose actions are of kind `space`: `(block, action)` of
/// [`gpi_argmax`] over the `actions` indices, or of [`gpi_box`] over the torque box.
pub fn gpi_action(
    space: ActionSpace,
    psi: &[f32],
    actions: usize,
    features: usize,
    w: &[f64],
    policies: impl Iterator<Item = usize>,
) -> (usize, Action) {
    match space {
        ActionSpace::Discrete => {
            let (j, a, _) = gpi_argmax(psi, actions, features, w, policies);
            (j, Action::Index(a))
        }
        ActionSpace::Continuous => {
            let (j, a, _) = gpi_box(psi, features, w, policies);
            (j, Action::Box(a))
        }
    }
}

/// `Q_j(a) = ψ̂_j(a)ᵀ w` for the listed policies: `(policy, action, q)` of the GPI argmax, ties to
/// the lowest action then the lowest policy.
pub fn gpi_argmax(
    psi: &[f32],
    actions: usize,
    features: usize,
    w: &[f64],
    policies: impl Iterator<Item = usize>,
) -> (usize, usize, f64) {
    let mut best = (0, 0, f64::NEG_INFINITY);
    for j in policies {
        for a in 0..actions {
            let q = q_of(psi, actions, features, w, j, a);
            if q > best.2 || (q == best.2 && a < best.1) {
                best = (j, a, q);
            }
        }
    }
    best
}

#[cfg(test)]
mod tests {
    use candle_core::{Device, Tensor};

    use super::*;
    use crate::deep::net::{seeded_init, SfNet};

    /// The folded plain heads compute what candle's dueling forward computes.
    #[test]
    fn a_folded_dueling_head_equals_the_dueling_network() {
        for (head, layout) in [
            (Head::Dueling, Layout::Shared),
            (Head::Dueling, Layout::PerPolicy),
            (Head::Plain, Layout::Shared),
        ] {
            let shape = NetShape {
                inputs: 6,
                hidden: vec![8, 8],
                policies: 3,
                actions: 9,
                features: 12,
                layout,
                head,
                task_inputs: 0,
                action_space: Default::default(),
            };
            let vars = VarMap::new();
            let net = SfNet::new(&vars, shape.clone()).unwrap();
            seeded_init(&vars, 7).unwrap();
            let policy = SfPolicy::from_vars(&vars, &shape).unwrap();
            assert_eq!(policy.shape.head, Head::Plain);
            for i in 0..5 {
                let obs: Vec<f64> = (0..6).map(|k| ((i * 6 + k) as f64 * 0.7).sin() * 2.0).collect();
                let x =
                    Tensor::from_vec(obs.iter().map(|&v| v as f32).collect::<Vec<_>>(), (1, 6), &Device::Cpu)
                        .unwrap();
                let want: Vec<f32> = net.forward(&x).unwrap().flatten_all().unwrap().to_vec1().unwrap();
                let got = policy.psi(&obs);
                assert_eq!(got.len(), want.len());
                for (j, slice) in got.chunks_exact(9 * 12).enumerate() {
                    assert_eq!(policy.psi_of(j, &obs), slice, "psi_of({j}) is psi's slice");
                }
                for (g, w) in got.iter().zip(&want) {
                    assert!((g - w).abs() < 1e-5, "{head:?} {layout:?}: {g} vs {w}");
                }
            }
        }
    }

    /// A universal policy's blocks are the network at `[obs; z_c]` for each candidate, and a
    /// candidate width other than the network's is refused by name.
    #[test]
    fn a_universal_view_evaluates_the_network_at_each_candidate() {
        let shape = NetShape {
            inputs: 6 + 12,
            hidden: vec![8, 8],
            policies: 1,
            actions: 9,
            features: 12,
            layout: Layout::Shared,
            head: Head::Plain,
            task_inputs: 12,
            action_space: Default::default(),
        };
        let vars = VarMap::new();
        let net = SfNet::new(&vars, shape.clone()).unwrap();
        seeded_init(&vars, 3).unwrap();
        let policy = SfPolicy::from_vars(&vars, &shape).unwrap();
        let zs: Vec<Vec<f64>> =
            (0..3).map(|c| (0..12).map(|k| ((c * 12 + k) as f64).cos()).collect()).collect();
        let view = policy.with_candidates(&zs).unwrap();
        assert_eq!(view.blocks(), 3);
        let obs: Vec<f64> = (0..6).map(|k| (k as f64 * 0.9).sin()).collect();
        let got = view.psi(&obs);
        assert_eq!(got.len(), 3 * 108);
        for (c, z) in zs.iter().enumerate() {
            let x: Vec<f32> = obs.iter().chain(z).map(|&v| v as f32).collect();
            let want: Vec<f32> = net
                .forward(&Tensor::from_vec(x, (1, 18), &Device::Cpu).unwrap())
                .unwrap()
                .flatten_all()
                .unwrap()
                .to_vec1()
                .unwrap();
            for (g, w) in got[c * 108..(c + 1) * 108].iter().zip(&want) {
                assert!((g - w).abs() < 1e-5, "candidate {c}: {g} vs {w}");
            }
            assert_eq!(view.psi_of(c, &obs), &got[c * 108..(c + 1) * 108]);
        }
        let err = policy.with_candidates(&[vec![1.0; 11]]).unwrap_err().to_string();
        assert!(err.contains("has 11 entries, the network takes 12"), "{err}");
        assert!(SfPolicy { shape: NetShape { task_inputs: 0, ..shape }, ..policy }
            .with_candidates(&zs)
            .is_err());
    }
}
