# MAVLink tests compile mavgen's C headers with the host C compiler
# (tests/test_mavlink_codegen.py) to check they pack the same bytes as Python.
# Installs gcc from Debian only when no gcc is on PATH.

.PHONY: mavlink-tools
TEST_DEPS += mavlink-tools

mavlink-tools:
	@command -v gcc >/dev/null 2>&1 || { apt-get update && apt-get install -y --no-install-recommends gcc libc6-dev; }
