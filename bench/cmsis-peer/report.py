#!/usr/bin/env python3
"""The CMSIS-NN peer section of bench/results/mcu.md, from the cmsis-peer firmware's output.

usage: report.py DIR
DIR holds peer-<board>-<opt>.txt (the UART output of one QEMU run each, see src/main.rs) and
inspect.json (`sf-train inspect models/reacher.sfb --json`, for the MACs per decision).
Exits with status 1 if a run is missing, incomplete or reports a failed check.
"""
import json
import pathlib
import statistics
import sys

work = pathlib.Path(sys.argv[1])
macs = json.loads((work / "inspect.json").read_text())["files"][0]["macs_per_decision"]
folded_macs, unfolded_macs = macs["folded"], macs["unfolded"]
# (board, core, CMSIS-NN path, instructions per tick, C optimization levels built)
BOARDS = [
    ("mps2-an386", "Cortex-M4F", "DSP (`-mcpu=cortex-m4 -mfloat-abi=hard -mfpu=fpv4-sp-d16`)", 40.0, ["O3"]),
    ("lm3s6965evb", "Cortex-M3", "pure C (`-mcpu=cortex-m3`; no DSP extension)", 80.0, ["O3"]),
    ("microbit", "Cortex-M0", "pure C (`-mcpu=cortex-m0`)", 62.5, ["O3", "Os"]),
]


def n(x):
    return f"{x:,.0f}".replace(",", " ")


def parse(board, opt):
    path = work / f"peer-{board}-{opt}.txt"
    lines = [l.split() for l in path.read_text().splitlines() if l.strip()] if path.exists() else []
    ends = [l for l in lines if l[0] == "E"]
    fails = [" ".join(l) for l in lines if l[0] == "X"]
    if not ends or fails or int(ends[-1][2]) != 0:
        sys.exit(f"cmsis-peer {board} -{opt}: " + ("; ".join(fails[:5]) or "incomplete run"))
    if lines[0][:3] != ["P", board, opt]:
        sys.exit(f"cmsis-peer {board} -{opt}: the firmware reports {' '.join(lines[0])}")
    d = [l for l in lines if l[0] == "D"]
    t = [l for l in lines if l[0] == "T"]
    med = lambda rows, i: statistics.median_low(int(r[i]) for r in rows)
    return {
        "decisions": int(ends[-1][1]),
        "saturated": int(ends[-1][3]), "saturated_scaled": int(ends[-1][4]),
        "same_scaled": int(ends[-1][5]), "drop": int(ends[-1][6]),
        "sf_folded": med(d, 3), "sf_unfolded": med(d, 4),
        "peer_folded": med(d, 5), "peer_unfolded": med(d, 6),
        "same_folded": sum(int(r[7]) for r in d), "same_unfolded": sum(int(r[8]) for r in d),
        "fold": med(t, 2), "prep": med(t, 3), "k": sorted({int(r[4]) for r in t}),
    }


