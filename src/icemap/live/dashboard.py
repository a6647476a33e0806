"""The live dashboard: a Tornado server (it comes with Dask) that shows a live run in any number of
browsers, with server-sent events.

The analysis only calls :meth:`Hub.publish`, which puts the news on an in-process queue and
never blocks (when the queue is full, the news is dropped and counted). The server's own thread
drains the queue, keeps what a newly connected browser needs (the rolling series, the track, the
anomaly tiles, the latest frame) and sends each event to every connected browser through a
bounded queue of its own: a slow or vanished browser loses events, not the analysis' time.
The page (``templates/dashboard.html``) loads nothing from elsewhere.

Operator controls write into the output folder: ``events.csv`` (a moment marked with a note)
and ``decisions.json`` (accepted and rejected anomalies, in the review format of the report,
which ``icemap report OUT --review OUT/decisions.json`` reads).
"""

from __future__ import annotations

import asyncio
import csv
import io
import json
import logging
import math
import queue
import threading
import time
from collections import deque
from datetime import UTC, datetime
from importlib import resources
from pathlib import Path
from typing import Any

import tornado.web
from tornado.iostream import StreamClosedError

from icemap.config import PRIMARY_DEFAULT
from icemap.errors import InputError
from icemap.io.atomic import write_json, write_text

__all__ = ["DECISIONS_FILE", "EVENTS_FILE", "Dashboard", "Hub", "parse_address"]

logger = logging.getLogger(__name__)

EVENTS_FILE = "events.csv"
DECISIONS_FILE = "decisions.json"
EVENT_COLUMNS = ("utc", "time_s", "frame", "x", "y", "lat", "lon", "note")
SERIES_ROWS = 3000      # rows of the rolling series a new browser gets
CLIENT_QUEUE = 500      # events waiting for one browser before it starts losing them
FRAME_HZ = 4.0          # the latest frame is announced at most this often


def parse_address(text: str) -> tuple[str, int]:
    """``HOST:PORT`` (or ``:PORT``, or ``PORT``) -> (host, port); the host defaults to
    127.0.0.1, so the dashboard is local unless asked otherwise.

    >>> parse_address(":8765"), parse_address("0.0.0.0:80")
    (('127.0.0.1', 8765), ('0.0.0.0', 80))
    """
    host, _, port = text.rpartition(":")
    try:
        number = int(port)
    except ValueError:
        raise InputError(f"--serve {text!r}: give HOST:PORT, e.g. 127.0.0.1:8765") from None
    if not 0 <= number < 65536:
        raise InputError(f"--serve {text!r}: the port must be 0..65535")
    return host.strip("[]") or "127.0.0.1", number


class Hub:
    """The queue between the analysis and the server: :meth:`publish` never blocks."""

    def __init__(self, maxsize: int = 20000):
        self.queue: queue.Queue = queue.Queue(maxsize=maxsize)
        self.dropped = 0

    def publish(self, kind: str, payload: dict[str, Any]) -> None:
        try:
            self.queue.put_nowait((kind, payload))
        except queue.Full:
            self.dropped += 1


def _clean(row: dict[str, Any], keys) -> dict[str, Any]:
    out = {}
    for k in keys:
        v = row.get(k)
        if isinstance(v, float) and not math.isfinite(v):
            v = None
        if v is not None and hasattr(v, "item"):
            v = v.item()
        out[k] = v
    return out


_ROW_KEYS = ("frame", "time_s", "skipped", "texture_pct", "nonice_pct", "colour_novelty_pct",
             "x", "y", "lat", "lon", "utc", "model_id")


