# firmware/fil/Makefile - build the firmware-in-the-loop harness against simavr.
#   make            -> build/fil_harness
#   make clean
# Needs: simavr, libsimavr-dev, libelf-dev (Debian/Ubuntu: apt install simavr libsimavr-dev libelf-dev).
CC      ?= cc
BUILD   ?= build
PKGS    := simavr simavrparts
SIMAVR_CFLAGS := $(shell pkg-config --cflags $(PKGS) 2>/dev/null || echo -I/usr/include/simavr -I/usr/include/simavr/parts)
SIMAVR_LIBS   := $(shell pkg-config --libs $(PKGS) 2>/dev/null || echo -lsimavr -lsimavrparts)
CFLAGS  ?= -O2 -g
# -I../bblab_rig: the reference sketch's pins.h gives the default pins.
PINS_DIR ?= ../bblab_rig
CFLAGS  += -std=gnu11 -Wall -Wextra -I$(PINS_DIR) $(SIMAVR_CFLAGS)
LDLIBS  += $(SIMAVR_LIBS) -lelf -lpthread -lutil

all: $(BUILD)/fil_harness

$(BUILD)/fil_harness: fil_harness.c Makefile $(wildcard $(PINS_DIR)/pins.h) | $(BUILD)
	$(CC) $(CFLAGS) -o $@ $< $(LDFLAGS) $(LDLIBS)

$(BUILD):
	mkdir -p $@

clean:
	rm -rf $(BUILD)

.PHONY: all clean
