//! The SF-DQN update in plain Rust: forward, backward and Adam for the plain-head SF network,
//! written for its one job instead of through a general tensor library.
//!
//! Why it exists: through candle an update of `configs/reacher.toml` (batch 32, 4 policies,
//! 9 actions × 12 features) spends most of its time in per-op dispatch and allocation and in
//! work the loss never uses. This module does the same math with what the loss needs:
//!
//! - **Sparse online head.** The loss reads `ψ̂_j(s, a)` only at the sampled action, so the
//!   online forward computes those `d` rows of each head (12 of 108), and the head backward
//!   touches only them.
//! - **Folded greedy target.** The bootstrap action is `argmax_a ψ̂⁻_j(s', a)ᵀ w_j`. Its scores
//!   are a linear map of the trunk's output, `M_j h + β_j` with `M_j[a] = Σ_k w_j[k] W⁻_j[a·d+k]`,
//!   folded once per target sync (θ⁻ is constant in between); then only the chosen action's `d`
//!   rows are evaluated. For one-hot `w_j` (the training tasks) and for DQN the fold is exact:
//!   `M_j[a]` is a copy of one row.
//! - **Only active policies.** On task i the mask zeroes policies `j > i`; their gradients are
//!   exactly zero, so Adam leaves them (and their moments) exactly as they are, and skipping them
//!   changes nothing.
//! - **Candle's Adam, op for op.** The moment and parameter updates repeat candle's `AdamW`
//!   (weight decay 0) f32 operation by operation, except that subnormal moments and steps are
//!   flushed to zero (see `descend_impl`: they cost microcode assists and cannot move a weight).
//! - **Register-blocked products** for the trunk (forward and backward) and the greedy scores,
//!   compiled for AVX2 + FMA when the CPU has them (checked at run time), plain otherwise.
//!
//! What differs from candle is the summation order inside dot products and matrix products (and
//! FMA where the CPU has it), so the weights agree to rounding, not bit for bit: after 1000
//! updates across task changes and target syncs the largest weight difference is ~2e-6 (the
//! tests in `sfdqn/tests.rs` allow 2e-5). Over a whole run such differences grow as in any
//! chaotic training, so a long run's checkpoint is not candle's, only as good. The candle path
//! stays as the reference (`backend = "candle"`) and is what dueling heads and double targets
//! use; this module does not implement them.
//!
//! Layout: parameters live in one flat vector, policy by policy, so the active ones are a
//! prefix. Trunk weights are stored transposed (`[in][out]`) because the batched trunk products
//! run along the output dimension; head weights keep candle's `[out][in]` because the sparse
//! head reads whole rows. [`FastSf::from_vars`] and [`FastSf::write_vars`] convert to and from
//! the checkpoint's `VarMap` names (`trunk{t}.{l}`, `head{j}`).

use candle_core::{Device, Tensor};
use candle_nn::VarMap;

use super::config::{Head, Layout};
use super::net::NetShape;
use super::replay::Batch;

/// How the loss picks the bootstrap action `a'` at each next state.
#[derive(Debug, Clone, Copy)]
pub enum Bootstrap<'a> {
    /// Greedy for each policy's own `w_j` by the target network (training).
    Greedy,
    /// Fixed actions, `[B][P]` (settling).
    Frozen(&'a [u32]),
    /// A universal network's target: row r's task vector `z_r` (`[B][d]`, also the last `d`
    /// inputs of its observation) picks `argmax_a ψ̂⁻(s'_r, a, z_r)ᵀ z_r`.
    PerRow(&'a [f32]),
}

/// Parameter-shaped arrays by checkpoint name (`trunk{t}.{l}.weight`, …), `[out][in]` layout.
pub type Named = Vec<(String, Vec<f32>)>;

/// Where one dense layer sits in the flat parameter vector.
#[derive(Debug, Clone, Copy)]
struct Dense {
    w: usize,
    b: usize,
    inputs: usize,
    outputs: usize,
}

/// The offsets of every layer, and how many parameters the first `j + 1` policies own.
#[derive(Debug, Clone)]
struct Plan {
    trunks: Vec<Vec<Dense>>,
    heads: Vec<Dense>,
    /// `prefix[j]`: how many parameters policies `0..j` own (their heads and, per-policy, their
    /// trunks; the shared trunk, stored first, counts for every j ≥ 1). Adam runs on
    /// `..prefix[active]`.
    prefix: Vec<usize>,
    len: usize,
}

impl Plan {
    fn new(s: &NetShape) -> Plan {
        let mut len = 0;
        let mut dense = |inputs: usize, outputs: usize| {
            let d = Dense { w: len, b: len + inputs * outputs, inputs, outputs };
            len += inputs * outputs + outputs;
            d
        };
        let mut trunks = Vec::new();
        let mut heads = Vec::new();
        let mut prefix = vec![0];
        let trunk = |dense: &mut dyn FnMut(usize, usize) -> Dense| {
            let mut width = s.inputs;
            s.hidden
                .iter()
                .map(|&h| {
                    let d = dense(width, h);
                    width = h;
                    d
                })
                .collect::<Vec<_>>()
        };
        let h = s.hidden.last().copied().unwrap_or(s.inputs);
        for j in 0..s.policies {
            if j == 0 || s.layout == Layout::PerPolicy {
                trunks.push(trunk(&mut dense));
            }
            let head = dense(h, s.actions * s.features);
            // Policy j's parameters end where its head does.
            prefix.push(head.b + head.outputs);
            heads.push(head);
        }
        Plan { trunks, heads, prefix, len }
    }

    fn trunk_of(&self, j: usize) -> usize {
        if self.trunks.len() == 1 {
            0
        } else {
            j
        }
    }
}

/// Why a network cannot take the fast path.
pub fn unsupported(shape: &NetShape, double_target: bool) -> Option<&'static str> {
    if shape.hidden.is_empty() {
        Some("a trunk without hidden layers")
    } else if shape.head != Head::Plain {
        Some("dueling heads")
    } else if double_target {
        Some("double targets")
    } else if !shape.action_space.is_discrete() {
        Some("continuous actions")
    } else {
        None
    }
}

