#!/usr/bin/env bash
# GPI decision cost on the host, as ratios against an f32 baseline measured in the same run.
# Usage: bench/gpi.sh            (writes bench/results/gpi-host.md and prints it)
set -euo pipefail
cd "$(dirname "$0")/.."
log=$(mktemp)
cargo bench -p sf-infer --features std --bench gpi -- --noplot 2>&1 | tee "$log" >/dev/null
mkdir -p bench/results
python3 - "$log" > bench/results/gpi-host.md <<'PY'
import json, re, sys, pathlib
log = open(sys.argv[1]).read()
macs = dict(re.findall(r"^MACS (\S+) (\d+)$", log, re.M))
root = pathlib.Path("target/criterion")
ns = {}
for name in macs:
    est = json.loads((root / name / "new" / "estimates.json").read_text())
    ns[name] = (est["median"]["point_estimate"], est["median"]["confidence_interval"])
base = ns["mlp_shared_f32"][0]
print("| benchmark | MACs/decision | median ns/decision (95% CI) | ns/MAC | time vs f32 MLP |")
print("|---|---:|---:|---:|---:|")
for name, (t, ci) in ns.items():
    m = int(macs[name])
    print(f"| `{name}` | {m} | {t:.0f} ({ci['lower_bound']:.0f}–{ci['upper_bound']:.0f}) | {t/m:.3f} | {t/base:.2f}× |")
PY
cat bench/results/gpi-host.md
