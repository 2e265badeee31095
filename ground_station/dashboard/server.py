"""The live dashboard: a web page served by the daemon on 127.0.0.1 (starlette on uvicorn).

``flotilla run MISSION [--sim] --dashboard [--dashboard-port P]``. The pieces:

* :class:`Dashboard` is the run's ``progress(t_s, station)`` callback (called
  on the daemon's stepping thread after every pass). At most ``rate_hz``
  times a second of wall time it builds a snapshot
  (:mod:`ground_station.dashboard.snapshot`: plain data, built there because
  only that thread may read the station) and hands it to the server's event
  loop with ``call_soon_threadsafe`` (a write to the loop's wake-up pipe):
  the daemon never waits for the server, a browser or the network.
* The server (uvicorn, its own thread and asyncio loop) encodes each snapshot
  once and sends it to every page on its WebSocket ``/ws``; a page that is
  slow gets the newest snapshot, never a backlog (each connection holds one
  slot). ``/`` is the page (``static/index.html`` and ``static/dashboard.js``:
  no build step), ``/api/mission`` the static part.
* ``flotilla replay RUN.mcap --dashboard`` shows a recorded run on the same
  page: :meth:`Dashboard.show` takes a
  :class:`~ground_station.dashboard.replay_view.ReplayView` in place of a
  station, and the page's commands are refused (409: a recording takes none).
* ``POST /api/ctl`` ``{"action": ..., "target": ...}`` is ``flotilla ctl``
  from the page: a :class:`~drivers.bus.messages.CtlRequest` submitted to the
  station's :class:`~ground_station.daemon.operator.OperatorDesk` (the same
  queue and the same answers), answered with the desk's final reply. It needs
  the run's token in the ``X-Flotilla-Token`` header: a page on 127.0.0.1 is
  reachable by every local process and by scripts of any web page the
  operator has open, so without the token (printed by the daemon at start,
  never served) a command is refused (401; recorded on ``/daemon/operator``).
  A custom header also makes a browser preflight a cross-site request, which
  this server does not allow. The Host header must be 127.0.0.1 or localhost
  (a DNS-rebinding page cannot read the state either).
"""

from __future__ import annotations

import asyncio
import hmac
import json
import os
import secrets
import socket
import threading
import time
from pathlib import Path

from ..errors import UsageError

DEFAULT_PORT = 8750
RATE_HZ = 20.0                  # snapshots a second of wall time
HOST = "127.0.0.1"
TOKEN_HEADER = "x-flotilla-token"
CTL_TIMEOUT_S = 5.0             # how long a page's command waits for the desk's final answer
STATIC = Path(__file__).with_name("static")


def bind(port, host=HOST):
    """A listening TCP socket on ``host:port`` (0: a free port); a busy port is one line."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    try:
        sock.bind((host, int(port)))
    except OSError as err:
        sock.close()
        raise UsageError(f"--dashboard-port {port}: cannot listen on {host}:{port} "
                         f"({err.strerror}); give another port or 0 for a free one") from None
    sock.listen(64)
    sock.setblocking(False)
    return sock


class _Client:
    """One page's WebSocket: one slot for the newest snapshot."""

    def __init__(self):
        self.text = None
        self.closed = False
        self.ready = asyncio.Event()

    def offer(self, text):
        self.text = text                 # a snapshot not sent yet is replaced: no backlog
        self.ready.set()


