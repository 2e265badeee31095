"""A mission under the daemon (``flotilla run --sim``) with a fault script, and what it shows.

One function, :func:`run_fault`, runs the daemon on the lockstep HIL with the
faults of a script (plain data, :mod:`hil_tests.faults`), watches what every
boat acts on (:class:`~hil_tests.command_audit.CommandAudit`) and reads the
figures the fault table of ``docs/reliability.md`` gives, each from the side
that knows it:

* ``converged_s``: seconds from the mission's start until the tank first
  shows the target within one boat (boats physically at the tasks, from the
  fleet's arrivals on the mocap, not the counts X); None if never;
* ``retries``, ``given_up``: the radio bridge's command retries and commands
  given up (``failed``);
* ``ran_twice``: commands a boat acted on again (seen inside the boat's code);
  ``decisions``, ``gos_acted``: per boat the gos the allocation issued (the
  start's and one per switch) and the gos the boat acted on;
* ``stopped``: per boat hit by a mocap fault, whether it went to FAILSAFE
  with POSE_LOST (motors off) inside the fault's window (its own record);
  ``others_stopped``: boats not hit that did;
* ``stale_switches``: switches the allocator drew for a boat while its poses
  were stale (from ``pose_stale_s`` after the fault's start to its end): must
  be none, a stale boat is never counted as moved;
* ``resume_s``: seconds from the end of the last windowed fault until every
  boat is on its task again by itself (GO or CIRCLE: out of FAILSAFE, and
  not left idle) and the team is whole in X (0 when nothing had stopped);
  None if that never happened.
"""

from __future__ import annotations

import numpy as np

from .command_audit import CommandAudit
from .run import load_script

FAILSAFE = 3                 # FLOTILLA_BOAT_STATE_FAILSAFE
MOVING = (1, 2)              # GO, CIRCLE: a boat on its task
POSE_LOST = 1                # FLOTILLA_FAILSAFE bit
MOCAP_KINDS = ("mocap_dropout", "lost_body")


def run_fault(mission, seed, faults, duration_s, agents=None):
    """Run ``mission`` (loaded) with ``faults`` (a list of fault entries, plain data) under the
    daemon for ``duration_s`` of mission; returns (figures dict, world, daemon)."""
    from ground_station.commands.run import run_sim

    parsed, _ = load_script(mission, {"faults": list(faults)})
    target = np.asarray(mission.target)
    seen = {}

    def progress(t_s, daemon):
        seen["audit"].attach()               # a boat switched back on is a new Boat
        if "t" not in seen and daemon.started_s is not None:
            if np.abs(daemon.fleet.arrived_counts() - target).sum() <= 2:   # one boat off at most
                seen["t"] = t_s - daemon.started_s

    world, daemon = run_sim(mission, seed=seed, agents=agents, duration_s=duration_s,
                            progress=progress, faults=parsed,
                            on_world=lambda w: seen.setdefault("audit", CommandAudit(w)))
    return figures(world, daemon, seen["audit"], parsed, seen.get("t")), world, daemon


def figures(world, daemon, audit, faults, converged_s):
    rec = world.record
    boats = world.boats
    by_body = {b.rigid_body_id: b for b in boats}
    n = len(boats)
    stale_s = daemon.allocation.fleet.stale_s
    st = daemon.summary()["commands"]
    states = {b.system_id: [(t / 1e6, m["state"], m["failsafe"]) for t, m in rec.topic("/boat/state")
                            if m["boat"] == b.system_id] for b in boats}
    switches = [(t / 1e6, m["boat"]) for t, m in rec.topic("/daemon/switch")]
    out = {"converged_s": converged_s, "retries": st["retries"], "given_up": st["failed"],
           "acked": st["acked"], "sent": st["sent"],
           "ran_twice": sum(len(v) for v in audit.twice().values()), "twice": audit.twice()}
    started = daemon.started_s
    out["decisions"] = {b.name: (1 if started is not None else 0)
                        + sum(1 for _t, who in switches if who == b.name) for b in boats}
    out["gos_acted"] = {b.name: len(audit.gos(b.system_id)) for b in boats}
    # mocap faults: who was hit, did they stop, did the allocator switch them while stale
    hit, stopped, stale = {}, {}, []
    for f in faults:
        if f.kind not in MOCAP_KINDS or f.until_s is None:
            continue
        body = f.params.get("body", "all")
        for b in (boats if body == "all" else [by_body[body]]):
            hit.setdefault(b.name, []).append((f.at_s, f.until_s))
    for name, windows in hit.items():
        sid = next(b.system_id for b in boats if b.name == name)
        stopped[name] = all(any(a <= t <= u + 0.2 and s == FAILSAFE and fs & POSE_LOST
                                for t, s, fs in states[sid]) for a, u in windows)
        stale += [(t, name) for t, who in switches if who == name
                  for a, u in windows if a + stale_s + 0.02 <= t <= u]
    out["stopped"] = stopped
    out["others_stopped"] = sorted(
        b.name for b in boats if b.name not in hit and started is not None
        and any(t > started and s == FAILSAFE and fs & POSE_LOST for t, s, fs in states[b.system_id]))
    out["stale_switches"] = stale
    # resume: after the last windowed fault ends, every boat out of FAILSAFE and the team whole
    ends = [f.until_s for f in faults if f.until_s is not None and f.until_s < 1e5]
    out["resume_s"] = _resume(states, rec, n, max(ends)) if ends else None
    return out


def _resume(states, rec, n, end_s):
    """First time at or after ``end_s`` when every boat is in GO or CIRCLE and X counts the
    whole team, less ``end_s`` (0: nothing was still stopped); None: never in the run."""
    events = [(t, sid, s) for sid, log in states.items() for t, s, _fs in log]
    events += [(t / 1e6, "team", m["team"]) for t, m in rec.topic("/daemon/counts")]
    events.sort(key=lambda e: e[0])
    now = {sid: None for sid in states}
    now["team"] = 0

    def fine():
        return now["team"] == n and all(v in MOVING for k, v in now.items() if k != "team")
    i = 0
    while i < len(events) and events[i][0] <= end_s:
        now[events[i][1]] = events[i][2]
        i += 1
    if fine():
        return 0.0
    while i < len(events):
        t = events[i][0]
        while i < len(events) and events[i][0] == t:
            now[events[i][1]] = events[i][2]
            i += 1
        if fine():
            return t - end_s
    return None
