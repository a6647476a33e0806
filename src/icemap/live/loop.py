"""The live run: frames scored as they arrive, the tables growing on disk, the run finished as
``icemap analyze`` finishes one.

Three kinds of thread share the work. The source thread (:mod:`icemap.live.sources`) decodes
frames and queues them. Analysis threads (one per core: OpenCV and the numba kernels release
the GIL) each take the oldest queued frame and score it with the same per-frame methods and
configuration as ``analyze`` (:func:`icemap.core.frame.analyze_frame`); a frame that has waited
longer than ``max_wait_s`` for a free thread is skipped (a row with ``skipped = True``), so the
latency stays bounded when the analysis cannot keep up. Rows are written in arrival order as
soon as every earlier frame is resolved (:mod:`icemap.live.tables`). A checkpoint thread links
the detections so far into the live anomaly list (``anomalies.csv``,
``frames_of_interest.csv`` and a provisional ``run.json``, so ``icemap report OUT`` works at
any moment) and fits or refits the ``adaptive`` method's background model.

Time: ``time_s`` counts from the first frame's arrival (a replayed file: its own frame times),
``utc`` is the topside clock at the first frame plus ``time_s``.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import deque
from dataclasses import dataclass
from datetime import datetime, timedelta
from pathlib import Path
from typing import Any

from icemap.config import AnalysisConfig
from icemap.errors import InputError
from icemap.live.model import LiveModel
from icemap.live.options import LiveOptions, Status
from icemap.live.recording import RECORDING_FILE
from icemap.live.sources import LiveFrame, open_live_source
from icemap.live.tables import AppendTable, read_table
from icemap.live.tiles import Tiles
from icemap.methods import get_method, model_methods

__all__ = ["LiveOptions", "LiveRun", "run_live"]

logger = logging.getLogger(__name__)

LIVE_FRAMES = ("frame", "time_s", "skipped", "model_id", "utc", "file")
NAV_COLUMNS = ("x", "y", "range_m", "heading_deg", "lat", "lon")
STATUS_STATES = ("connected", "waiting", "ended")


@dataclass
class _Queued:
    seq: int
    frame: int
    time_s: float
    item: LiveFrame


class LiveRun:
    """One live run into ``out``: :meth:`start`, then :meth:`wait` (or :meth:`stop`), then
    :meth:`finish`. ``publish(kind, payload)`` (optional) hears of every row, anomaly and state
    change, for the dashboard; it must not block."""

    def __init__(self, source: str, out: str | Path, *, config: AnalysisConfig = AnalysisConfig(),
                 options: LiveOptions | None = None, publish=None):
        from icemap.pipeline.resume import check_out

        self.spec = str(source)
        self.out = Path(out)
        self.config = config
        self.opts = options or LiveOptions()
        self.publish = publish or (lambda kind, payload: None)
        self.status = Status()
        self.methods = tuple(config.pipeline.methods)
        with_model = model_methods(self.methods)  # scored once a model is fitted
        self.uses_model = bool(with_model)
        self.paper_config = (config.with_values(pipeline__methods=tuple(
            m for m in self.methods if m not in with_model)) if self.uses_model else config)
        if self.opts.workers < 1:
            raise InputError(f"`workers` must be >= 1, got {self.opts.workers}")
        check_out(self.out, resume=False, overwrite=self.opts.overwrite)
        self.source = open_live_source(self.spec, replay=self.opts.replay,
                                       on_frame=self._arrive, on_state=self._state,
                                       stall_s=self.opts.stall_s,
                                       record=self.out / RECORDING_FILE
                                       if self.opts.record else None)
        self.recording: dict[str, Any] | None = None   # what was kept of a network stream
        self.nav_follower = None
        self._desc_cache: dict[str, Any] | None = None
        self._cond = threading.Condition()
        self._queue: deque[_Queued] = deque()
        self._seq = 0
        self._first: LiveFrame | None = None
        self.video_start: datetime | None = None
        self._done: dict[int, tuple[dict, list]] = {}
        self._next_write = 0
        self._write_lock = threading.Lock()
        self._stopping = threading.Event()
        self._source_ended = threading.Event()
        self._last_arrival = time.monotonic()
        self._threads: list[threading.Thread] = []
        self.models = LiveModel(config, self.opts, self.out, self.status, self.publish)
        self.gaps: list[dict[str, Any]] = []
        self._gap_start: datetime | None = None
        self.frames_table = self.det_table = None
        self.t0 = time.perf_counter()
        self.stop_reason = ""
        self.tiles = Tiles()   # recent crops of the shown method, for the dashboard's tiles

    # ------------------------------------------------------------------ lifecycle
    def start(self) -> LiveRun:
        import cv2

        from icemap.pipeline.chunks import warm_up
        from icemap.pipeline.resume import prepare_out

        if self.opts.mask is not None and not Path(self.opts.mask).is_file():
            raise InputError(f"mask {self.opts.mask} does not exist: give a PNG, white = "
                             f"analysed")
        prepare_out(self.out, resume=False, overwrite=self.opts.overwrite)
        if self.opts.nav is not None:
            from icemap.live.nav import NavFollower

            self.nav_follower = NavFollower(self.opts.nav, self.out, params=self.config.nav,
                                            nav_offset_s=self.opts.nav_offset_s)
        cv2.setNumThreads(1)  # one analysis thread per core instead
        # no tune_allocator(): with threads, frames freed in another thread than the one that
        # allocated them, its 1 GB trim threshold let the resident memory grow by 20 MB a
        # second at 1080p (benchmarks/live.py); without it, it stays flat
        warm_up()
        if self.opts.model is not None and self.uses_model:
            self.models.use_given(Path(self.opts.model))
        self._last_arrival = self.status.started = time.monotonic()  # the clocks start now
        self.source.start()
        if self.nav_follower is not None:
            self.nav_follower.start()
        for n in range(max(1, self.opts.workers)):
            t = threading.Thread(target=self._work, name=f"icemap-live-analysis-{n}",
                                 daemon=True)
            t.start()
            self._threads.append(t)
        t = threading.Thread(target=self._housekeeping, name="icemap-live-checkpoint",
                             daemon=True)
        t.start()
        self._threads.append(t)
        return self

    def wait(self) -> str:
        """Block until the run should end (the source ended, ``duration_s``, ``idle_timeout_s``,
        or :meth:`stop`); return why. Ctrl-C raises KeyboardInterrupt here."""
        opts = self.opts
        while not self._stopping.is_set():
            now = time.monotonic()
            if self._source_ended.is_set():
                self.stop_reason = "the source ended"
                break
            if opts.duration_s is not None and now - self.status.started >= opts.duration_s:
                self.stop_reason = f"--duration {opts.duration_s:g} s reached"
                break
            if (opts.idle_timeout_s is not None
                    and now - self._last_arrival >= opts.idle_timeout_s):
                self.stop_reason = f"no frame for {opts.idle_timeout_s:g} s (--idle-timeout)"
                break
            self._stopping.wait(0.1)
        return self.stop_reason or "stopped"

    def stop(self, reason: str = "stopped") -> None:
        self.stop_reason = self.stop_reason or reason
        self._stopping.set()

    def finish(self, *, report: bool = False) -> dict[str, Any]:
        """Stop reading, let the analysis threads end their frames (the queued ones are
        skipped), write the last rows and finish the run as ``analyze`` does. Returns the
        ``run.json`` content; ``report``: also build the report."""
        self._stopping.set()
        self.source.stop()
        with self._cond:
            while self._queue:
                self._skip(self._queue.popleft())
            self._cond.notify_all()
        for t in self._threads:
            t.join(timeout=60)
        self.models.join()  # the model it fits is the run's, in run.json
        self.source.join(timeout=10)
        self._close_recording()
        if self.nav_follower is not None:
            self.nav_follower.stop()
        self._flush_done(final=True)
        if self.frames_table is None:
            if self.source.error is not None:
                raise self.source.error
            raise InputError(f"no frame arrived from {self.spec} ({self.status.source_text}): "
                             f"check that the vehicle is sending and the address is right")
        self.frames_table.close()
        self.det_table.close()
        self._set_state("ended", self.stop_reason or "finished")
        info = self._finish_run(final=True)
        if report:
            from icemap.report import build_report

            build_report(self.out)
        self.publish("finished", {"run_id": info.get("run_id")})
        return info

    # ------------------------------------------------------------------ the source
    def _close_recording(self) -> None:
        recorder = self.source.recorder
        if recorder is None:
            return
        if self.source.is_alive():   # still blocked in a read: the file stays as written
            self.recording = {"path": RECORDING_FILE if recorder.path.exists() else None,
                              "frames": recorder.frames,
                              "stopped": "the source did not stop in time to finish it"}
        else:
            self.recording = recorder.close()
        if self.recording["path"] is not None:
            logger.info("the stream is kept in %s (%d frames)", self.out / RECORDING_FILE,
                        self.recording["frames"])

    def _state(self, state: str, text: str) -> None:
        now = datetime.now().astimezone()
        if state == "waiting" and self.status.source_state == "connected":
            self._gap_start = now
        if state == "connected" and self._gap_start is not None:
            self.gaps.append(dict(start_utc=self._gap_start.isoformat(timespec="milliseconds"),
                                  end_utc=now.isoformat(timespec="milliseconds"),
                                  seconds=round((now - self._gap_start).total_seconds(), 3),
                                  after_frame=self._seq - 1))
            self._gap_start = None
        if state == "ended":  # a replayed file's end, or a source that could not go on
            self._source_ended.set()
        self._set_state(state, text)

    def _set_state(self, state: str, text: str) -> None:
        with self.status.lock:
            changed = state != self.status.source_state
            self.status.source_state, self.status.source_text = state, text
        if changed:
            logger.warning("%s", text) if state == "waiting" else logger.info("%s", text)
            self.publish("state", {"source_state": state, "text": text})

    def _arrive(self, item: LiveFrame) -> None:
        if self._stopping.is_set():
            return
        self._last_arrival = item.arrived
        if self._first is None:
            self._first = item
            # a replayed file that says when it was recorded keeps its own clock
            self.video_start = self.source.start_time or item.utc
            if self.nav_follower is not None:
                self.nav_follower.video_start = self.video_start
            self._open_tables(item)
        time_s = (item.stream_s if item.stream_s is not None
                  else item.arrived - self._first.arrived)
        with self._cond:
            seq = self._seq
            self._seq += 1
            frame = item.index if item.index is not None else seq
            self._queue.append(_Queued(seq, frame, float(time_s), item))
            self._cond.notify()
        with self.status.lock:
            self.status.received += 1
        if self.uses_model and self.opts.model is None:
            self.models.sample(item, float(time_s))

    # ------------------------------------------------------------------ analysis
    def _work(self) -> None:
        while True:
            with self._cond:
                while not self._queue and not self._stopping.is_set():
                    self._cond.wait(0.2)
                if not self._queue:
                    return
                now = time.monotonic()
                while len(self._queue) > 1 and now - self._queue[0].item.arrived > \
                        self.opts.max_wait_s:
                    self._skip(self._queue.popleft())
                job = self._queue.popleft()
            self._analyse(job)

    def _skip(self, job: _Queued) -> None:
        row = self._row(job, skipped=True)
        self._resolve(job, row, [])
        with self.status.lock:
            self.status.skipped += 1

    def _row(self, job: _Queued, *, skipped: bool) -> dict[str, Any]:
        utc = self.video_start + timedelta(seconds=job.time_s)
        return dict(frame=job.frame, time_s=job.time_s, skipped=skipped, model_id=None,
                    utc=utc.isoformat(timespec="milliseconds"), file=job.item.name,
                    _arrived=job.item.arrived)

    def _analyse(self, job: _Queued) -> None:
        from icemap.core.frame import analyze_frame
        from icemap.pipeline.background import frame_mask
        from icemap.pipeline.chunks import box_colours

        model, model_id = self.models.model, self.models.model_id
        image = job.item.pixels()
        if self.models.user_mask is None and self.opts.mask is not None:
            from icemap.io.masks import load_mask

            self.models.user_mask = load_mask(self.opts.mask, image.shape[:2])
        mask = frame_mask(model, self.models.user_mask, self.config.pipeline.auto_mask)
        if model is not None:
            result = analyze_frame(image, mask=mask, config=self.config, model=model)
        else:
            result = analyze_frame(image, mask=mask, config=self.paper_config)
        row = self._row(job, skipped=False)
        row.update(result.as_record())
        row["model_id"] = model_id
        dets = []
        records = result.detection_records()
        for rec, lab in zip(records, box_colours(image, records)):
            dets.append(dict(frame=job.frame, time_s=job.time_s, **rec, **lab))
        self.tiles.keep(job.frame, image, dets, self.shown_method())
        shown = self.shown_method()
        self.publish("frame", dict(frame=job.frame, time_s=job.time_s, image=image,
                                   method=shown,
                                   boxes=[(d["x0"], d["y0"], d["x1"], d["y1"], d["score"])
                                          for d in dets if d["method"] == shown]))
        self._resolve(job, row, dets, analysed=True)

    def _resolve(self, job: _Queued, row: dict, dets: list, analysed: bool = False) -> None:
        with self._write_lock:
            self._done[job.seq] = (row, dets, job)
            self._flush_done()
        if analysed:
            with self.status.lock:
                self.status.analysed += 1

    def _flush_done(self, final: bool = False) -> None:
        """Write the rows of every frame whose predecessors are all written (call with the
        write lock held, or at the end)."""
        rows, dets = [], []
        while self._next_write in self._done:
            row, det, job = self._done.pop(self._next_write)
            self._next_write += 1
            self._add_position(row)
            rows.append(row)
            dets.extend(det)
        if not rows:
            return
        self.det_table.append(dets)
        self.frames_table.append(rows)
        done = time.monotonic()
        with self.status.lock:
            for row in rows:
                if not row["skipped"]:
                    self.status.latencies.append(done - row["_arrived"])
        for row in rows:
            self.publish("row", row)

    def _add_position(self, row: dict) -> None:
        nav = None if self.nav_follower is None else self.nav_follower.nav
        if nav is not None:
            pose = nav.at([row["time_s"]]).iloc[0]
            for c in NAV_COLUMNS:
                if c in pose:
                    row[c] = float(pose[c])

    def shown_method(self) -> str:
        """The method whose anomalies the dashboard shows: the run's primary, or, while
        ``adaptive`` waits for its model, the first other method that runs."""
        lead = self.config.pipeline.lead
        if get_method(lead).run_model and self.models.model is None:
            return next((m for m in self.methods if not get_method(m).run_model), lead)
        return lead

    # ------------------------------------------------------------------ tables
    def _open_tables(self, first: LiveFrame) -> None:
        from icemap.schema import chunk_columns, output_columns, table_columns

        names = [c.name for c in table_columns("frames", self.methods)]
        have = set(LIVE_FRAMES) | set(chunk_columns("frames", self.methods))
        have |= {c.name for m in self.methods for c in _method_frame_columns(m)}
        have |= {n for n in names if n.startswith("n_") and n.endswith("_anomalies")}
        if self.nav_follower is not None:
            have |= set(NAV_COLUMNS)
        if first.name is None:
            have.discard("file")
        if not self.uses_model:
            have.discard("model_id")
        columns = output_columns("frames", have, self.methods)
        self.frames_table = AppendTable(self.out / "frames.csv", columns)
        self.det_table = AppendTable(self.out / "detections.csv",
                                     chunk_columns("detections", self.methods))

    def _read_tables(self):
        """What is on disk so far: the analysed frames, their detections, the skipped rows."""
        from icemap.schema import table_columns, text_columns

        ints = [c.name for t in ("frames", "detections") for c in table_columns(t, self.methods)
                if c.type == "int"]
        text = list(text_columns()) + ["model_id"]
        with self._write_lock:
            sizes = self.frames_table.size, self.det_table.size
        frames = read_table(self.out / "frames.csv", size=sizes[0], ints=ints, text=text)
        det = read_table(self.out / "detections.csv", size=sizes[1], ints=ints, text=text)
        # the order of merged chunks (pipeline.outputs.merge_chunks)
        det = det.sort_values(["frame", "method", "x0", "y0"], kind="stable").reset_index(
            drop=True)
        scored = frames[~frames["skipped"]].reset_index(drop=True)
        for c in ints:
            if c in scored and scored[c].notna().all():
                scored[c] = scored[c].astype("int64")
        unscored = frames[frames["skipped"]].reset_index(drop=True)
        drop = [c for c in ("utc", *NAV_COLUMNS) if c in frames]
        return scored.drop(columns=drop), det, unscored[["frame", "time_s", "skipped"]
                                                        + (["file"] if "file" in frames else [])]

    # ------------------------------------------------------------------ checkpoints
    def _housekeeping(self) -> None:
        last_sync = last_check = time.monotonic()
        while not self._stopping.wait(0.1):
            now = time.monotonic()
            if now - last_sync >= self.opts.sync_s and self.frames_table is not None:
                with self._write_lock:
                    self.frames_table.sync()
                    self.det_table.sync()
                last_sync = now
            if self.uses_model and self.opts.model is None:
                self.models.maybe_fit(None if self._first is None else self._first.arrived)
            if now - last_check >= self.opts.checkpoint_s and self.frames_table is not None:
                try:
                    cost = time.monotonic()
                    self._finish_run(final=False)
                    cost = time.monotonic() - cost
                except Exception:  # a checkpoint is a courtesy; the run goes on
                    logger.exception("live checkpoint failed")
                    cost = 1.0
                last_check = time.monotonic() + max(0.0, 4 * cost - self.opts.checkpoint_s)

    def _plan(self, frames_n: int):
        """The run described as a :class:`~icemap.pipeline.plan.MissionPlan`, so that the
        finishing code of ``analyze`` writes its tables and run.json."""
        from icemap.pipeline.options import AnalyzeOptions
        from icemap.pipeline.plan import MissionPlan
        from icemap.pipeline.resume import fingerprint

        width, height = self.source.size or (0, 0)
        desc = self._source_desc(frames_n, width, height)
        received = max(self.status.received, 1)
        step = max(1, int(round(received / max(self.status.analysed, 1))))
        opts = AnalyzeOptions(nav=None, nav_offset_s=self.opts.nav_offset_s, mask=self.opts.mask,
                              stride=step, workers=self.opts.workers, engine="live",
                              command=self.opts.command)
        nav = None
        if self.nav_follower is not None:
            nav = self.nav_follower.nav
        fp = fingerprint(desc, self.config, stride=1, start=0, stop=received, mask_digest=None)
        src = _SourceInfo(width=width, height=height, fps=self._fps(), kind=desc["kind"],
                          files=None, start_time_from=self._utc_from())
        return MissionPlan(source_path=Path(self.spec), out=self.out, config=self.config,
                           opts=opts, source=src, source_desc=desc, source_options={}, nav=nav,
                           video_start=self.video_start, start=0, stop=received,
                           selected=received, fingerprint=fp, model=self.models.run_model)

    def _utc_from(self) -> str:
        return "file" if self.source.start_time is not None else "arrival"

    def _fps(self) -> float | None:
        if self.source.fps:
            return float(self.source.fps)
        s = self.status
        span = time.monotonic() - (self._first.arrived if self._first else time.monotonic())
        return round(s.received / span, 3) if span > 0 and s.received > 1 else None

    def _source_desc(self, frames_n: int, width: int, height: int) -> dict[str, Any]:
        kind = {"replay": "video", "folder": "images"}.get(self.source.kind, "stream")
        desc = {"path": self.spec, "kind": kind, "size_bytes": None, "sha256": None,
                "width": width, "height": height, "fps": self._fps(),
                "frame_count": self.status.received, "creation_time": None,
                "start_time": None if self.video_start is None else self.video_start.isoformat(),
                "start_time_from": self._utc_from(), "live": self.source.kind}
        kept = self.recording
        recorder = self.source.recorder
        if kept is None and recorder is not None and recorder.frames:  # a checkpoint: so far
            kept = {"path": RECORDING_FILE, "frames": recorder.frames}
        if kept is not None and kept["path"] and kept["frames"]:
            # the frames as they were analysed, for the report (relative to OUT)
            desc["recording"] = kept["path"]
            desc["recording_frames"] = kept["frames"]
        if self.source.kind == "replay":
            if self._desc_cache is None:
                from icemap.io.sources import open_source

                with open_source(self.spec) as src:
                    self._desc_cache = src.describe(hash=False)
            desc.update({k: self._desc_cache[k]
                         for k in ("size_bytes", "frame_count", "creation_time")})
        return desc

    def _finish_run(self, *, final: bool) -> dict[str, Any]:
        """A checkpoint (the live anomaly list, frames of interest, run.json) or, ``final``,
        the run's outputs as ``analyze`` writes them."""
        from icemap.pipeline.outputs import in_schema, run_info, write_csv, write_run_info
        from icemap.pipeline.run import finish_tables, link_and_rank

        with self._write_lock:
            self.frames_table.sync()
            self.det_table.sync()
        frames, det, unscored = self._read_tables()
        if frames.empty:
            if final:
                raise InputError(f"no frame of {self.spec} was analysed "
                                 f"({len(unscored)} skipped): give the analysis more time")
            return {}
        plan = self._plan(len(frames))
        if final and self.nav_follower is not None:
            plan.nav = self.nav_follower.final()
        analysis_s = time.perf_counter() - self.t0
        if final:
            info = finish_tables(plan, frames, det, [], t0=self.t0, t_analysis=analysis_s,
                                 unscored=unscored)
        else:
            tables = in_schema(link_and_rank(plan, frames, det), self.methods)
            write_csv(tables.anomalies, self.out / "anomalies.csv")
            write_csv(tables.foi, self.out / "frames_of_interest.csv")
            info = run_info(plan, tables, [], wall_s=time.perf_counter() - self.t0,
                            analysis_s=analysis_s)
            self.tiles.publish(tables.anomalies, self.shown_method(), self.status, self.publish)
        info["live"] = self._live_info(final)
        write_run_info(self.out, info)
        return info

    def _live_info(self, final: bool) -> dict[str, Any]:
        snap = self.status.snapshot()
        return {"state": "finished" if final else "running", "source": self.spec,
                "source_kind": self.source.kind, "stop_reason": self.stop_reason or None,
                "frames_received": snap["frames_received"],
                "frames_analysed": snap["frames_analysed"],
                "frames_skipped": snap["frames_skipped"],
                "latency_p50_s": snap["latency_p50_s"], "latency_p95_s": snap["latency_p95_s"],
                "max_wait_s": self.opts.max_wait_s, "gaps": list(self.gaps),
                "recording": self.recording,
                "models": self.models.count,
                "time_from": "arrival" if self.source.kind != "replay" else "the file's frames",
                "utc_from": "the file's start" if self.source.start_time is not None
                else "the topside clock at the first frame"}


