"""``python -m boat_mutants``: mutation testing of the boat code, on every runtime.

    python -m boat_mutants --sample 20 --firmware-sample 30   # make mutants-boat's seeded sample
    python -m boat_mutants --sample all          # every mutant (hours)
    python -m boat_mutants --sample 10 --files guidance.py,boat.cpp --seed 3

Mutants come from universalmutator (boat_mutants/generate.py); each is judged
in a child process (boat_mutants/judge.py) by the scenario harness: the
MicroPython boat's on unix MicroPython, CPython and WebAssembly MicroPython,
the firmware's rebuilt and run under simavr; the first failure kills it.
The sample is drawn per file by a numpy Generator seeded with ``--seed``, so
a run replays.  Results are kept in build/mutants_boat/results.jsonl: a
mutant already killed is not judged again, a survivor is judged again when a
scenario, the harness or the judge changed.  Prints per file and runtime the
killed, survived, stillborn (does not parse or build: not counted) and
equivalent (the same flash image as the real build: not counted) mutants,
the score killed / (killed + survived), and every survivor.
"""

import argparse
import hashlib
import json
import os
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from collections import Counter, defaultdict
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

from . import generate
from .generate import FIRMWARE_FILES, ONBOARD_FILES, ROOT

OUT = ROOT / "build" / "mutants_boat"
RESULTS = OUT / "results.jsonl"
FW_BUILD = ROOT / "build" / "firmware"
SCENARIOS = ROOT / "tests" / "scenarios"
# what a survivor's verdict depends on: judged again when one of these changes
JUDGES = [SCENARIOS / "harness.py", SCENARIOS / "agreement.py", ROOT / "boat_mutants" / "judge.py",
          ROOT / "tests" / "test_onboard_codec.py", ROOT / "tests" / "test_onboard_recovery.py",
          ROOT / "tests" / "test_hil_event_steps.py", ROOT / "tests" / "test_onboard_switching_hil.py",
          ROOT / "tests" / "test_guidance_hull.py"]
JOB_TIMEOUT_S = 3600


def tests_digest():
    h = hashlib.sha256()
    for p in sorted(SCENARIOS.glob("*.json")) + JUDGES:
        h.update(p.name.encode() + p.read_bytes())
    return h.hexdigest()[:16]


def flash_image(elf):
    with tempfile.NamedTemporaryFile(suffix=".bin") as f:
        subprocess.run(["avr-objcopy", "-O", "binary", "-j", ".text", "-j", ".data", str(elf), f.name],
                       check=True, capture_output=True)
        return Path(f.name).read_bytes()