class Dashboard:
    """Serves the page, ``/status.json``, ``/events`` (server-sent events), ``/frame.jpg``,
    ``/tile/ID.jpg`` and the operator's ``POST /mark`` and ``POST /review``, from its own
    thread. ``status()`` gives the counters of ``/status.json``."""

    def __init__(self, hub: Hub, status, out: Path, *, host: str = "127.0.0.1", port: int = 0,
                 alert_score: float = 0.5, lead: str = PRIMARY_DEFAULT):
        self.hub, self.status, self.out = hub, status, Path(out)
        self.host, self.port = host, port
        self.alert_score, self.lead = alert_score, lead
        self.series: deque = deque(maxlen=SERIES_ROWS)
        self.anomalies: dict[int, dict[str, Any]] = {}
        self.tiles: dict[int, bytes] = {}
        self.latest: dict[str, Any] | None = None
        self.latest_row: dict[str, Any] | None = None
        self._frame_version = 0
        self._jpeg: tuple[int, bytes] | None = None
        self._last_frame_news = 0.0
        self.clients: set[asyncio.Queue] = set()
        self.decisions: dict[str, dict[str, Any]] = {}
        self._ready = threading.Event()
        self._loop: asyncio.AbstractEventLoop | None = None
        self._thread = threading.Thread(target=self._serve, name="icemap-live-dashboard",
                                        daemon=True)
        self._error: BaseException | None = None
        self._next_tile = 1

    # ------------------------------------------------------------------ lifecycle
    def start(self) -> Dashboard:
        self._thread.start()
        self._ready.wait(30)
        if self._error is not None:
            raise InputError(f"cannot serve the dashboard on {self.host}:{self.port} "
                             f"({self._error}): choose another --serve port") from None
        return self

    @property
    def url(self) -> str:
        return f"http://{self.host}:{self.port}/"

    def stop(self) -> None:
        loop = self._loop
        if loop is not None and loop.is_running():
            loop.call_soon_threadsafe(loop.stop)
        self._thread.join(timeout=10)

    def _serve(self) -> None:
        loop = asyncio.new_event_loop()
        asyncio.set_event_loop(loop)
        self._loop = loop
        app = tornado.web.Application([
            (r"/", _Page, dict(board=self)),
            (r"/status\.json", _Status, dict(board=self)),
            (r"/events", _Events, dict(board=self)),
            (r"/frame\.jpg", _Frame, dict(board=self)),
            (r"/tile/(\d+)\.jpg", _Tile, dict(board=self)),
            (r"/mark", _Mark, dict(board=self)),
            (r"/review", _Review, dict(board=self)),
            (r"/favicon\.ico", _NoIcon, dict(board=self)),
        ])
        try:
            server = app.listen(self.port, address=self.host, xheaders=False)
        except OSError as exc:
            self._error = exc
            self._ready.set()
            return
        self.port = next(iter(server._sockets.values())).getsockname()[1]
        self._ready.set()
        loop.call_soon(self._drain_soon)
        try:
            loop.run_forever()
        finally:
            server.stop()
            for q in list(self.clients):
                _offer(q, None)
            loop.run_until_complete(asyncio.sleep(0.05))
            loop.close()

    # ------------------------------------------------------------------ news
    def _drain_soon(self) -> None:
        self._drain()
        self._loop.call_later(0.1, self._drain_soon)

    def _drain(self) -> None:
        last_status = getattr(self, "_last_status", 0.0)
        for _ in range(5000):
            try:
                kind, payload = self.hub.queue.get_nowait()
            except queue.Empty:
                break
            self._take(kind, payload)
        now = time.monotonic()
        if self.latest is not None and self.latest["version"] != self._frame_version and \
                now - self._last_frame_news >= 1 / FRAME_HZ:
            self._frame_version = self.latest["version"]
            self._last_frame_news = now
            self._send("frame", {"frame": self.latest["frame"], "time_s": self.latest["time_s"],
                                 "version": self._frame_version,
                                 "method": self.latest.get("method")})
        if now - last_status >= 1.0:
            self._last_status = now
            self._send("status", self.status_json())

    def _take(self, kind: str, payload: dict[str, Any]) -> None:
        if kind == "row":
            row = _clean(payload, _ROW_KEYS)
            self.series.append(row)
            self.latest_row = row
            self._send("row", row)
        elif kind == "frame":
            version = (self.latest or {"version": 0})["version"] + 1
            self.latest = dict(payload, version=version)
        elif kind == "anomaly":
            tile = payload.get("tile")
            item = _clean(payload, ("anomaly_id", "method", "first_time_s", "last_time_s",
                                    "best_time_s", "best_frame", "best_score", "world_x",
                                    "world_y", "lat", "lon"))
            item["id"] = self._next_tile
            self._next_tile += 1
            item["tile"] = f"/tile/{item['id']}.jpg" if tile else None
            item["alert"] = (item["best_score"] or 0) >= self.alert_score
            item["utc"] = datetime.now(UTC).isoformat(timespec="seconds")
            if tile:
                self.tiles[item["id"]] = tile
            self.anomalies[item["id"]] = item
            while len(self.anomalies) > 200:
                old = next(iter(self.anomalies))
                self.anomalies.pop(old)
                self.tiles.pop(old, None)
            self._send("anomaly", item)
        else:  # state, model, finished
            self._send("status", self.status_json())

    def _send(self, kind: str, data: dict[str, Any]) -> None:
        message = f"event: {kind}\ndata: {json.dumps(data, default=str)}\n\n"
        for q in list(self.clients):
            _offer(q, message)

    def status_json(self) -> dict[str, Any]:
        snap = self.status.snapshot()
        snap["dashboard_dropped"] = self.hub.dropped
        snap["browsers"] = len(self.clients)
        return snap

    def history(self) -> dict[str, Any]:
        return {"rows": list(self.series), "anomalies": list(self.anomalies.values()),
                "status": self.status_json(), "alert_score": self.alert_score,
                "lead": self.lead, "decisions": self.decisions}

    def frame_jpeg(self) -> bytes | None:
        import cv2

        latest = self.latest
        if latest is None:
            return None
        if self._jpeg is not None and self._jpeg[0] == latest["version"]:
            return self._jpeg[1]
        image = latest["image"]
        scale = min(1.0, 960 / image.shape[1])
        view = cv2.resize(image, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA) \
            if scale < 1 else image.copy()
        for x0, y0, x1, y1, _score in latest["boxes"]:
            cv2.rectangle(view, (int(x0 * scale), int(y0 * scale)),
                          (int(x1 * scale) - 1, int(y1 * scale) - 1), (0, 0, 255), 2)
        ok, jpg = cv2.imencode(".jpg", view, [cv2.IMWRITE_JPEG_QUALITY, 80])
        self._jpeg = (latest["version"], jpg.tobytes())
        return self._jpeg[1]

    # ------------------------------------------------------------------ operator controls
    def mark(self, note: str) -> dict[str, Any]:
        row = self.latest_row or {}
        entry = {"utc": datetime.now(UTC).isoformat(timespec="milliseconds"),
                 "time_s": row.get("time_s"), "frame": row.get("frame"),
                 "x": row.get("x"), "y": row.get("y"), "lat": row.get("lat"),
                 "lon": row.get("lon"), "note": note}
        path = self.out / EVENTS_FILE
        self.out.mkdir(parents=True, exist_ok=True)
        new = not path.exists()
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        if new:
            w.writerow(EVENT_COLUMNS)
        w.writerow(["" if entry[c] is None else entry[c] for c in EVENT_COLUMNS])
        if new:   # the file appears whole, header and first row, for a reader at any moment
            write_text(path, buf.getvalue())
        else:
            with open(path, "a") as f:
                f.write(buf.getvalue())
        self._send("marked", entry)
        return entry

    def review(self, item_id: int, status: str | None, note: str = "") -> dict[str, Any]:
        from icemap.report.review import REVIEW_FORMAT, REVIEW_VERSION

        item = self.anomalies.get(item_id)
        if item is None:
            raise KeyError(item_id)
        if status not in ("accepted", "rejected", None):
            raise ValueError(status)
        decision = {"kind": "anomaly", "key": f"a:{item['anomaly_id']}", "status": status,
                    "class": None, "note": note, "time_s": item["best_time_s"],
                    "t0": item["first_time_s"], "t1": item["last_time_s"],
                    "x": item.get("world_x"), "y": item.get("world_y"),
                    "frame": item["best_frame"], "methods": [item["method"]]}
        self.decisions[str(item_id)] = decision
        write_json(self.out / DECISIONS_FILE, {
            "format": REVIEW_FORMAT, "version": REVIEW_VERSION,
            "run": {"key": None, "source": None, "sha256": None}, "classes": [],
            "decisions": list(self.decisions.values())})
        self._send("reviewed", {"id": item_id, "status": status})
        return decision


