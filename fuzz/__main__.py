"""``python -m fuzz``: every decoder, on both sides of the radio, against mutated and random input.

    python -m fuzz                      # 100,000 inputs per target (make fuzz)
    python -m fuzz --runs 2000 mavlink  # a short run of one target
    python -m fuzz --atheris mavlink    # coverage-guided (atheris/libFuzzer) instead of the mutator

Targets: the station's MAVLink endpoint, XBee API decoder, NatNet parsers and
client, the bus schema and the mission loader (in this process), and the
boat's XBee decoder, RX64 parser and MAVLink parser under the real unix
MicroPython (``micropython``). Every input comes from one seeded generator, so
``--seed`` replays a run; a failing input is written to runs/fuzz/ and the exit
status is 1. Per target it prints inputs, inputs per second, the slowest
input and the growth of the process's peak memory.
"""

import argparse
import random
import resource
import struct
import subprocess
import sys
import time
from pathlib import Path

from .mutate import mutate
from .targets import ROOT, TARGETS

MPY_TARGET = "micropython"
# a hang is an input that takes more CPU than this (CPU, not wall time: the machine may be busy);
# a valid 50-boat mission with designed gains takes about 0.3 s to load
SLOW_INPUT_CPU_S = {"mission": 3.0}
SLOW_DEFAULT_CPU_S = 0.5
OUT = ROOT / "runs" / "fuzz"


def _peak_kib():
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss


def run_host(name, runs, seed, say=print):
    seeds, check = TARGETS[name]
    corpus = seeds()
    rng = random.Random(f"{seed}:{name}")
    peak0 = _peak_kib()
    slowest = 0.0
    start = time.perf_counter()
    for i in range(runs):
        data = corpus[i] if i < len(corpus) else mutate(rng, corpus)
        t = time.process_time()
        try:
            check(data)
        except Exception as err:       # any escape is a finding: keep the input
            return _failed(name, seed, i, data, f"{type(err).__name__}: {err}")
        dt = time.process_time() - t
        slowest = max(slowest, dt)
        if dt > SLOW_INPUT_CPU_S.get(name, SLOW_DEFAULT_CPU_S):
            return _failed(name, seed, i, data, f"took {dt:.2f} s of CPU (a hang)")
    wall = time.perf_counter() - start
    say(f"fuzz {name:<11} {runs} inputs  {runs / wall:8.0f}/s  slowest {slowest * 1e3:6.1f} ms  "
        f"peak memory +{(_peak_kib() - peak0) / 1024:.1f} MiB")
    return True


def run_micropython(runs, seed, say=print, timeout_s=1800):
    from hil_tests.agents.process import command_for, tool_missing
    from hil_tests.agents.base import ensure_table

    reason = tool_missing("micropython-unix")
    if reason:
        raise SystemExit(f"fuzz: {reason}")
    ensure_table()
    mav = TARGETS["mavlink"][0]()
    corpus = mav + TARGETS["xbee"][0]() + _mpy_seeds(mav)
    rng = random.Random(f"{seed}:{MPY_TARGET}")
    inputs = [corpus[i] if i < len(corpus) else mutate(rng, corpus, max_len=600) for i in range(runs)]
    blob = b"".join(struct.pack("<I", len(d)) + d for d in inputs)
    cmd, env = command_for("micropython-unix", Path(__file__).with_name("mpy_codecs.py"), heapsize="2m")
    start = time.perf_counter()
    proc = subprocess.run(cmd, input=blob, capture_output=True, env=env, timeout=timeout_s)
    wall = time.perf_counter() - start
    out = proc.stdout.decode(errors="replace").strip()
    if proc.returncode != 0 or not out.startswith("ok"):
        line = out.splitlines()[-1] if out else proc.stderr.decode(errors="replace").strip()[-300:]
        index = int(line.split()[1]) if line.startswith("fail") else -1
        return _failed(MPY_TARGET, seed, index, inputs[index] if index >= 0 else blob[:0], line)
    say(f"fuzz {MPY_TARGET:<11} {runs} inputs  {runs / wall:8.0f}/s  (xbee decoder, rx64, mavlink parser "
        f"signed and unsigned; heap bounded)")
    return True


def _mpy_seeds(mavlink_frames):
    """Radio payloads as a boat receives them: the XBee frame data of RX64 packets carrying MAVLink."""
    from drivers.xbee import frames as xf

    return [xf.rx64_packet(0x0013A20040A1B2C1, f) for f in mavlink_frames[:6]]


def _failed(name, seed, index, data, reason):
    OUT.mkdir(parents=True, exist_ok=True)
    path = OUT / f"{name}-seed{seed}-{index}.bin"
    path.write_bytes(data)
    print(f"fuzz {name}: input {index} (seed {seed}) failed: {reason}; the input is in {path}",
          file=sys.stderr)
    return False


def run_atheris(name, runs, seed):
    """Coverage-guided: atheris drives ``check`` in a child process, seeded with the corpus."""
    corpus_dir = OUT / f"corpus-{name}"
    corpus_dir.mkdir(parents=True, exist_ok=True)
    for i, s in enumerate(TARGETS[name][0]()):
        (corpus_dir / f"seed{i}").write_bytes(s)
    cmd = [sys.executable, "-m", "fuzz.atheris_entry", name, f"-runs={runs}", f"-seed={seed or 1}",
           f"-artifact_prefix={OUT}/{name}-", str(corpus_dir)]
    return subprocess.run(cmd, cwd=ROOT).returncode == 0


def main(argv=None):
    p = argparse.ArgumentParser(prog="python -m fuzz", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("targets", nargs="*", metavar="TARGET",
                   help=f"some of: {', '.join(TARGETS)}, {MPY_TARGET} (default: all)")
    p.add_argument("--runs", type=int, default=100_000, help="inputs per target (default 100000)")
    p.add_argument("--seed", type=int, default=0, help="the generator's seed (default 0)")
    p.add_argument("--atheris", action="store_true", help="coverage-guided with atheris (host targets)")
    args = p.parse_args(argv)
    names = args.targets or [*TARGETS, MPY_TARGET]
    unknown = [n for n in names if n not in TARGETS and n != MPY_TARGET]
    if unknown or args.runs < 1:
        p.error(f"unknown target {unknown[0]!r}" if unknown else "--runs must be >= 1")
    ok = True
    for name in names:
        if name == MPY_TARGET:
            ok &= run_micropython(args.runs, args.seed)
        elif args.atheris:
            ok &= run_atheris(name, args.runs, args.seed)
        else:
            ok &= run_host(name, args.runs, args.seed)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
