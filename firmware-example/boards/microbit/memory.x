/* BBC micro:bit v1, Nordic nRF51822 (Cortex-M0), as QEMU's microbit models it:
   256 KiB flash at 0, 16 KiB SRAM at 0x20000000 (QEMU's nRF51 SoC has exactly 16 KiB, so a
   larger LENGTH would put the initial stack pointer in unmapped memory).

   The last 80 KiB of flash are the model partition (docs/PARTITION.md): slots A and B of
   40 KiB each (40 flash pages of 1 KiB), for a blob of up to 40 928 B (the reacher's int8 blob
   is 37 256 B; int16 heads are refused on the M0). `sf-train image` reads this file. */
MEMORY
{
  FLASH   : ORIGIN = 0x00000000, LENGTH = 176K
  MODEL_A : ORIGIN = 0x0002C000, LENGTH = 40K
  MODEL_B : ORIGIN = 0x00036000, LENGTH = 40K
  RAM     : ORIGIN = 0x20000000, LENGTH = 16K
}

/* For src/board/slots.rs. */
_sf_slot_a = ORIGIN(MODEL_A);
_sf_slot_b = ORIGIN(MODEL_B);
_sf_slot_len = LENGTH(MODEL_A);
