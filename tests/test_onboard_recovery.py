"""A MicroPython boat that recovers: the e-stop latch across resets, and a way in for a re-deploy.

On real MicroPython (unix port; the latch on the WebAssembly port too):

- the e-stop latch is a file (flotboat/latch.py): e-stop, a new Boat on the
  same filesystem (what a watchdog or power reset gives), the boat is still
  e-stopped, go and continue are denied, only the station's resume clears it;
- main.py's boot window: a Ctrl-C (SIGINT, as the unix port gets it) within
  BOOT_HOLD_MS holds the board, no watchdog started, no boat loop; the hold
  file does the same; without either the watchdog starts and the boat runs;
- `flotilla onboard deploy`'s hold step (ground_station/board_hold.py)
  against a board simulated on a pseudo-terminal: the staged main.py under
  unix MicroPython with a stand-in machine module, restarted as a watchdog
  would restart it: a running boat is stopped, reset, and held in its window.
"""

import json
import os
import signal
import subprocess
import threading
import time

import pytest

from drivers.mavlink import dialect
from drivers.mavlink import messages as P
from drivers.xbee import decoder as XD
from drivers.xbee import frames as XF
from ground_station import board_hold, cli
from scenarios import runtimes

D = dialect()
SYSID = 3
GCS64 = 0x0013A20040000001

LATCH_SCRIPT = r'''
import json, sys, binascii
from flotboat import hw_host
from flotboat.boat import Boat
from flotboat.latch import FileLatch
if sys.implementation.name == "micropython":
    import time
    add, diff = time.ticks_add, time.ticks_diff
else:
    import cpython_shim
    cpython_shim.install()
    add, diff = cpython_shim.ticks_add, cpython_shim.ticks_diff
req = json.loads(sys.stdin.read())
latch = FileLatch(req["path"])
clock = hw_host.HostClock(add, diff, 0)
out = []
boat = None
for phase in req["phases"]:
    if phase == "reset":
        uart = hw_host.HostUart()
        boat = Boat(uart, hw_host.HostMotor(), hw_host.HostMotor(), clock, 3, None, latch)
        out.append({"reset": boat.state()})
        continue
    uart.inject(binascii.unhexlify(phase))
    for _ in range(5):
        boat.step()
        clock.advance(20)
    out.append({"state": boat.state(), "latched": latch.latched(),
                "tx": binascii.hexlify(uart.take_tx()).decode()})
print(json.dumps(out))
'''


class Station:
    def __init__(self):
        self.tx = D.MAVLink(None, srcSystem=255, srcComponent=190)
        self.rx = D.MAVLink(None)

    def frame(self, msg):
        raw = msg.pack(self.tx)
        self.tx.seq = (self.tx.seq + 1) % 256
        return XF.encode_frame(XF.rx64_packet(GCS64, raw), escaped=True).hex()

    def acks(self, tx_hex):
        out = []
        for fr in XD.FrameDecoder(escaped=True).feed(bytes.fromhex(tx_hex)):
            out += [m.result for m in self.rx.parse_buffer(fr.payload) or []
                    if m.get_type() == "COMMAND_ACK"]
        return out


@pytest.mark.parametrize("runtime", ["micropython-unix", "micropython-wasm"])
def test_estop_latch_survives_a_reset(tmp_path, runtime):
    runtimes.ensure_table()
    st = Station()
    hb = st.frame(P.gcs_heartbeat())
    phases = ["reset", hb, st.frame(P.estop_command(SYSID)),
              "reset", hb, st.frame(P.go_command(SYSID, 0, 1.0, 1.0, 0.25)),
              st.frame(P.continue_command(SYSID)), st.frame(P.hold_command(SYSID)),
              "reset", hb, st.frame(P.resume_command(SYSID)),
              "reset"]
    script = tmp_path / "latch.py"
    script.write_text(LATCH_SCRIPT)
    # the wasm port's files live in its own memory filesystem: a relative name
    path = "estop.latch" if runtime == "micropython-wasm" else str(tmp_path / "estop.latch")
    cmd, env = runtimes.command_for(runtime, script)
    proc = subprocess.run(cmd, input=json.dumps({"path": path, "phases": phases}),
                          capture_output=True, text=True, env=env, timeout=60)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    ESTOP = D.FLOTILLA_BOAT_STATE_ESTOP
    assert out[0] == {"reset": D.FLOTILLA_BOAT_STATE_IDLE} and not out[1]["latched"]
    assert out[2]["state"] == ESTOP and out[2]["latched"]
    assert st.acks(out[2]["tx"]) == [D.MAV_RESULT_ACCEPTED]
    assert out[3] == {"reset": ESTOP}                     # back from the reset still e-stopped
    assert st.acks(out[5]["tx"]) == [D.MAV_RESULT_DENIED]     # go
    assert st.acks(out[6]["tx"]) == [D.MAV_RESULT_DENIED]     # continue
    assert st.acks(out[7]["tx"]) == [D.MAV_RESULT_DENIED]     # hold: no release either
    assert out[7]["state"] == ESTOP and out[7]["latched"]
    assert st.acks(out[10]["tx"]) == [D.MAV_RESULT_ACCEPTED]  # the station's resume
    assert out[10]["state"] != ESTOP and not out[10]["latched"]
    assert out[11] == {"reset": D.FLOTILLA_BOAT_STATE_IDLE}   # released for good
    if runtime == "micropython-unix":
        assert not (tmp_path / "estop.latch").exists()


