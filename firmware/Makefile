# firmware/Makefile - build an Uno sketch with avr-g++ directly against Debian's Arduino core
# (apt: gcc-avr avr-libc arduino-core-avr). No Arduino IDE needed.
#
#   make                      # firmware/bblab_rig -> build/bblab_rig.elf, .hex; size check
#   make SKETCH=path/to/dir   # any sketch folder holding <dir name>.ino (e.g. your copy)
#   make flash PORT=/dev/ttyACM0     # avrdude, Uno bootloader (optiboot, 115200 baud)
#   make clean
#
# Fails (exit 2) when flash or RAM use is above BUDGET_PCT (75 %) of the Uno's
# 32256 B flash (32 KiB minus the 512 B bootloader) / 2048 B RAM.

ARDUINO_AVR ?= /usr/share/arduino/hardware/arduino/avr
CORE_DIR    := $(ARDUINO_AVR)/cores/arduino
VARIANT_DIR := $(ARDUINO_AVR)/variants/standard

SKETCH      ?= bblab_rig
SKETCH_NAME := $(notdir $(abspath $(SKETCH)))
BUILD       ?= build
ELF         := $(BUILD)/$(SKETCH_NAME).elf
HEX         := $(BUILD)/$(SKETCH_NAME).hex
CORE_BUILD  := $(BUILD)/core

FLASH_BYTES := 32256
RAM_BYTES   := 2048
BUDGET_PCT  ?= 75
EXTRA_FLAGS ?=

CC      := avr-gcc
CXX     := avr-g++
AR      := avr-gcc-ar
OBJCOPY := avr-objcopy
SIZE    := avr-size
AVRDUDE ?= avrdude
PORT    ?= /dev/ttyACM0

MCU_FLAGS := -mmcu=atmega328p -DF_CPU=16000000L -DARDUINO=10819 -DARDUINO_AVR_UNO \
             -DARDUINO_ARCH_AVR -DDECIMAL_DIG=__DECIMAL_DIG__
OPT       := -Os -g -flto -ffunction-sections -fdata-sections
INCLUDES  := -I$(CORE_DIR) -I$(VARIANT_DIR)
CFLAGS    := $(MCU_FLAGS) $(OPT) $(INCLUDES) -std=gnu11 -fno-fat-lto-objects $(EXTRA_FLAGS)
CXXFLAGS  := $(MCU_FLAGS) $(OPT) $(INCLUDES) -std=gnu++11 -fpermissive -fno-exceptions \
             -fno-threadsafe-statics -fno-fat-lto-objects $(EXTRA_FLAGS)
SKETCH_FLAGS := -Wall -Wextra -Werror -I$(SKETCH)
ASFLAGS   := $(MCU_FLAGS) -x assembler-with-cpp -flto $(INCLUDES)
LDFLAGS   := -mmcu=atmega328p -Os -g -flto -fuse-linker-plugin -Wl,--gc-sections

CORE_C   := $(wildcard $(CORE_DIR)/*.c)
CORE_CXX := $(wildcard $(CORE_DIR)/*.cpp)
CORE_S   := $(wildcard $(CORE_DIR)/*.S)
CORE_OBJ := $(patsubst $(CORE_DIR)/%,$(CORE_BUILD)/%.o,$(CORE_C) $(CORE_CXX) $(CORE_S))
SKETCH_SRC := $(SKETCH)/$(SKETCH_NAME).ino
SKETCH_HDR := $(wildcard $(SKETCH)/*.h)

.PHONY: all size flash clean
all: $(HEX) size

$(CORE_BUILD)/%.c.o: $(CORE_DIR)/%.c | $(CORE_BUILD)
	$(CC) $(CFLAGS) -c $< -o $@
$(CORE_BUILD)/%.cpp.o: $(CORE_DIR)/%.cpp | $(CORE_BUILD)
	$(CXX) $(CXXFLAGS) -c $< -o $@
$(CORE_BUILD)/%.S.o: $(CORE_DIR)/%.S | $(CORE_BUILD)
	$(CC) $(ASFLAGS) -c $< -o $@
$(BUILD)/core.a: $(CORE_OBJ)
	rm -f $@
	$(AR) rcs $@ $^

# The .ino is C++ with Arduino.h included first, as the Arduino IDE does.
$(BUILD)/$(SKETCH_NAME).ino.o: $(SKETCH_SRC) $(SKETCH_HDR) | $(BUILD)
	$(CXX) $(CXXFLAGS) $(SKETCH_FLAGS) -x c++ -include Arduino.h -c $< -o $@

$(ELF): $(BUILD)/$(SKETCH_NAME).ino.o $(BUILD)/core.a
	$(CC) $(LDFLAGS) $^ -lm -o $@

$(HEX): $(ELF)
	$(OBJCOPY) -O ihex -R .eeprom $< $@

# Flash = .text + .data (initialised data is stored in flash); RAM = .data + .bss.
size: $(ELF)
	@$(SIZE) -A $(ELF) | awk -v fb=$(FLASH_BYTES) -v rb=$(RAM_BYTES) -v pct=$(BUDGET_PCT) \
	  -v name=$(SKETCH_NAME) ' \
	  $$1 == ".text" { t = $$2 } $$1 == ".data" { d = $$2 } $$1 == ".bss" { b = $$2 } \
	  END { f = t + d; r = d + b; \
	    printf "%s: flash %d B of %d B (%.1f %%), RAM %d B of %d B (%.1f %%), budget %d %%\n", \
	      name, f, fb, 100 * f / fb, r, rb, 100 * r / rb, pct; \
	    if (100 * f > pct * fb || 100 * r > pct * rb) { print "FAIL: over budget"; exit 2 } }'

flash: $(HEX) size
	$(AVRDUDE) -p atmega328p -c arduino -P $(PORT) -b 115200 -D -U flash:w:$(HEX):i

$(BUILD) $(CORE_BUILD):
	mkdir -p $@

clean:
	rm -rf $(BUILD)