/// Activations of one trunk on one batch.
#[derive(Debug, Default, Clone)]
struct TrunkActs {
    /// Pre-activations per layer, `[B][out]` (ReLU's gradient passes where `z ≥ 0`, as candle's).
    z: Vec<Vec<f32>>,
    /// Post-ReLU outputs per layer.
    h: Vec<Vec<f32>>,
}

/// Scratch space reused by every update, sized on first use.
#[derive(Debug, Default)]
struct Scratch {
    online: Vec<TrunkActs>,
    target: Vec<TrunkActs>,
    /// `[B][P][d]` output gradient of the loss wrt ψ̂_j(s, a).
    e: Vec<f32>,
    /// Gradient wrt the current trunk layer's output `[B][out]`, and wrt its pre-activation.
    gh: Vec<f32>,
    gz: Vec<f32>,
    /// A trunk layer's weights as `[out][in]`.
    wt: Vec<f32>,
    /// Target scores `[B][P·A]`.
    q: Vec<f32>,
    /// The gradient, laid out as the parameters.
    grad: Vec<f32>,
    /// The batch's actions.
    actions: Vec<u32>,
    /// The batch's observations, the first layer's input.
    obs: Vec<f32>,
    batch: usize,
    active: usize,
}

/// The SF network's online and target parameters, Adam's moments and the folded target heads.
#[derive(Debug)]
pub struct FastSf {
    shape: NetShape,
    plan: Plan,
    online: Vec<f32>,
    target: Vec<f32>,
    m: Vec<f32>,
    v: Vec<f32>,
    step_t: i32,
    /// `w_j`, `[P][d]`.
    w: Vec<f32>,
    /// Folded target scores `M_j`, stored transposed as `[h][P·A]`, and `β_j`, `[P][A]`. For a
    /// universal network, whose task varies by row, the target head itself, transposed
    /// `[h][A·d]`, and its bias.
    fold_w: Vec<f32>,
    fold_b: Vec<f32>,
    s: Scratch,
    fma: bool,
}

/// Adam's constants: candle's `ParamsAdamW` defaults, weight decay 0.
const BETA1: f64 = 0.9;
const BETA2: f64 = 0.999;
const EPS: f64 = 1e-8;

impl FastSf {
    /// The network of `shape` with the weights of `online` and `target` (candle `VarMap`s with
    /// the checkpoint's names) and fresh Adam moments; `tasks` are the `w_j`.
    pub fn from_vars(
        shape: &NetShape,
        tasks: &[Vec<f64>],
        online: &VarMap,
        target: &VarMap,
    ) -> anyhow::Result<FastSf> {
        if let Some(what) = unsupported(shape, false) {
            anyhow::bail!("the fast SF-DQN update does not implement {what}");
        }
        // A universal network's tasks come with each row (`Bootstrap::PerRow`); `tasks` is unused.
        anyhow::ensure!(
            shape.is_universal()
                || (tasks.len() == shape.policies && tasks.iter().all(|w| w.len() == shape.features)),
            "{} task vectors for {} policies of {} features",
            tasks.len(),
            shape.policies,
            shape.features
        );
        let plan = Plan::new(shape);
        let mut f = FastSf {
            shape: shape.clone(),
            online: vec![0.0; plan.len],
            target: vec![0.0; plan.len],
            m: vec![0.0; plan.len],
            v: vec![0.0; plan.len],
            step_t: 0,
            w: tasks.iter().flatten().map(|&x| x as f32).collect(),
            fold_w: Vec::new(),
            fold_b: Vec::new(),
            s: Scratch::default(),
            fma: fma_available(),
            plan,
        };
        f.load(online, false)?;
        f.load(target, true)?;
        f.refold();
        Ok(f)
    }

