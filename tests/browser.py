"""A `flotilla run --sim --dashboard` child and Debian's headless Chromium driven by Playwright.

Shared by tests/test_dashboard_browser.py and bench/dashboard_rate.py. Playwright
never downloads a browser here: it is pointed at /usr/bin/chromium (the apt
package chromium, installed by mk/dashboard.mk) through ``executable_path``,
with a new empty profile directory each time.
"""

import contextlib
import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

os.environ.setdefault("PLAYWRIGHT_SKIP_BROWSER_DOWNLOAD", "1")

ROOT = Path(__file__).resolve().parents[1]
CHROMIUM = "/usr/bin/chromium"
LAUNCH_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--no-first-run",
               "--disable-background-networking", "--disable-component-update", "--disable-sync"]
URL_LINE = re.compile(r"dashboard (http://127\.0\.0\.1:\d+/)#token=(\S+)")


class RunChild:
    """``flotilla run MISSION --sim --dashboard --dashboard-port 0 ARGS...`` as a child
    process; stderr is read on a thread (``lines``); ``url`` and ``token`` from its first
    lines."""

    def __init__(self, mission, *args, timeout_s=60.0):
        env = dict(os.environ, PYTHONPATH=str(ROOT))
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "ground_station.cli", "run", str(mission), "--sim", "--dashboard",
             "--dashboard-port", "0", *map(str, args)],
            cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        self.lines = []
        self._got = threading.Event()
        self.url = self.token = None
        threading.Thread(target=self._read, daemon=True).start()
        if not self._got.wait(timeout_s):
            self.kill()
            raise AssertionError("flotilla run printed no dashboard line:\n" + "".join(self.lines))
        if self.url is None:
            raise AssertionError("flotilla run ended before its dashboard:\n" + "".join(self.lines))

    def _read(self):
        for line in self.proc.stderr:
            self.lines.append(line)
            m = URL_LINE.search(line)
            if m and self.url is None:
                self.url, self.token = m.group(1), m.group(2)
                self._got.set()
        self._got.set()

    def stop(self, timeout_s=30.0):
        """SIGTERM (the mission ends early, every boat held, the log closed); (rc, stdout)."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
        out, _ = self.proc.communicate(timeout=timeout_s)
        return self.proc.returncode, out

    def kill(self):
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(10)


@contextlib.contextmanager
def chromium_page(profile_dir, viewport=(1400, 1000)):
    """A Playwright page in Debian's Chromium, headless, on a new empty profile."""
    from playwright.sync_api import sync_playwright

    profile_dir = Path(profile_dir)
    profile_dir.mkdir(parents=True, exist_ok=False)          # new and empty
    with sync_playwright() as pw:
        ctx = pw.chromium.launch_persistent_context(
            str(profile_dir), executable_path=CHROMIUM, headless=True, args=LAUNCH_ARGS,
            viewport={"width": viewport[0], "height": viewport[1]})
        try:
            yield ctx.pages[0] if ctx.pages else ctx.new_page()
        finally:
            ctx.close()


def fast_tank(path, k=0.3):
    """The tank experiment with every gain k (1/s): switches within a second or two."""
    text = (ROOT / "config/missions/tank_experiment.yaml").read_text()
    fast = text.replace('": 0.01\n', f'": {k}\n')
    assert fast.count(f'": {k}\n') == 8
    Path(path).write_text(fast)
    return Path(path)


def wait_until(cond, timeout_s, what):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        v = cond()
        if v:
            return v
        time.sleep(0.05)
    raise AssertionError(f"timed out after {timeout_s} s: {what}")