def _offer(q: asyncio.Queue, message) -> None:
    try:
        q.put_nowait(message)
    except asyncio.QueueFull:
        pass


class _Base(tornado.web.RequestHandler):
    def initialize(self, board: Dashboard):
        self.board = board

    def set_default_headers(self):
        self.set_header("Cache-Control", "no-store")


class _Page(_Base):
    def get(self):
        html = resources.files("icemap.live").joinpath("templates/dashboard.html")
        self.set_header("Content-Type", "text/html; charset=utf-8")
        self.write(html.read_text(encoding="utf-8"))


class _Status(_Base):
    def get(self):
        self.set_header("Content-Type", "application/json")
        self.write(json.dumps(self.board.status_json()))


class _Events(_Base):
    """Server-sent events: everything a new browser needs first, then each event."""

    async def get(self):
        self.set_header("Content-Type", "text/event-stream")
        q: asyncio.Queue = asyncio.Queue(maxsize=CLIENT_QUEUE)
        self.board.clients.add(q)
        try:
            history = json.dumps(self.board.history(), default=str)
            self.write(f"event: hello\ndata: {history}\n\n")
            await self.flush()
            while True:
                message = await q.get()
                if message is None:
                    break
                self.write(message)
                await self.flush()
        except StreamClosedError:
            pass
        finally:
            self.board.clients.discard(q)


class _NoIcon(_Base):
    def get(self):
        self.set_status(204)


class _Frame(_Base):
    def get(self):
        jpg = self.board.frame_jpeg()
        if jpg is None:
            raise tornado.web.HTTPError(404)
        self.set_header("Content-Type", "image/jpeg")
        self.write(jpg)


class _Tile(_Base):
    def get(self, n):
        jpg = self.board.tiles.get(int(n))
        if jpg is None:
            raise tornado.web.HTTPError(404)
        self.set_header("Content-Type", "image/jpeg")
        self.write(jpg)


class _Mark(_Base):
    def post(self):
        try:
            body = json.loads(self.request.body or b"{}")
        except ValueError:
            raise tornado.web.HTTPError(400) from None
        self.write(self.board.mark(str(body.get("note", ""))[:2000]))


class _Review(_Base):
    def post(self):
        try:
            body = json.loads(self.request.body or b"{}")
            self.write(self.board.review(int(body["id"]), body.get("status"),
                                         str(body.get("note", ""))[:2000]))
        except (KeyError, ValueError, TypeError):
            raise tornado.web.HTTPError(400) from None