class Runner:
    def __init__(self, args):
        self.args = args
        self.tests = tests_digest()
        self.lock = threading.Lock()
        self.kills = defaultdict(Counter)     # (kind, file) -> scenario -> kills
        self.durations = {p.stem: json.loads(p.read_text())["duration_s"] for p in SCENARIOS.glob("*.json")}
        self.base_flash = None
        self.done = 0
        self.total = 0
        self.tmp = Path(tempfile.mkdtemp(prefix="boat-mutants-"))

    def order(self, kind, name):
        k = self.kills[(kind, name)]
        return sorted(self.durations, key=lambda s: (-k[s], self.durations[s], s))

    # --- one mutant -----------------------------------------------------------
    def judge(self, m):
        t0, c0 = time.time(), _children_cpu()
        where = self.tmp / m.key.replace("/", "_").replace("#", "_")
        try:
            if m.kind == "onboard":
                shutil.copytree(ROOT / "onboard", where / "onboard",
                                ignore=shutil.ignore_patterns("__pycache__", "node_modules"))
                (where / "onboard" / "flotboat" / m.name).write_text(m.text)
                arg = where / "onboard"
            else:
                result = self.build_firmware(m, where)
                if result:
                    return self.finish(m, result, t0, c0)
                arg = where / "build"
            env = dict(os.environ, PYTHONDONTWRITEBYTECODE="1")
            env.pop("FLOTILLA_ONBOARD_DIR", None)
            cmd = [sys.executable, "-m", "boat_mutants.judge", m.kind, str(arg), m.name,
                   ",".join(self.order(m.kind, m.name))]
            try:
                proc = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True,
                                      timeout=JOB_TIMEOUT_S)
                lines = proc.stdout.strip().splitlines()
                result = json.loads(lines[-1]) if proc.returncode == 0 and lines else None
                if result is None:
                    raise RuntimeError(f"judge of {m.key} failed (exit {proc.returncode}): "
                                       f"{proc.stderr.strip()[-600:]}")
            except subprocess.TimeoutExpired:
                result = {"status": "killed", "runtime": "?", "by": "timeout",
                          "why": f"no verdict in {JOB_TIMEOUT_S} s"}
            return self.finish(m, result, t0, c0)
        finally:
            shutil.rmtree(where, ignore_errors=True)

    def build_firmware(self, m, where):
        """Build the mutant in its own build dir, recompiling only its object.
        None when built and different; else the verdict (stillborn / equivalent)."""
        src, build = where / "src", where / "build"
        shutil.copytree(ROOT / "firmware" / "flotboat", src)            # mtimes kept
        (build / "sketch").mkdir(parents=True)
        for part in ("core", "core.a", "mavlink"):
            (build / part).symlink_to(FW_BUILD / part)
        for o in (FW_BUILD / "sketch").glob("*.o"):
            shutil.copy2(o, build / "sketch" / o.name)
        mutated = src / m.name
        mutated.write_text(m.text)
        later = max(p.stat().st_mtime for p in (build / "sketch").glob("*.o")) + 1
        os.utime(mutated, (later, later))
        cmd = ["make", "-s", "-C", str(ROOT / "firmware"), f"BUILD={build}", f"SKETCH={src}",
               f"PYTHON={sys.executable}", str(build / "flotboat.elf"), "check-size"]
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
        if proc.returncode != 0:
            errs = [ln for ln in proc.stderr.splitlines() if "error" in ln.lower()] or \
                   (proc.stdout + proc.stderr).strip().splitlines()[-1:]
            return {"status": "stillborn", "runtime": "avr-gcc", "by": "", "why": (errs or ["?"])[0][:300]}
        if flash_image(build / "flotboat.elf") == self.base_flash:
            return {"status": "equivalent", "runtime": "avr-gcc", "by": "", "why": "same flash image"}
        return None

    def finish(self, m, result, t0, c0):
        result.update(key=m.key, kind=m.kind, file=m.name, index=m.index, digest=m.digest,
                      line=m.line, before=m.before, after=m.after, tests=self.tests,
                      wall_s=round(time.time() - t0, 2), cpu_s=round(_children_cpu() - c0, 2))
        with self.lock:
            if result["status"] == "killed":
                self.kills[(m.kind, m.name)][result["by"]] += 1
            self.done += 1
            with RESULTS.open("a") as f:
                f.write(json.dumps(result) + "\n")
            print(f"[{self.done}/{self.total}] {m.key:28s} {result['status']:10s} "
                  f"{result['runtime']:16s} {result['by']:26s} {result['wall_s']:6.1f} s  "
                  f"{m.describe()[:90]}", flush=True)
        return result

    # --- the run --------------------------------------------------------------
    def run(self):
        a = self.args
        OUT.mkdir(parents=True, exist_ok=True)
        files = [("onboard", f) for f in ONBOARD_FILES] + [("firmware", f) for f in FIRMWARE_FILES]
        if a.files:
            want = a.files.split(",")
            bad = [w for w in want if w not in ONBOARD_FILES + FIRMWARE_FILES]
            if bad:
                sys.exit(f"boat_mutants: --files: {bad[0]!r} is not boat logic "
                         f"(one of {', '.join(ONBOARD_FILES + FIRMWARE_FILES)})")
            files = [kf for kf in files if kf[1] in want]
        if any(k == "firmware" for k, _ in files):
            if not (FW_BUILD / "flotboat.elf").is_file():
                sys.exit("boat_mutants: build/firmware/flotboat.elf missing: run `make firmware`")
            self.base_flash = flash_image(FW_BUILD / "flotboat.elf")
        cached = {}
        if RESULTS.exists() and not a.fresh:
            for line in RESULTS.read_text().splitlines():
                r = json.loads(line)
                cached[(r["key"], r["digest"])] = r
        chosen, population = [], {}
        for kind, name in files:
            ms = generate.mutants_of(kind, name)
            live = [m for m in ms if not m.stillborn]
            population[(kind, name)] = (len(ms), len(ms) - len(live))
            sample = a.firmware_sample if kind == "firmware" and a.firmware_sample else a.sample
            if sample != "all" and int(sample) < len(live):
                # one seeded shuffle per file, the sample its first N: a smaller
                # sample is part of a larger one with the same seed
                file_no = (ONBOARD_FILES + FIRMWARE_FILES).index(name)
                order = np.random.default_rng([a.seed, file_no]).permutation(len(live))
                live = [live[i] for i in sorted(order[:int(sample)])]
            chosen += live
        results, todo = [], []
        for m in chosen:
            r = cached.get((m.key, m.digest))
            if r and (r["status"] != "survived" or r["tests"] == self.tests):
                results.append(r)
                if r["status"] == "killed":
                    self.kills[(m.kind, m.name)][r["by"]] += 1
            else:
                todo.append(m)
        self.total = len(todo)
        self.reviewed = reviewed_equivalents()
        print(f"boat_mutants: {len(chosen)} mutants sampled (seed {a.seed}, {a.sample} per file, "
              f"{a.firmware_sample or a.sample} per firmware file), "
              f"{len(results)} judged before, {len(todo)} to judge on {a.workers} workers; "
              f"load {os.getloadavg()[0]:.1f}", flush=True)
        t0 = time.time()
        # the fast onboard ones first: their kills teach the scenario order early
        todo.sort(key=lambda m: (m.kind != "onboard", m.key))
        with ThreadPoolExecutor(max_workers=a.workers) as pool:
            results += list(pool.map(self.judge, todo))
        for r in results:   # a survivor reviewed as equivalent (boat_mutants/equivalent.txt)
            why = self.reviewed.get((r["key"], r["digest"]))
            if why and r["status"] == "survived":
                r.update(status="equivalent", runtime="review", why=why)
        shutil.rmtree(self.tmp, ignore_errors=True)
        report(results, population, time.time() - t0, a)
        return 0


