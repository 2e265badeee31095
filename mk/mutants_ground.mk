# make mutants-ground: mutation testing of the ground station's allocator and decoders
# (docs/mutation.md). mutmut (a dev dependency, in the venv) copies the tree to mutants/,
# makes every mutant of the files [tool.mutmut] in pyproject.toml lists (the allocator and
# its rate function; the NatNet, XBee, MAVLink link and bus decoders), runs per mutant
# only the fast tests that reach the mutated function, and mutation/ground.py prints the
# kill rate per group and every survivor, failing below 90% in any group. Each run starts
# afresh (mutants/ removed), so the score is that of the tree as it is. About 5,200
# mutants; about 24 CPU-minutes (docs/mutation.md has the measured figures).
# MUTANTS_JOBS sets mutmut's parallel children.

.PHONY: mutants-ground
MUTANTS_JOBS ?= 2

mutants-ground: venv
	rm -rf mutants
	env -u PYTHONPATH $(BIN)/mutmut run --max-children $(MUTANTS_JOBS)
	$(BIN)/python mutation/ground.py
