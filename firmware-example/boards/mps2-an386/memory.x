/* MPS2 AN386 (Cortex-M4F) as QEMU models it: 4 MiB SSRAM1 for code at 0, 4 MiB SSRAM2/3 at 0x20000000.

   The top 128 KiB of the code memory are the model partition (docs/PARTITION.md): slots A and
   B of 64 KiB each, for a blob of up to 65 504 B (the reacher's int16-head blob is 64 904 B).
   `sf-train image` reads this file. */
MEMORY
{
  FLASH   : ORIGIN = 0x00000000, LENGTH = 3968K
  MODEL_A : ORIGIN = 0x003E0000, LENGTH = 64K
  MODEL_B : ORIGIN = 0x003F0000, LENGTH = 64K
  RAM     : ORIGIN = 0x20000000, LENGTH = 4M
}

/* For src/board/slots.rs. */
_sf_slot_a = ORIGIN(MODEL_A);
_sf_slot_b = ORIGIN(MODEL_B);
_sf_slot_len = LENGTH(MODEL_A);
