#!/usr/bin/env bash
# GPI decision cost on the three QEMU boards, in instructions per MAC, against a plain f32
# implementation of the same network built for the M4F (firmware-example feature f32-baseline)
# and measured in the same run.
#
# Method: each firmware runs in QEMU with `-icount shift=0` under `sf-train hil` (the reacher
# episodes of the 8 test tasks, then the golden vectors folded and unfolded); the device times
# each decision and each SetTask with SysTick. Under -icount a tick is a fixed number of guest
# instructions (firmware-example/src/board/ticks.rs): 40 on mps2-an386, 80 on lm3s6965evb,
# 62.5 on microbit. So these are instruction counts, not cycles: QEMU does not model wait
# states, pipelines or the FPU's latencies.
#
# It also runs the CMSIS-NN peer (bench/cmsis-peer, needs gcc-arm-none-eabi) on each board and
# appends its comparison, measured in the same firmware as sf-infer's decisions beside it.
#
# Usage: bench/mcu.sh            (writes bench/results/mcu.md and prints it)
set -euo pipefail
cd "$(dirname "$0")/.."
root=$PWD
sf=target/release/sf-train
[ -x "$sf" ] || cargo build --release -p sf-train
blob=$root/models/reacher.sfb
golden=models/reacher.golden.json
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
# A target directory of its own, so that a concurrent `sf-train hil` build cannot replace an
# ELF between its build and its run.
tdir=$root/firmware-example/target/bench-mcu

# build NAME TARGET FEATURES: firmware-example as sf-train's build_firmware builds it.
build() {
    (cd firmware-example && SF_BLOB=$blob CARGO_TARGET_DIR=$tdir \
        cargo build --release --quiet --target "$2" --no-default-features --features "$3")
    cp "$tdir/$2/release/firmware-example" "$work/$1.elf"
}
# run NAME BOARD: the HIL report as JSON (exit status kept for the checks below).
run() {
    local rc=0
    "$sf" hil --board "$2" --elf "$work/$1.elf" --golden "$golden" --json >"$work/$1.json" || rc=$?
    echo "$rc" >"$work/$1.rc"
}

variants=(
    "mps2-an386 mps2-an386 thumbv7em-none-eabihf board-mps2-an386"
    "mps2-an386-f32 mps2-an386 thumbv7em-none-eabihf board-mps2-an386,f32-baseline"
    "lm3s6965evb lm3s6965evb thumbv7m-none-eabi board-lm3s6965evb"
    "microbit microbit thumbv6m-none-eabi board-microbit"
)
for v in "${variants[@]}"; do
    read -r name board target features <<<"$v"
    echo "building and running $name ($target, $features) ..." >&2
    build "$name" "$target" "$features"
    run "$name" "$board"
done
"$sf" inspect models/reacher.sfb --json >"$work/inspect.json"

# --- CMSIS-NN peer (bench/cmsis-peer): sf-infer and CMSIS-NN timed in one firmware per board;
# its report (bench/cmsis-peer/report.py) is appended to mcu.md below. --------------------------
peer_tdir=$root/bench/cmsis-peer/target/bench-mcu
# peer BOARD TARGET OPT: builds bench/cmsis-peer for BOARD with CMSIS-NN compiled at -OPT and
# runs it once under QEMU; the firmware exits non-zero if the peer's outputs differ from sf-infer's.
peer() {
    (cd bench/cmsis-peer && SF_BLOB=$blob SF_GOLDEN=$root/$golden CMSIS_OPT=$3 CARGO_TARGET_DIR=$peer_tdir \
        cargo build --release --quiet --target "$2" --no-default-features --features "board-$1")
    local rc=0
    timeout 1200 firmware-example/run-qemu.sh "$1" "$peer_tdir/$2/release/cmsis-peer" </dev/null \
        >"$work/peer-$1-$3.txt" || rc=$?
    if [ "$rc" != 0 ]; then
        echo "mcu.sh: cmsis-peer on $1 (-$3) exited $rc:" >&2
        grep -m5 '^X' "$work/peer-$1-$3.txt" >&2 || tail -3 "$work/peer-$1-$3.txt" >&2
        exit 1
    fi
}
for p in "mps2-an386 thumbv7em-none-eabihf O3" "lm3s6965evb thumbv7m-none-eabi O3" \
    "microbit thumbv6m-none-eabi O3" "microbit thumbv6m-none-eabi Os"; do
    read -r board target opt <<<"$p"
    echo "building and running cmsis-peer on $board (CMSIS-NN -$opt) ..." >&2
    peer "$board" "$target" "$opt"
done
# --- end of the CMSIS-NN peer runs ---------------------------------------------------------------

mkdir -p bench/results
python3 - "$work" "$(qemu-system-arm --version | head -1)" "$(rustc --version)" >"$work/mcu.md" <<'PY'
import json, pathlib, sys

work = pathlib.Path(sys.argv[1])
qemu, rustc = sys.argv[2], sys.argv[3]
macs = json.loads((work / "inspect.json").read_text())["files"][0]["macs_per_decision"]
folded_macs, unfolded_macs = macs["folded"], macs["unfolded"]

def report(name):
    text = (work / f"{name}.json").read_text()
    if not text.strip():
        sys.exit(f"mcu.sh: sf-train hil produced no report for {name}")
    r = json.loads(text)
    rc = int((work / f"{name}.rc").read_text())
    if r["timeouts"] or r["errors"] or r["golden_checked"] == 0:
        sys.exit(f"mcu.sh: {name}: {r['timeouts']} timeouts, {r['errors']} errors, "
                 f"{r['golden_checked']} golden checks")
    f32 = name.endswith("-f32")
    # The int8 builds must be bit-exact with host sf-infer; the f32 one cannot be.
    if not f32 and (not r["bit_exact"] or rc != 0):
        sys.exit(f"mcu.sh: {name} is not bit-exact with host sf-infer (exit {rc})")
    return r

