#!/usr/bin/env bash
# The full test suite: what CI runs, and what a developer runs before pushing.
# Installs what it needs (the thumb targets, QEMU), so it works on a fresh machine.
set -euo pipefail
cd "$(dirname "$0")/.."

step() { printf '\n==> %s\n' "$*"; }

THUMB_TARGETS=(thumbv6m-none-eabi thumbv7m-none-eabi thumbv7em-none-eabihf)

step "install toolchain pieces"
rustup target add "${THUMB_TARGETS[@]}"
rustup component add rustfmt clippy
# The HIL tests run the firmware under QEMU (Debian's qemu-system-arm); the integer kernels build
# C peers with the ARM GCC and newlib. `sf-train demo` checks for the same three packages.
if ! command -v qemu-system-arm >/dev/null || ! command -v arm-none-eabi-gcc >/dev/null \
    || ! { [ -f /usr/lib/arm-none-eabi/newlib/libc.a ] || [ -f /usr/lib/arm-none-eabi/lib/libc.a ]; }; then
    SUDO=$([ "$(id -u)" -eq 0 ] && echo "" || echo sudo)
    $SUDO apt-get update
    $SUDO env DEBIAN_FRONTEND=noninteractive apt-get install -y qemu-system-arm gcc-arm-none-eabi libnewlib-arm-none-eabi
fi
qemu-system-arm --version | head -1
arm-none-eabi-gcc --version | head -1
# The sweep's Slurm backend is tested against a real one-node Slurm (scripts/slurm-test.sh).
if ! command -v slurmctld >/dev/null || ! command -v slurmd >/dev/null || ! command -v sbatch >/dev/null \
    || ! command -v munged >/dev/null; then
    SUDO=$([ "$(id -u)" -eq 0 ] && echo "" || echo sudo)
    $SUDO apt-get update
    $SUDO env DEBIAN_FRONTEND=noninteractive apt-get install -y slurmctld slurmd slurm-client munge
fi

# The SF-DQN update is checked against a PyTorch twin (sf-train/tests/torch_twin.rs). PyPI's Linux
# wheel is the CUDA build, about 5 GB with its packages; installed once per machine.
if ! python3 -c "import torch" 2>/dev/null; then
    python3 -m pip install --quiet torch
fi
python3 -c "import torch; print('torch', torch.__version__)"

step "format"
cargo fmt --all --check
(cd firmware-example && cargo fmt --check)
(cd bench/cmsis-peer && cargo fmt --check)

step "clippy (host workspace, all features)"
cargo clippy --workspace --all-targets --all-features -- -D warnings

step "tests (host workspace, all features)"
test_log=$(mktemp)
cargo test --workspace --all-features 2>&1 | tee "$test_log"

step "sf-infer on every thumb target, default features: no std anywhere in its tree"
for t in "${THUMB_TARGETS[@]}"; do
    cargo build -p sf-infer --release --target "$t"
done
# No dependency of the device build may enable std or alloc.
if cargo tree -p sf-infer --target thumbv6m-none-eabi -e no-dev,features --prefix none \
    | grep -E 'feature "(std|alloc|use-std)"'; then
    echo "sf-infer's default dependency tree enables std or alloc" >&2
    exit 1
fi

step "firmware-example: clippy and build for each board (the HIL tests above ran them in QEMU)"
(
    cd firmware-example
    cargo clippy --release -- -D warnings
    cargo clippy --release --target thumbv7m-none-eabi --no-default-features --features board-lm3s6965evb -- -D warnings
    cargo clippy --release --target thumbv6m-none-eabi --no-default-features --features board-microbit -- -D warnings
)

step "kernels: the shipped firmware runs the assembly kernels (disassembly check)"
./scripts/check-kernels.sh

step "CMSIS-NN peer: the same network through CMSIS-NN's kernels, checked against sf-infer on the device"
# bench/cmsis-peer exits non-zero when the peer's trunk activations, ψ or folded outputs differ
# from sf-infer's (bench/results/mcu.md states the relation per layer); bench/mcu.sh times it.
peer_log=$(mktemp)
for b in "thumbv7em-none-eabihf board-mps2-an386" "thumbv7m-none-eabi board-lm3s6965evb" "thumbv6m-none-eabi board-microbit"; do
    read -r target feature <<<"$b"
    if ! (cd bench/cmsis-peer && cargo run --release --quiet --target "$target" --no-default-features \
        --features "$feature" </dev/null >"$peer_log" 2>&1); then
        tail -20 "$peer_log" >&2
        echo "cmsis-peer on $feature failed (log above)" >&2
        exit 1
    fi
    echo "cmsis-peer $feature: outputs checked, $(grep -c . "$peer_log") report lines"
done
rm -f "$peer_log"

step "no-panic proof: a probe calling sf-infer's whole public API must link without a panic handler"
./scripts/no-panic.sh

step "fuzz smoke run: 60 s per target (the recorded 10-minute runs are in bench/results/fuzz.md)"
./scripts/fuzz.sh 60

step "sweep on a real Slurm: one node on localhost, 2 configs x 2 seeds of the smoke sweep"
# The daemons run as root (through sudo for another user); the jobs run the sf-train that the
# tests above built.
SUDO=$([ "$(id -u)" -eq 0 ] && echo "" || echo sudo)
$SUDO env SF_TRAIN="$PWD/target/debug/sf-train" ./scripts/slurm-test.sh

echo
# One closing line for the whole suite, summed over every cargo test binary.
awk '/^test result:/ { p += $4; f += $6 } END { printf "tests: %d passed, %d failed\n", p, f }' "$test_log"
