#!/usr/bin/env bash
# The CMSIS-NN peer check: the reacher's network through CMSIS-NN's kernels on each board in
# QEMU (bench/cmsis-peer), which exits non-zero when the peer's trunk activations, ψ or folded
# outputs differ from sf-infer's (bench/results/mcu.md states the relation per layer).
#
# CMSIS-NN is Arm's tree, not this repository's. It is found at $CMSIS_NN, else at
# ../shared/peers/cmsis-nn beside the clone. Without it the check is skipped: the script says
# why and how to point it at a checkout, and exits 77 (the usual "skipped" status) so that
# scripts/test.sh counts it as skipped. Under CI=true the check must run: a missing tree fails.
set -euo pipefail
cd "$(dirname "$0")/.."

if [ -z "${CMSIS_NN:-}" ] && [ -d ../shared/peers/cmsis-nn ]; then
    CMSIS_NN=$(cd ../shared/peers/cmsis-nn && pwd)
fi
if [ -z "${CMSIS_NN:-}" ] || [ ! -f "$CMSIS_NN/Include/arm_nnfunctions.h" ]; then
    where="CMSIS_NN=${CMSIS_NN:-unset}, and no ../shared/peers/cmsis-nn beside the clone"
    if [ "${CI:-}" = true ]; then
        echo "cmsis-peer: CMSIS-NN not found ($where); under CI=true the peer check must run" >&2
        exit 1
    fi
    echo "SKIPPED: the CMSIS-NN peer check: CMSIS-NN not found ($where)."
    echo "  To run it, point CMSIS_NN at a checkout of Arm's CMSIS-NN (github.com/ARM-software/CMSIS-NN):"
    echo "    CMSIS_NN=/path/to/CMSIS-NN ./scripts/test.sh"
    echo "  It compiles Source/FullyConnectedFunctions and Source/NNSupportFunctions from it."
    exit 77
fi
export CMSIS_NN

peer_log=$(mktemp)
trap 'rm -f "$peer_log"' EXIT
for b in "thumbv7em-none-eabihf board-mps2-an386" "thumbv7m-none-eabi board-lm3s6965evb" "thumbv6m-none-eabi board-microbit"; do
    read -r target feature <<<"$b"
    if ! (cd bench/cmsis-peer && cargo run --release --quiet --target "$target" --no-default-features \
        --features "$feature" </dev/null >"$peer_log" 2>&1); then
        tail -20 "$peer_log" >&2
        echo "cmsis-peer on $feature failed (log above)" >&2
        exit 1
    fi
    echo "cmsis-peer $feature: outputs checked against sf-infer, $(grep -c . "$peer_log") report lines"
done
