"""Navigation while the dive goes on: a CSV that the vehicle's logger keeps writing, followed as
it grows, or NMEA 0183 sentences on a UDP port, written into such a CSV as they come.

Either way the rows are read as ``icemap analyze`` reads a navigation CSV
(:func:`icemap.io.nav.load_nav`: the same column recognition, ``--nav-offset``, ISO or relative
times); :attr:`NavFollower.nav` is the newest complete reading, or None before the first fix.
"""

from __future__ import annotations

import logging
import math
import socket
import threading
from datetime import UTC, datetime
from pathlib import Path
from urllib.parse import urlsplit

from icemap.errors import InputError, NavigationError
from icemap.io.atomic import atomic_path

__all__ = ["NavFollower", "parse_nmea"]

logger = logging.getLogger(__name__)

NMEA_FILE = "nav_nmea.csv"   # in OUT: the fixes received as NMEA, as a navigation CSV
NMEA_COLUMNS = ("utc", "lat", "lon", "heading_deg", "range_m")


def _checksum_ok(sentence: str) -> bool:
    body, star, given = sentence.partition("*")
    if not star:
        return True  # a checksum is optional in NMEA 0183
    value = 0
    for ch in body.lstrip("$!"):
        value ^= ord(ch)
    try:
        return value == int(given[:2], 16)
    except ValueError:
        return False