    /// Uses plain multiply-add even where the CPU has FMA (tests compare both kernels).
    pub fn without_fma(mut self) -> FastSf {
        self.fma = false;
        self
    }

    fn layers(&self) -> Vec<(String, Dense)> {
        let mut out = Vec::new();
        for (t, layers) in self.plan.trunks.iter().enumerate() {
            for (l, d) in layers.iter().enumerate() {
                out.push((format!("trunk{t}.{l}"), *d));
            }
        }
        for (j, d) in self.plan.heads.iter().enumerate() {
            out.push((format!("head{j}"), *d));
        }
        out
    }

    fn is_trunk(name: &str) -> bool {
        name.starts_with("trunk")
    }

    fn load(&mut self, vars: &VarMap, into_target: bool) -> anyhow::Result<()> {
        let data = vars.data().lock().map_err(|_| anyhow::anyhow!("poisoned var map"))?;
        for (name, d) in self.layers() {
            let get = |n: String| -> anyhow::Result<Vec<f32>> {
                let var = data.get(&n).ok_or_else(|| anyhow::anyhow!("the network lacks {n}"))?;
                Ok(var.as_tensor().flatten_all()?.to_vec1::<f32>()?)
            };
            let (w, b) = (get(format!("{name}.weight"))?, get(format!("{name}.bias"))?);
            anyhow::ensure!(
                w.len() == d.inputs * d.outputs && b.len() == d.outputs,
                "{name} has {} weights and {} biases, the shape says {}×{}",
                w.len(),
                b.len(),
                d.outputs,
                d.inputs
            );
            let p = if into_target { &mut self.target } else { &mut self.online };
            if Self::is_trunk(&name) {
                // candle's [out][in] → ours [in][out].
                for o in 0..d.outputs {
                    for i in 0..d.inputs {
                        p[d.w + i * d.outputs + o] = w[o * d.inputs + i];
                    }
                }
            } else {
                p[d.w..d.w + w.len()].copy_from_slice(&w);
            }
            p[d.b..d.b + d.outputs].copy_from_slice(&b);
        }
        Ok(())
    }

    /// Writes the online and target weights into the same-named variables of `online` and
    /// `target` (for checkpoints, evaluation and export, which read `VarMap`s).
    pub fn write_vars(&self, online: &VarMap, target: &VarMap) -> anyhow::Result<()> {
        self.store(online, &self.online)?;
        self.store(target, &self.target)
    }

    fn store(&self, vars: &VarMap, p: &[f32]) -> anyhow::Result<()> {
        let data = vars.data().lock().map_err(|_| anyhow::anyhow!("poisoned var map"))?;
        for (name, d) in self.layers() {
            let w: Vec<f32> = if Self::is_trunk(&name) {
                let mut w = vec![0.0; d.inputs * d.outputs];
                for o in 0..d.outputs {
                    for i in 0..d.inputs {
                        w[o * d.inputs + i] = p[d.w + i * d.outputs + o];
                    }
                }
                w
            } else {
                p[d.w..d.w + d.inputs * d.outputs].to_vec()
            };
            let set = |n: String, v: Vec<f32>, shape: &[usize]| -> anyhow::Result<()> {
                let var = data.get(&n).ok_or_else(|| anyhow::anyhow!("the network lacks {n}"))?;
                var.set(&Tensor::from_vec(v, shape, &Device::Cpu)?)?;
                Ok(())
            };
            set(format!("{name}.weight"), w, &[d.outputs, d.inputs])?;
            set(format!("{name}.bias"), p[d.b..d.b + d.outputs].to_vec(), &[d.outputs])?;
        }
        Ok(())
    }

    /// Hard target sync: θ⁻ ← θ, and the greedy scores refolded.
    pub fn sync_target(&mut self) {
        self.target.copy_from_slice(&self.online);
        self.refold();
    }

