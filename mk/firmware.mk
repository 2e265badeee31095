# Arduino Fio firmware: Debian's avr-gcc, avr-libc and Arduino AVR core to
# build it, simavr (libsimavr) to run it in the tests (tests/test_firmware_*.py).
# Idempotent: apt runs only when a tool or header is missing; the build is
# the firmware's own Makefile (firmware/Makefile), which rebuilds what changed.

FIRMWARE_APT := gcc-avr avr-libc arduino-core-avr simavr libsimavr-dev
FIRMWARE_CORE := /usr/share/arduino/hardware/arduino/avr/cores/arduino/Arduino.h

.PHONY: firmware-tools firmware
TEST_DEPS += firmware

firmware-tools:
	@if ! command -v avr-gcc >/dev/null || ! command -v simavr >/dev/null \
	    || [ ! -f /usr/include/simavr/sim_avr.h ] || [ ! -f $(FIRMWARE_CORE) ]; then \
	  echo "firmware: installing $(FIRMWARE_APT)"; \
	  apt-get update && apt-get install -y --no-install-recommends $(FIRMWARE_APT); \
	fi

firmware: firmware-tools venv
	$(MAKE) -C firmware PYTHON=$(abspath $(BIN))/python
