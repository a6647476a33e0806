"""The run's background-model pass: which frames it samples, how it is stored and shipped."""

import json
import sys

import numpy as np
import pytest

from icemap.errors import OutputError
from icemap.pipeline.background import DECODE_PER_SAMPLE, frame_mask, sample_indices

pytestmark = pytest.mark.slow  # whole runs with a model fit


def test_the_sample_is_spread_evenly_over_the_selected_frames():
    assert sample_indices(0, 100, stride=1, n=4) == [12, 37, 62, 87]
    # the selection and the stride decide: frames 10..89, every 5th
    picks = sample_indices(10, 90, stride=5, n=4)
    assert picks == [20, 40, 60, 80] and all(p % 5 == 0 for p in picks)
    # fewer frames than asked: all of them
    assert sample_indices(3, 8, stride=2, n=10) == [4, 6]
    assert sample_indices(0, 1, stride=1, n=40) == [0]


def test_keyframes_are_the_sample_when_the_selection_has_enough():
    keyframes = np.arange(0, 1000, 50)  # a keyframe every 50 frames
    picks = sample_indices(100, 900, stride=1, n=4, keyframes=keyframes)
    assert set(picks) <= set(keyframes.tolist()) and len(picks) == 4
    assert picks == [200, 400, 600, 800]  # 16 keyframes 100..850: the 3rd, 7th, 11th, 15th
    # too few keyframes in a selection of at most DECODE_PER_SAMPLE x 40 = 640 frames: evenly
    # spread frames instead
    assert sample_indices(100, 700, stride=1, n=40, keyframes=keyframes) == \
        sample_indices(100, 700, stride=1, n=40)


