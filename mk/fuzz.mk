# make fuzz: every decoder on both sides of the radio, 100,000 seeded mutated inputs
# each (the station's MAVLink, XBee, NatNet, bus and mission decoders in CPython;
# the boat's XBee and MAVLink decoders under the unix MicroPython), then a
# coverage-guided atheris pass over the host decoders. A short run of the same
# harness is in `make test` (tests/test_fuzz_short.py). About 15 minutes.

.PHONY: fuzz
FUZZ_RUNS ?= 100000

fuzz: venv onboard-tools
	$(BIN)/python -m fuzz --runs $(FUZZ_RUNS)
	$(BIN)/python -m fuzz --atheris --runs $(FUZZ_RUNS) mavlink xbee natnet bus