    /// `M_j[a] = Σ_k w_j[k] W⁻_j[a·d + k]`, `β_j[a] = Σ_k w_j[k] b⁻_j[a·d + k]`, summed in k order
    /// as candle's `(ψ ⊙ w).sum(d)` does.
    fn refold(&mut self) {
        let (p, a, d) = (self.shape.policies, self.shape.actions, self.shape.features);
        let h = self.plan.heads[0].inputs;
        if self.shape.is_universal() {
            let hd = self.plan.heads[0];
            self.fold_w = vec![0.0; h * a * d];
            for r in 0..a * d {
                for i in 0..h {
                    self.fold_w[i * a * d + r] = self.target[hd.w + r * h + i];
                }
            }
            self.fold_b = self.target[hd.b..hd.b + a * d].to_vec();
            return;
        }
        self.fold_w = vec![0.0; p * a * h];
        self.fold_b = vec![0.0; p * a];
        for j in 0..p {
            let hd = self.plan.heads[j];
            let w = &self.w[j * d..(j + 1) * d];
            for act in 0..a {
                let col = j * a + act;
                let mut bias = 0.0f32;
                for (k, &wk) in w.iter().enumerate() {
                    let r = act * d + k;
                    let row = &self.target[hd.w + r * h..hd.w + (r + 1) * h];
                    for (i, &x) in row.iter().enumerate() {
                        self.fold_w[i * p * a + col] += x * wk;
                    }
                    bias += self.target[hd.b + r] * wk;
                }
                self.fold_b[j * a + act] = bias;
            }
        }
    }

    /// True if every online and target weight is finite.
    pub fn all_finite(&self) -> bool {
        self.online.iter().chain(&self.target).all(|x| x.is_finite())
    }

    /// Test hook: makes one online weight NaN.
    pub fn poison(&mut self) {
        if let Some(x) = self.online.first_mut() {
            *x = f32::NAN;
        }
    }

    /// `ψ̂(s, ·)` of one observation by the online network for policies `0..=last`, laid out
    /// `[P][A][d]` (later policies left 0), for acting by GPI.
    pub fn psi(&self, obs: &[f32], last: usize) -> Vec<f32> {
        let (a, d) = (self.shape.actions, self.shape.features);
        let mut out = vec![0.0; self.shape.policies * a * d];
        let mut shared: Option<Vec<f32>> = None;
        for j in 0..=last.min(self.shape.policies - 1) {
            let t = self.plan.trunk_of(j);
            let h = match (&shared, t) {
                (Some(h), 0) => h.clone(),
                _ => {
                    let h = trunk_one(&self.plan.trunks[t], &self.online, obs);
                    if t == 0 {
                        shared = Some(h.clone());
                    }
                    h
                }
            };
            let hd = self.plan.heads[j];
            for r in 0..a * d {
                let row = &self.online[hd.w + r * hd.inputs..hd.w + (r + 1) * hd.inputs];
                out[j * a * d + r] = dot_plain(row, &h) + self.online[hd.b + r];
            }
        }
        out
    }

    /// The loss `Σ_{b, j<active, k} (ψ̂_j(s,a)[k] − φ[k] − γ ψ̂⁻_j(s', a'_j)[k])² / (B·active·d)`
    /// of `batch`, keeping what [`FastSf::descend`] needs; `boot` says how `a'_j` is chosen.
    pub fn loss(&mut self, batch: &Batch, active: usize, gamma: f64, boot: Bootstrap) -> f32 {
        if self.fma {
            fma::loss(self, batch, active, gamma, boot)
        } else {
            loss_impl::<false>(self, batch, active, gamma, boot)
        }
    }

    /// One Adam step at rate `lr` along the gradient of the last [`FastSf::loss`].
    pub fn descend(&mut self, lr: f64) {
        if self.fma {
            fma::descend(self, lr)
        } else {
            descend_impl::<false>(self, lr)
        }
    }

    /// The gradient of the last loss, in the checkpoint's names and layouts (`[out][in]`), for
    /// comparisons with other implementations.
    pub fn gradient(&mut self) -> Named {
        if self.fma {
            fma::backward(self)
        } else {
            backward_impl::<false>(self)
        }
        self.named(&self.s.grad)
    }

    /// Adam's first and second moments in the checkpoint's names and layouts, and its step
    /// count.
    pub fn moments(&self) -> (Named, Named, i32) {
        (self.named(&self.m), self.named(&self.v), self.step_t)
    }

    /// A flat parameter-shaped vector as named `[out][in]` arrays.
    fn named(&self, g: &[f32]) -> Named {
        let mut out = Vec::new();
        for (name, d) in self.layers() {
            let mut w = vec![0.0; d.inputs * d.outputs];
            for o in 0..d.outputs {
                for i in 0..d.inputs {
                    w[o * d.inputs + i] = if Self::is_trunk(&name) {
                        g[d.w + i * d.outputs + o]
                    } else {
                        g[d.w + o * d.inputs + i]
                    };
                }
            }
            out.push((format!("{name}.weight"), w));
            out.push((format!("{name}.bias"), g[d.b..d.b + d.outputs].to_vec()));
        }
        out
    }
}

fn fma_available() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// The same kernels compiled for AVX2 + FMA. Only called after `fma_available()` said the CPU
/// has both, which is what makes the `unsafe` calls sound.
#[cfg(target_arch = "x86_64")]
mod fma {
    use super::*;

