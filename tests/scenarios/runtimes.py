"""Runners for the scenario tests: a thin re-export of hil_tests/agents.

The reusable code (paths, the generated MAVLink table, the child-process
runner of onboard/host/driver.py, the script runner) lives in
``hil_tests.agents`` (docs/hil_agents.md); this module keeps the names the
onboard tests use.

Interface (what a firmware/simavr runner implements too)::

    runner.start(system_id, key=None, wrap_in_ms=None) -> dict
    runner.step(dt_ms, rx) -> Observation
    runner.jump_ms(ms)
    runner.close()

``ProcessRunner(runtime)`` with runtime "cpython", "micropython-unix" or
"micropython-wasm" is ``hil_tests.agents.process.ProcessAgent``.
"""

from hil_tests.agents.base import BUILD, HOST, ONBOARD, ROOT, AgentError, Observation  # noqa: F401
from hil_tests.agents.base import Agent as Runner  # noqa: F401
from hil_tests.agents.base import ensure_table  # noqa: F401
from hil_tests.agents.process import (HEAPSIZE, MPY_UNIX, MPY_WASM_DIR, RUNTIMES, TOOLS,  # noqa: F401
                                      WASM_RUNNER, command_for, run_script, tool_missing)
from hil_tests.agents.process import ProcessAgent as ProcessRunner  # noqa: F401

RunnerError = AgentError