def reviewed_equivalents():
    """{(key, digest): why} from boat_mutants/equivalent.txt."""
    out = {}
    for line in (ROOT / "boat_mutants" / "equivalent.txt").read_text().splitlines():
        if line.strip() and not line.startswith("#"):
            key, digest, why = line.split(None, 2)
            out[(key, digest)] = why
    return out


def _children_cpu():
    import resource
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def report(results, population, wall, a):
    by = defaultdict(Counter)
    for r in results:
        by[(r["kind"], r["file"])][r["status"]] += 1
        if r["status"] == "killed":
            by[(r["kind"], r["file"])]["on " + r["runtime"]] += 1
    print(f"\nboat mutants (universalmutator; sample {a.sample} per file, {a.firmware_sample or a.sample} "
          f"per firmware file, seed {a.seed}); "
          f"{wall:.0f} s wall this run, load {os.getloadavg()[0]:.1f}")
    head = f"{'file':22s} {'mutants':>8s} {'sampled':>8s} {'killed':>7s} {'survived':>9s} " \
           f"{'stillborn':>10s} {'equiv':>6s} {'score':>6s}  killed on"
    print(head)
    tot = Counter()
    for (kind, name), c in sorted(by.items()):
        n_all, n_dead = population.get((kind, name), (0, 0))
        k, s = c["killed"], c["survived"]
        stillborn = c["stillborn"] + n_dead
        tot.update(killed=k, survived=s, stillborn=stillborn, equivalent=c["equivalent"],
                   mutants=n_all, sampled=sum(c[x] for x in ("killed", "survived", "stillborn", "equivalent")))
        on = ", ".join(f"{key[3:]} {v}" for key, v in sorted(c.items()) if key.startswith("on "))
        score = f"{100 * k / (k + s):.1f}%" if k + s else "-"
        sampled = sum(c[x] for x in ("killed", "survived", "stillborn", "equivalent"))
        print(f"{kind[:2]}:{name:19s} {n_all:8d} {sampled:8d} {k:7d} {s:9d} {stillborn:10d} "
              f"{c['equivalent']:6d} {score:>6s}  {on}")
    k, s = tot["killed"], tot["survived"]
    print(f"{'all':22s} {tot['mutants']:8d} {tot['sampled']:8d} {k:7d} {s:9d} {tot['stillborn']:10d} "
          f"{tot['equivalent']:6d} {100 * k / max(1, k + s):5.1f}%")
    rev = sum(1 for r in results if r["status"] == "equivalent" and r["runtime"] == "review")
    print(f"score = killed / (killed + survived); counting the {rev} reviewed equivalents as survivors: "
          f"{100 * k / max(1, k + s + rev):.1f}%")
    print("(stillborn counts the Python mutants of the whole file that do not parse, and the sampled "
          "C++ ones that do not build; equiv: the same flash image, or reviewed in boat_mutants/equivalent.txt)")
    for status, title in (("equivalent", "equivalent"), ("survived", "survivors")):
        rows = sorted((r for r in results if r["status"] == status),
                      key=lambda r: (r["kind"], r["file"], r["line"]))
        if rows:
            print(f"\n{len(rows)} {title}:")
        for r in rows:
            why = f"  ({r['why']})" if status == "equivalent" else ""
            print(f"  {r['kind']}/{r['file']}:{r['line']} #{r['index']}: {r['before'].strip()}  ==>  "
                  f"{r['after'].strip()}{why}")
    (OUT / "report.json").write_text(json.dumps({"results": results, "seed": a.seed, "sample": a.sample},
                                                indent=1))


def main(argv=None):
    p = argparse.ArgumentParser(prog="python -m boat_mutants", description=__doc__.split("\n\n")[1],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--sample", default="10", help="mutants per file, or 'all' (default 10)")
    p.add_argument("--firmware-sample", help="mutants per firmware file (default: --sample); most "
                   "C++ mutants do not build, so a larger sample gives as many live ones")
    p.add_argument("--seed", type=int, default=1, help="seed of the sample (default 1)")
    p.add_argument("--workers", type=int, default=2, help="mutants judged at once (default 2)")
    p.add_argument("--files", help="comma-separated file names (default: all the boat logic)")
    p.add_argument("--fresh", action="store_true", help="judge every mutant again (ignore results.jsonl)")
    a = p.parse_args(argv)
    for name in ("sample", "firmware_sample"):
        v = getattr(a, name)
        if v is not None and v != "all" and not (v.isdigit() and int(v) > 0):
            p.error(f"--{name.replace('_', '-')}: {v!r} is neither a positive number nor 'all'")
    return Runner(a).run()


if __name__ == "__main__":
    sys.exit(main())