    #[target_feature(enable = "avx2,fma")]
    fn loss_avx(f: &mut FastSf, batch: &Batch, active: usize, gamma: f64, boot: Bootstrap) -> f32 {
        loss_impl::<true>(f, batch, active, gamma, boot)
    }

    #[target_feature(enable = "avx2,fma")]
    fn descend_avx(f: &mut FastSf, lr: f64) {
        descend_impl::<true>(f, lr)
    }

    #[target_feature(enable = "avx2,fma")]
    fn backward_avx(f: &mut FastSf) {
        backward_impl::<true>(f)
    }

    pub(super) fn loss(f: &mut FastSf, batch: &Batch, active: usize, gamma: f64, boot: Bootstrap) -> f32 {
        debug_assert!(f.fma);
        // SAFETY: `f.fma` is set only when the CPU reports AVX2 and FMA.
        unsafe { loss_avx(f, batch, active, gamma, boot) }
    }

    pub(super) fn descend(f: &mut FastSf, lr: f64) {
        debug_assert!(f.fma);
        // SAFETY: as above.
        unsafe { descend_avx(f, lr) }
    }

    pub(super) fn backward(f: &mut FastSf) {
        debug_assert!(f.fma);
        // SAFETY: as above.
        unsafe { backward_avx(f) }
    }
}

#[cfg(not(target_arch = "x86_64"))]
mod fma {
    use super::*;
    pub(super) fn loss(f: &mut FastSf, b: &Batch, a: usize, g: f64, boot: Bootstrap) -> f32 {
        loss_impl::<false>(f, b, a, g, boot)
    }
    pub(super) fn descend(f: &mut FastSf, lr: f64) {
        descend_impl::<false>(f, lr)
    }
    pub(super) fn backward(f: &mut FastSf) {
        backward_impl::<false>(f)
    }
}

/// `x`, or 0 when `|x| < below`.
#[inline(always)]
fn flush(x: f32, below: f32) -> f32 {
    if x.abs() < below {
        0.0
    } else {
        x
    }
}

/// `a·b + c`, fused where the kernel was compiled for FMA.
#[inline(always)]
fn madd<const F: bool>(a: f32, b: f32, c: f32) -> f32 {
    if F {
        a.mul_add(b, c)
    } else {
        a * b + c
    }
}

/// `Σ a_i b_i` in 8 independent lanes (so it vectorizes), then summed pairwise.
#[inline(always)]
fn dot<const F: bool>(a: &[f32], b: &[f32]) -> f32 {
    let mut acc = [0.0f32; 8];
    let (ca, cb) = (a.chunks_exact(8), b.chunks_exact(8));
    let (ra, rb) = (ca.remainder(), cb.remainder());
    for (x, y) in ca.zip(cb) {
        for i in 0..8 {
            acc[i] = madd::<F>(x[i], y[i], acc[i]);
        }
    }
    let mut tail = 0.0f32;
    for (x, y) in ra.iter().zip(rb) {
        tail = madd::<F>(*x, *y, tail);
    }
    let mut w = 4;
    while w > 0 {
        for i in 0..w {
            acc[i] += acc[i + w];
        }
        w /= 2;
    }
    acc[0] + tail
}

/// The plain dot product for single observations (acting), where speed does not matter.
fn dot_plain(a: &[f32], b: &[f32]) -> f32 {
    dot::<false>(a, b)
}

/// `y += α x`.
#[inline(always)]
fn axpy<const F: bool>(y: &mut [f32], alpha: f32, x: &[f32]) {
    for (y, &x) in y.iter_mut().zip(x) {
        *y = madd::<F>(alpha, x, *y);
    }
}

/// `C (+)= A·B` for row-major `B` `[k][n]` and `C` `[m][n]`, `A[r][p]` read at `a[r·ars + p·aks]`
/// (so `A` may be a transpose). Register-blocked: four rows of `C` × 16 columns stay in
/// registers while `p` runs, so each loaded row of `B` feeds four rows.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn gemm<const F: bool>(
    m: usize,
    k: usize,
    n: usize,
    a: &[f32],
    ars: usize,
    aks: usize,
    b: &[f32],
    c: &mut [f32],
    accumulate: bool,
) {
    let mut r = 0;
    while r + 4 <= m {
        gemm_rows::<F, 4>(r, k, n, a, ars, aks, b, c, accumulate);
        r += 4;
    }
    while r < m {
        gemm_rows::<F, 1>(r, k, n, a, ars, aks, b, c, accumulate);
        r += 1;
    }
}

