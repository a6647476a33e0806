"""Batch mode of ``icemap analyze``: several inputs or a manifest, one sub-folder each, resume
per sub-folder, and one-line errors for a bad manifest."""

from __future__ import annotations

import json
import signal

import pandas as pd
import pytest

from icemap.pipeline.batch import output_names
from icemap.pipeline.run import OUTPUT_FILES
from helpers import assert_same_tables, one_line_error, run, run_until_chunks


@pytest.fixture(scope="module")
def config(tmp_path_factory):
    path = tmp_path_factory.mktemp("batch-config") / "chunks.toml"
    path.write_text("[pipeline]\nchunk_frames = 10\n")
    return path


@pytest.fixture(scope="module")
def dives(mission, tmp_path_factory):
    """The mission's video twice, in two folders (same stem), and a single-run reference."""
    root = tmp_path_factory.mktemp("dives")
    (root / "b").mkdir()
    copy = root / "b" / "dive.mp4"
    copy.write_bytes(mission["video"].read_bytes())
    return dict(first=mission["video"], second=copy, root=root)


@pytest.fixture(scope="module")
def reference(mission, config, tmp_path_factory):
    out = tmp_path_factory.mktemp("batch-reference") / "single"
    result = run([mission["video"], "--mask", mission["mask"], "-o", out, "--config", config,
                  "--workers", 1, "-q", "--no-report"])
    assert result.exit_code == 0, result.output
    return out


def test_output_names_are_stems_made_unique():
    assert output_names(["x/dive.mp4", "y/dive.mp4", "dive-2.mov", "stills/", "DIVE.MP4"]) == \
        ["dive", "dive-2", "dive-2-2", "stills", "DIVE-3"]


@pytest.mark.slow
def test_batch_writes_one_complete_output_per_input(mission, dives, config, reference,
                                                    tmp_path):
    out = tmp_path / "season"
    result = run([dives["first"], dives["second"], mission["images"], "--mask", mission["mask"],
                  "--fps", 2, "-o", out, "--config", config, "--workers", 1, "--no-report"])
    assert result.exit_code == 0, result.output
    assert sorted(p.name for p in out.iterdir()) == ["dive", "dive-2", "stills"]
    for name in ("dive", "dive-2", "stills"):
        for file in OUTPUT_FILES:
            assert (out / name / file).exists(), (name, file)
    assert_same_tables(reference, out / "dive")
    assert_same_tables(reference, out / "dive-2")
    stills = pd.read_csv(out / "stills" / "frames.csv")
    assert len(stills) == 12 and stills["time_s"].iloc[3] == pytest.approx(1.5)
    info = json.loads((out / "dive-2" / "run.json").read_text())
    assert info["inputs"]["source"]["path"] == str(dives["second"])
    assert result.output.count("results in") == 3  # one summary line per input


@pytest.mark.slow
def test_manifest_gives_each_input_its_own_nav_and_mask(mission, dives, config, tmp_path):
    folder = tmp_path / "m"
    folder.mkdir()
    (folder / "nav1.csv").write_bytes(mission["nav"].read_bytes())
    (folder / "own.png").write_bytes(mission["mask"].read_bytes())
    manifest = folder / "dives.csv"
    manifest.write_text("input,nav,mask,nav_offset\n"
                        f"{dives['first']},nav1.csv,,0.5\n"
                        f"{dives['second']},,own.png,\n")
    out = tmp_path / "out"
    result = run(["--manifest", manifest, "--mask", mission["mask"], "-o", out,
                  "--config", config, "--workers", 1, "-q", "--no-report"])
    assert result.exit_code == 0, result.output
    one = json.loads((out / "dive" / "run.json").read_text())
    two = json.loads((out / "dive-2" / "run.json").read_text())
    assert one["inputs"]["nav"] and one["time"]["nav_offset_s"] == 0.5
    assert one["inputs"]["mask"]["path"] == str(mission["mask"])  # empty cell: --mask
    assert "nav" not in two["inputs"] and two["inputs"]["mask"]["path"] == str(folder / "own.png")
    assert "x" in pd.read_csv(out / "dive" / "frames.csv")
    assert "x" not in pd.read_csv(out / "dive-2" / "frames.csv")


@pytest.mark.slow
def test_batch_resume_is_per_sub_folder(dives, config, reference, mission, tmp_path):
    out = tmp_path / "out"
    base = [dives["first"], dives["second"], "--mask", mission["mask"], "-o", out,
            "--config", config, "--workers", 1, "-q", "--no-report"]
    # Ctrl-C once the second input's first chunk is saved
    status, stderr = run_until_chunks(base, out, sig=signal.SIGINT, chunks=6)
    assert status == 130, stderr
    saved = len(list(out.glob("*/.icemap/chunks/*.done.json")))
    assert 6 <= saved < 10
    assert f"{saved} of 10 chunks" in stderr and "--resume" in stderr
    one_line_error(run(base), "dive", "not empty", "--resume")
    resumed = run([*base, "--resume"])
    assert resumed.exit_code == 0, resumed.output
    assert_same_tables(reference, out / "dive")
    assert_same_tables(reference, out / "dive-2")


def test_bad_manifests_are_one_line_errors(mission, tmp_path):
    out = tmp_path / "out"

    def manifest(text):
        path = tmp_path / "m.csv"
        path.write_text(text)
        return ["--manifest", path, "-o", out]

    one_line_error(run(["--manifest", tmp_path / "none.csv", "-o", out]), "does not exist")
    one_line_error(run(manifest("")), "empty")
    one_line_error(run(manifest("video,nav\nx.mp4,\n")), "unknown column 'video'", "input")
    one_line_error(run(manifest("nav,mask\n,\n")), "no 'input' column")
    one_line_error(run(manifest(f"input,nav\n{mission['video']},nowhere.csv\n")),
                   "line 2", "nav", "nowhere.csv", "does not exist")
    one_line_error(run(manifest(f"input,nav_offset\n{mission['video']},soon\n")),
                   "nav_offset 'soon' is not a number")
    one_line_error(run(manifest("input\n\n")), "lists no input")
    one_line_error(run([mission["video"], *manifest(f"input\n{mission['video']}\n")]),
                   "not both")
    one_line_error(run(["-o", out]), "no input")
    assert not out.exists()
