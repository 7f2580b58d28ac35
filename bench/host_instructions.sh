#!/usr/bin/env bash
# Host instructions per decision, this checkout against a baseline revision, counted by
# callgrind (repeatable to about 0.3 %, unlike wall time on a shared VM): folded and unfolded decisions and
# task folds of models/reacher.sfb through the portable kernels.
# Usage: bench/host_instructions.sh [BASE_REV]   (default: HEAD~1). Needs valgrind.
set -euo pipefail
cd "$(dirname "$0")/.."
root=$PWD
base=${1:-HEAD~1}
command -v valgrind >/dev/null || { echo "host_instructions.sh: needs valgrind (apt-get install valgrind)" >&2; exit 1; }
work=$(mktemp -d)
trap 'git worktree remove --force "$work/base" >/dev/null 2>&1 || true; rm -rf "$work"' EXIT
git worktree add --detach "$work/base" "$base" >/dev/null 2>&1
# The same harness built against each sf-infer.
for side in base head; do
    mkdir -p "$work/$side-count"
    cp -r bench/host-count/src bench/host-count/Cargo.toml "$work/$side-count/"
    src=$root/sf-infer
    [ "$side" = base ] && src=$work/base/sf-infer
    sed -i "s|path = \"../../sf-infer\"|path = \"$src\"|" "$work/$side-count/Cargo.toml"
    (cd "$work/$side-count" && cargo build --release --quiet)
done
count() { valgrind --tool=callgrind --callgrind-out-file=/dev/null "$@" 2>&1 | awk '/Collected/ { print $NF }'; }
n=200
echo "| path | $base | HEAD | HEAD ÷ $base |"
echo "|---|---:|---:|---:|"
for mode in folded unfolded fold; do
    per=()
    for side in base head; do
        bin=$work/$side-count/target/release/host-count
        zero=$(count "$bin" models/reacher.sfb "$mode" 0)
        full=$(count "$bin" models/reacher.sfb "$mode" "$n")
        per+=($(( (full - zero) / n )))
    done
    python3 -c "b, h = ${per[0]}, ${per[1]}; print(f'| {\"$mode\"} | {b} | {h} | {h / b:.3f} |')"
done