runs = {(b, o): parse(b, o) for b, _, _, _, opts in BOARDS for o in opts}
print()
print("## sf-infer beside the CMSIS-NN peer (bench/cmsis-peer, same run)")
print()
print("One bench firmware per board (`bench/cmsis-peer`, board support compiled from")
print("`firmware-example/src/board`) embeds `models/reacher.sfb` and links the unmodified CMSIS-NN")
print("subset of `../shared/peers/cmsis-nn` (see its PROVENANCE.md), compiled by `arm-none-eabi-gcc`.")
print("For each of the 10 golden tasks × 32 golden observations it times, with SysTick as above,")
print("sf-infer's folded (`gpi_folded`) and unfolded (`gpi`) decision and the peer's two decisions on")
print("the same weights, per-channel multipliers and shifts; ticks are medians over the 320.")
print()
print("- **Trunk (both peer decisions):** the observation quantizer, then")
print("  `arm_fully_connected_per_channel_s8` for 6→64 and 64→64 (ReLU as the activation range")
print("  `[zp, 127]`). CMSIS-NN takes one input offset per tensor, so the first layer's per-element")
print("  input zero points are folded into its bias offline, `b' = b − Σ_i W_ri·zp_i` (input offset")
print("  0); the second layer's input offset is −zp₁. Both use CMSIS-NN's default double-rounding")
print("  requantization, which is TFLite's `MultiplyByQuantizedMultiplier`, as in sf-infer.")
print("- **Unfolded decision:** the 432 head rows as one `arm_fully_connected_per_channel_s8` (int8")
print("  weights, per-channel requantization), then ψ·w and the argmax in Rust. CMSIS-NN's output is")
print("  int8 where sf-infer's ψ is int16: ψ_peer = clamp(ψ_sf-infer, −128, 127).")
print("- **Folded decision:** CMSIS-NN has no layer with int16 weights. The nearest kernel is the")
print("  int16 × int8 `arm_nn_vec_mat_mult_t_s16` (what `arm_fully_connected_s16` runs per batch),")
print("  with roles transposed: each of the 36 folded rows v_r (sf-infer's fold, copied to natural")
print("  order) is its int16 vector and the trunk's 64 int8 outputs its one-row matrix, one call per")
print("  row with the int64 bias `b'_r = c_r − zp₂·Σ_i v_ri` and a per-row shift, then the argmax in")
print("  Rust. Its requantization ends in int16, so every row is put on one output scale Q·2^−k,")
print("  k chosen per task so that no row can reach the int16 clamp:")
print("  `out_r = requantize_s64(Σ_i v_ri·x_i + b'_r, 2^14, 1 − E_r − k)` (round half up), against")
print("  sf-infer's `Q_r = round((Σ_i v_ri·x̃_i + c_r)·2^−E_r)` (half away from zero): the same")
print("  integer before the last rounding, k more bits dropped.")
print("- **Peer fold:** CMSIS-NN has nothing to fold; the peer uses sf-infer's `fold_task` plus its")
print("  own preparation (reorder v, b'_r, shifts, k), timed separately.")
print()
print("**Checked on the device, every decision (a mismatch fails the bench):** the peer's trunk")
print("activations equal sf-infer's bit for bit (sf-infer's own `psi` through the same trunk under")
print("identity heads, `ψ = x − zp`); all 432 peer ψ equal clamp(sf-infer's ψ, −128, 127), both at the")
print("blob's head shifts (the timed call) and, in a second untimed call of the same layer, at the head")
print("shifts lowered by 8, against sf-infer's ψ on the blob rebuilt with those shifts (ψ/2^8 fits int8,")
print("so this compares the full value, not just a clamp); every peer")
print("folded output equals the formula above evaluated on sf-infer's folded rows and trunk, and that")
print("same integer rounds to sf-infer's folded Q (`q_values_folded`) for all 36 rows.")
print()
print("| board | decision | MACs | sf-infer instructions | sf-infer instr/MAC | CMSIS-NN instructions | CMSIS-NN instr/MAC | sf-infer ÷ CMSIS-NN | same (action, policy) |")
print("|---|---|---:|---:|---:|---:|---:|---:|---:|")
for board, core, path, ipt, opts in BOARDS:
    for key, macs in [("folded", folded_macs), ("unfolded", unfolded_macs)]:
        # The peer at its best C optimization level for this decision; sf-infer from that run.
        best = min(opts, key=lambda o: runs[(board, o)][f"peer_{key}"])
        r = runs[(board, best)]
        sf, pe = r[f"sf_{key}"] * ipt, r[f"peer_{key}"] * ipt
        flag = f" (`-{best}`)" if len(opts) > 1 else ""
        print(f"| {board} ({core}) | {key} | {n(macs)} | {n(sf)} | {sf / macs:.2f} | {n(pe)}{flag} | "
              f"{pe / macs:.2f} | {sf / pe:.2f}× | {r[f'same_{key}']}/{r['decisions']} |")
print()
print("| board | CMSIS-NN path | C flags | peer folded instructions | peer unfolded instructions | SetTask (sf-infer fold) | peer preparation | k |")
print("|---|---|---|---:|---:|---:|---:|---|")
for board, core, path, ipt, opts in BOARDS:
    for o in opts:
        r = runs[(board, o)]
        print(f"| {board} | {path} | `-{o}` | {n(r['peer_folded'] * ipt)} | {n(r['peer_unfolded'] * ipt)} | "
              f"{n(r['fold'] * ipt)} | {n(r['prep'] * ipt)} | {', '.join(map(str, r['k']))} |")
r = runs[("mps2-an386", "O3")]
print()
print("The M0 rows of the first table use CMSIS-NN's best of `-O3`/`-Os` for each decision. The")
print("peer's decisions are not sf-infer's: at the blob's shifts its int8 ψ saturate "
      f"({n(r['saturated'])} of {n(r['decisions'] * 432)} sf-infer")
print("ψ values are outside int8: this model's ψ are int16 Q-format values), and its folded Q keeps k")
print("fewer bits, so near-ties resolve differently; the last column counts the decisions whose")
print("(action, policy) still equals sf-infer's. With the heads' shifts lowered by "
      f"{r['drop']} (ψ/2^{r['drop']} in int8, {n(r['saturated_scaled'])}")
print(f"saturated) the peer's unfolded decision equals sf-infer's in {r['same_scaled']}/{r['decisions']} (M4F). "
      "The instruction counts do not depend on the scale.")