boards = [
    ("mps2-an386", "Cortex-M4F", "thumbv7em-none-eabihf", 40.0),
    ("lm3s6965evb", "Cortex-M3", "thumbv7m-none-eabi", 80.0),
    ("microbit", "Cortex-M0", "thumbv6m-none-eabi", 62.5),
]
reports = {b[0]: report(b[0]) for b in boards}
f32 = report("mps2-an386-f32")

def n(x):
    return f"{x:,.0f}".replace(",", " ")

def spread(s):
    lo, hi = s["min"], s["max"]
    return n(s["median"]) + ("" if lo == hi else f" ({n(lo)}–{n(hi)})")

print("# GPI decision cost on the microcontrollers (QEMU)")
print()
print("Generated by `bench/mcu.sh`. Model `models/reacher.sfb` (6 inputs, 64-64 ReLU trunk shared")
print("by 4 policies, heads 4 × (9 actions × 12 features)); every build embeds it and runs")
print("`sf-train hil --golden models/reacher.golden.json` (8 test tasks × 100 steps, then the golden")
print("vectors folded and unfolded). The f32 baseline (`--features f32-baseline`, M4F only) is a plain")
print("f32 implementation of the same network (the f32 checkpoint `models/reacher-ckpt/online.safetensors`")
print("the blob was quantized from, weights in flash), with the same MACs as the unfolded int8 path;")
print("it answers every `Observe`, in either mode, so its two tick rows are the same code.")
print()
print("**Method:** QEMU `-icount shift=0`: the guest executes one instruction per virtual ns and SysTick")
print("runs at the board's modelled clock, so a tick is a fixed number of instructions")
print("(`firmware-example/src/board/ticks.rs`); instructions = SysTick ticks × instructions/tick.")
print("These are **instruction counts, not cycles**: QEMU models no wait states, pipeline or FPU")
print("latencies (a `vdiv.f32` or a 64-bit multiply counts as one instruction). Ticks are medians")
print("over the run (min–max when they differ).")
print()
print(f"MACs per decision (`sf-train inspect --json`): folded int8 {n(folded_macs)}, "
      f"unfolded int8 {n(unfolded_macs)}, f32 baseline {n(unfolded_macs)}.")
base = f32["ticks"]["median"] * 40.0
for board, core, target, ipt in boards:
    r = reports[board]
    rows = [
        ("int8 folded (`gpi_folded`)", r["ticks"], folded_macs),
        ("int8 unfolded (`gpi`)", r["ticks_unfolded"], unfolded_macs),
    ]
    if board == "mps2-an386":
        rows.append(("f32 baseline", f32["ticks"], unfolded_macs))
    print()
    print(f"## {board} ({core}, `{target}`, {ipt:g} instructions/tick)")
    print()
    head = "| decision | MACs | ticks/decision | instructions/decision | instructions/MAC |"
    rule = "|---|---:|---:|---:|---:|"
    if board == "mps2-an386":
        head += " × f32 instructions |"
        rule += "---:|"
    print(head)
    print(rule)
    for label, s, m in rows:
        ins = s["median"] * ipt
        line = f"| {label} | {n(m)} | {spread(s)} | {n(ins)} | {ins / m:.2f} |"
        if board == "mps2-an386":
            line += f" {ins / base:.2f}× |"
        print(line)
    print()
    print("| build | SetTask (fold) ticks | fold instructions | flash bytes | RAM bytes (static + stack peak) | bit-exact with host sf-infer |")
    print("|---|---:|---:|---:|---:|---|")
    builds = [("int8", r)] + ([("f32 baseline", f32)] if board == "mps2-an386" else [])
    for label, x in builds:
        fold = x["fold_ticks"]
        exact = "yes" if x["bit_exact"] else (
            f"no (expected: f32; {x['mismatches']}/{x['decisions']} decisions differ in action, policy or q)")
        print(f"| {label} | {spread(fold)} | {n(fold['median'] * ipt)} | {n(x['flash_bytes'])} | "
              f"{n(x['ram_bytes'])} ({x['static_ram_bytes']} + {x['stack_peak_bytes']}) | {exact} |")
m4 = reports["mps2-an386"]
fi, ui = m4["ticks"]["median"] * 40.0, m4["ticks_unfolded"]["median"] * 40.0
print()
print(f"On the M4F, per decision the folded int8 path executes {fi / base:.2f}× the f32 baseline's")
print(f"instructions and the unfolded int8 path {ui / base:.2f}×; per MAC, "
      f"{(fi / folded_macs) / (base / unfolded_macs):.2f}× and {(ui / unfolded_macs) / (base / unfolded_macs):.2f}×.")
print("The f32 build still folds on SetTask (the protocol is unchanged); its decisions never use the fold.")
print()
print(f"Toolchain: {rustc}; {qemu}; LTO, one codegen unit; opt-level \"s\" on the M4F and M0, 3 on the M3 (`firmware-example/.cargo/config.toml`; `bench/opt_levels.sh` measures the choice, `bench/results/opt-levels.md`).")
PY
# CMSIS-NN peer section (exits non-zero on a missing run or a failed output check).
python3 bench/cmsis-peer/report.py "$work" >>"$work/mcu.md"
mv "$work/mcu.md" bench/results/mcu.md
cat bench/results/mcu.md
