"""A line on stderr (terminal only) for a command's step that is still running after a while.

    with slow_step("design", "the stationary moments of 200 tasks"):
        ...

prints ``design: the stationary moments of 200 tasks ...`` once the step has
taken :data:`AFTER_S` seconds, and ``design: ... done in 3.1 s`` when it
ends; a step that ends sooner prints nothing. Only when stderr is a terminal
(a pipe or a file gets nothing, so JSON and logs stay clean); the line comes
from a timer thread, so the step itself is untouched.
"""

import sys
import threading
import time
from contextlib import contextmanager

AFTER_S = 2.0


@contextmanager
def slow_step(command, label, stream=None, after_s=AFTER_S, clock=time.monotonic):
    stream = sys.stderr if stream is None else stream
    if not stream.isatty():
        yield
        return
    start = clock()
    said = threading.Event()

    def say():
        said.set()
        print(f"{command}: {label} ...", file=stream, flush=True)

    timer = threading.Timer(after_s, say)
    timer.daemon = True
    timer.start()
    try:
        yield
    finally:
        timer.cancel()
        timer.join()
        if said.is_set():
            print(f"{command}: {label}: done in {clock() - start:.1f} s", file=stream, flush=True)