# --- main.py's boot window --------------------------------------------------------

MACHINE_STANDIN = '''
import os
class Pin:
    def __init__(self, n):
        self.n = n
class PWM:
    def __init__(self, pin, freq, duty_ns=None):
        self.ns = duty_ns
    def duty_ns(self, ns):
        self.ns = ns
class WDT:
    def __init__(self, timeout):
        # what the simulated board's supervisor reads: a watchdog now runs
        open(os.getenv("FAKE_WDT_FILE"), "w").write(str(timeout))
    def feed(self):
        pass
class UART:
    def __init__(self, uart_id, **kw):
        pass
    def any(self):
        return 0
    def read(self, n):
        return None
    def write(self, b):
        return len(b)
'''

HOLD_MS = 400   # the staged config's BOOT_HOLD_MS, shortened to keep the tests fast


def _board(tmp_path):
    """Staged tree with the stand-in machine module and a short boot window."""
    out = tmp_path / "board"
    assert cli.main(["onboard", "stage", "--out", str(out), "--system-id", "3"]) == 0
    cfg = out / "flotboat" / "config.py"
    text = cfg.read_text()
    assert "BOOT_HOLD_MS = const(2000)" in text
    cfg.write_text(text.replace("BOOT_HOLD_MS = const(2000)", f"BOOT_HOLD_MS = const({HOLD_MS})"))
    (tmp_path / "standin").mkdir()
    (tmp_path / "standin" / "machine.py").write_text(MACHINE_STANDIN)
    env = dict(os.environ, MICROPYPATH=f"{out}:{tmp_path / 'standin'}",
               FAKE_WDT_FILE=str(tmp_path / "wdt"))
    return out, env


def _main(out, env, **kw):
    # SIGINT at its default in the child whatever the parent ignores: a Ctrl-C reaches it
    return subprocess.Popen([str(runtimes.MPY_UNIX), "main.py"], cwd=out, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL), **kw)


def test_ctrl_c_in_the_boot_window_holds_the_board(tmp_path):
    out, env = _board(tmp_path)
    p = _main(out, env)
    first = p.stdout.readline()
    assert "Ctrl-C now holds it" in first
    p.send_signal(signal.SIGINT)
    rest = p.communicate(timeout=10)[0]
    assert p.returncode == 0 and board_hold.HELD_MARK in rest, rest
    assert "boat running" not in rest and not (tmp_path / "wdt").exists()   # no watchdog


def test_without_a_ctrl_c_the_watchdog_starts_and_the_boat_runs(tmp_path):
    out, env = _board(tmp_path)
    p = _main(out, env)
    t0 = time.monotonic()
    try:
        assert "Ctrl-C now holds it" in p.stdout.readline()
        assert "boat running, watchdog on" in p.stdout.readline()
        waited = time.monotonic() - t0
        assert (tmp_path / "wdt").read_text() == "1000"
        assert waited >= HOLD_MS / 1000 * 0.9       # not before the window closed
    finally:
        p.kill()
        p.wait()


def test_the_hold_file_holds_the_board_at_every_boot(tmp_path):
    out, env = _board(tmp_path)
    (out / "flotilla_hold").write_text("")
    p = _main(out, env)
    text = p.communicate(timeout=10)[0]
    assert p.returncode == 0 and board_hold.HELD_MARK in text and "Ctrl-C" not in text
    assert not (tmp_path / "wdt").exists()


# --- deploy's hold step against a simulated board ----------------------------------

