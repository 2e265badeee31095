# Flotilla: two entry points for a fresh machine.
#   make run   set up the venv and run the daemon on the embedded HIL (flotilla run --sim)
#   make test  set up everything the tests need and run the whole suite
# Everything installs itself; re-running skips what is already in place.

PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.flotilla-installed
MISSION ?= config/missions/tank_experiment.yaml

.PHONY: run test venv bench hil trials clean

# Each area that needs tools beyond the venv (MicroPython, simavr, avr-gcc,
# node) adds a fragment mk/AREA.mk that defines its setup target and appends
# it to TEST_DEPS (and RUN_DEPS if `make run` needs it too).
TEST_DEPS :=
RUN_DEPS :=
-include mk/*.mk

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	touch $@

venv: $(STAMP)

run: venv $(RUN_DEPS)
	$(BIN)/flotilla check $(MISSION)
	$(BIN)/flotilla design $(MISSION)
	$(BIN)/flotilla run $(MISSION) --sim --seed 1 --log runs/make-run.mcap

test: venv $(TEST_DEPS)
	$(BIN)/python -m pytest -q

bench: venv
	$(BIN)/python -m pip install --quiet -e '.[bench]'
	@# daemon_trials.py is about 50 CPU-minutes: it is `make trials`
	@for b in bench/*.py; do [ $$b = bench/daemon_trials.py ] && continue; \
	  echo "== $$b"; $(BIN)/python $$b || exit 1; done

# Long HIL trials (not in `make test`, which runs short ones): the 240 s tank
# mission on every agent kind, timed, and the 50-boat fleet.
hil: venv $(TEST_DEPS)
	$(BIN)/python bench/hil_mission.py
	$(BIN)/python -m hil_tests config/missions/hil_fleet50.yaml --duration 60

# The daemon's HIL trials against the paper and the exact model (docs/daemon_trials.md):
# the 240 s tank experiment five times per setting (no beta, the paper's beta, beta: auto)
# on the firmware and MicroPython agents, the counting-policy and transit-aware variants
# on host agents, Example 1 at 30 boats. Resumable: results go to runs/daemon_trials.jsonl
# and a trial already there is not run again. About 50 min of CPU (the firmware's is most).
trials: venv $(TEST_DEPS)
	$(BIN)/python bench/daemon_trials.py

clean:
	rm -rf $(VENV) .pytest_cache build *.egg-info