#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn gemm_rows<const F: bool, const R: usize>(
    r0: usize,
    k: usize,
    n: usize,
    a: &[f32],
    ars: usize,
    aks: usize,
    b: &[f32],
    c: &mut [f32],
    accumulate: bool,
) {
    const W: usize = 16;
    let mut col = 0;
    while col + W <= n {
        let mut acc = [[0.0f32; W]; R];
        if accumulate {
            for (rr, acc) in acc.iter_mut().enumerate() {
                acc.copy_from_slice(&c[(r0 + rr) * n + col..(r0 + rr) * n + col + W]);
            }
        }
        for p in 0..k {
            let bw: &[f32; W] = b[p * n + col..p * n + col + W].try_into().expect("a 16-wide row");
            for (rr, acc) in acc.iter_mut().enumerate() {
                let av = a[(r0 + rr) * ars + p * aks];
                for l in 0..W {
                    acc[l] = madd::<F>(av, bw[l], acc[l]);
                }
            }
        }
        for (rr, acc) in acc.iter().enumerate() {
            c[(r0 + rr) * n + col..(r0 + rr) * n + col + W].copy_from_slice(acc);
        }
        col += W;
    }
    for col in col..n {
        for rr in 0..R {
            let mut acc = if accumulate { c[(r0 + rr) * n + col] } else { 0.0 };
            for p in 0..k {
                acc = madd::<F>(a[(r0 + rr) * ars + p * aks], b[p * n + col], acc);
            }
            c[(r0 + rr) * n + col] = acc;
        }
    }
}

/// One observation through a trunk (acting).
fn trunk_one(layers: &[Dense], p: &[f32], obs: &[f32]) -> Vec<f32> {
    let mut x = obs.to_vec();
    for d in layers {
        let mut z = p[d.b..d.b + d.outputs].to_vec();
        for (i, &xi) in x.iter().enumerate() {
            axpy::<false>(&mut z, xi, &p[d.w + i * d.outputs..d.w + (i + 1) * d.outputs]);
        }
        x = z.into_iter().map(|v| if v > 0.0 { v } else { 0.0 }).collect();
    }
    x
}

/// A batch `[B][in]` through a trunk, keeping pre- and post-activations.
#[inline(always)]
fn trunk_batch<const F: bool>(layers: &[Dense], p: &[f32], x0: &[f32], b: usize, acts: &mut TrunkActs) {
    acts.z.resize(layers.len(), Vec::new());
    acts.h.resize(layers.len(), Vec::new());
    for (l, d) in layers.iter().enumerate() {
        let (lower, upper) = acts.h.split_at_mut(l);
        let x: &[f32] = if l == 0 { x0 } else { &lower[l - 1] };
        let (z, h) = (&mut acts.z[l], &mut upper[0]);
        z.resize(b * d.outputs, 0.0);
        h.resize(b * d.outputs, 0.0);
        let wt = &p[d.w..d.w + d.inputs * d.outputs];
        let bias = &p[d.b..d.b + d.outputs];
        for r in 0..b {
            z[r * d.outputs..(r + 1) * d.outputs].copy_from_slice(bias);
        }
        gemm::<F>(b, d.inputs, d.outputs, x, d.inputs, 1, wt, z, true);
        for (hv, &zv) in h.iter_mut().zip(z.iter()) {
            *hv = if zv > 0.0 { zv } else { 0.0 };
        }
    }
}

