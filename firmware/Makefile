# Flotilla boat firmware for the Arduino Fio, built with Debian's avr-gcc and
# arduino-core-avr (no Arduino IDE, no arduino-mk), plus the simavr harness.
#
#   make -C firmware            firmware ELF/HEX + size check + harness
#   make -C firmware size       print flash/SRAM use (fails over the limits;
#                               FLASH_LIMIT=, SRAM_BYTES=, MIN_STACK= override)
#   make -C firmware clean
#
# Everything lands in $(BUILD) (repo build/firmware, never committed),
# including the MAVLink C headers generated from drivers/mavlink/flotilla.xml.

ROOT     := $(abspath $(dir $(lastword $(MAKEFILE_LIST)))/..)
BUILD    ?= $(ROOT)/build/firmware
PYTHON   ?= $(ROOT)/.venv/bin/python
ARDUINO  ?= /usr/share/arduino/hardware/arduino/avr
CORE_DIR := $(ARDUINO)/cores/arduino
VARIANT  := $(ARDUINO)/variants/eightanaloginputs
SKETCH   := $(ROOT)/firmware/flotboat
SIM_DIR  := $(ROOT)/firmware/sim
MAVGEN   := $(BUILD)/mavlink

MCU      := atmega328p
# the limits are config.h's (one place for every constant)
fb_config = $(shell sed -n 's/^\#define FB_$(1)  *\([0-9][0-9]*\).*/\1/p' $(SKETCH)/config.h)
F_CPU    := $(call fb_config,F_CPU_HZ)L
FLASH_LIMIT := $(call fb_config,FLASH_LIMIT_BYTES)
SRAM_BYTES  := $(call fb_config,SRAM_BYTES)
MIN_STACK   := $(call fb_config,MIN_STACK_BYTES)

CC       := avr-gcc
CXX      := avr-g++
AR       := avr-gcc-ar
OBJCOPY  := avr-objcopy
SIZE     := avr-size

DEFS     := -mmcu=$(MCU) -DF_CPU=$(F_CPU) -DARDUINO=10807 -DARDUINO_AVR_FIO -DARDUINO_ARCH_AVR \
            -DSERIAL_RX_BUFFER_SIZE=$(call fb_config,UART_RX_BUFFER_BYTES) \
            -DSERIAL_TX_BUFFER_SIZE=$(call fb_config,UART_TX_BUFFER_BYTES)
COMMON   := $(DEFS) -Os -g -Wall -ffunction-sections -fdata-sections -I$(CORE_DIR) -I$(VARIANT)
CFLAGS   := $(COMMON) -std=gnu11
# avr-gcc 5.4's <float.h> lacks DECIMAL_DIG in C++ (the core's WString.cpp needs it)
CXXFLAGS := $(COMMON) -std=gnu++11 -fno-exceptions -fno-threadsafe-statics -DDECIMAL_DIG=__DECIMAL_DIG__
SKFLAGS  := $(CXXFLAGS) -Wextra -Wno-unused-parameter -Wno-address-of-packed-member -I$(SKETCH) -I$(MAVGEN)
LDFLAGS  := -mmcu=$(MCU) -Os -Wl,--gc-sections