@dataclass(frozen=True)
class _SourceInfo:
    width: int
    height: int
    fps: float | None
    kind: str
    files: Any
    start_time_from: str


def _method_frame_columns(method: str):
    from icemap.methods import get_method

    return get_method(method).frame_columns


def run_live(source: str, out: str | Path, *, config: AnalysisConfig = AnalysisConfig(),
             options: LiveOptions | None = None, publish=None, report: bool = False
             ) -> dict[str, Any]:
    """Analyse the live ``source`` into ``out`` until it ends (or ``options.duration_s``,
    ``options.idle_timeout_s``, Ctrl-C, SIGTERM), then finish the run as ``icemap analyze``
    does. Returns the ``run.json`` content.

    Parameters
    ----------
    source : str
        ``udp://HOST:PORT`` (MPEG-TS), ``rtsp://...`` (over TCP), ``srt://``, ``tcp://``,
        ``http://``, an ``.sdp`` file (RTP), a V4L2 device (``/dev/video0``), a folder that
        images are written into, or a video file with ``options.replay``.
    out : path
        The output folder (empty, or ``options.overwrite``).
    publish : callable, optional
        ``publish(kind, payload)`` for every row, anomaly and state change (the dashboard's
        :class:`~icemap.live.dashboard.Hub`).
    """
    import signal

    run = LiveRun(source, out, config=config, options=options, publish=publish)

    def on_term(signum, frame):
        run.stop("SIGTERM")

    main = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGTERM, on_term) if main else None
    try:
        run.start()
        try:
            run.wait()
        except KeyboardInterrupt:
            run.stop("Ctrl-C")
        return run.finish(report=report)
    finally:
        if main:
            signal.signal(signal.SIGTERM, previous)

