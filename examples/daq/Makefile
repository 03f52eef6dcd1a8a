# The generated controller in a fixed-rate DAQ loop, on a simulated cylinder (see README.md).
#
#   make        generate the controller and the plant into build/, compile build/daq
#   make run    run SECONDS (default 10) of control; the last stdout line is the JSON summary
#
# To run on hardware, replace hal_sim.c by your board's HAL and drop the plant (HAL_SRC, HAL_HDR).

ROOT    := ../..
ARCGEN  ?= $(ROOT)/.venv/bin/arcgen
PYTHON  ?= $(ROOT)/.venv/bin/python
MODEL   ?= ../swing_arm.yaml
# the model's name: its file's top-level `name:` key
NAME    ?= $(shell sed -n 's/^name:[[:space:]]*\([a-z_0-9]*\).*/\1/p' $(MODEL))
BUILD   := build
SECONDS ?= 10
# --rt: lock memory and run under SCHED_FIFO when permitted (a warning otherwise); RUNFLAGS= to skip.
RUNFLAGS ?= --rt

CC      ?= cc
CFLAGS  ?= -O2
WARN    := -std=c99 -pedantic -Wall -Wextra -Wshadow -Wdouble-promotion -Wfloat-conversion \
           -Wmissing-prototypes -Wstrict-prototypes -Werror
DEFS    := -D_POSIX_C_SOURCE=200809L
LDLIBS  := -lm

CONTROLLER := $(BUILD)/$(NAME)
VELOCITY   := $(BUILD)/$(NAME)_velocity
PLANT      := $(BUILD)/$(NAME)_plant
# The generator itself: regenerate when it changes.
GENERATOR  := $(wildcard $(ROOT)/arcgen/*.py $(ROOT)/arcgen/*/*.py $(ROOT)/arcgen/*/*/*.py $(ROOT)/arcgen/*/*/*/*.py \
              $(ROOT)/templates/*/*.j2)

# The hardware layer: the simulated cylinder. For a board: HAL_SRC := hal_myboard.c, HAL_HDR :=
HAL_SRC := hal_sim.c $(PLANT)/$(NAME)_plant.c
HAL_HDR := $(PLANT)/$(NAME)_plant.h
SRC     := daq_main.c trajectory.c $(CONTROLLER)/$(NAME).c $(VELOCITY)/$(NAME)_velocity.c $(HAL_SRC)
HDR     := hal.h trajectory.h $(BUILD)/daq_config.h $(CONTROLLER)/$(NAME).h $(VELOCITY)/$(NAME)_velocity.h $(HAL_HDR)

.PHONY: all run clean FORCE

all: $(BUILD)/daq

run: all
	@$(BUILD)/daq --seconds $(SECONDS) $(RUNFLAGS)

# Controller: arcgen build writes build/swing_arm/ (C, Python, IR, manifest) atomically, and the
# velocity estimate its loop check assumes, build/swing_arm_velocity/.
$(CONTROLLER)/manifest.json: $(MODEL) $(GENERATOR)
	$(ARCGEN) build $(MODEL) --out $(BUILD)
$(CONTROLLER)/$(NAME).c $(CONTROLLER)/$(NAME).h: $(CONTROLLER)/manifest.json ;
$(VELOCITY)/$(NAME)_velocity.c $(VELOCITY)/$(NAME)_velocity.h: $(CONTROLLER)/manifest.json ;

# Plant: the same model file's cylinder (1)-(3) with valve dynamics, build/swing_arm_plant/.
$(PLANT)/manifest.json: $(MODEL) $(GENERATOR)
	$(ARCGEN) plant $(MODEL) --out $(BUILD)
$(PLANT)/$(NAME)_plant.c $(PLANT)/$(NAME)_plant.h: $(PLANT)/manifest.json ;

# The sample period Ts, from the controller's manifest, and the model's names (MODEL= any model file).
# build/model.name changes when MODEL does, so switching models rebuilds the loop against the new one.
$(BUILD)/model.name: FORCE
	@mkdir -p $(BUILD); echo '$(NAME) $(MODEL)' | cmp -s - $@ || echo '$(NAME) $(MODEL)' > $@

$(BUILD)/daq_config.h: $(CONTROLLER)/manifest.json $(BUILD)/model.name
	$(PYTHON) -c 'import json, sys; m = json.load(open(sys.argv[1])); c, n = m["constants"], m["name"]; \
	print("/* From %s; written by examples/daq/Makefile. */\n#define DAQ_TS_S %r" % (sys.argv[1], c["Ts"])); \
	print("#define DAQ_CONTROLLER_HEADER \"%s.h\"\n#define DAQ_PLANT_HEADER \"%s_plant.h\"" % (n, n)); \
	print("#define DAQ_VELOCITY_HEADER \"%s_velocity.h\"\n#define DAQ_N_REF %d" % (n, len(m["inputs"]["ref"]))); \
	print("\n".join("#define daq_%s %s_%s" % (f, n, f) for f in ("state", "init", "step", "plant_rest", "plant_step", \
	"velocity_state", "velocity_init", "velocity_step"))); \
	print("\n".join("#define DAQ_%s %s_%s" % (f, n.upper(), f) for f in ("XV_SATURATED", "NONFINITE_INPUT", \
	"NUMERIC_FAULT", "PLANT_N_STATE", "PLANT_P1", "PLANT_P2", "PLANT_X", "PLANT_STROKE_MIN", "PLANT_STROKE_MAX")))' \
	$< > $@.tmp && mv $@.tmp $@

$(BUILD)/daq: $(SRC) $(HDR)
	$(CC) $(WARN) $(DEFS) $(CFLAGS) -I. -I$(BUILD) -I$(CONTROLLER) -I$(VELOCITY) -I$(PLANT) -o $@ $(SRC) $(LDLIBS)

clean:
	rm -rf $(BUILD)
