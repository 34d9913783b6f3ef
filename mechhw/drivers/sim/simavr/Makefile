# simavr harness for the stepper firmware: builds build/stepper_sim.
#   make -C mechhw/drivers/sim/simavr [MUJOCO_DIR=DIR]
# MUJOCO_DIR: the mujoco pip package directory (python -c "import mujoco, os;
# print(os.path.dirname(mujoco.__file__))"), holding include/mujoco/*.h and libmujoco.so.X.
# With it the harness turns a MuJoCo crank (--mjcf); without it only the ideal, unloaded crank.
# Debian's simavr.pc wants a libelf.pc that Debian does not ship: flags are spelled out.
CC ?= cc
BUILD ?= build
FIRMWARE_DIR ?= ../../../firmware
MUJOCO_DIR ?=
CFLAGS ?= -O2 -g -Wall -Wextra -Wno-unused-parameter
CPPFLAGS += -I/usr/include/simavr -I/usr/include/simavr/parts -I$(FIRMWARE_DIR)
LDLIBS = -lsimavr -lsimavrparts -lelf -lpthread -lutil -lm

ifneq ($(MUJOCO_DIR),)
MUJOCO_LIB := $(firstword $(wildcard $(MUJOCO_DIR)/libmujoco.so*))
ifeq ($(MUJOCO_LIB),)
$(error no libmujoco.so* in MUJOCO_DIR=$(MUJOCO_DIR))
endif
CPPFLAGS += -DMECHHW_MUJOCO -I$(MUJOCO_DIR)/include
LDLIBS += $(MUJOCO_LIB) -Wl,-rpath,$(MUJOCO_DIR)
endif

# rebuild when the MuJoCo choice changes
CONFIG := mujoco=$(MUJOCO_DIR)
$(shell mkdir -p $(BUILD); [ "$$(cat $(BUILD)/config 2>/dev/null)" = "$(CONFIG)" ] || echo "$(CONFIG)" > $(BUILD)/config)

all: $(BUILD)/stepper_sim

$(BUILD)/stepper_sim: harness.c crank_world.c crank_world.h $(FIRMWARE_DIR)/board.h Makefile $(BUILD)/config
	@mkdir -p $(BUILD)
	$(CC) $(CPPFLAGS) $(CFLAGS) harness.c crank_world.c -o $@ $(LDLIBS)

clean:
	rm -f $(BUILD)/stepper_sim $(BUILD)/config

.PHONY: all clean
