"""``icemap live`` on a simulated mission streamed as MPEG-TS over UDP on the loopback at
real-time pace: latency from a frame's decode to its row, the share of frames analysed, and the
live process' memory over time. Prints one table (docs/performance.md keeps it).

    python benchmarks/live.py [--sizes 1280x720,1920x1080] [--fps 25] [--seconds 120]

For each size the simulator renders a mission of ``--mission-seconds`` (kept in
``bench-live/`` and reused), and this script sends its H.264 packets, remuxed into MPEG-TS
without re-encoding (as a topside encoder would send them; the sender costs next to no CPU),
to ``udp://127.0.0.1:PORT`` at the video's own pace, looping it with continuing timestamps for
``--seconds``. ``icemap live`` runs as its own process with the default methods (the paper's
three and ``adaptive``) and every core; its ``run.json`` gives the counters and the latency
percentiles over the whole run, ``psutil`` its resident memory every few seconds and its CPU
time (``cores used``: its CPU seconds over the stream's seconds; ``CPU ms / analysed frame``
includes decoding every received frame, so the frames/s the cores could analyse alone is about
``cores x 1000 / that``). Run it on a quiet machine: the analysis shares the cores with
whatever else runs (the load average is printed with the table), and the share analysed
falls with their load.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import socket
import subprocess
import sys
import time

from pathlib import Path

import av
import psutil

HERE = Path(__file__).resolve().parent
ICEMAP = str(Path(sys.executable).with_name("icemap"))


def simulate(root: Path, size: str, fps: float, seconds: float) -> Path:
    folder = root / f"mission-{size}-{fps:g}fps-{seconds:g}s"
    video = folder / "mission.mp4"
    if not video.exists():
        subprocess.run([ICEMAP, "simulate", str(folder), "--frames", str(int(seconds * fps)),
                        "--size", size, "--fps", str(fps), "--seed", "3", "--overwrite", "-q"],
                       check=True)
    return video


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def send(video: Path, port: int, seconds: float) -> int:
    """Remux ``video``'s packets to MPEG-TS over UDP at their own pace, looped for ``seconds``;
    returns the frames sent."""
    with av.open(str(video)) as src:
        stream = src.streams.video[0]
        tb = stream.time_base
        packets = [(bytes(p), p.pts, p.dts, p.is_keyframe) for p in src.demux(stream)
                   if p.size]
        rate = stream.average_rate
        dst = av.open(f"udp://127.0.0.1:{port}?pkt_size=1316", "w", format="mpegts")
        out = dst.add_stream_from_template(stream)
    span = int(round(len(packets) / rate / tb))          # one loop, in time_base units
    first = min(dts for _, _, dts, _ in packets)
    sent, loop, t0 = 0, 0, time.monotonic()
    while True:
        for data, pts, dts, key in packets:
            at = float((dts - first + loop * span) * tb)
            if at >= seconds:
                dst.close()
                return sent
            wait = t0 + at - time.monotonic()
            if wait > 0:
                time.sleep(wait)
            p = av.Packet(data)
            p.pts, p.dts = pts + loop * span, dts + loop * span
            p.time_base, p.stream, p.is_keyframe = tb, out, key
            dst.mux(p)
            sent += 1
        loop += 1


def run_one(video: Path, out: Path, seconds: float, extra: list[str]) -> dict:
    port = free_port()
    shutil.rmtree(out, ignore_errors=True)
    proc = subprocess.Popen([ICEMAP, "live", f"udp://127.0.0.1:{port}", "-o", str(out),
                             "--no-report", "-q", "--idle-timeout", "5", *extra],
                            stdin=subprocess.DEVNULL)
    me = psutil.Process(proc.pid)
    time.sleep(4.0)                       # its start-up (kernels loaded) before the stream
    rss: list[tuple[float, float]] = []
    import threading

    done = threading.Event()

    cpu = [0.0, 0.0]   # the live process' CPU seconds at the stream's start and at its end

    def sample():
        t0 = time.monotonic()
        c = me.cpu_times()
        cpu[0] = c.user + c.system
        while not done.wait(5.0):
            try:
                rss.append((time.monotonic() - t0, me.memory_info().rss / 2**20))
                c = me.cpu_times()
                cpu[1] = c.user + c.system
            except psutil.NoSuchProcess:
                return

    sampler = threading.Thread(target=sample, daemon=True)
    sampler.start()
    sent = send(video, port, seconds)
    proc.wait(timeout=600)
    done.set()
    info = json.loads((out / "run.json").read_text())
    live = info["live"]
    later = [m for t, m in rss if t >= 30] or [m for _, m in rss]
    cpu_s = cpu[1] - cpu[0]
    return dict(sent=sent, received=live["frames_received"], analysed=live["frames_analysed"],
                skipped=live["frames_skipped"], p50=live["latency_p50_s"],
                p95=live["latency_p95_s"], cores=cpu_s / seconds,
                cpu_ms=1000 * cpu_s / max(live["frames_analysed"], 1), rss_30s=later[0] if later else None,
                rss_end=[m for _, m in rss if m > 0][-1] if rss else None, rss_max=max(m for _, m in rss) if rss
                else None, rss=rss, gaps=len(live["gaps"]))


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="1280x720,1920x1080")
    ap.add_argument("--fps", type=float, default=25.0)
    ap.add_argument("--seconds", type=float, default=120.0, help="stream length, s")
    ap.add_argument("--mission-seconds", type=float, default=20.0,
                    help="length of the rendered mission that is looped, s")
    ap.add_argument("--root", type=Path, default=Path("bench-live"))
    ap.add_argument("--rss-trace", action="store_true", help="print the RSS samples too")
    args = ap.parse_args(argv)
    args.root.mkdir(exist_ok=True)
    rows = []
    for size in args.sizes.split(","):
        video = simulate(args.root, size, args.fps, args.mission_seconds)
        load = os.getloadavg()[0]
        r = run_one(video, args.root / f"out-{size}", args.seconds, [])
        r.update(size=size, load=load)
        rows.append(r)
        if args.rss_trace:
            print(size, "RSS MiB every 5 s:", " ".join(f"{m:.0f}" for _, m in r["rss"]))
    print(f"\nicemap live, MPEG-TS over UDP loopback, {args.fps:g} frames/s, "
          f"{args.seconds:g} s streams, {os.cpu_count()} cores, default methods")
    print("| size | sent | received | analysed | share analysed | latency p50 s | p95 s "
          "| cores used | CPU ms / analysed frame | RSS MiB at 30 s / end / max "
          "| load before |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        share = 100 * r["analysed"] / max(r["received"], 1)
        print(f"| {r['size']} | {r['sent']} | {r['received']} | {r['analysed']} | "
              f"{share:.1f} % | {r['p50']} | {r['p95']} | {r['cores']:.2f} | "
              f"{r['cpu_ms']:.0f} | {r['rss_30s']:.0f} / "
              f"{r['rss_end']:.0f} / {r['rss_max']:.0f} | {r['load']:.1f} |")


if __name__ == "__main__":
    main()


