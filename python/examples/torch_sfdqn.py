#!/usr/bin/env python3
"""PyTorch → blob → microcontroller: SF-DQN trained in PyTorch on sf_gpi's Gymnasium reacher,
exported with sf-train's PTQ, checked in Python against the PyTorch network, and run on the
Cortex-M0 (QEMU micro:bit) by `sf-train hil`.

1. Train ψ (a shared ReLU trunk, one head of A·d outputs per policy, as sf-train's SF-DQN and
   bench/torch_sfdqn.py) on the training targets 0..3 in turn: on task i, ε-greedy GPI over
   policies 0..i acts with w_i, and every update trains policies 0..i on one minibatch toward
   y = φ + γ ψ_j(s', argmax_a ψ_j(s', a; θ⁻)ᵀ w_j; θ⁻).
2. `sf_gpi.export(net.state_dict(), layout="sfnet", ...)`: the blob, its golden vectors and the
   quantization report (ε_calib, action agreement, return ratio).
3. On fresh states of the test tasks, the blob's folded GPI (the device's default mode, through
   sf-infer) must give up at most 2·ε_calib of PyTorch's best Q value on every decision, and
   choose PyTorch's action wherever PyTorch's best action leads the second by more than
   2·ε_calib (the margin the report certifies).
4. With --hil: `sf-train hil --board microbit --blob … --golden …` must be bit-exact.

Writes OUT/psi.pt, OUT/reacher-torch.sfb, OUT/reacher-torch.golden.json, OUT/returns.json
(the learning curve) and OUT/summary.json. Exit status 1 if a check fails.

    python3 python/examples/torch_sfdqn.py --out runs/torch --steps-per-task 50000 --hil
"""
import argparse
import json
import os
import pathlib
import subprocess
import sys
import time

for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ.setdefault(var, "1")

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402

import sf_gpi  # noqa: E402

torch.set_num_threads(1)
A, D, OBS = 9, 12, 6
TRAIN, TEST = [0, 1, 2, 3], [4, 5, 6, 7, 8, 9, 10, 11]


class SfNet(torch.nn.Module):
    """observation → ψ [B, P, A, d]: one trunk, every policy's head in one Linear (the
    `layout="sfnet"` names of sf_gpi.export)."""

    def __init__(self, hidden=(64, 64), policies=4):
        super().__init__()
        layers, width = [], OBS
        for h in hidden:
            layers += [torch.nn.Linear(width, h), torch.nn.ReLU()]
            width = h
        self.trunk = torch.nn.Sequential(*layers)
        self.heads = torch.nn.Linear(width, policies * A * D)
        self.policies = policies

    def forward(self, x):
        return self.heads(self.trunk(x)).view(x.shape[0], self.policies, A, D)


def gpi_q(psi, w, active):
    """max_j ψ_j(s, ·)ᵀ w over policies 0..active-1: [B, A]."""
    return (psi[:, :active] @ w).max(dim=1).values


def evaluate(net, w, active, episodes, seed):
    """Mean return of greedy GPI over `episodes` seeded episodes of task w."""
    env = gym.make("sf_gpi/Reacher-v0", w=w)
    wt = torch.tensor(w, dtype=torch.float32)
    total = 0.0
    for e in range(episodes):
        obs, _ = env.reset(seed=seed + e)
        done = False
        while not done:
            with torch.no_grad():
                a = int(gpi_q(net(torch.tensor(obs, dtype=torch.float32)[None]), wt, active).argmax())
            obs, r, term, trunc, _ = env.step(a)
            total += r
            done = term or trunc
    return total / episodes