#[inline(always)]
fn loss_impl<const F: bool>(
    f: &mut FastSf,
    batch: &Batch,
    active: usize,
    gamma: f64,
    bootstrap: Bootstrap,
) -> f32 {
    let (p, na, d) = (f.shape.policies, f.shape.actions, f.shape.features);
    let b = batch.action.len();
    let active = active.clamp(1, p);
    let trunks = if f.plan.trunks.len() == 1 { 1 } else { active };
    f.s.online.resize(f.plan.trunks.len(), TrunkActs::default());
    f.s.target.resize(f.plan.trunks.len(), TrunkActs::default());
    for t in 0..trunks {
        trunk_batch::<F>(&f.plan.trunks[t], &f.online, &batch.obs, b, &mut f.s.online[t]);
        trunk_batch::<F>(&f.plan.trunks[t], &f.target, &batch.next_obs, b, &mut f.s.target[t]);
    }
    if let Bootstrap::PerRow(_) = bootstrap {
        // The whole target head at every next state, `[B][A·d]`: the task differs by row.
        let h = f.plan.heads[0].inputs;
        f.s.q.clear();
        f.s.q.resize(b * na * d, 0.0);
        if let Some(hn) = f.s.target.first().and_then(|t| t.h.last()) {
            gemm::<F>(b, h, na * d, hn, h, 1, &f.fold_w, &mut f.s.q, false);
        }
    } else if let Bootstrap::Greedy = bootstrap {
        // Every policy's greedy scores of every next state in one product, `[B][P·A]`.
        let h = f.plan.heads[0].inputs;
        f.s.q.clear();
        f.s.q.resize(b * p * na, 0.0);
        match f.s.target.first().and_then(|t| t.h.last()) {
            Some(hn) if f.plan.trunks.len() == 1 => {
                gemm::<F>(b, h, p * na, hn, h, 1, &f.fold_w, &mut f.s.q, false)
            }
            _ => {
                // Per-policy trunks: each policy's scores from its own trunk's output.
                let mut qj = vec![0.0f32; b * p * na];
                for j in 0..active {
                    let hn = &f.s.target[j].h[f.s.target[j].h.len() - 1];
                    gemm::<F>(b, h, p * na, hn, h, 1, &f.fold_w, &mut qj, false);
                    for r in 0..b {
                        let at = r * p * na + j * na;
                        f.s.q[at..at + na].copy_from_slice(&qj[at..at + na]);
                    }
                }
            }
        }
    }
    f.s.e.clear();
    f.s.e.resize(b * p * d, 0.0);
    f.s.actions.clear();
    f.s.actions.extend_from_slice(&batch.action);
    f.s.obs.clear();
    f.s.obs.extend_from_slice(&batch.obs);
    f.s.batch = b;
    f.s.active = active;
    let gamma = gamma as f32;
    // candle: loss = Σ err² · (1/N); its gradient wrt ψ̂ is ((ψ̂ − y)·(1/N))·2.
    let inv_n = (1.0 / (b * active * d) as f64) as f32;
    let mut sum = 0.0f64;
    let mut pred = vec![0.0f32; d];
    let mut boot = vec![0.0f32; d];
    for j in 0..active {
        let t = f.plan.trunk_of(j);
        let hd = f.plan.heads[j];
        let hw = hd.inputs;
        // `TrainConfig::validate` guarantees at least one hidden layer.
        let (hs, ht) =
            (&f.s.online[t].h[f.s.online[t].h.len() - 1], &f.s.target[t].h[f.s.target[t].h.len() - 1]);
        for r in 0..b {
            let h = &hs[r * hw..(r + 1) * hw];
            let hn = &ht[r * hw..(r + 1) * hw];
            let a = batch.action[r] as usize;
            for (k, pk) in pred.iter_mut().enumerate() {
                let row = a * d + k;
                *pk = dot::<F>(&f.online[hd.w + row * hw..hd.w + (row + 1) * hw], h) + f.online[hd.b + row];
            }
            let next = match bootstrap {
                Bootstrap::Frozen(fr) => fr[r * p + j] as usize,
                Bootstrap::PerRow(z) => {
                    let z = &z[r * d..(r + 1) * d];
                    let psi = &f.s.q[r * na * d..(r + 1) * na * d];
                    let mut best = 0;
                    let mut best_q = f32::NEG_INFINITY;
                    for act in 0..na {
                        let mut q = 0.0f32;
                        for k in 0..d {
                            q += (psi[act * d + k] + f.fold_b[act * d + k]) * z[k];
                        }
                        if act == 0 || q > best_q {
                            best = act;
                            best_q = q;
                        }
                    }
                    for (k, bk) in boot.iter_mut().enumerate() {
                        *bk = psi[best * d + k] + f.fold_b[best * d + k];
                    }
                    best
                }
                Bootstrap::Greedy => {
                    // First maximum, as candle's argmax.
                    let mut best = 0;
                    let mut best_q = f32::NEG_INFINITY;
                    for act in 0..na {
                        let q = f.s.q[r * p * na + j * na + act] + f.fold_b[j * na + act];
                        if act == 0 || q > best_q {
                            best = act;
                            best_q = q;
                        }
                    }
                    best
                }
            };
            if !matches!(bootstrap, Bootstrap::PerRow(_)) {
                for (k, bk) in boot.iter_mut().enumerate() {
                    let row = next * d + k;
                    *bk = dot::<F>(&f.target[hd.w + row * hw..hd.w + (row + 1) * hw], hn)
                        + f.target[hd.b + row];
                }
            }
            let e = &mut f.s.e[(r * p + j) * d..(r * p + j + 1) * d];
            for k in 0..d {
                let y = batch.phi[r * d + k] + boot[k] * gamma;
                let diff = pred[k] - y;
                sum += f64::from(diff * diff);
                e[k] = (diff * inv_n) * 2.0;
            }
        }
    }
    (sum * f64::from(inv_n)) as f32
}