CORE_C   := $(wildcard $(CORE_DIR)/*.c)
CORE_CXX := $(wildcard $(CORE_DIR)/*.cpp)
CORE_S   := $(wildcard $(CORE_DIR)/*.S)
CORE_OBJ := $(patsubst $(CORE_DIR)/%,$(BUILD)/core/%.o,$(CORE_C) $(CORE_CXX) $(CORE_S))
SK_SRC   := $(wildcard $(SKETCH)/*.cpp)
SK_OBJ   := $(patsubst $(SKETCH)/%.cpp,$(BUILD)/sketch/%.o,$(SK_SRC)) $(BUILD)/sketch/flotboat.ino.o
SK_HDR   := $(wildcard $(SKETCH)/*.h)
MAV_STAMP := $(MAVGEN)/flotilla/mavlink.h

ELF      := $(BUILD)/flotboat.elf
HEX      := $(BUILD)/flotboat.hex
SIM      := $(BUILD)/flotsim
SHA_CHECK := $(BUILD)/sha256_check.elf
SWITCH_CHECK := $(BUILD)/switch_check.elf
BOOT_HEX     := $(BUILD)/fio_bootloader.hex
BOOT_REBUILT := $(BUILD)/fio_bootloader_stock.hex

.PHONY: all size check-size clean
all: $(HEX) check-size $(SIM) $(SHA_CHECK) $(SWITCH_CHECK) $(BOOT_HEX) $(BOOT_REBUILT)

# --- MAVLink C headers from the one dialect ------------------------------------
$(MAV_STAMP): $(ROOT)/drivers/mavlink/flotilla.xml $(ROOT)/drivers/mavlink/codegen.py
	rm -rf $(MAVGEN).tmp
	cd $(ROOT) && $(PYTHON) -m drivers.mavlink.codegen --lang C --out $(MAVGEN).tmp
	rm -rf $(MAVGEN) && mv $(MAVGEN).tmp $(MAVGEN)

# --- Arduino core as an archive (only what is used gets linked; rebuilt when
# config.h changes: its F_CPU and UART buffer sizes are passed to the core) ---
$(BUILD)/core/%.c.o: $(CORE_DIR)/%.c $(SKETCH)/config.h
	@mkdir -p $(@D)
	$(CC) $(CFLAGS) -c $< -o $@
$(BUILD)/core/%.cpp.o: $(CORE_DIR)/%.cpp $(SKETCH)/config.h
	@mkdir -p $(@D)
	$(CXX) $(CXXFLAGS) -c $< -o $@
$(BUILD)/core/%.S.o: $(CORE_DIR)/%.S $(SKETCH)/config.h
	@mkdir -p $(@D)
	$(CC) $(COMMON) -x assembler-with-cpp -c $< -o $@
$(BUILD)/core.a: $(CORE_OBJ)
	rm -f $@
	$(AR) rcs $@ $^

# --- the sketch -------------------------------------------------------------------
$(BUILD)/sketch/%.o: $(SKETCH)/%.cpp $(SK_HDR) $(MAV_STAMP)
	@mkdir -p $(@D)
	$(CXX) $(SKFLAGS) -c $< -o $@
$(BUILD)/sketch/flotboat.ino.o: $(SKETCH)/flotboat.ino $(SK_HDR) $(MAV_STAMP)
	@mkdir -p $(@D)
	$(CXX) $(SKFLAGS) -x c++ -c $< -o $@

$(ELF): $(SK_OBJ) $(BUILD)/core.a
	$(CC) $(LDFLAGS) -o $@ $(SK_OBJ) $(BUILD)/core.a -lm
$(HEX): $(ELF)
	$(OBJCOPY) -O ihex -R .eeprom $< $@

# Flash = .text + .data, SRAM = .data + .bss; fail over the Fio's limits.
# Runs on every build (prints the figures; also written to $(BUILD)/size.txt).
check-size: $(ELF)
	@$(SIZE) -A $< | awk -v flash_limit=$(FLASH_LIMIT) -v sram=$(SRAM_BYTES) -v min_stack=$(MIN_STACK) ' \
	  $$1 == ".text" { t = $$2 } $$1 == ".data" { d = $$2 } $$1 == ".bss" { b = $$2 } \
	  END { flash = t + d; ram = d + b; free = sram - ram; \
	        printf "flash %d of %d bytes (text %d + data %d)\n", flash, flash_limit, t, d; \
	        printf "sram %d of %d bytes (data %d + bss %d), %d left for the stack (need %d)\n", ram, sram, d, b, free, min_stack; \
	        if (flash > flash_limit) { print "FAIL: flash over the limit"; exit 1 } \
	        if (free < min_stack) { print "FAIL: too little SRAM left for the stack"; exit 1 } }' \
	  > $(BUILD)/size.txt; status=$$?; cat $(BUILD)/size.txt; exit $$status

size: check-size

# SHA-256 check program (tests/test_firmware_build.py runs it in flotsim)
$(SHA_CHECK): $(SIM_DIR)/sha256_check.cpp $(SKETCH)/fb_sha256.cpp $(SKETCH)/fb_sha256.h
	$(CXX) -mmcu=$(MCU) -DF_CPU=$(F_CPU) -Os -Wall -I$(SKETCH) -o $@ $(SIM_DIR)/sha256_check.cpp $(SKETCH)/fb_sha256.cpp

# onboard switching check program (tests/test_onboard_switching_firmware.py runs it in flotsim)
$(SWITCH_CHECK): $(SIM_DIR)/switch_check.cpp $(SKETCH)/fb_switching.cpp $(SKETCH)/fb_switching.h $(SKETCH)/config.h
	$(CXX) -mmcu=$(MCU) -DF_CPU=$(F_CPU) -Os -Wall -I$(SKETCH) -o $@ $(SIM_DIR)/switch_check.cpp $(SKETCH)/fb_switching.cpp -lm

# --- the Fio's bootloader (docs/firmware.md "Watchdog resets and the bootloader")
# Debian's ATmegaBOOT_168.c with the Arduino core's atmega328_pro8 flags: built
# as shipped it is byte for byte ATmegaBOOT_168_atmega328_pro_8MHz.hex (the
# tests check); with WATCHDOG_MODS it starts the sketch at once, watchdog
# off and MCUSR cleared, after any reset but the RESET pin's, so a watchdog
# reset no longer loops in the bootloader. Same STK500 protocol (flash and
# EEPROM writes), baud rate, boot section (0x7800, 2 KB) and fuses.
BOOT_SRC     := $(ARDUINO)/bootloaders/atmega/ATmegaBOOT_168.c
BOOT_START   := 0x7800
BOOT_LIMIT   := 2048
BOOT_FLAGS   := -w -Os -mmcu=$(MCU) -DF_CPU=$(F_CPU) '-DMAX_TIME_COUNT=F_CPU>>4' \
                -DNUM_LED_FLASHES=1 -DBAUD_RATE=57600 -DDOUBLE_SPEED -Wl,--section-start=.text=$(BOOT_START)
$(BUILD)/fio_bootloader.elf: $(BOOT_SRC) $(ROOT)/firmware/Makefile
	@mkdir -p $(@D)
	$(CC) $(BOOT_FLAGS) -DWATCHDOG_MODS -o $@ $<
$(BUILD)/fio_bootloader_stock.elf: $(BOOT_SRC) $(ROOT)/firmware/Makefile
	@mkdir -p $(@D)
	$(CC) $(BOOT_FLAGS) -o $@ $<
boot_hex = $(OBJCOPY) -j .text -j .data -O ihex $(1) $(2) && $(SIZE) -A $(1) | awk -v limit=$(BOOT_LIMIT) \
  -v f=$(notdir $(2)) '$$1 == ".text" { t = $$2 } $$1 == ".data" { d = $$2 } \
  END { printf "%s: %d of %d bytes of the boot section\n", f, t + d, limit; if (t + d > limit) exit 1 }'
$(BOOT_HEX): $(BUILD)/fio_bootloader.elf
	@$(call boot_hex,$<,$@)
$(BOOT_REBUILT): $(BUILD)/fio_bootloader_stock.elf
	@$(call boot_hex,$<,$@)

# --- simavr harness (host C, linked against libsimavr) -------------------------
$(SIM): $(SIM_DIR)/flotsim.c
	@mkdir -p $(@D)
	gcc -O2 -Wall -Wextra -std=gnu11 -I/usr/include/simavr -o $@ $< -lsimavr -lutil

clean:
	rm -rf $(BUILD)
