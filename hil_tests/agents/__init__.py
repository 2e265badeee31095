"""Boat agents: the real boat code on four runtimes behind one interface.

``make_agent(kind, system_id=3, key=None, **opts)`` with ``kind`` one of

* ``"host"``: the MicroPython boat code imported into this CPython process
  (no subprocess; the fastest);
* ``"cpython"``: the same code on CPython in a child process
  (onboard/host/driver.py);
* ``"micropython"``: the unix MicroPython port (64-bit) in a child process;
* ``"wasm"``: the WebAssembly MicroPython port under node; start() fails
  with AgentError unless it reports the 32-bit ``sys.maxsize`` of the boards;
* ``"firmware"``: the Arduino Fio ELF under simavr (build/firmware/flotsim),
  motors read at the pins.

Then ``info = agent.start()``, ``out = agent.step(dt_ms, rx)`` (see
base.Observation), ``agent.close()``; ``step_many(agents, dt_ms, rxs)``
steps several agents with their child processes working at the same time.
docs/hil_agents.md has the details and measured costs.
"""

from .base import AgentError, Observation, permille_to_pulse_us, pulses_equal

KINDS = ("host", "cpython", "micropython", "wasm", "firmware")


def make_agent(kind, system_id=3, key=None, **opts):
    """A new (not yet started) agent of ``kind``; options per kind in its class."""
    if not isinstance(system_id, int) or not 1 <= system_id <= 254:
        raise AgentError(f"system_id: {system_id!r} is not a MAVLink system id 1..254")
    if kind == "host":
        from .inprocess import HostAgent
        return HostAgent(system_id, key, **opts)
    if kind in ("cpython", "micropython", "wasm"):
        from .process import ProcessAgent
        return ProcessAgent(kind, system_id, key, **opts)
    if kind == "firmware":
        from .firmware import FirmwareAgent
        return FirmwareAgent(system_id, key, **opts)
    raise AgentError(f"unknown agent kind {kind!r}; known: {', '.join(KINDS)}")


def step_many(agents, dt_ms, rxs):
    """Step every agent by dt_ms with its rx bytes; their outputs, in order.

    Every request is sent before any reply is read, so agents in child
    processes (cpython, micropython, wasm, firmware) run at the same time;
    the result is the same as stepping them one by one.
    """
    if len(agents) != len(rxs):
        raise AgentError(f"step_many: {len(agents)} agents but {len(rxs)} rx buffers")
    for agent, rx in zip(agents, rxs):
        agent.send_step(dt_ms, rx)
    return [agent.finish_step() for agent in agents]


__all__ = ["KINDS", "AgentError", "Observation", "make_agent", "step_many",
           "permille_to_pulse_us", "pulses_equal"]