/// The gradient of the last loss into `f.s.grad` (the active prefix; the rest stays zero).
#[inline(always)]
fn backward_impl<const F: bool>(f: &mut FastSf) {
    let (p, d) = (f.shape.policies, f.shape.features);
    let (b, active) = (f.s.batch, f.s.active);
    f.s.grad.clear();
    f.s.grad.resize(f.plan.len, 0.0);
    let trunks = if f.plan.trunks.len() == 1 { 1 } else { active };
    let hw = f.plan.heads[0].inputs;
    let s = &mut f.s;
    for t in 0..trunks {
        let layers = &f.plan.trunks[t];
        let acts = &s.online[t];
        let top = &acts.h[layers.len() - 1];
        // Gradient wrt the trunk's output, from every active head that reads it; each head's
        // gradient touches only the d rows of the sampled action.
        s.gh.clear();
        s.gh.resize(b * hw, 0.0);
        for j in (0..active).filter(|&j| f.plan.trunk_of(j) == t) {
            let hd = f.plan.heads[j];
            for r in 0..b {
                let a = s.actions[r] as usize;
                let h = &top[r * hw..(r + 1) * hw];
                let ghr = &mut s.gh[r * hw..(r + 1) * hw];
                for k in 0..d {
                    let row = a * d + k;
                    let e = s.e[(r * p + j) * d + k];
                    axpy::<F>(&mut s.grad[hd.w + row * hw..hd.w + (row + 1) * hw], e, h);
                    s.grad[hd.b + row] += e;
                    axpy::<F>(ghr, e, &f.online[hd.w + row * hw..hd.w + (row + 1) * hw]);
                }
            }
        }
        for (l, dl) in layers.iter().enumerate().rev() {
            let (ni, no) = (dl.inputs, dl.outputs);
            s.gz.clear();
            s.gz.extend(s.gh.iter().zip(&acts.z[l]).map(|(&gv, &z)| if z >= 0.0 { gv } else { 0.0 }));
            let x: &[f32] = if l == 0 { &s.obs } else { &acts.h[l - 1] };
            for r in 0..b {
                for (gb, &gv) in s.grad[dl.b..dl.b + no].iter_mut().zip(&s.gz[r * no..(r + 1) * no]) {
                    *gb += gv;
                }
            }
            // ∂W (stored [in][out]) = xᵀ·gz.
            gemm::<F>(ni, b, no, x, 1, ni, &s.gz, &mut s.grad[dl.w..dl.w + ni * no], true);
            if l > 0 {
                // ∂x = gz·W, with W [out][in] transposed from our [in][out] so that the product
                // runs along rows.
                s.wt.clear();
                s.wt.resize(no * ni, 0.0);
                let wt = &f.online[dl.w..dl.w + ni * no];
                for i in 0..ni {
                    for o in 0..no {
                        s.wt[o * ni + i] = wt[i * no + o];
                    }
                }
                s.gh.clear();
                s.gh.resize(b * ni, 0.0);
                gemm::<F>(b, no, ni, &s.gz, no, 1, &s.wt, &mut s.gh, false);
            }
        }
    }
}

#[inline(always)]
fn descend_impl<const F: bool>(f: &mut FastSf, lr: f64) {
    backward_impl::<F>(f);
    f.step_t += 1;
    let end = f.plan.prefix[f.s.active];
    // candle's AdamW::step, op for op in f32: its affine ops compute `x·mul + add`, hence the
    // `+ 0.0`s (they only turn −0 into +0, but keep the bits equal to candle's).
    let b1 = BETA1 as f32;
    let b2 = BETA2 as f32;
    let c1 = (1.0 - BETA1) as f32;
    let c2 = (1.0 - BETA2) as f32;
    let sm = (1.0 / (1.0 - BETA1.powi(f.step_t))) as f32;
    let sv = (1.0 / (1.0 - BETA2.powi(f.step_t))) as f32;
    let eps = EPS as f32;
    let lr = lr as f32;
    let (theta, m, v, g) = (&mut f.online[..end], &mut f.m[..end], &mut f.v[..end], &f.s.grad[..end]);
    // One departure: subnormal moments and steps are flushed to zero. A parameter whose gradient
    // stays zero (the head weights of a dead ReLU unit) has its first moment decay by 0.9 per
    // update into the subnormal range, where every multiply takes a microcode assist (measured:
    // 70 % of the update's time). The flushed amounts are below 2⁻¹²⁶; subtracted from a weight
    // they would change it only if |θ| < 2⁻¹⁰⁰ or so, so the weights keep candle's bits.
    let tiny_step = f32::MIN_POSITIVE / lr.max(f32::MIN_POSITIVE);
    for i in 0..end {
        let gi = g[i];
        let nm = flush(m[i] * b1 + 0.0 + (gi * c1 + 0.0), f32::MIN_POSITIVE);
        let nv = flush(v[i] * b2 + 0.0 + ((gi * gi) * c2 + 0.0), f32::MIN_POSITIVE);
        let mh = nm * sm + 0.0;
        let vh = nv * sv + 0.0;
        let adj = flush(mh / (vh.sqrt() * 1.0 + eps), tiny_step);
        theta[i] = (theta[i] * 1.0 + 0.0) - (adj * lr + 0.0);
        m[i] = nm;
        v[i] = nv;
    }
}