class SimulatedBoard:
    """The staged main.py under unix MicroPython as a board on its USB REPL.  A
    Ctrl-C from the host interrupts the running code (SIGINT, which the unix
    port turns into KeyboardInterrupt, as a board's REPL UART does with 0x03)
    once MicroPython runs code; while it starts, a Ctrl-C is lost, as while a
    board boots.  When main.py ends with a watchdog started, the board resets
    ``watchdog_s`` later (main.py runs again); when it ends held, it sits at
    its REPL (a prompt for each Ctrl-C).  The host side is ``write`` /
    ``read_some``: a hold() link."""

    def __init__(self, out, env, watchdog_s=1.0):
        self.out, self.env, self.watchdog_s = out, env, watchdog_s
        self.buf = bytearray()
        self.cond = threading.Condition()
        self.story = []
        self.proc = None
        self.running_code = False
        self.at_repl = False
        self.stop = False
        self.thread = threading.Thread(target=self._supervise, daemon=True)
        self.thread.start()

    def _emit(self, data):
        with self.cond:
            self.buf += data
            self.cond.notify_all()

    def _run_main(self):
        self.running_code = False
        self.proc = subprocess.Popen([str(runtimes.MPY_UNIX), "main.py"], cwd=self.out,
                                     env=self.env, stdout=subprocess.PIPE,
                                     stderr=subprocess.STDOUT,
                                     preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
        for line in iter(self.proc.stdout.readline, b""):
            self.running_code = True
            self._emit(line)
        self.proc.wait()
        self.proc.stdout.close()
        self.running_code = False

    def _supervise(self):
        wdt = self.env["FAKE_WDT_FILE"]
        while not self.stop:
            self.story.append("boot")
            self._run_main()
            if self.stop:
                return
            if os.path.exists(wdt):          # the loop stopped, the watchdog was on
                os.remove(wdt)
                self.story.append("watchdog reset")
                self._emit(b">>> ")
                time.sleep(self.watchdog_s)
                continue
            self.story.append("repl")        # held: the REPL stays
            self.at_repl = True
            self._emit(b">>> ")
            return

    def write(self, data):
        if b"\x03" not in data:
            return
        if self.at_repl:
            self._emit(b"\r\n>>> ")
        elif self.running_code and self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)

    def read_some(self, timeout_s):
        with self.cond:
            if not self.buf:
                self.cond.wait(timeout_s)
            data = bytes(self.buf)
            self.buf.clear()
        return data

    def close(self):
        self.stop = True
        if self.proc and self.proc.poll() is None:
            self.proc.kill()
        self.thread.join(5)


def test_deploy_hold_stops_a_running_boat_and_holds_it(tmp_path):
    out, env = _board(tmp_path)
    board = SimulatedBoard(out, env)
    try:
        text = b""
        while b"boat running" not in text:      # the boat is up, watchdog on
            text += board.read_some(5)
        t0 = time.monotonic()
        how = board_hold.hold(board, timeout_s=15)
        took = time.monotonic() - t0
        time.sleep(0.3)
        story = list(board.story)
    finally:
        board.close()
    assert how == "held"
    assert story == ["boot", "watchdog reset", "boot", "repl"], story
    assert took < 1.0 + HOLD_MS / 1000 + 1.5, took


def test_deploy_hold_on_a_board_already_at_its_repl(tmp_path):
    out, env = _board(tmp_path)
    (out / "flotilla_hold").write_text("")      # held at boot: a REPL and no watchdog
    board = SimulatedBoard(out, env)
    try:
        t0 = time.monotonic()
        how = board_hold.hold(board, timeout_s=15, quiet_s=1.5)
        took = time.monotonic() - t0
    finally:
        board.close()
    assert how in ("held", "repl") and took < 10


def test_deploy_hold_gives_up_in_one_line():
    class Silent:
        def write(self, data):
            pass

        def read_some(self, timeout_s):
            time.sleep(timeout_s)
            return b""
    with pytest.raises(board_hold.HoldError, match="no REPL without a watchdog within 0.3 s"):
        board_hold.hold(Silent(), timeout_s=0.3)


def test_deploy_holds_the_board_before_mpremote_copies(tmp_path, monkeypatch, capsys):
    from ground_station.commands import onboard as cmd
    port = tmp_path / "ttyUSB0"
    port.write_text("")
    calls = []
    monkeypatch.setattr(cmd, "_hold", lambda p: calls.append(("hold", p)) or "held")
    monkeypatch.setattr(cmd.subprocess, "run", lambda argv, **kw: calls.append(("mpremote", argv[3:5]))
                        or subprocess.CompletedProcess(argv, 0, "", ""))
    assert cli.main(["onboard", "deploy", "--port", str(port), "--system-id", "3"]) == 0
    assert calls == [("hold", str(port)), ("mpremote", ["connect", str(port)])]
    assert "held in its boot window" in capsys.readouterr().out
