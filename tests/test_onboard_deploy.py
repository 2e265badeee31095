"""`flotilla onboard deploy/stage`: errors, staged files, and the staged tree on real MicroPython."""

import subprocess
import sys

import pytest

from ground_station import cli
from ground_station.commands import onboard as cmd
from scenarios import runtimes


def test_deploy_absent_port_is_one_clear_line(tmp_path, capsys):
    port = str(tmp_path / "ttyUSB9")
    rc = cli.main(["onboard", "deploy", "--port", port, "--system-id", "3"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 1
    assert len(err) == 1 and port in err[0] and "no such serial device" in err[0]


def test_deploy_needs_an_identity(tmp_path, capsys):
    rc = cli.main(["onboard", "deploy", "--port", str(tmp_path), "--dry-run"])
    assert rc == 2
    assert "--system-id" in capsys.readouterr().err


def test_bad_system_id_and_key_file(tmp_path, capsys):
    assert cli.main(["onboard", "stage", "--out", str(tmp_path / "a"), "--system-id", "255"]) == 2
    assert "1..254" in capsys.readouterr().err
    key = tmp_path / "k"
    key.write_bytes(b"short")
    assert cli.main(["onboard", "stage", "--out", str(tmp_path / "b"), "--system-id", "3",
                     "--key-file", str(key)]) == 2
    assert "32 raw bytes or 64 hex digits" in capsys.readouterr().err


def test_dry_run_prints_the_mpremote_command(tmp_path, capsys):
    rc = cli.main(["onboard", "deploy", "--port", "/dev/ttyFAKE0", "--system-id", "3", "--dry-run"])
    out = capsys.readouterr().out
    assert rc == 0
    assert "-m mpremote connect /dev/ttyFAKE0 cp -r flotboat : +" in out
    assert "hw_host" not in out


def test_mpremote_is_installed_and_runs():
    proc = subprocess.run([sys.executable, "-m", "mpremote", "version"], capture_output=True, text=True)
    assert proc.returncode == 0 and "mpremote" in proc.stdout


def _stage(tmp_path, **kw):
    key = tmp_path / "key.hex"
    key.write_text(bytes(range(32)).hex() + "\n")
    out = tmp_path / "board"
    args = ["onboard", "stage", "--out", str(out), "--system-id", "7", "--key-file", str(key)]
    assert cli.main(args) == 0
    return out


MACHINE_STANDIN = '''
class Pin:
    def __init__(self, n):
        self.n = n
class PWM:
    made = []
    def __init__(self, pin, freq, duty_ns=None):
        self.pin = pin.n
        self.freq = freq
        self.ns = duty_ns
        self.born_ns = duty_ns     # the pulse before any duty_ns() call
        PWM.made.append(self)
    def duty_ns(self, ns):
        self.ns = ns
class WDT:
    fed = 0
    def __init__(self, timeout):
        self.timeout = timeout
    def feed(self):
        WDT.fed += 1
class UART:
    rx = b""
    def __init__(self, uart_id, **kw):
        self.kw = kw
        self.written = b""
    def any(self):
        return len(UART.rx)
    def read(self, n):
        data = UART.rx[:n]
        UART.rx = UART.rx[n:]
        return data
    def write(self, b):
        self.written += bytes(b)
        return len(b)
'''

CHECK = '''
import boat_id, mavlink_table
from flotboat import hw_machine as HW
from flotboat.boat import Boat
import machine
assert boat_id.SYSTEM_ID == 7
assert boat_id.KEY == bytes(range(32))
m = HW.Motor(boat_id.LEFT_PIN)
out = []
for v in (0, 1000, -1000, 500, 2000, -5000):
    m.set(v)
    out.append(m.pwm.ns)
print(out, machine.PWM.made[0].pin, machine.PWM.made[0].freq, machine.PWM.made[0].born_ns)
compile(open("main.py").read(), "main.py", "exec")
u = HW.Uart(2, 17, 16)
b = Boat(u, m, HW.Motor(26), HW.Clock(), boat_id.SYSTEM_ID, boat_id.KEY)
b.step()
assert u.u.written == b""          # silent until the ground station is heard
machine.UART.rx = bytes.fromhex("GCS_FRAME")
b.next_telemetry = b.clock.ticks_ms()
b.step()
print("state", b.state(), u.u.kw["baudrate"])
print(u.u.written.hex())
dog = HW.Watchdog()
dog.feed()
assert dog.wdt.timeout == 1000 and machine.WDT.fed == 1
'''


@pytest.mark.parametrize("runtime", ["micropython-unix", "micropython-wasm"])
def test_staged_tree_runs_on_micropython(tmp_path, runtime):
    """The staged files import and run on MicroPython; hw_machine maps thrust to ESC pulses."""
    out = _stage(tmp_path)
    # a signed ground-station heartbeat, as the boat's XBee hands it over (RX64)
    from drivers.mavlink import dialect
    from drivers.mavlink import messages as P
    from drivers.xbee import frames as XF
    gcs = dialect().MAVLink(None, srcSystem=255, srcComponent=190)
    gcs.signing.secret_key = bytes(range(32))
    gcs.signing.sign_outgoing = True
    gcs.signing.timestamp = 123456789
    gcs_frame = XF.encode_frame(XF.rx64_packet(0x0013A20040000001, P.gcs_heartbeat().pack(gcs)),
                                escaped=True).hex()
    assert sorted(p.name for p in (out / "flotboat").iterdir()) == sorted(
        p.name for p in (cmd.ONBOARD / "flotboat").glob("*.py") if p.name != "hw_host.py")
    stand_in = tmp_path / "standin"
    stand_in.mkdir()
    (stand_in / "machine.py").write_text(MACHINE_STANDIN)
    script = tmp_path / "check.py"
    # read main.py relative to the board root
    check = CHECK.replace("GCS_FRAME", gcs_frame)
    script.write_text(check.replace('open("main.py")', f'open("{out / "main.py"}")'))
    if runtime == "micropython-wasm":
        # the wasm port reads files from its own in-memory filesystem: inline main.py's text
        script.write_text(check.replace('open("main.py").read()', repr((out / "main.py").read_text())))
    cmdline, env = runtimes.command_for(runtime, script, paths=[out, stand_in])
    proc = subprocess.run(cmdline, capture_output=True, text=True, env=env, timeout=60)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    lines = proc.stdout.strip().splitlines()
    # born at neutral (1.5 ms), not at the port's default duty until the first set()
    assert lines[0] == "[1500000, 1900000, 1100000, 1700000, 1900000, 1100000] 25 50 1500000"
    assert lines[1] == "state 3 57600"   # FAILSAFE: no pose yet
    # what the boat wrote at boot: signed HEARTBEAT + FLOTILLA_BOAT_STATUS, TX64 to the GCS
    from drivers.xbee import decoder as XD
    from drivers.mavlink import dialect
    frames = XD.FrameDecoder(escaped=True).feed(bytes.fromhex(lines[2]))
    assert [f.dest64 for f in frames] == [0x0013A20040000001] * 2
    mav = dialect().MAVLink(None)
    mav.signing.secret_key = bytes(range(32))
    msgs = [mav.parse_buffer(f.payload)[0] for f in frames]
    assert [m.get_type() for m in msgs] == ["HEARTBEAT", "FLOTILLA_BOAT_STATUS"]
    assert all(m.get_signed() for m in msgs) and mav.signing.badsig_count == 0
    assert msgs[0].get_srcSystem() == 7
    assert all(m._signed for m in msgs)
    # the boat's signing clock continued from the station's timestamp
    ts = [int.from_bytes(f.payload[-12:-6], "little") for f in frames]
    assert ts == [123456790, 123456791]


def test_system_id_from_the_mission(tmp_path, capsys):
    mission = str(cmd.ROOT / "config" / "missions" / "tank_experiment.yaml")
    out = tmp_path / "b2"
    key = tmp_path / "link.key"
    key.write_text("ab" * 32)
    assert cli.main(["onboard", "stage", "--out", str(out), "--mission", mission, "--boat", "boat2",
                     "--key-file", str(key)]) == 0
    assert "SYSTEM_ID = 2\n" in (out / "boat_id.py").read_text()
    assert cli.main(["onboard", "stage", "--out", str(tmp_path / "x"), "--mission", mission,
                     "--boat", "nope"]) == 2
    err = capsys.readouterr().err
    assert "--boat nope" in err and "boat1" in err


def test_mission_radio_must_suit_the_boat(tmp_path, capsys):
    """A boat staged from a mission can talk to its station: signing key present exactly
    when the mission signs, and an 802.15.4 module (the only framing the boat speaks)."""
    src = (cmd.ROOT / "config" / "missions" / "tank_experiment.yaml").read_text()
    assert "signing: true" in src and "module: xbee-802.15.4" in src
    key = tmp_path / "link.key"
    key.write_text("ab" * 32)
    def stage(text, *extra):
        m = tmp_path / f"m{len(list(tmp_path.iterdir()))}.yaml"
        m.write_text(text)
        rc = cli.main(["onboard", "stage", "--out", str(tmp_path / (m.stem + "-out")),
                       "--mission", str(m), "--boat", "boat1", *extra])
        return rc, capsys.readouterr().err.strip().splitlines()
    rc, err = stage(src)
    assert rc == 2 and len(err) == 1 and "radio.signing is on" in err[0] and "--key-file" in err[0]
    rc, err = stage(src.replace("signing: true", "signing: false"), "--key-file", str(key))
    assert rc == 2 and "radio.signing is off" in err[0]
    rc, err = stage(src.replace("module: xbee-802.15.4", "module: xbee-zigbee"), "--key-file", str(key))
    assert rc == 2 and "xbee-zigbee" in err[0] and "802.15.4" in err[0]
    assert stage(src, "--key-file", str(key))[0] == 0
    assert stage(src.replace("signing: true", "signing: false"))[0] == 0


# --- boards (issue 11): defaults per board, and pins a board cannot give refused before writing

@pytest.mark.parametrize("board, want", [
    ("esp32", (2, 17, 16, 25, 26)),
    ("esp32-wrover", (2, 32, 33, 25, 26)),     # 16/17 are the WROVER's PSRAM
    ("esp32s3", (1, 17, 18, 4, 5)),
    ("esp32c3", (1, 6, 7, 4, 5)),
    ("rp2040", (0, 0, 1, 2, 3)),
])
def test_each_board_stages_its_own_default_wiring(tmp_path, board, want):
    out = tmp_path / board
    assert cli.main(["onboard", "stage", "--out", str(out), "--system-id", "3", "--board", board]) == 0
    ns = {}
    exec((out / "boat_id.py").read_text(), ns)
    assert (ns["UART_ID"], ns["TX_PIN"], ns["RX_PIN"], ns["LEFT_PIN"], ns["RIGHT_PIN"]) == want


@pytest.mark.parametrize("flags, problem", [
    (["--tx-pin", "99"], "has no GPIO 99"),
    (["--tx-pin", "-1"], "has no GPIO -1"),
    (["--left-pin", "7"], "GPIO 7 drives the SPI flash"),
    (["--tx-pin", "35"], "GPIO 35 is input only"),
    (["--right-pin", "25"], "GPIO 25 is already the left pin"),
    (["--uart-id", "0"], "UART 0 is the REPL console"),
    (["--uart-id", "3"], "has UARTs 0, 1, 2"),
    (["--board", "esp32-wrover", "--tx-pin", "17", "--rx-pin", "16"], "GPIO 17 drives the PSRAM"),
    (["--board", "esp32s3", "--left-pin", "22"], "has no GPIO 22"),
    (["--board", "esp32s3", "--left-pin", "20"], "GPIO 20 is a USB data pin"),
    (["--board", "esp32c3", "--tx-pin", "21"], "is UART 0 (the REPL) TX"),
    (["--board", "rp2040", "--left-pin", "25"], "drives the Pico's LED"),
    (["--board", "rp2040", "--tx-pin", "4"], "UART 0 of --board rp2040"),
])
def test_pins_the_board_cannot_give_are_one_line_and_nothing_is_written(tmp_path, capsys, flags, problem):
    out = tmp_path / "boat"
    assert cli.main(["onboard", "stage", "--out", str(out), "--system-id", "3", *flags]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and problem in err, err
    assert not out.exists()


def test_an_unwritable_out_is_one_line(tmp_path, capsys):
    blocker = tmp_path / "a-file"
    blocker.write_text("not a folder")
    assert cli.main(["onboard", "stage", "--out", str(blocker / "boat"), "--system-id", "3"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "cannot write" in err and "Not a directory" in err
    assert cli.main(["onboard", "stage", "--out", str(blocker), "--system-id", "3"]) == 2
    assert "is not an empty folder" in capsys.readouterr().err
