"""Code generation from flotilla.xml: the cache, C headers that compile, the onboard table."""

import os
import shutil
import struct
import subprocess
import sys
import textwrap

from drivers.mavlink import DIALECT_XML, dialect
from drivers.mavlink import codegen
from drivers.mavlink import messages as M
from drivers.mavlink.link import MavlinkEndpoint
from drivers.mavlink.onboard_table import ONBOARD_MESSAGES, write_onboard_table

REPO = DIALECT_XML.parents[2]


def _copy_dialect(tmp_path):
    xml = tmp_path / "xml" / "flotilla.xml"
    xml.parent.mkdir()
    shutil.copyfile(DIALECT_XML, xml)
    return xml


def test_cache_regenerates_when_the_xml_changes(tmp_path, monkeypatch):
    monkeypatch.setenv("FLOTILLA_CACHE_DIR", str(tmp_path / "cache"))
    xml = _copy_dialect(tmp_path)
    first = codegen.generated_python_path(xml)
    assert first.is_file() and str(first).startswith(str(tmp_path / "cache"))
    stamp = first.stat().st_mtime_ns
    assert codegen.generated_python_path(xml) == first and first.stat().st_mtime_ns == stamp

    # a new field in the pose relay: new key, new bindings, new CRC_EXTRA
    text = xml.read_text().replace(
        '<field type="uint8_t" name="sysid_base">',
        '<field type="uint8_t" name="spare">Spare.</field>\n      <field type="uint8_t" name="sysid_base">')
    xml.write_text(text)
    second = codegen.generated_python_path(xml)
    assert second != first and second.is_file()
    old, new = dialect(), codegen.load_dialect(xml)
    assert "spare" in new.MAVLink_flotilla_pose_relay_message.fieldnames
    assert "spare" not in old.MAVLink_flotilla_pose_relay_message.fieldnames
    assert new.MAVLink_flotilla_pose_relay_message.crc_extra != old.MAVLink_flotilla_pose_relay_message.crc_extra


def test_cache_key_covers_included_xml(tmp_path):
    xml = _copy_dialect(tmp_path)
    before = codegen.cache_key(xml)
    # a local common.xml next to the dialect wins over pymavlink's: the key must follow it
    common = codegen.pymavlink_dialect_dir() / "common.xml"
    (xml.parent / "common.xml").write_bytes(common.read_bytes() + b"\n<!-- changed -->\n")
    assert codegen.cache_key(xml) != before


