/* BBC micro:bit v1, Nordic nRF51822 (Cortex-M0), as QEMU's microbit models it:
   256 KiB flash at 0, 16 KiB SRAM at 0x20000000 (QEMU's nRF51 SoC has exactly 16 KiB, so a
   larger LENGTH would put the initial stack pointer in unmapped memory). */
MEMORY
{
  FLASH : ORIGIN = 0x00000000, LENGTH = 256K
  RAM   : ORIGIN = 0x20000000, LENGTH = 16K
}