def train(args):
    torch.manual_seed(args.seed)
    rng = np.random.default_rng(args.seed)
    net, target = SfNet(policies=len(TRAIN)), SfNet(policies=len(TRAIN))
    target.load_state_dict(net.state_dict())
    opt = torch.optim.Adam(net.parameters(), lr=1e-3)
    ws = torch.eye(D)[TRAIN]  # one-hot training tasks
    n = len(TRAIN) * args.steps_per_task
    buf = {"obs": np.zeros((n, OBS), np.float32), "act": np.zeros(n, np.int64),
           "phi": np.zeros((n, D), np.float32), "next": np.zeros((n, OBS), np.float32)}
    size, updates, curve = 0, 0, []
    env = gym.make("sf_gpi/Reacher-v0")
    for i, k in enumerate(TRAIN):
        w = np.eye(D)[k]
        obs, _ = env.reset(seed=int(rng.integers(2**31)), options={"w": w})
        for t in range(args.steps_per_task):
            if rng.random() < args.epsilon:
                a = int(rng.integers(A))
            else:
                with torch.no_grad():
                    a = int(gpi_q(net(torch.tensor(obs, dtype=torch.float32)[None]), ws[i], i + 1).argmax())
            nxt, _, term, trunc, info = env.step(a)
            buf["obs"][size], buf["act"][size], buf["phi"][size], buf["next"][size] = obs, a, info["phi"], nxt
            size += 1
            obs = nxt
            if term or trunc:
                obs, _ = env.reset(seed=int(rng.integers(2**31)))
            if size >= args.warmup:
                update(net, target, opt, ws, buf, rng.integers(0, size, args.batch), i + 1, args.gamma)
                updates += 1
                if updates % args.target_sync == 0:
                    target.load_state_dict(net.state_dict())
            if (t + 1) % args.eval_every == 0 or t + 1 == args.steps_per_task:
                ret = evaluate(net, w, i + 1, args.eval_episodes, seed=10_000 + len(curve))
                curve.append({"task": i, "step": i * args.steps_per_task + t + 1, "return": ret})
                print(f"task {i} step {t + 1}: return {ret:.2f}", file=sys.stderr)
    return net, curve


def update(net, target, opt, ws, buf, idx, active, gamma):
    obs, act = torch.from_numpy(buf["obs"][idx]), torch.from_numpy(buf["act"][idx])
    phi, nxt = torch.from_numpy(buf["phi"][idx]), torch.from_numpy(buf["next"][idx])
    b = obs.shape[0]
    with torch.no_grad():
        psi_next = target(nxt)[:, :active]  # [B, active, A, d]
        a_next = (psi_next * ws[:active, None, :]).sum(-1).argmax(-1)  # each policy's own task
        boot = psi_next.gather(2, a_next[:, :, None, None].expand(b, active, 1, D)).squeeze(2)
        y = phi[:, None, :] + gamma * boot
    pred = net(obs)[:, :active].gather(2, act[:, None, None, None].expand(b, active, 1, D)).squeeze(2)
    loss = ((pred - y) ** 2).mean()
    opt.zero_grad(set_to_none=True)
    loss.backward()
    opt.step()


