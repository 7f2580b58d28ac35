#!/usr/bin/env python3
"""The PyTorch twin of sf-train's SF-DQN update (sf-train/src/deep/sfdqn.rs,
its targets, and sf-train/src/deep/learner.rs, the step), for
bench/train_speed.sh.

The same network (a ReLU trunk, one linear head of A*d outputs per policy, the heads of all
policies stored as one Linear because that is the fastest way to run them in torch), the same
loss and the same optimizer:

    L = mean over b, j < active, k of (psi_j(s_b, a_b; theta)[k] - y)^2,
    y = phi_b[k] + gamma * psi_j(s'_b, a'_j; theta-)[k],
    a'_j = argmax_a psi_j(s'_b, a; theta-)^T w_j            (first maximum, as candle)

semi-gradient (y carries no gradient), Adam(lr, betas .9/.999, eps 1e-8), a hard target sync
every `target_sync` updates. On task i every update trains policies 0..=i on the same minibatch.

Two modes:
  --bench: time updates on one thread and print one JSON line {"updates_per_s": ...}
  --check RECORD: read the JSON that `sf-train reacher speed --record` writes (weights, one
      minibatch, the loss, the gradient and the weights after one Adam step, from Rust),
      recompute all of it in float32 torch, print the differences and exit 1 if one exceeds
      --tol (default 1e-5).
"""

import argparse
import json
import os
import sys
import time
import warnings

# torch warns that numpy is missing; nothing here needs it.
warnings.filterwarnings("ignore", message=".*NumPy.*")

# One thread, before torch starts its pools.
for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ.setdefault(var, "1")

try:
    import torch
except ImportError:
    sys.exit("torch_sfdqn.py: PyTorch is not installed (bench/train_speed.sh installs it with pip)")

torch.set_num_threads(1)
torch.set_num_interop_threads(1)


class SfNet(torch.nn.Module):
    """observation -> psi [B, P, A, d]: one trunk, every policy's head in one Linear."""

    def __init__(self, inputs, hidden, policies, actions, features):
        super().__init__()
        layers, width = [], inputs
        for h in hidden:
            layers += [torch.nn.Linear(width, h), torch.nn.ReLU()]
            width = h
        self.trunk = torch.nn.Sequential(*layers)
        self.heads = torch.nn.Linear(width, policies * actions * features)
        self.shape = (policies, actions, features)

    def forward(self, x):
        return self.heads(self.trunk(x)).view(x.shape[0], *self.shape)


def sf_loss(online, target, w, obs, action, phi, next_obs, active, gamma):
    """The SF-DQN loss of one minibatch on policies 0..active-1."""
    b = obs.shape[0]
    _, _, d = online.shape
    with torch.no_grad():
        psi_next = target(next_obs)[:, :active]  # [B, active, A, d]
        q = (psi_next * w[:active, None, :]).sum(-1)  # [B, active, A]
        a_next = q.argmax(-1)  # first maximum
        boot = psi_next.gather(2, a_next[:, :, None, None].expand(b, active, 1, d)).squeeze(2)
        y = phi[:, None, :] + gamma * boot
    psi = online(obs)[:, :active]
    pred = psi.gather(2, action[:, None, None, None].expand(b, active, 1, d)).squeeze(2)
    return ((pred - y) ** 2).mean()


def bench(args):
    p, a, d, obs_dim = 4, 9, 12, 6
    hidden = [int(h) for h in args.hidden.split(",")]
    torch.manual_seed(0)
    online = SfNet(obs_dim, hidden, p, a, d)
    target = SfNet(obs_dim, hidden, p, a, d)
    target.load_state_dict(online.state_dict())
    kw = {"fused": True} if args.adam == "fused" else {"foreach": args.adam == "foreach"}
    opt = torch.optim.Adam(online.parameters(), lr=1e-3, **kw)
    w = torch.eye(d)[[0, 3, 6, 9]]  # one-hot tasks, as the reacher's training targets
    n = args.fill
    data = {
        "obs": torch.randn(n, obs_dim),
        "action": torch.randint(0, a, (n,)),
        "phi": torch.rand(n, d),
        "next_obs": torch.randn(n, obs_dim),
    }
    active = args.task + 1

    def update(u):
        idx = torch.randint(0, n, (args.batch,))
        loss = sf_loss(online, target, w, *(data[k][idx] for k in ("obs", "action", "phi", "next_obs")),
                       active, args.gamma)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        if (u + 1) % args.target_sync == 0:
            target.load_state_dict(online.state_dict())
        return loss

    for u in range(200):
        update(u)
    start, cpu_start = time.perf_counter(), time.thread_time()
    for u in range(args.updates):
        loss = update(u)
    secs, cpu = time.perf_counter() - start, time.thread_time() - cpu_start
    print(json.dumps({"backend": f"torch {torch.__version__} adam={args.adam}", "updates": args.updates,
                      "seconds": secs, "updates_per_s": args.updates / secs, "cpu_seconds": cpu,
                      "updates_per_cpu_s": args.updates / cpu, "task": args.task,
                      "last_loss": loss.item(), "threads": torch.get_num_threads()}))


def tensor(entry):
    return torch.tensor(entry["data"], dtype=torch.float32).view(entry["shape"])