def _degrees(value: str, hemisphere: str) -> float | None:
    if not value:
        return None
    raw = float(value)
    deg = int(raw // 100)
    out = deg + (raw - 100 * deg) / 60
    return -out if hemisphere in ("S", "W") else out


def parse_nmea(sentence: str) -> dict[str, float]:
    """What one NMEA 0183 sentence says: ``lat``/``lon`` (GGA, RMC), ``heading_deg`` (HDT, HDG
    with its deviation and variation), ``range_m`` (DBT, DPT: the water the sounder sees, which
    under ice is the range to it); ``{}`` for any other or a damaged sentence.

    >>> parse_nmea("$GPGGA,123519,7751.000,S,16640.200,E,1,08,0.9,0.0,M,,,,*03")
    {'lat': -77.85, 'lon': 166.67}
    >>> parse_nmea("$HEHDT,274.5,T")
    {'heading_deg': 274.5}
    """
    sentence = sentence.strip()
    if not sentence.startswith(("$", "!")) or not _checksum_ok(sentence):
        return {}
    fields = sentence.split("*")[0].split(",")
    kind = fields[0][-3:]
    try:
        if kind == "GGA" and len(fields) > 6 and fields[6] not in ("", "0"):
            lat, lon = _degrees(fields[2], fields[3]), _degrees(fields[4], fields[5])
            return {} if lat is None or lon is None else {"lat": round(lat, 9),
                                                           "lon": round(lon, 9)}
        if kind == "RMC" and len(fields) > 6 and fields[2] == "A":
            lat, lon = _degrees(fields[3], fields[4]), _degrees(fields[5], fields[6])
            return {} if lat is None or lon is None else {"lat": round(lat, 9),
                                                           "lon": round(lon, 9)}
        if kind == "HDT" and fields[1]:
            return {"heading_deg": float(fields[1]) % 360}
        if kind == "HDG" and fields[1]:
            heading = float(fields[1])
            for value, sign in ((fields[2:4]), (fields[4:6])) if len(fields) > 5 else ():
                if value:
                    heading += float(value) * (-1 if sign == "W" else 1)
            return {"heading_deg": heading % 360}
        if kind == "DBT" and len(fields) > 3 and fields[3]:
            return {"range_m": float(fields[3])}
        if kind == "DPT" and fields[1]:
            offset = float(fields[2]) if len(fields) > 2 and fields[2] else 0.0
            return {"range_m": float(fields[1]) + offset}
    except ValueError:
        return {}
    return {}


class NavFollower(threading.Thread):
    """Follows ``spec`` (a CSV path, or ``udp://[HOST]:PORT`` for NMEA) into :attr:`nav`.

    ``video_start``: the UTC time of the run's first frame, set once it arrives (ISO nav times
    are put on the run's clock with it; nothing is read before).
    """

    def __init__(self, spec: str, out: Path, *, params, nav_offset_s: float = 0.0,
                 poll_s: float = 1.0):
        super().__init__(name="icemap-live-nav", daemon=True)
        self.spec, self.out, self.params = str(spec), Path(out), params
        self.nav_offset_s, self.poll_s = nav_offset_s, poll_s
        self.nav = None
        self.video_start: datetime | None = None
        self.stopping = threading.Event()
        self._said: set[str] = set()
        parts = urlsplit(self.spec)
        if parts.scheme == "udp":
            if parts.port is None:
                raise InputError(f"--nav {self.spec}: give the NMEA port, e.g. udp://:10110")
            self.path = self.out / NMEA_FILE
            self._udp = (parts.hostname or "0.0.0.0", parts.port)
            self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            try:
                self._sock.bind(self._udp)
            except OSError as exc:
                raise InputError(f"--nav {self.spec}: cannot listen on UDP port {parts.port} "
                                 f"({exc.strerror}): is another program using it?") from None
            self._sock.settimeout(0.2)
            with open(self.path, "w") as f:
                f.write(",".join(NMEA_COLUMNS) + "\n")
        else:
            self._udp = None
            self.path = Path(self.spec)
            if not self.path.is_file():
                raise InputError(f"--nav {self.spec} does not exist: give the navigation CSV "
                                 f"the logger writes (or udp://:PORT for NMEA sentences)")
        self._snapshot = self.out / ".icemap" / "nav_live.csv"
        self._read_size = -1

    def stop(self) -> None:
        self.stopping.set()

    def run(self) -> None:
        if self._udp is not None:
            threading.Thread(target=self._listen, name="icemap-live-nmea", daemon=True).start()
        while not self.stopping.wait(self.poll_s):
            self.refresh()

    def refresh(self) -> None:
        """Read the file again if it grew (whole lines only)."""
        if self.video_start is None:
            return
        try:
            size = self.path.stat().st_size
        except OSError:
            return
        if size == self._read_size:
            return
        data = self.path.read_bytes()
        whole = data[:data.rfind(b"\n") + 1]
        if whole.count(b"\n") < 2:
            return
        self._snapshot.parent.mkdir(parents=True, exist_ok=True)
        with atomic_path(self._snapshot) as tmp:
            tmp.write_bytes(whole)
        self._read_size = size
        self.nav = self._load(self._snapshot) or self.nav

    def final(self):
        """The navigation for the finished run: the whole file when it reads, else the last
        reading."""
        self.refresh()
        return self._load(self.path) or self.nav

    def _load(self, path: Path):
        from icemap.io.nav import load_nav

        try:
            nav = load_nav(path, params=self.params, video_start=self.video_start,
                           nav_offset_s=self.nav_offset_s)
        except NavigationError as exc:
            self._say(str(exc))
            return None
        nav.path = self.path
        return nav

    def _say(self, text: str) -> None:
        if text not in self._said:
            self._said.add(text)
            logger.warning("nav %s: %s", self.path.name, text)

    def _listen(self) -> None:
        """NMEA sentences into the CSV: a row for every position, with the latest heading and
        range; times are the topside clock's at arrival (the frames' clock)."""
        state: dict[str, float] = {}
        with open(self.path, "a", buffering=1) as f:
            while not self.stopping.is_set():
                try:
                    data = self._sock.recv(65536)
                except TimeoutError:
                    continue
                except OSError:
                    return
                for line in data.decode("ascii", "replace").splitlines():
                    fix = parse_nmea(line)
                    state.update(fix)
                    if "lat" in fix and "lon" in state:
                        now = datetime.now(UTC).isoformat(timespec="milliseconds")
                        row = [now] + [_num(state.get(c)) for c in NMEA_COLUMNS[1:]]
                        f.write(",".join(row) + "\n")
        self._sock.close()


def _num(value) -> str:
    return "" if value is None or not math.isfinite(value) else repr(float(value))
