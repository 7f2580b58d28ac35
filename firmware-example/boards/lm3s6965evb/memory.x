/* TI Stellaris LM3S6965 (Cortex-M3) on the LM3S6965EVB, as QEMU's lm3s6965evb models it:
   256 KiB flash at 0, 64 KiB SRAM at 0x20000000.

   The upper 128 KiB of flash are the model partition (docs/PARTITION.md): slots A and B of
   64 KiB each (64 flash pages of 1 KiB), for a blob of up to 65 504 B (the reacher's int16-head
   blob is 64 904 B). `sf-train image` reads this file. */
MEMORY
{
  FLASH   : ORIGIN = 0x00000000, LENGTH = 128K
  MODEL_A : ORIGIN = 0x00020000, LENGTH = 64K
  MODEL_B : ORIGIN = 0x00030000, LENGTH = 64K
  RAM     : ORIGIN = 0x20000000, LENGTH = 64K
}

/* For src/board/slots.rs. */
_sf_slot_a = ORIGIN(MODEL_A);
_sf_slot_b = ORIGIN(MODEL_B);
_sf_slot_len = LENGTH(MODEL_A);