def test_concurrent_first_imports_generate_once(tmp_path):
    env = dict(os.environ, FLOTILLA_CACHE_DIR=str(tmp_path / "cache"))
    code = ("import drivers.mavlink as m, sys; d = m.dialect(); "
            "print(d.__file__, d.MAVLink_flotilla_pose_relay_message.crc_extra)")
    procs = [subprocess.Popen([sys.executable, "-c", code], cwd=REPO, env=env,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for _ in range(3)]
    outs = [p.communicate(timeout=120) for p in procs]
    assert all(p.returncode == 0 for p in procs), [o[1] for o in outs]
    lines = {o[0].strip() for o in outs}
    assert len(lines) == 1
    generated = list((tmp_path / "cache").rglob("flotilla.py"))
    assert len(generated) == 1 and not list((tmp_path / "cache").rglob(".flotilla.*.py"))


def test_c_headers_compile_and_pack_the_same_bytes_as_python(tmp_path):
    out = tmp_path / "mavlink"
    assert subprocess.run([sys.executable, "-m", "drivers.mavlink.codegen", "--lang", "C", "--out", str(out)],
                          cwd=REPO, capture_output=True).returncode == 0
    assert (out / "flotilla" / "mavlink.h").is_file()
    src = tmp_path / "pack.c"
    src.write_text(textwrap.dedent("""\
        #include <stdio.h>
        #include "flotilla/mavlink.h"
        int main(void) {
            mavlink_message_t msg;
            int16_t x[8], y[8], yaw[8];
            for (int i = 0; i < 8; i++) { x[i] = 100 * i - 300; y[i] = -7 * i; yaw[i] = 3000 * i - 12000; }
            mavlink_msg_flotilla_pose_relay_pack(255, 190, &msg, x, y, yaw, 4242, 9);
            uint8_t buf[MAVLINK_MAX_PACKET_LEN];
            uint16_t n = mavlink_msg_to_send_buffer(buf, &msg);
            for (uint16_t i = 0; i < n; i++) printf("%02x", buf[i]);
            printf("\\n");
            return 0;
        }
        """))
    exe = tmp_path / "pack"
    cc = subprocess.run(["gcc", "-std=c99", "-Wall", "-I", str(out), str(src), "-o", str(exe)],
                        capture_output=True, text=True)
    assert cc.returncode == 0, cc.stderr
    c_bytes = bytes.fromhex(subprocess.run([str(exe)], capture_output=True, text=True, check=True).stdout.strip())
    d = dialect()
    msg = d.MAVLink_flotilla_pose_relay_message([100 * i - 300 for i in range(8)], [-7 * i for i in range(8)],
                                                [3000 * i - 12000 for i in range(8)], 4242, 9)
    py_bytes = MavlinkEndpoint(255, 190).encode(msg)
    assert c_bytes == py_bytes


def test_onboard_table_is_plain_python_with_the_generated_values(tmp_path):
    path = write_onboard_table(tmp_path / "mavlink_table.py")
    text = path.read_text()
    assert "import" not in text.replace("# ", "").split("\n", 5)[-1]  # no imports in the body
    ns = {}
    exec(compile(text, str(path), "exec"), ns)
    d = dialect()
    for name in ONBOARD_MESSAGES:
        cls = d.mavlink_map[getattr(d, f"MAVLINK_MSG_ID_{name}")]
        assert ns[f"MSG_ID_{name}"] == cls.id
        assert ns[f"CRC_EXTRA_{name}"] == cls.crc_extra == ns["CRC_EXTRA"][cls.id]
        assert ns[f"LEN_{name}"] == cls.unpacker.size == struct.calcsize(ns[f"FORMAT_{name}"])
    assert ns["MIN_LEN_COMMAND_ACK"] == 3 < ns["LEN_COMMAND_ACK"]       # extensions after byte 3
    assert ns["MAV_CMD_NAV_LOITER_UNLIM"] == 17 and ns["FLOTILLA_BOAT_STATE_ESTOP"] == 4
    assert ns["POSE_SLOTS"] == M.POSE_SLOTS and ns["POSE_EMPTY"] == -32768

    # decode a real frame's payload the way the boat will: pad, unpack, read by FIELDS
    poses = {s: (0.5 * s, -0.25 * s, 0.3 * s) for s in range(4, 12)}
    msg = M.pose_relay_messages(poses, 9)[0]
    frame = MavlinkEndpoint(255, 190).encode(msg)
    payload = frame[10:10 + frame[1]]
    payload += bytes(ns["LEN_FLOTILLA_POSE_RELAY"] - len(payload))
    values = struct.unpack(ns["FORMAT_FLOTILLA_POSE_RELAY"], payload)
    fields, i = {}, 0
    for fname, code, count, offset in ns["FIELDS_FLOTILLA_POSE_RELAY"]:
        assert struct.calcsize("<" + ns["FORMAT_FLOTILLA_POSE_RELAY"][1:][:i]) == offset
        fields[fname] = values[i:i + count] if count > 1 else values[i]
        i += count
    assert list(fields["x"]) == msg.x and list(fields["yaw"]) == msg.yaw
    assert fields["sysid_base"] == 4 and fields["frame"] == 9


def test_codegen_cli_reports_failures_in_one_line(tmp_path):
    bad = tmp_path / "out"
    bad.write_text("a file where a folder must go")
    proc = subprocess.run([sys.executable, "-m", "drivers.mavlink.codegen", "--lang", "C", "--out", str(bad)],
                          cwd=REPO, capture_output=True, text=True)
    assert proc.returncode == 1
    assert proc.stderr.startswith("codegen: ") and len(proc.stderr.strip().splitlines()) == 1