def test_a_long_selection_with_few_keyframes_is_sampled_soon_after_them():
    keyframes = np.arange(0, 1000, 50)
    picks = sample_indices(100, 900, stride=1, n=40, keyframes=keyframes)
    # 800 frames, 16 groups of pictures: 640 / 16 = the first 40 frames after each keyframe
    assert len(picks) == 40 == len(set(picks))
    assert all((p - 100) % 50 < 40 for p in picks)
    assert picks[:3] == [108, 124, 150] and picks[-1] == 882  # every 16th of those 640
    # reading the picks decodes each group up to its last pick: within the budget
    last = {}
    for p in picks:
        last[p // 50] = p % 50
    assert sum(v + 1 for v in last.values()) <= DECODE_PER_SAMPLE * 40
    # keyframes every 250 over 1750 frames (a camera's default): 7 groups, 92 frames each
    picks = sample_indices(0, 1750, stride=1, n=40, keyframes=np.arange(0, 1750, 250))
    assert all(p % 250 < 92 for p in picks) and picks[0] < 92 and picks[-1] >= 1500


class _Model:
    def __init__(self, static_mask):
        self.static_mask = self.analysed = static_mask


def test_auto_mask_gives_the_static_mask_to_every_method_only_when_asked():
    static = np.ones((4, 6), bool)
    static[0, :2] = False  # a burned-in label
    user = np.ones((4, 6), np.uint8)
    user[3, 5] = 0
    model = _Model(static)
    assert frame_mask(model, user, "adaptive") is user
    assert frame_mask(model, None, "off") is None
    both = frame_mask(model, user, "all")
    assert both.sum() == 24 - 2 - 1 and not both[0, :2].any() and not both[3, 5]
    assert (frame_mask(model, None, "all") == static).all()
    assert frame_mask(_Model(None), user, "all") is user  # a single image: no static mask


# --------------------------------------------------------------------------- fit pass, stored
# A stand-in for icemap.core.adaptive with the interface's signatures: the static mask is the
# pixels that never change over the sample (a single frame: none), so the answers are known.
class FakeModel:
    optics_mask = None

    def __init__(self, shape, static_mask, n_sample):
        self.shape, self.static_mask, self.n_sample = shape, static_mask, n_sample
        self.analysed = static_mask
        self.kind_frames = np.array([n_sample])  # one scene kind

    def to_arrays(self):
        out = dict(shape=np.array(self.shape), n_sample=np.array(self.n_sample))
        if self.static_mask is not None:
            out["static_mask"] = self.static_mask
        return out

    @classmethod
    def from_arrays(cls, a):
        return cls(tuple(int(v) for v in a["shape"]),
                   a["static_mask"].astype(bool) if "static_mask" in a else None,
                   int(a["n_sample"]))

    def describe(self):
        return dict(n_sample=self.n_sample)


def fake_fit(frames, /, *, mask=None, params=None):
    stack = np.stack(frames)
    if len(frames) == 1:
        return FakeModel(stack.shape[1:3], None, 1)
    moving = (stack != stack[0]).any(axis=(0, 3))
    return FakeModel(stack.shape[1:3], moving, len(frames))


class FakeSource:
    path = "fake.mp4"

    def __init__(self, n, h=8, w=10):
        self.n, self.h, self.w, self.reads = n, h, w, []

    def keyframe_indices(self):
        return np.arange(0, self.n, 5)

    def read_frames(self, indices):
        self.reads.append(list(indices))
        for i in indices:
            frame = np.full((self.h, self.w, 3), i % 250, np.uint8)
            frame[:2, :3] = 255  # a burned-in label
            yield i, i / 10, frame


@pytest.fixture
def fake_core(monkeypatch):
    import types

    module = types.ModuleType("icemap.core.adaptive")
    module.BackgroundModel, module.fit_background = FakeModel, fake_fit
    module.FEW_FRAMES = 5
    monkeypatch.setitem(sys.modules, "icemap.core.adaptive", module)
    params = types.SimpleNamespace(sample_frames=6, static_max_share=0.5,
                                   as_dict=lambda: {"sample_frames": 6})
    return types.SimpleNamespace(adaptive=params)


def fit(out, config, source, resume=False, **kw):
    from icemap.pipeline.background import fit_run_model

    return fit_run_model(source, out, config=config, start=0, stop=source.n, stride=1,
                         source_desc={"sha256": kw.pop("sha", "abc")}, mask=None,
                         mask_digest=None, resume=resume, **kw)


def test_the_model_is_stored_its_static_mask_written_and_reused_on_resume(tmp_path, fake_core):
    import cv2

    source = FakeSource(100)
    first = fit(tmp_path, fake_core, source)
    # 6 of the 20 keyframes (one every 5 frames), spread evenly
    assert source.reads == [[5, 25, 40, 55, 75, 90]]  # keyframes 1, 5, 8, 11, 15, 18 of 0..19
    png = cv2.imread(str(tmp_path / "static_mask.png"), cv2.IMREAD_GRAYSCALE)
    assert (png[:2, :3] == 0).all() and png.sum() == 255 * (80 - 6)  # white = analysed
    assert first.masked_px == 6 and not first.reused
    info = first.describe("adaptive", ["adaptive", "points"])
    assert info["static_mask"]["applied_to"] == ["adaptive"]
    assert first.describe("all", ["adaptive", "points"])["static_mask"]["applied_to"] == \
        ["adaptive", "points"]
    model_file = tmp_path / ".icemap" / "adaptive_model.npz"
    stamp = model_file.stat().st_mtime_ns
    again = fit(tmp_path, fake_core, source, resume=True)
    assert again.reused and again.fit_s == 0 and model_file.stat().st_mtime_ns == stamp
    assert len(source.reads) == 1  # nothing read again
    assert again.sample == first.sample and again.summary == first.summary
    # another input (or other settings) in the same folder: the stored model does not fit
    with pytest.raises(OutputError, match="fitted with other settings"):
        fit(tmp_path, fake_core, source, resume=True, sha="other")
    # a fresh run refits and overwrites
    fit(tmp_path, fake_core, source, sha="other")
    assert len(source.reads) == 2


def test_a_static_mask_over_the_set_share_is_a_warning(tmp_path, fake_core, caplog):
    assert fit(tmp_path, fake_core, FakeSource(100)).warnings == ()  # 6 of 80 px: 7.5 %
    fake_core.adaptive.static_max_share = 0.05
    with caplog.at_level("WARNING", logger="icemap.pipeline.background"):
        model = fit(tmp_path, fake_core, FakeSource(100))
    assert len(model.warnings) == 1 and "7.5 % of the frame" in model.warnings[0]
    assert "--no-auto-mask" in model.warnings[0] and model.warnings[0] in caplog.text
    assert model.describe("adaptive", ["adaptive"])["warnings"] == list(model.warnings)


def test_a_single_image_gets_no_static_mask(tmp_path, fake_core):
    (tmp_path / "static_mask.png").write_bytes(b"stale")
    model = fit(tmp_path, fake_core, FakeSource(1))
    assert model.static_mask is None and model.sample == (0,)
    assert not (tmp_path / "static_mask.png").exists()
    assert model.describe("adaptive", ["adaptive"])["static_mask"] is None


def test_a_sample_too_small_to_learn_from_says_so_once_and_what_was_done(tmp_path, fake_core,
                                                                          caplog):
    with caplog.at_level("WARNING", logger="icemap.pipeline.background"):
        model = fit(tmp_path, fake_core, FakeSource(1))
    assert len(model.warnings) == 1 and "only 1 frame" in model.warnings[0]
    assert "border" in model.warnings[0] and caplog.text.count("only 1 frame") == 1
    assert model.describe("adaptive", ["adaptive"])["warnings"] == list(model.warnings)
    # 6 sampled frames of one kind are enough; 2 of 8 in kinds of their own are not
    assert fit(tmp_path, fake_core, FakeSource(100)).warnings == ()
    from icemap.pipeline.background import few_frames_warning

    assert few_frames_warning([6, 1, 1]).startswith("adaptive: 2 of the 8 sampled frames")
    assert few_frames_warning([5, 5]) is None


# --------------------------------------------------------------------------- whole runs
def analyse(source, out, config, *args, env=None):
    from helpers import run

    result = run([source, "-o", out, "--config", config, "-q", "--no-report", *args], env=env)
    assert result.exit_code == 0, result.output
    return json.loads((out / "run.json").read_text())


@pytest.fixture(scope="module")
def small_chunks(tmp_path_factory):
    path = tmp_path_factory.mktemp("background") / "c.toml"
    path.write_text('[pipeline]\nchunk_frames = 10\nmethods = ["points", "hue-peaks", '
                    '"hue-threshold"]\n')
    return path


@pytest.fixture(scope="module")
def masked_all(overlaid, small_chunks, tmp_path_factory):
    """The paper's methods with the run's static mask (--auto-mask all), one worker."""
    out = tmp_path_factory.mktemp("background") / "all"
    return out, analyse(overlaid, out, small_chunks, "--workers", 1, "--auto-mask", "all")


def test_auto_mask_all_gives_the_paper_methods_the_static_mask_as_if_it_were_theirs(
        overlaid, small_chunks, masked_all, tmp_path):
    import cv2

    from helpers import assert_same_tables, tables

    out, info = masked_all
    W, H = info["inputs"]["source"]["width"], info["inputs"]["source"]["height"]
    entry = info["adaptive_model"]
    model_file = out / ".icemap" / "adaptive_model.npz"
    assert entry["file"] == ".icemap/adaptive_model.npz" and model_file.exists()
    assert entry["model"]["n_sample"] == len(entry["sample_frames"]) == 40  # of 48 frames
    assert entry["fit_s"] > 0 and info["timings"]["model_fit_s"] == entry["fit_s"]
    # static_mask.png is the model's static mask: white = analysed, the frames' size
    png = cv2.imread(str(out / "static_mask.png"), cv2.IMREAD_UNCHANGED)
    with np.load(model_file) as arrays:
        static = arrays["static_mask"]
    assert png.shape == (H, W) and png.dtype == np.uint8 and set(np.unique(png)) <= {0, 255}
    assert ((png == 255) == static).all()
    assert (png[H - 20:, :36] == 0).mean() > 0.9  # the vehicle part (24 x 40 px)
    assert (png[10:22, 10:70] == 0).any()  # the label
    assert entry["static_mask"] == dict(
        path="static_mask.png", masked_px=int((png == 0).sum()), auto_mask="all",
        applied_to=["points", "hue-peaks", "hue-threshold"])
    # the same tables as the user giving that PNG as --mask
    as_user = tmp_path / "as-user"
    assert analyse(overlaid, as_user, small_chunks, "--workers", 1,
                   "--mask", out / "static_mask.png")["adaptive_model"] is None
    assert_same_tables(out, as_user)
    # and other tables than without it
    plain = tmp_path / "plain"
    analyse(overlaid, plain, small_chunks, "--workers", 1)
    assert not (plain / "static_mask.png").exists()
    assert not tables(plain)["frames.csv"].equals(tables(out)["frames.csv"])


def test_auto_mask_flags_contradicting_each_other_are_refused(mission, tmp_path):
    from helpers import one_line_error, run

    one_line_error(run([mission["video"], "-o", tmp_path / "x", "--auto-mask", "all",
                        "--no-auto-mask"]), "--auto-mask", "--no-auto-mask")
