#!/usr/bin/env bash
# Firmware opt-level against speed and flash, per board: the measurement behind the per-core
# choice in firmware-example/.cargo/config.toml.
#
# Builds firmware-example for each board at four settings (the whole build at "s"; "s" with
# sf-infer at 3; 2; 3), runs each under `sf-train hil --golden` (QEMU -icount shift=0, so
# instruction counts repeat exactly) and prints one Markdown row per build: flash, RAM, and the
# median instructions per folded and unfolded decision and per fold (SetTask). Each build must
# stay bit-exact with the host.
#
# Usage: bench/opt_levels.sh        (about 10 minutes on two cores)
set -euo pipefail
cd "$(dirname "$0")/.."
root=$PWD
sf=target/release/sf-train
[ -x "$sf" ] || cargo build --release -p sf-train
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT

# quote LEVEL: a Cargo config value ("s" and "z" are strings, digits are integers).
quote() { case $1 in s | z) echo "\"$1\"" ;; *) echo "$1" ;; esac; }

echo "| board | opt-level | sf-infer opt-level | flash B | RAM B | folded decision | unfolded decision | fold (SetTask) |"
echo "|---|---|---|---:|---:|---:|---:|---:|"
for b in "mps2-an386 thumbv7em-none-eabihf" "lm3s6965evb thumbv7m-none-eabi" "microbit thumbv6m-none-eabi"; do
    read -r board target <<<"$b"
    for levels in "s s" "s 3" "2 2" "3 3"; do
        read -r all sfi <<<"$levels"
        tdir=$root/firmware-example/target/opt-levels-$all-$sfi
        # RUSTFLAGS replaces the per-target opt-level of .cargo/config.toml, so the profile's
        # level is the one that counts here.
        (cd firmware-example && SF_BLOB=$root/models/reacher.sfb CARGO_TARGET_DIR=$tdir \
            RUSTFLAGS="-C link-arg=-Tlink.x" cargo build --release --quiet --target "$target" \
            --no-default-features --features "board-$board" \
            --config "profile.release.opt-level=$(quote "$all")" \
            --config "profile.release.package.sf-infer.opt-level=$(quote "$sfi")")
        "$sf" hil --board "$board" --elf "$tdir/$target/release/firmware-example" \
            --golden models/reacher.golden.json --steps 20 --json >"$work/r.json"
        python3 - "$work/r.json" "$board" "$all" "$sfi" <<'PY'
import json, sys
r = json.load(open(sys.argv[1]))
if not r["bit_exact"]:
    sys.exit(f"opt_levels.sh: {sys.argv[2]} at {sys.argv[3]}/{sys.argv[4]} is not bit-exact")
i = r["instructions"]
f = lambda x: f"{round(x):,}".replace(",", " ")
print(f"| {sys.argv[2]} | {sys.argv[3]} | {sys.argv[4]} | {f(r['flash_bytes'])} | {f(r['ram_bytes'])} "
      f"| {f(i['decision_folded'])} | {f(i['decision_unfolded'])} | {f(i['fold'])} |")
PY
    done
done
