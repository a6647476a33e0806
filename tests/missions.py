"""A tiny under-ice 'mission' written inside the tests: blue ice, a few platelets, a yellow
sponge drifting through the view, a static black vehicle part, and a nav log; and a clip with
burned-in overlays. The fixtures ``mission`` and ``overlaid`` are given to the test folders that
use them by their conftest (``from missions import mission``); the builders are imported by name
from here, never from a ``conftest`` (which resolves to whichever folder's was loaded first)."""

from __future__ import annotations

import av
import cv2
import numpy as np
import pandas as pd
import pytest

W, H, FPS, N = 320, 192, 10, 48


def mission_frame(i: int) -> np.ndarray:
    rng = np.random.default_rng(1000 + i)
    img = np.zeros((H, W, 3), np.uint8)
    img[:] = (200, 110, 30)
    for _ in range(30):  # platelets that move with the camera
        x = int((rng.integers(0, W) + 4 * i) % W)
        y = int(rng.integers(0, H))
        cv2.ellipse(img, (x, y), (7, 3), float(rng.integers(0, 180)), 0, 360, (240, 170, 90), -1)
    cx = 40 + 5 * i  # the sponge drifts right through the view
    cv2.circle(img, (cx, 90), 14, (20, 210, 230), -1)
    img[H - 24:, :40] = (15, 15, 15)  # a vehicle part, always at the same pixels
    return img


def write_mission(path, n=N):
    container = av.open(str(path), "w")
    stream = container.add_stream("libx264", rate=FPS)
    stream.width, stream.height, stream.pix_fmt = W, H, "yuv420p"
    stream.options = {"crf": "12", "g": "12", "bf": "2"}
    for i in range(n):
        for packet in stream.encode(av.VideoFrame.from_ndarray(mission_frame(i), format="bgr24")):
            container.mux(packet)
    for packet in stream.encode():
        container.mux(packet)
    container.close()
    return path


def write_nav(path, n=N, *, heading=0.0, geographic=False):
    t = np.arange(0, n / FPS + 1, 0.5)
    nav = pd.DataFrame({"time": t, "x": 0.2 * t, "y": 1.0 + 0.0 * t, "range_m": 2.0,
                        "heading_deg": heading})
    if geographic:
        nav["lat"] = -77.85 + 1e-6 * t
        nav["lon"] = 166.67 + 1e-6 * t
        nav = nav.drop(columns=["x", "y"])
    nav.to_csv(path, index=False)
    return path


@pytest.fixture(scope="session")
def mission(tmp_path_factory):
    root = tmp_path_factory.mktemp("mission")
    video = write_mission(root / "dive.mp4")
    nav = write_nav(root / "nav.csv")
    mask = np.full((H, W), 255, np.uint8)
    mask[H - 28:, :44] = 0
    cv2.imwrite(str(root / "mask.png"), mask)
    images = root / "stills"
    images.mkdir()
    for i in range(0, 12):
        cv2.imwrite(str(images / f"img{i}.png"), mission_frame(i))
    return dict(video=video, nav=nav, mask=root / "mask.png", images=images, root=root)


def overlaid_frame(i: int, w: int = 320, h: int = 192):
    """Textured ice sliding 6 px a frame under a burned-in label and a dark vehicle part."""
    import cv2

    rng = np.random.default_rng(7)
    field = cv2.GaussianBlur(rng.normal(0, 1, (h, 2 * w)).astype(np.float32), (0, 0), 6)
    field = np.roll(field / field.std(), -6 * i, axis=1)[:, :w]
    img = np.empty((h, w, 3), np.uint8)
    for c, (base, gain) in enumerate(((190, 30), (110, 25), (35, 12))):
        img[..., c] = np.clip(base + gain * field, 0, 255)
    cv2.putText(img, "DIVE 7", (8, 22), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (255, 255, 255), 2)
    img[h - 24:, :40] = (15, 15, 15)
    return img


@pytest.fixture(scope="module")
def overlaid(tmp_path_factory):
    """A 48-frame clip whose scene changes all the time while two overlays stay put."""
    import av

    path = tmp_path_factory.mktemp("overlaid") / "overlaid.mp4"
    with av.open(str(path), "w") as container:
        stream = container.add_stream("libx264", rate=10)
        stream.width, stream.height, stream.pix_fmt = 320, 192, "yuv420p"
        stream.options = {"crf": "12", "g": "12", "bf": "2"}
        for i in range(48):
            frame = av.VideoFrame.from_ndarray(overlaid_frame(i), format="bgr24")
            for packet in stream.encode(frame):
                container.mux(packet)
        for packet in stream.encode():
            container.mux(packet)
    return path