class Dashboard:
    """See the module docstring. ``wall``: the wall clock the rate is kept on (seconds)."""

    def __init__(self, port=DEFAULT_PORT, token=None, rate_hz=RATE_HZ, wall=time.monotonic):
        self.token = token or secrets.token_urlsafe(16)
        self.period_s = 1.0 / float(rate_hz)
        self.wall = wall
        self.sock = bind(port)
        self.port = self.sock.getsockname()[1]
        self.station = None
        self.snapshotter = None
        self.mission = None            # the encoded static part, once the station is known
        self.latest = None             # the newest encoded snapshot
        self.published = 0             # snapshots handed to the server
        self.info_version = 0          # +1 each time the static part changes (the band arrives)
        self.build_s = 0.0             # CPU seconds spent building them on the daemon's thread
        self._next = 0.0
        self._clients = set()
        self._loop = None
        self._server = None
        self._thread = None
        self._started = threading.Event()
        self._closed = False
        self.readonly = None           # why the page's commands are refused (a recorded run)

    @property
    def url(self):
        return f"http://{HOST}:{self.port}/"

    @property
    def pages(self):
        """How many pages are connected now (their WebSockets)."""
        return len(self._clients)

    # --- the daemon's thread --------------------------------------------------------
    def __call__(self, t_s, station):
        """The run's progress callback: a snapshot at most every ``period_s`` of wall time."""
        if not self._due():
            return
        if self.station is not station:
            self._attach(station)
        self._build(station)

    def show(self, view):
        """A recorded run instead of a station (``flotilla replay --dashboard``): ``view`` (a
        :class:`~ground_station.dashboard.replay_view.ReplayView`) makes the snapshots and
        the static part; at the same rate as a live run. The page's commands are refused."""
        if not self._due():
            return
        if self.snapshotter is not view:
            from .snapshot import LatePrediction

            self.snapshotter = view
            self._info_of = view.mission_info
            self._prediction = LatePrediction()
            self.readonly = view.readonly
            self._info(None)
        self._build(view)

    def _due(self):
        now = self.wall()
        if now < self._next:
            return False
        # on a fixed grid (a pass 5 ms late does not push every later snapshot back),
        # unless more than a period behind: then from now
        self._next = self._next + self.period_s if now < self._next + self.period_s \
            else now + self.period_s
        return True

    def _build(self, source):
        t0 = time.thread_time()               # CPU of the daemon's thread, not wall time
        if self.snapshotter.prediction is None:
            pred = self._prediction.get(source)
            if pred is not None:
                self.snapshotter.prediction = pred
                self._info(pred)
        snap = self.snapshotter.snapshot()
        snap["info_version"] = self.info_version
        self.build_s += time.thread_time() - t0
        self.published += 1
        if self._loop is not None:
            self._loop.call_soon_threadsafe(self._publish, snap)

    def _attach(self, station):
        from .snapshot import LatePrediction, Snapshotter, mission_info

        self.station = station
        self.snapshotter = Snapshotter(station, None)
        self._info_of = lambda prediction: mission_info(station, prediction)
        self._prediction = LatePrediction()
        self._info(None)

    def _info(self, prediction):
        """The static part again (the band comes once the mission started and the model is solved)."""
        info = self._info_of(prediction)
        self.info_version += 1
        info["info_version"] = self.info_version
        self.mission = json.dumps(info)

    def stats(self):
        """For the run's --json summary: the snapshots made and their cost on the daemon's thread."""
        n = self.published
        return {"dashboard": {"url": self.url, "snapshots": n,
                              "build_cpu_ms_mean": round(1e3 * self.build_s / n, 3) if n else None}}

    def final(self, station):
        """The last snapshot (the run ended): shown until the page is closed or the server stops."""
        self._next = 0.0
        self(None, station)

    def final_view(self, view):
        """The last snapshot of a recorded run (:meth:`show`), whatever the rate."""
        self._next = 0.0
        self.show(view)

    # --- the server's thread ------------------------------------------------------
    def _publish(self, snap):
        if self.snapshotter is not None:
            snap["history_len"] = len(self.snapshotter.history)
        text = json.dumps(snap, separators=(",", ":"))
        self.latest = text
        for c in self._clients:
            c.offer(text)

    def _app(self):
        from starlette.applications import Starlette
        from starlette.middleware import Middleware
        from starlette.middleware.trustedhost import TrustedHostMiddleware
        from starlette.responses import FileResponse, JSONResponse, Response
        from starlette.routing import Mount, Route, WebSocketRoute
        from starlette.staticfiles import StaticFiles
        from starlette.websockets import WebSocketDisconnect

        async def index(request):
            return FileResponse(STATIC / "index.html", headers={"Cache-Control": "no-store"})

        async def mission(request):
            if self.mission is None:
                return JSONResponse({"detail": "the daemon has not started yet"}, status_code=503)
            return Response(self.mission, media_type="application/json")

        async def history(request):
            snap = self.snapshotter
            return JSONResponse({"history": [] if snap is None else list(snap.history)})

        async def ws(websocket):
            await websocket.accept()
            client = _Client()
            self._clients.add(client)
            if self.latest is not None:
                client.offer(self.latest)

            async def listen():            # only to see the page go (it sends nothing)
                try:
                    while (await websocket.receive())["type"] != "websocket.disconnect":
                        pass
                except Exception:          # noqa: BLE001 - any end of the connection
                    pass
                finally:
                    client.closed = True
                    client.ready.set()

            listener = asyncio.create_task(listen())
            try:
                while True:
                    await client.ready.wait()
                    client.ready.clear()
                    if client.closed:
                        break
                    await websocket.send_text(client.text)
            except Exception:              # noqa: BLE001 - the page went away mid-send
                pass
            finally:
                listener.cancel()
                self._clients.discard(client)

        async def ctl(request):
            return await self._ctl(request)

        routes = [Route("/", index), Route("/api/mission", mission), Route("/api/history", history),
                  Route("/api/ctl", ctl, methods=["POST"]), WebSocketRoute("/ws", ws),
                  Mount("/static", StaticFiles(directory=STATIC), name="static")]
        middleware = [Middleware(TrustedHostMiddleware, allowed_hosts=[HOST, "localhost"])]
        return Starlette(routes=routes, middleware=middleware)

    async def _ctl(self, request):
        from starlette.responses import JSONResponse

        from drivers.bus.messages import CtlRequest

        peer = f"{request.client.host}:{request.client.port}" if request.client else "?"
        if self.readonly is not None:
            return JSONResponse({"status": "refused", "detail": self.readonly}, status_code=409)
        given = request.headers.get(TOKEN_HEADER, "")
        station = self.station
        if not given or not hmac.compare_digest(given.encode(), self.token.encode()):
            why = (f"dashboard: a command from {peer} " +
                   ("without the token" if not given else "with a wrong token") + ": refused")
            if station is not None:
                station.operator.submit(why)       # recorded on /daemon/operator, nothing done
            return JSONResponse({"status": "refused", "detail": "the run's token is needed "
                                 "(printed by flotilla run at start)"}, status_code=401)
        try:
            body = await request.json()
            action, target = str(body["action"]), str(body.get("target", "all"))
        except (ValueError, KeyError, TypeError):
            return JSONResponse({"status": "refused", "detail": 'the body must be JSON '
                                 '{"action": ..., "target": ...}'}, status_code=400)
        if station is None or self._closed:
            return JSONResponse({"status": "refused", "detail": "the daemon is not running"},
                                status_code=503)
        loop = asyncio.get_running_loop()
        answers = asyncio.Queue()

        def reply(msg, final):                      # the daemon's thread
            loop.call_soon_threadsafe(answers.put_nowait, (msg, final))

        req = CtlRequest(int.from_bytes(os.urandom(4), "little"), action, target,
                         f"dashboard {peer}", os.getpid(), time.time(), CTL_TIMEOUT_S)
        station.operator.submit(req, reply)
        replies = []
        deadline = loop.time() + CTL_TIMEOUT_S + 1.0
        while True:
            try:
                msg, final = await asyncio.wait_for(answers.get(), max(0.0, deadline - loop.time()))
            except asyncio.TimeoutError:
                return JSONResponse({"status": "timeout", "detail": "no final answer from the daemon",
                                     "replies": replies}, status_code=504)
            replies.append({"status": msg.status, "detail": msg.detail, "t_s": msg.t_s})
            if final:
                return JSONResponse({"status": msg.status, "detail": msg.detail, "t_s": msg.t_s,
                                     "boats": [[b.boat, b.outcome, round(b.after_s, 4)]
                                               for b in msg.boats],
                                     "replies": replies})

    # --- start and stop -----------------------------------------------------------------
    def start(self):
        """Serve from a thread of its own; returns once the server listens."""
        import uvicorn

        config = uvicorn.Config(self._app(), log_level="warning", access_log=False,
                                lifespan="off", ws="websockets-sansio",
                                timeout_graceful_shutdown=1)
        self._server = uvicorn.Server(config)

        def serve():
            async def main():
                self._loop = asyncio.get_running_loop()
                self._started.set()
                await self._server.serve(sockets=[self.sock])
            asyncio.run(main())

        self._thread = threading.Thread(target=serve, name="flotilla-dashboard", daemon=True)
        self._thread.start()
        self._started.wait(10.0)
        deadline = time.monotonic() + 10.0
        while not self._server.started and self._thread.is_alive() and time.monotonic() < deadline:
            time.sleep(0.01)
        return self

    def close(self):
        self._closed = True
        if self._server is not None:
            self._server.should_exit = True
        if self._thread is not None:
            self._thread.join(timeout=5.0)
        self.sock.close()

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.close()
