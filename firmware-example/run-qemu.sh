#!/bin/sh
# Runs a firmware ELF under QEMU with the board's UART0 on stdin/stdout.
#
#   run-qemu.sh BOARD ELF        BOARD: mps2-an386 | lm3s6965evb | microbit
#
# Works with stdin/stdout on pipes as well as a terminal: `-serial stdio` without a monitor
# (on a terminal, Ctrl-C stops QEMU). `-icount shift=0` makes the guest's clock advance
# 1 ns per instruction, so tick counts repeat run to run. Semihosting lets a firmware panic
# end QEMU with exit status 1. QEMU's own messages go to stderr. Extra QEMU flags may follow
# in QEMU_EXTRA (e.g. QEMU_EXTRA="-d guest_errors").
set -eu

if [ $# -ne 2 ]; then
    echo "usage: $0 mps2-an386|lm3s6965evb|microbit ELF" >&2
    exit 2
fi
board=$1
elf=$2
case "$board" in
    mps2-an386 | lm3s6965evb | microbit) ;;
    *)
        echo "$0: unknown board '$board' (mps2-an386, lm3s6965evb, microbit)" >&2
        exit 2
        ;;
esac
if [ ! -f "$elf" ]; then
    echo "$0: no such ELF: $elf" >&2
    exit 2
fi

# shellcheck disable=SC2086 # QEMU_EXTRA is a list of flags
exec qemu-system-arm -machine "$board" -display none -monitor none -serial stdio \
    -icount shift=0 -semihosting-config enable=on,target=native ${QEMU_EXTRA:-} -kernel "$elf"
