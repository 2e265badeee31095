# make mutants-boat: mutation testing of the boat code (docs/mutation.md, "Boat code").
# universalmutator's mutants of the boat logic (onboard/flotboat and
# firmware/flotboat: state machine and failsafes, guidance, e-stop latch,
# codecs), each judged by the scenario harness: the MicroPython boat's on unix
# MicroPython, CPython and WebAssembly MicroPython, the firmware's rebuilt
# (one object) and run under simavr. A seeded sample of MUTANTS_BOAT_SAMPLE
# mutants per file, MUTANTS_BOAT_FIRMWARE_SAMPLE per firmware file (most C++
# mutants do not build); MUTANTS_BOAT_SAMPLE=all MUTANTS_BOAT_FIRMWARE_SAMPLE=all
# judges every mutant (about 20,000: days on two cores);
# results are kept in build/mutants_boat/, so a re-run judges only what changed.

.PHONY: mutants mutants-boat
MUTANTS_BOAT_SAMPLE ?= 20
MUTANTS_BOAT_FIRMWARE_SAMPLE ?= 30
MUTANTS_BOAT_SEED ?= 1

# both halves: the ground station's (mk/mutants_ground.mk) and the boat's
mutants: mutants-ground mutants-boat

mutants-boat: venv onboard-tools firmware
	PYTHONPATH=$(CURDIR) $(BIN)/python -m boat_mutants --sample $(MUTANTS_BOAT_SAMPLE) \
	  --firmware-sample $(MUTANTS_BOAT_FIRMWARE_SAMPLE) --seed $(MUTANTS_BOAT_SEED)