def held_out_states(net, n, seed):
    """States from greedy GPI rollouts of the PyTorch network on the test tasks."""
    out = []
    for e in range(n // 100 + 1):
        k = TEST[e % len(TEST)]
        env = gym.make("sf_gpi/Reacher-v0", w=np.eye(D)[k])
        obs, _ = env.reset(seed=seed + e)
        wt = torch.eye(D)[k]
        for _ in range(100):
            out.append(obs)
            with torch.no_grad():
                a = int(gpi_q(net(torch.tensor(obs, dtype=torch.float32)[None]), wt, len(TRAIN)).argmax())
            obs, *_ = env.step(a)
    return np.array(out[:n])


def agreement(net, model, states, eps_calib):
    """PyTorch's GPI against the blob's folded GPI (sf-infer, the device's mode) on each test
    task. If |Q_f32 − Q_int| ≤ ε_calib, the blob's action gives up at most 2·ε_calib of
    PyTorch's best value, and equals PyTorch's action wherever PyTorch's best leads its second
    by more than 2·ε_calib: both are checked, with PyTorch's own Q values."""
    obs_int = np.array([model.observation_from_f64(s) for s in states], dtype=np.int16)
    with torch.no_grad():
        psi = net(torch.tensor(states, dtype=torch.float32))
    regrets, certified, agree_cert, agree_all = [], 0, 0, 0
    for k in TEST:
        w = np.eye(D)[k]
        q = gpi_q(psi, torch.tensor(w, dtype=torch.float32), len(TRAIN)).numpy().astype(np.float64)
        top2 = np.sort(q, axis=1)[:, -2:]
        mine = q.argmax(axis=1)
        actions, _, _ = model.gpi_batch(obs_int, model.fold(model.task_from_f64(w)))
        regrets.append(q.max(axis=1) - q[np.arange(len(q)), actions])
        same = actions == mine
        cert = top2[:, 1] - top2[:, 0] > 2 * eps_calib
        certified += int(cert.sum())
        agree_cert += int((same & cert).sum())
        agree_all += int(same.sum())
    regret = np.concatenate(regrets)
    total = len(states) * len(TEST)
    return {"decisions": total, "agreement": agree_all / total, "regret_max": float(regret.max()),
            "regret_mean": float(regret.mean()), "within_2eps": float((regret <= 2 * eps_calib).mean()),
            "margin_over_2eps": certified,
            "agreement_margin_over_2eps": None if certified == 0 else agree_cert / certified}


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", required=True, type=pathlib.Path, help="output directory (created)")
    p.add_argument("--steps-per-task", type=int, default=50_000)
    p.add_argument("--warmup", type=int, default=1000)
    p.add_argument("--batch", type=int, default=32)
    p.add_argument("--gamma", type=float, default=0.9)
    p.add_argument("--epsilon", type=float, default=0.1)
    p.add_argument("--target-sync", type=int, default=1000)
    p.add_argument("--eval-every", type=int, default=5000)
    p.add_argument("--eval-episodes", type=int, default=4)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--calib", type=int, default=4096, help="calibration states of the export")
    p.add_argument("--held-out", type=int, default=2048, help="held-out states of the report and the check")
    p.add_argument("--episodes", type=int, default=16, help="report episodes per test task")
    p.add_argument("--hil", action="store_true", help="run the blob on the M0 (sf-train hil --board microbit)")
    p.add_argument("--sf-train", default=os.environ.get("SF_TRAIN", "sf-train"), help="the sf-train CLI")
    args = p.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    start = time.time()
    net, curve = train(args)
    torch.save(net.state_dict(), args.out / "psi.pt")
    (args.out / "returns.json").write_text(json.dumps(curve, indent=1) + "\n")
    blob, golden = args.out / "reacher-torch.sfb", args.out / "reacher-torch.golden.json"
    report = sf_gpi.export(net.state_dict(), layout="sfnet", out=blob, golden=golden, calib=args.calib,
                           held_out=args.held_out, episodes=args.episodes, gamma=args.gamma, seed=args.seed)
    model = sf_gpi.Model.load(blob)
    check = agreement(net, model, held_out_states(net, args.held_out, seed=777_000), report["eps_calib"])
    summary = {
        "train_seconds": time.time() - start,
        "steps_per_task": args.steps_per_task,
        "blob_bytes": model.flash_bytes,
        "eps_calib": report["eps_calib"],
        "report_action_agreement": report["action_agreement"],
        "report_certified_agreement": report["certified_agreement"],
        "return_f32": report["return_f32"],
        "return_int8": report["return_int8"],
        "return_ratio": report["return_ratio"],
        "python_check": check,
    }
    ok = check["within_2eps"] == 1.0 and check["agreement_margin_over_2eps"] in (None, 1.0)
    if args.hil:
        r = subprocess.run([args.sf_train, "hil", "--board", "microbit", "--blob", str(blob), "--golden",
                            str(golden), "--json"], capture_output=True, text=True)
        if r.returncode not in (0, 1) or not r.stdout.strip():
            sys.exit(f"sf-train hil failed (exit {r.returncode}): {r.stderr.strip()}")
        hil = json.loads(r.stdout)
        summary["hil"] = {k: hil[k] for k in ("board", "bit_exact", "decisions", "mismatches", "golden_checked",
                                              "golden_mismatches", "timeouts", "errors", "flash_bytes")}
        ok = ok and hil["bit_exact"] and hil["golden_mismatches"] == 0 and hil["timeouts"] == 0 and hil["errors"] == 0
    (args.out / "summary.json").write_text(json.dumps(summary, indent=1) + "\n")
    print(json.dumps(summary, indent=1))
    sys.exit(0 if ok else 1)


if __name__ == "__main__":
    main()
