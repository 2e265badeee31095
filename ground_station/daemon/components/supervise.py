"""``flotilla run MISSION --processes``: every component in its own child process.

The supervisor opens the mission's bus (``bus.listen``, loopback
``tcp/127.0.0.1:7447`` by default) as the hub; each child
(``flotilla component NAME``) dials it and listens on a port of its own
(``tcp/127.0.0.1:0``), so the children find each other through the hub's
gossip and talk directly. It watches their heartbeats like any component
(and says on stderr when one is lost or back), waits for the allocation to
finish, then stops the radio bridge (which holds every boat), the mocap
bridge and last the recorder, each with SIGTERM (SIGKILL 15 s later).
A child that exits with an error stops the whole run with its message
(each child's stderr goes to ``LOG.NAME.err``).

A mission with several radios gets one radio bridge child per radio
(``flotilla component radio --radio K``, bus node and log name ``radioK``:
``LOG.radio0.mcap``, ``LOG.radio1.mcap``, ...); each is stopped (and holds its
boats) before the mocap bridge.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from ...errors import FlotillaError
from .liveness import Presence
from .radio import radio_nodes
from .zenoh_bus import ZenohBus

STOP_ORDER = ("radio", "mocap", "recorder")   # "radio": every radio bridge
KILL_AFTER_S = 15.0


class SupervisorError(FlotillaError):
    exit_status = 1


def hub_endpoint(config):
    """The endpoint children dial: the hub's first listen endpoint (0.0.0.0 as loopback)."""
    ep = config.listen[0]
    return ep.replace("/0.0.0.0:", "/127.0.0.1:")


class Supervisor:
    def __init__(self, mission_path, mission, bus_config, log, key=None, seed=0, duration_s=None,
                 policy=None, transit_aware=None, ready_timeout_s=None,
                 python=sys.executable, out=None):
        self.mission_path, self.mission = str(mission_path), mission
        self.config = bus_config
        self.log = Path(log)
        self.key, self.seed, self.duration_s = key, seed, duration_s
        self.policy, self.transit_aware = policy, transit_aware
        self.ready_timeout_s = ready_timeout_s        # None: the mission's daemon section
        self.python = python
        self.out = out            # None: sys.stderr as it is when a line is printed
        self.children = {}
        self.logs = {}
        self.errs = {}             # name -> the file its stderr goes to (LOG.NAME.err)
        self.bus = None
        self.presence = None
        self.changes = []          # (wall monotonic s, PeerChange) the supervisor saw
        self.radios = radio_nodes(mission)    # the radio bridge children: radio, or radio0, radio1, ...

    @property
    def names(self):
        """Every child, by its bus node name (the order they start in)."""
        return ["recorder", "mocap", *self.radios, "allocation"]

    def argv(self, name):
        component = "radio" if name in self.radios else name
        a = [self.python, "-m", "ground_station.cli", "component", component, self.mission_path,
             "--connect", hub_endpoint(self.config), "--listen", "tcp/127.0.0.1:0"]
        if self.ready_timeout_s is not None:
            a += ["--ready-timeout", f"{self.ready_timeout_s:g}"]
        log = self.log if name == "recorder" else self.log.with_suffix(f".{name}.mcap")
        self.logs[name] = log
        a += ["--log", str(log)]
        if component == "radio" and self.key:
            a += ["--key", str(self.key)]
        if component == "radio":
            k = self.radios.index(name)
            a += ["--seed", str(self.seed + 1 + k)]
            if len(self.radios) > 1:
                a += ["--radio", str(k)]
        if name == "allocation":
            a += ["--seed", str(self.seed), "--json"]
            if self.policy is not None:
                a += ["--policy", self.policy]
            if self.duration_s is not None:
                a += ["--duration", f"{self.duration_s:g}"]
            if self.transit_aware is not None:
                a.append("--transit-aware" if self.transit_aware else "--no-transit-aware")
        return a

    def start(self):
        self.bus = ZenohBus.for_mission(self.mission, self.config)
        self.presence = Presence(self.bus, "supervisor", watch=self.names)
        for name in self.names:
            argv = self.argv(name)
            err = self.errs[name] = self.log.with_suffix(f".{name}.err")
            with open(err, "w") as fh:          # a file, not a pipe: a chatty child never blocks
                self.children[name] = subprocess.Popen(
                    argv, stdout=subprocess.PIPE if name == "allocation" else subprocess.DEVNULL,
                    stderr=fh, text=True, env=dict(os.environ))
        return self

    def last_error(self, name):
        try:
            lines = Path(self.errs[name]).read_text().strip().splitlines()
        except OSError:
            return "no message"
        return lines[-1] if lines else "no message"

    def poll(self):
        """Watch the children once; returns the allocation's exit status once it has one."""
        now = time.monotonic()
        for ch in self.presence.step(now, ready=True):
            self.changes.append((now, ch))
            print(f"supervisor: {ch.node} {'back' if ch.alive else 'lost'} ({ch.why})",
                  file=self.out or sys.stderr, flush=True)
        for name, p in self.children.items():
            rc = p.poll()
            if rc is not None and rc != 0:
                raise SupervisorError(f"component {name} exited with status {rc}: "
                                      f"{self.last_error(name)}")
        return self.children["allocation"].poll()

    def wait(self, limit_s=None, step_s=0.05):
        """Until the allocation ends; then stop the others. Returns its summary (dict)."""
        t0 = time.monotonic()
        while self.poll() is None:
            if limit_s is not None and time.monotonic() - t0 > limit_s:
                raise SupervisorError(f"the allocation did not finish in {limit_s:g} s")
            time.sleep(step_s)
        out = self.children["allocation"].stdout.read()
        self.stop()
        try:
            return json.loads(out)
        except ValueError:
            raise SupervisorError(f"the allocation printed no summary: {out[-200:]!r}") from None

    def stop(self):
        order = [n for s in STOP_ORDER + ("allocation",)
                 for n in (self.radios if s == "radio" else [s])]
        for name in order:
            p = self.children.get(name)
            if p is None or p.poll() is not None:
                continue
            p.send_signal(signal.SIGCONT)          # a stopped child cannot act on SIGTERM
            p.terminate()
            try:
                p.wait(timeout=KILL_AFTER_S)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
        if self.presence is not None:
            self.presence.close()
        if self.bus is not None:
            self.bus.close()
            self.bus = None

    def command_stats(self):
        """sent, retries, acked, failed from the radio bridges' records (after :meth:`stop`)."""
        from ...recorder import read_mcap

        ends = [m for name in self.radios for t, _, m in read_mcap(self.logs[name])
                if t == "/daemon/command"
                and m["event"] in ("acked", "failed", "superseded", "cancelled")]
        sent = sum(m["attempts"] for m in ends)
        return {"sent": sent, "retries": sent - sum(1 for m in ends if m["attempts"]),
                "acked": sum(m["event"] == "acked" for m in ends),
                "failed": sum(m["event"] == "failed" for m in ends)}

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.stop()
