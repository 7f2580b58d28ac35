#!/usr/bin/env bash
# Disassembly check: the firmware that ships runs sf-infer's assembly kernels, not their
# portable twins.
#
# For the M4F (thumbv7em, DSP extension) build, `sf_infer::kernel::dot3_i8` must contain the
# `SXTB16`/`SMLAD` loop and `dot3_i16` and `dot3_w16` (int16 heads read from the blob) the
# `SMLAD` loop; for the M0 (thumbv6m) build, both must
# contain the `LDRSB`/`LDRSH` + `MULS` loops; the M3 (thumbv7m) build has no DSP and must not
# contain `SMLAD` at all. In each build the decision path must call `dot3_i8`, so the kernels are
# not dead code. The HIL tests tie the same builds to the host's portable twin bit for bit.
#
# Needs arm-none-eabi-objdump (gcc-arm-none-eabi), which scripts/test.sh installs.
set -euo pipefail
cd "$(dirname "$0")/../firmware-example"

status=0
failed=0
fail() {
    echo "check-kernels: $*" >&2
    status=1
    failed=1
}

# body DISASSEMBLY SYMBOL: the disassembly of one function (demangled name, hash dropped).
# (Reads all its input: an early exit would SIGPIPE the producer under pipefail.)
body() {
    awk -v sym="<$2>:" '$2 == sym { on = 1; next } on && /^$/ { on = 0 } on { print }' "$1"
}

# check BOARD TARGET MNEMONIC...: every mnemonic in both kernels, and a call to dot3_i8.
check() {
    local board=$1 target=$2
    shift 2
    failed=0
    # `unsigned`, as the HIL tests build it (a build that takes updates must choose).
    cargo build --release --quiet --target "$target" --no-default-features --features "board-$board,unsigned"
    local elf=target/$target/release/firmware-example dis
    dis=$(mktemp)
    arm-none-eabi-objdump -d --no-show-raw-insn -C "$elf" >"$dis"
    for k in dot3_i8 dot3_i16 ${EXTRA_KERNELS:-}; do
        local text
        text=$(body "$dis" "sf_infer::kernel::$k")
        [ -n "$text" ] || { fail "$board: no function sf_infer::kernel::$k in $elf"; continue; }
        for m in "$@"; do
            # dot3_i16 loads half-words: ldrsb stands for ldrsh there.
            local want=$m
            [ "$k" = dot3_i16 ] && [ "$m" = ldrsb ] && want=ldrsh
            [ "$k" != dot3_i8 ] && [ "$m" = sxtb16 ] && continue
            grep -qE "^\s+[0-9a-f]+:\s+$want\b" <<<"$text" || fail "$board: $k has no $want"
        done
    done
    grep -qE "bl\s+[0-9a-f]+ <sf_infer::kernel::dot3_i8>" "$dis" || fail "$board: nothing calls sf_infer::kernel::dot3_i8"
    rm -f "$dis"
    [ "$failed" = 1 ] || echo "check-kernels: $board ($target): kernels present and called (${*})"
}

# Only the M4F has an assembly kernel for the int16 heads (the M0 keeps int8 heads).
EXTRA_KERNELS=dot3_w16 check mps2-an386 thumbv7em-none-eabihf sxtb16 smlad
check microbit thumbv6m-none-eabi ldrsb muls
# The M3 has no DSP extension: an SMLAD there would fault.
cargo build --release --quiet --target thumbv7m-none-eabi --no-default-features --features board-lm3s6965evb
m3=$(arm-none-eabi-objdump -d --no-show-raw-insn target/thumbv7m-none-eabi/release/firmware-example)
if grep -qE "\s(smlad|sxtb16)\s" <<<"$m3"; then
    fail "lm3s6965evb: the Cortex-M3 build contains DSP instructions"
else
    echo "check-kernels: lm3s6965evb (thumbv7m-none-eabi): no DSP instructions, portable kernels"
fi
exit "$status"
