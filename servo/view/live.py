"""The live operator view in a browser (``view.live=true``): a local web page with the camera frame
and its overlay (lumen contour, centre, target circles), the controller state, the command, live
plots of rho, e_z and the contact force, and a STOP button.

The server is aiohttp in a daemon thread with its own event loop (no GUI toolkit; works headless).
It binds to ``view.host`` (127.0.0.1 unless set) and ``view.port`` (0: any free port). STOP goes
through the same stop path as SIGINT (servo.loop.signals.request_stop): the loop commands zero at
its next tick and ends in ABORT, the command exits 3. STOP needs the per-run token printed on the
console (the URL printed there carries it, so the page opened from it can stop the robot).

Endpoints: ``/`` (the page), ``/state?since=N`` (JSON: rows after sequence number N),
``/frame.jpg`` (the newest overlay), ``/static/<file>`` (uPlot), ``POST /stop`` (header
``X-Stop-Token``).
"""

from __future__ import annotations

import asyncio
import secrets
import threading
from collections import deque
from collections.abc import Callable
from pathlib import Path

from servo.loop.signals import request_stop

HERE = Path(__file__).resolve().parent
STATIC = {"uPlot.iife.min.js": "application/javascript", "uPlot.min.css": "text/css"}
#: Telemetry keys the page shows (missing ones are null: e_mm needs a tracker or the sim).
FIELDS = ("t", "state", "rho", "e_mm", "contact_force_n", "qdot1", "qdot2", "qdot3", "found",
          "cx", "cy", "event")


class LiveViewError(RuntimeError):
    """The live view could not start (the port is taken, aiohttp is missing)."""


class LiveView:
    """Serves the newest overlay frame and the telemetry rows (the last ``history`` kept)."""

    def __init__(self, host: str = "127.0.0.1", port: int = 8765, token: str | None = None,
                 history: int = 2000, log: Callable[[str], None] = print):
        try:
            from aiohttp import web  # noqa: F401  (the `live` extra; checked before the rig opens)
        except ImportError as e:
            raise LiveViewError("view.live=true needs aiohttp: pip install -e '.[live]'") from e
        self.host, self.token = str(host), token or secrets.token_urlsafe(12)
        self._lock = threading.Lock()
        self._jpeg = b""
        self._rows: deque[tuple[int, dict]] = deque(maxlen=int(history))
        self._seq = 0
        self.stopped = False
        self._loop = asyncio.new_event_loop()
        self._runner = None
        self._error: BaseException | None = None
        started = threading.Event()
        self._thread = threading.Thread(target=self._serve, args=(int(port), started),
                                        daemon=True, name="live-view")
        self._thread.start()
        started.wait(15.0)
        if self._error is not None or not started.is_set():
            raise LiveViewError(f"view.live: cannot serve on {self.host}:{port}: "
                                f"{self._error or 'the server did not start'}")
        self.url = f"http://{self.host}:{self.port}/?token={self.token}"
        log(f"live view: {self.url}  (STOP token {self.token})")

    # ---- the loop's side ---------------------------------------------------------------------
    def publish(self, jpeg: bytes | None, row: dict) -> None:
        """A new tick: its overlay (JPEG bytes, or None to keep the last) and telemetry row."""
        r = {k: _json_value(row.get(k)) for k in FIELDS}
        with self._lock:
            self._seq += 1
            self._rows.append((self._seq, r))
            if jpeg:
                self._jpeg = jpeg

    def close(self) -> None:
        if self._runner is not None and self._loop.is_running():
            fut = asyncio.run_coroutine_threadsafe(self._runner.cleanup(), self._loop)
            try:
                fut.result(5.0)
            except Exception:
                pass
            self._loop.call_soon_threadsafe(self._loop.stop)
        self._thread.join(5.0)

    # ---- the server's side -------------------------------------------------------------------
    def _serve(self, port: int, started: threading.Event) -> None:
        from aiohttp import web

        asyncio.set_event_loop(self._loop)
        app = web.Application()
        app.router.add_get("/", self._index)
        app.router.add_get("/state", self._state)
        app.router.add_get("/frame.jpg", self._frame)
        app.router.add_get("/static/{name}", self._static)
        app.router.add_post("/stop", self._stop)
        try:
            self._runner = web.AppRunner(app, access_log=None)
            self._loop.run_until_complete(self._runner.setup())
            site = web.TCPSite(self._runner, self.host, port)
            self._loop.run_until_complete(site.start())
            self.port = self._runner.addresses[0][1]
        except BaseException as e:  # reported by __init__ in the caller's thread
            self._error = e
            started.set()
            return
        started.set()
        self._loop.run_forever()

    async def _index(self, request):
        from aiohttp import web

        return web.Response(text=(HERE / "page.html").read_text(), content_type="text/html")

    async def _state(self, request):
        from aiohttp import web

        try:
            since = int(request.query.get("since", "0"))
        except ValueError:
            return web.json_response({"error": "since: expected an integer"}, status=400)
        with self._lock:
            rows = [dict(r, seq=s) for s, r in self._rows if s > since]
            seq = self._seq
        return web.json_response({"seq": seq, "rows": rows, "stopped": self.stopped},
                                 headers={"Cache-Control": "no-store"})

    async def _frame(self, request):
        from aiohttp import web

        with self._lock:
            jpeg = self._jpeg
        if not jpeg:
            return web.Response(status=204)
        return web.Response(body=jpeg, content_type="image/jpeg",
                            headers={"Cache-Control": "no-store"})

    async def _static(self, request):
        from aiohttp import web

        name = request.match_info["name"]
        if name not in STATIC:  # a fixed list: nothing else on disk is served
            raise web.HTTPNotFound()
        return web.Response(body=(HERE / "static" / name).read_bytes(), content_type=STATIC[name])

    async def _stop(self, request):
        from aiohttp import web

        given = request.headers.get("X-Stop-Token", "")
        if not secrets.compare_digest(given.encode(), self.token.encode()):
            return web.json_response({"error": "STOP needs the run's token (printed on the console)"},
                                     status=403)
        request_stop("STOP (live view)")
        self.stopped = True
        return web.json_response({"stopped": True})


def _json_value(v):
    if isinstance(v, float) and v != v:  # NaN is not JSON
        return None
    if hasattr(v, "item"):
        v = v.item()
    return v if isinstance(v, (int, float, str, bool, type(None))) else str(v)


_LIVE: LiveView | None = None


def live_view(plain: dict, log: Callable[[str], None] = print) -> LiveView | None:
    """The run's live view (one per process, started on first use) when ``view.live`` is on."""
    global _LIVE
    v = plain.get("view") or {}
    if not v.get("live", False):
        return None
    if _LIVE is None:
        _LIVE = LiveView(v.get("host", "127.0.0.1"), int(v.get("port", 8765)), log=log)
    return _LIVE


def close_live_view() -> None:
    """Stop the process's live view (end of the command)."""
    global _LIVE
    if _LIVE is not None:
        _LIVE.close()
        _LIVE = None
