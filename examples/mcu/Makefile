# The generated float step on Cortex-M4F and Cortex-M7, run under QEMU (see README.md).
#
#   make        generate the float build and the rows, cross-compile both images into build/
#   make run    run them under QEMU, compare with the host float build bit for bit, print the figures
#
# Needs: apt-get install gcc-arm-none-eabi picolibc-arm-none-eabi qemu-system-arm

ROOT    := ../..
ARCGEN  ?= $(ROOT)/.venv/bin/arcgen
PYTHON  ?= $(ROOT)/.venv/bin/python
MODEL   ?= ../swing_arm.yaml
# the model's name: its file's top-level `name:` key
NAME    ?= $(shell sed -n 's/^name:[[:space:]]*\([a-z_0-9]*\).*/\1/p' $(MODEL))
BUILD   := build
CROSS   ?= arm-none-eabi-
QEMU    ?= qemu-system-arm
CORES   := m4 m7

# The project's strict flags; -ffp-contract=off keeps a*b+c two roundings, as on the host.
WARN    := -std=c99 -pedantic -Wall -Wextra -Wshadow -Wdouble-promotion -Wfloat-conversion \
           -Wmissing-prototypes -Wstrict-prototypes -Wconversion -Wundef -Werror
OPT     := -O2 -ffp-contract=off
CPU_m4  := -mcpu=cortex-m4 -mthumb -mfpu=fpv4-sp-d16 -mfloat-abi=hard
CPU_m7  := -mcpu=cortex-m7 -mthumb -mfpu=fpv5-d16 -mfloat-abi=hard
BOARD_m4 := mps2-an386
BOARD_m7 := mps2-an500
# picolibc's crt0 sets up the C runtime, enables the FPU and exits through semihosting.
PICOLIBC := --specs=picolibc.specs --oslib=semihost --crt0=semihost
# mps2 boards: code in SSRAM1 at 0 (the vector table first), data in SSRAM2/3 at 0x20000000;
# picolibc.ld places its memories at these symbols.
MEMORY  := -Wl,--defsym=__flash=0x00000000 -Wl,--defsym=__flash_size=0x00400000 \
           -Wl,--defsym=__ram=0x20000000 -Wl,--defsym=__ram_size=0x00400000
# printf without floating point: the image holds no double code at all.
LDFLAGS := -DPICOLIBC_INTEGER_PRINTF_SCANF $(MEMORY)
# -icount shift=0: every instruction is 1 ns of virtual time; SysTick counts it deterministically.
QEMUFLAGS := -nographic -semihosting-config enable=on,target=native -icount shift=0

STEP      := $(BUILD)/$(NAME)
# The model the build folder holds: rewritten when MODEL names another file (two models of the same
# name, the paper's law and a valve step, must not share a stale build).
MODEL_STAMP := $(BUILD)/model.txt
ifneq ($(filter-out clean,$(or $(MAKECMDGOALS),all)),)
$(shell mkdir -p $(BUILD) && echo '$(abspath $(MODEL))' | cmp -s - $(MODEL_STAMP) \
        || echo '$(abspath $(MODEL))' > $(MODEL_STAMP))
endif
GENERATOR := $(wildcard $(ROOT)/arcgen/*.py $(ROOT)/arcgen/*/*.py $(ROOT)/arcgen/*/*/*.py $(ROOT)/arcgen/*/*/*/*.py \
                        $(ROOT)/templates/c/*.j2 \
                        $(ROOT)/templates/mcu/*.j2)

.PHONY: all run clean

all: $(foreach c,$(CORES),$(BUILD)/$(c)/mcu.elf)

run: $(foreach c,$(CORES),$(BUILD)/$(c)/run.txt) $(BUILD)/expected.txt
	@$(PYTHON) -m arcgen.targets.mcu check $(BUILD) --name $(NAME) $(CORES)

$(STEP)/manifest.json: $(MODEL) $(MODEL_STAMP) $(GENERATOR)
	$(ARCGEN) build $(MODEL) --out $(BUILD) --precision float

$(BUILD)/expected.txt: $(STEP)/manifest.json
	$(PYTHON) -m arcgen.targets.mcu rows $(MODEL) $(STEP) --out $(BUILD)
$(BUILD)/mcu_rows.h: $(BUILD)/expected.txt ;

define core
$(BUILD)/$(1)/$(NAME).o: $(STEP)/manifest.json
	@mkdir -p $(BUILD)/$(1)
	$(CROSS)gcc $(WARN) $(OPT) $(CPU_$(1)) $(PICOLIBC) -fstack-usage -c $(STEP)/$(NAME).c -o $$@

$(BUILD)/$(1)/mcu_main.o: mcu_main.c $(BUILD)/mcu_rows.h
	@mkdir -p $(BUILD)/$(1)
	$(CROSS)gcc $(WARN) $(OPT) $(CPU_$(1)) $(PICOLIBC) -I$(BUILD) -I$(STEP) -c mcu_main.c -o $$@

$(BUILD)/$(1)/mcu.elf: $(BUILD)/$(1)/mcu_main.o $(BUILD)/$(1)/$(NAME).o
	$(CROSS)gcc $(CPU_$(1)) $(PICOLIBC) $(LDFLAGS) -o $$@ $$^ -lm

$(BUILD)/$(1)/run.txt: $(BUILD)/$(1)/mcu.elf
	timeout 300 $(QEMU) -M $(BOARD_$(1)) $(QEMUFLAGS) -kernel $$< > $$@.tmp 2>&1
	@mv $$@.tmp $$@
endef
$(foreach c,$(CORES),$(eval $(call core,$(c))))

clean:
	rm -rf $(BUILD)