def load_net(rec, which):
    s = rec["shape"]
    if s.get("layout", "shared") != "shared" or s.get("head", "plain") != "plain":
        sys.exit("torch_sfdqn.py --check: only the shared layout with plain heads is implemented")
    net = SfNet(s["inputs"], s["hidden"], s["policies"], s["actions"], s["features"])
    vars_ = rec[which]
    state = {}
    for l in range(len(s["hidden"])):
        state[f"trunk.{2 * l}.weight"] = tensor(vars_[f"trunk0.{l}.weight"])
        state[f"trunk.{2 * l}.bias"] = tensor(vars_[f"trunk0.{l}.bias"])
    state["heads.weight"] = torch.cat([tensor(vars_[f"head{j}.weight"]) for j in range(s["policies"])])
    state["heads.bias"] = torch.cat([tensor(vars_[f"head{j}.bias"]) for j in range(s["policies"])])
    net.load_state_dict(state)
    return net


def named(net, s, grad):
    """The weights (or, with `grad`, their gradient) of `net` in the checkpoint's names."""
    pick = (lambda t: t.grad) if grad else (lambda t: t.detach())
    out = {}
    rows = s["actions"] * s["features"]
    for l in range(len(s["hidden"])):
        out[f"trunk0.{l}.weight"] = pick(net.trunk[2 * l].weight)
        out[f"trunk0.{l}.bias"] = pick(net.trunk[2 * l].bias)
    heads_w, heads_b = pick(net.heads.weight), pick(net.heads.bias)
    for j in range(s["policies"]):
        out[f"head{j}.weight"] = heads_w[j * rows:(j + 1) * rows]
        out[f"head{j}.bias"] = heads_b[j * rows:(j + 1) * rows]
    return out


def named_to_params(net, s, arrays):
    """Named [out][in] arrays (checkpoint layout) as tensors shaped like net.parameters()."""
    t = {n: torch.tensor(a, dtype=torch.float32) for n, a in arrays.items()}
    out = []
    for l in range(len(s["hidden"])):
        out += [t[f"trunk0.{l}.weight"].view_as(net.trunk[2 * l].weight), t[f"trunk0.{l}.bias"]]
    out.append(torch.cat([t[f"head{j}.weight"] for j in range(s["policies"])]).view_as(net.heads.weight))
    out.append(torch.cat([t[f"head{j}.bias"] for j in range(s["policies"])]))
    return out


def check(args):
    with open(args.check) as f:
        rec = json.load(f)
    s = rec["shape"]
    online, target = load_net(rec, "online"), load_net(rec, "target")
    bt = rec["batch"]
    b = len(bt["action"])
    obs = torch.tensor(bt["obs"], dtype=torch.float32).view(b, s["inputs"])
    next_obs = torch.tensor(bt["next_obs"], dtype=torch.float32).view(b, s["inputs"])
    phi = torch.tensor(bt["phi"], dtype=torch.float32).view(b, s["features"])
    action = torch.tensor(bt["action"], dtype=torch.int64)
    w = torch.tensor(rec["tasks"], dtype=torch.float32)
    opt = torch.optim.Adam(online.parameters(), lr=rec["lr"], betas=(0.9, 0.999), eps=1e-8)
    if rec.get("adam"):
        # Continue Rust's Adam: its step count and moments, in torch's parameter layout.
        m, v = (named_to_params(online, s, rec["adam"][k]) for k in ("m", "v"))
        for p_, m_, v_ in zip(online.parameters(), m, v):
            opt.state[p_] = {"step": torch.tensor(float(rec["adam"]["step"])), "exp_avg": m_, "exp_avg_sq": v_}
    loss = sf_loss(online, target, w, obs, action, phi, next_obs, rec["active"], rec["gamma"])
    opt.zero_grad()
    loss.backward()
    worst = {}
    worst["loss (relative)"] = abs(loss.item() - rec["loss"]) / max(abs(rec["loss"]), 1e-12)
    grads = named(online, s, grad=True)
    gmax = max(max(abs(x) for x in g) for g in rec["grad"].values())
    worst["gradient (max abs diff / max |g|)"] = max(
        (grads[n].flatten() - torch.tensor(g)).abs().max().item() for n, g in rec["grad"].items()) / gmax
    opt.step()
    after = named(online, s, grad=False)
    worst["weights after one Adam step (max abs diff)"] = max(
        (after[n].flatten() - tensor(e).flatten()).abs().max().item()
        for n, e in rec["online_after"].items())
    failed = False
    step = rec["adam"]["step"] + 1 if rec.get("adam") else 1
    print(f"torch check: loss rust {rec['loss']:.9g} torch {loss.item():.9g}; max |grad| {gmax:.3g}; "
          f"{rec['active']} policies, batch {b}, Adam step {step}")
    for what, v in worst.items():
        ok = v <= args.tol
        failed |= not ok
        print(f"  {what:48s} {v:.3e}  {'ok' if ok else 'EXCEEDS ' + str(args.tol)}")
    sys.exit(1 if failed else 0)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--check", metavar="RECORD", help="compare with a Rust update record")
    ap.add_argument("--tol", type=float, default=1e-5)
    ap.add_argument("--bench", action="store_true")
    ap.add_argument("--updates", type=int, default=3000)
    ap.add_argument("--batch", type=int, default=32)
    ap.add_argument("--hidden", default="64,64")
    ap.add_argument("--gamma", type=float, default=0.9)
    ap.add_argument("--target-sync", type=int, default=1000)
    ap.add_argument("--task", type=int, default=3, help="policies 0..=task are trained")
    ap.add_argument("--fill", type=int, default=20000)
    ap.add_argument("--adam", choices=["single", "foreach", "fused"], default="foreach")
    args = ap.parse_args()
    if args.check:
        check(args)
    elif args.bench:
        bench(args)
    else:
        ap.error("give --bench or --check RECORD")


if __name__ == "__main__":
    main()
