/* Memory map of QEMU's mps2-an386 (Cortex-M4F): code in ZBT SSRAM1 at 0, data and stack in
   SSRAM2/3 at 0x2000_0000 (4 MiB each). QEMU's -kernel loads every segment where it is linked,
   so .data needs no copy; .bss is zeroed by the reset code. */
MEMORY
{
  CODE : ORIGIN = 0x00000000, LENGTH = 4M
  RAM  : ORIGIN = 0x20000000, LENGTH = 4M
}
ENTRY(reset);
SECTIONS
{
  .vectors ORIGIN(CODE) : { KEEP(*(.vectors)) } > CODE
  .text : { *(.text .text.*) } > CODE
  .rodata : { *(.rodata .rodata.*) } > CODE
  .data : { *(.data .data.*) } > RAM
  .bss (NOLOAD) : { . = ALIGN(4); __sbss = .; *(.bss .bss.*) *(COMMON); . = ALIGN(4); __ebss = .; } > RAM
  __stack_top = ORIGIN(RAM) + LENGTH(RAM);
  /DISCARD/ : { *(.ARM.exidx .ARM.exidx.*) }
}
