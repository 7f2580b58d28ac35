#!/usr/bin/env bash
# Coverage of KTD-SF's (1−δ) posterior bounds against the exact SFs: for each seed, the
# fraction of pairs (s, a) whose true error |ψ̂ᵀw − ψᵀw| is inside the pointwise bound, per
# training policy and test task, from `sf-train tabular learn --algo ktd --json`.
# Usage: scripts/ktd-coverage.sh MDP.json STEPS SEEDS [extra learn flags…] > out.json
set -euo pipefail
mdp=$1 steps=$2 seeds=$3
shift 3
bin=${SF_TRAIN:-sf-train}
for ((s = 0; s < seeds; s++)); do
    "$bin" tabular learn --mdp "$mdp" --algo ktd --steps "$steps" --seed "$s" --json "$@" 2>/dev/null || true
done | python3 -c '
import json, sys
runs = [json.loads(l) for l in sys.stdin if l.strip()]
cov = [c for r in runs for t in r["ktd"]["test_tasks"] for c in t["coverage"]]
err = [r["psi_error_max"] for r in runs]
print(json.dumps({
    "mdp": sys.argv[1], "steps": int(sys.argv[2]), "seeds": len(runs),
    "delta": runs[0]["ktd"]["delta"], "params": runs[0]["ktd"]["params"],
    "coverage_mean": sum(cov) / len(cov), "coverage_min": min(cov),
    "coverage_per_seed_policy_task": cov,
    "psi_error_max_mean": sum(err) / len(err),
    "posterior_eps_bound_holds": all(t["bound_holds"] for r in runs for t in r["ktd"]["test_tasks"]),
}, indent=1))
' "$mdp" "$steps"
