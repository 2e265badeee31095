"""Bus sessions on loopback: two processes both ways, readiness, queues, garbage, clean close."""

import select
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from drivers.bus import (AllocationState, Bus, BusConfig, BusError, BusTimeout, Command,
                         MocapFrame, Pose, Telemetry, free_loopback_endpoint, keys,
                         open_listening)

ROOT = Path(__file__).resolve().parents[1]
SITE = "test_site"


@pytest.fixture
def bus():
    b = open_listening(SITE)
    try:
        yield b
    finally:
        b.close()


def connect_to(b):
    return Bus(BusConfig.from_section({"listen": [], "connect": list(b.config.listen)}), site=SITE)


def spawn_echo(endpoint, boat, count, ready_timeout_s=5):
    return subprocess.Popen(
        [sys.executable, "-m", "drivers.bus", "echo", "--site", SITE, "--boat", boat,
         "--connect", endpoint, "--count", str(count), "--idle-timeout", "5",
         "--ready-timeout", str(ready_timeout_s)],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def stop(proc):
    """Kill the child if it still runs, reap it and close its pipes (no leaked fds)."""
    if proc.poll() is None:
        proc.kill()
        proc.wait(timeout=5)
    for pipe in (proc.stdout, proc.stderr):
        pipe.close()


def readline(proc, timeout_s):
    """One line of the child's stdout, or '' if none comes within ``timeout_s`` seconds."""
    ready, _, _ = select.select([proc.stdout], [], [], timeout_s)
    return proc.stdout.readline() if ready else ""


def test_two_processes_commands_and_telemetry_both_ways(bus):
    n = 200
    telemetry = bus.subscriber(keys.telemetry_all(SITE))
    cmd = bus.publisher(keys.cmd(SITE, "boat1"))
    child = spawn_echo(bus.config.listen[0], "boat1", n)
    try:
        cmd.wait_matched(timeout_s=5)        # readiness: the child's subscriber is known here
        bus.wait_alive("echo-boat1", timeout_s=5)
        assert "echo-boat1" in bus.alive()
        # The child prints "ready" once its telemetry publisher sees our subscriber.
        assert readline(child, 5).strip() == "ready"
        sent = [Command(seq=i, task=i % 4, x_m=0.5 * i, y_m=-0.25 * i, radius_m=0.25)
                for i in range(1, n + 1)]
        # First half in a burst (ordering under load), then lock-step (each answered
        # before the next is sent).
        got = []
        for c in sent[: n // 2]:
            cmd.put(c)
        while len(got) < n // 2:
            reply = telemetry.recv(timeout_s=2)
            assert reply is not None, f"only {len(got)} of {n // 2} burst replies"
            got.append(reply)
        for c in sent[n // 2:]:
            cmd.put(c)
            reply = telemetry.recv(timeout_s=2)
            assert reply is not None, f"no telemetry for seq {c.seq}"
            assert reply.message.last_seq == c.seq
            got.append(reply)
        assert child.wait(timeout=5) == 0, child.stderr.read()
    finally:
        stop(child)
    # Both directions arrive complete and in order.
    assert all(isinstance(r.message, Telemetry) for r in got)
    assert {r.key for r in got} == {keys.telemetry(SITE, "boat1")}
    assert [r.message.last_seq for r in got] == [c.seq for c in sent]
    assert [r.message.task for r in got] == [c.task for c in sent]
    assert [r.message.counter("rx") for r in got] == list(range(1, n + 1))
    assert all(r.message.counter("rejected") == 0 for r in got)
    assert telemetry.dropped == 0 and telemetry.rejected == 0
    assert cmd.sent == n


def test_echo_child_fails_cleanly_when_nobody_listens():
    b = open_listening(SITE)
    endpoint = b.config.listen[0]
    try:
        child = spawn_echo(endpoint, "boat2", 1, ready_timeout_s=0.5)
        try:
            out, err = child.communicate(timeout=15)
        finally:
            stop(child)
    finally:
        b.close()
    # Nobody subscribes to its telemetry: readiness times out with one line, status 1.
    assert child.returncode == 1
    assert "no subscriber for flotilla/test_site/telemetry/boat2 within 0.5 s" in err
    assert "Traceback" not in err and err.count("\n") == 1


def test_in_process_pair_all_message_types(bus):
    other = connect_to(bus).open()
    try:
        subs = {k: other.subscriber(k) for k in (keys.mocap(SITE), keys.state(SITE))}
        pubs = {k: bus.publisher(k, drop_when_congested=(k == keys.mocap(SITE))) for k in subs}
        for p in pubs.values():
            p.wait_matched(timeout_s=5)
        frame = MocapFrame(1.0, 42, (Pose(1, 0.5, 0.25, 1.5, True), Pose(2, 1.0, 1.0, 0.0, False)))
        state = AllocationState(1.0, (2, 1, 1))
        pubs[keys.mocap(SITE)].put(frame)
        pubs[keys.state(SITE)].put(state)
        assert subs[keys.mocap(SITE)].recv(2) == (keys.mocap(SITE), frame)
        assert subs[keys.state(SITE)].recv(2) == (keys.state(SITE), state)
    finally:
        other.close()


def test_garbage_is_counted_not_fatal(bus):
    other = connect_to(bus).open()
    try:
        sub = other.subscriber(keys.state(SITE))
        pub = bus.publisher(keys.state(SITE))
        pub.wait_matched(5)
        pub.put_raw(b"\x00garbage")
        pub.put_raw(b"FB\x07\x02")                      # a future schema version
        pub.put(AllocationState(2.0, (1, 1)))
        got = sub.recv(2)
        assert got.message == AllocationState(2.0, (1, 1))
        assert sub.rejected == 2
        assert "unknown schema version 7" in sub.last_error
    finally:
        other.close()


def test_full_queue_drops_oldest_and_counts(bus):
    sub = bus.subscriber(keys.state(SITE), capacity=3)
    pub = bus.publisher(keys.state(SITE))
    pub.wait_matched(2)  # local subscriber: matches at once
    for i in range(10):
        pub.put(AllocationState(float(i), (i,)))
    deadline = time.monotonic() + 2
    while sub.received < 10 and time.monotonic() < deadline:
        time.sleep(0.01)
    assert sub.received == 10 and sub.dropped == 7 and sub.pending() == 3
    assert [sub.recv(1).message.counts[0] for _ in range(3)] == [7, 8, 9]
    assert sub.recv(0.05) is None


def test_readiness_timeout_is_a_clear_error(bus):
    pub = bus.publisher(keys.cmd(SITE, "nobody"))
    t0 = time.monotonic()
    with pytest.raises(BusTimeout, match="no subscriber for flotilla/test_site/cmd/nobody within 0.2 s"):
        pub.wait_matched(0.2)
    assert time.monotonic() - t0 < 1.0
    with pytest.raises(BusTimeout, match="'ghost' not alive"):
        bus.wait_alive("ghost", 0.2)


def test_recv_times_out_and_close_wakes_a_blocked_reader(bus):
    sub = bus.subscriber(keys.mocap(SITE))
    t0 = time.monotonic()
    assert sub.recv(0.1) is None
    assert 0.09 <= time.monotonic() - t0 < 1.0
    errors = []

    def reader():
        try:
            sub.recv(10)
        except BusError as err:
            errors.append(str(err))

    t = threading.Thread(target=reader)
    t.start()
    time.sleep(0.05)
    sub.close()
    t.join(timeout=2)
    assert not t.is_alive() and errors == [f"subscriber on {keys.mocap(SITE)} is closed"]


def test_close_undeclares_everything_and_is_idempotent():
    b = open_listening(SITE)
    b.subscriber(keys.mocap(SITE))
    b.publisher(keys.mocap(SITE))
    b.announce("gs")
    assert len(b._entities) == 3
    b.close()
    assert b._entities == []
    b.close()
    with pytest.raises(BusError, match="not open"):
        b.publisher(keys.mocap(SITE))


def test_busy_port_is_a_one_line_error(bus):
    clash = Bus(BusConfig.from_section({"listen": list(bus.config.listen)}), site=SITE)
    with pytest.raises(BusError, match="cannot open zenoh session") as info:
        clash.open()
    assert "Address already in use" in str(info.value) and ".rs:" not in str(info.value)


def test_client_without_router_is_a_one_line_error():
    b = Bus(BusConfig.from_section({"mode": "client", "connect": ["tcp/127.0.0.1:9"]}), site=SITE)
    with pytest.raises(BusError, match="Unable to connect"):
        b.open()


def test_peers_dialing_one_hub_reach_each_other(bus):
    # B and C only know the hub's endpoint; gossip scouting tells them about each
    # other (peers do not forward for other peers in zenoh's default peer routing).
    hub = list(bus.config.listen)
    b_to_hub = Bus(BusConfig.from_section({"listen": [free_loopback_endpoint()], "connect": hub}), SITE)
    c_to_hub = Bus(BusConfig.from_section({"listen": [free_loopback_endpoint()], "connect": hub}), SITE)
    with b_to_hub, c_to_hub:
        sub = b_to_hub.subscriber(keys.state(SITE))
        pub = c_to_hub.publisher(keys.state(SITE))
        pub.wait_matched(5)
        pub.put(AllocationState(5.0, (3,)))
        got = sub.recv(2)
        assert got is not None and got.message == AllocationState(5.0, (3,))
        assert len(c_to_hub.session.info.peers_zid()) == 2  # hub and B
