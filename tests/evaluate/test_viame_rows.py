import math

import pytest

from icemap.errors import InputError
from icemap.evaluate.viame import viame_rows

TEXT = ("# 1: Detection or Track-id,2: Video or Image Identifier,3: Unique Frame Identifier\n"
        "# metadata,fps: 10\n"
        "\n"
        "4,dive.mp4,12,30,40,10,20,0.9,-1,sponge,0.9\n"
        "5,img_0007.png,,1,2,3,4,1,-1,(trk-atr) x,1\n")


def test_rows_are_read_once_with_corners_ordered(tmp_path):
    path = tmp_path / "t.csv"
    path.write_text(TEXT)
    a, b = viame_rows(path)
    assert (a.lineno, a.track, a.image, a.frame) == (4, 4, "dive.mp4", 12.0)
    assert (a.x0, a.y0, a.x1, a.y1, a.label) == (10.0, 20.0, 30.0, 40.0, "sponge")
    assert b.image == "img_0007.png" and math.isnan(b.frame) and b.label == ""  # an attribute


def test_a_truth_of_tracks_needs_frames_and_nine_columns(tmp_path):
    path = tmp_path / "t.csv"
    path.write_text(TEXT)
    with pytest.raises(InputError, match=r"line 5: track id, frame and box must be numbers"):
        viame_rows(path, min_columns=9, need_frame=True)
    path.write_text("1,dive.mp4,3,1,2,3,4\n")
    assert len(viame_rows(path)) == 1
    with pytest.raises(InputError, match=r"line 1: a VIAME row has at least 9 columns \(track id, "
                                         r"video or image, frame, TL-x, TL-y, BR-x, BR-y, "
                                         r"confidence, length\), got 7$"):
        viame_rows(path, min_columns=9)
    path.write_text("# nothing\n")
    with pytest.raises(InputError, match="has no annotation rows"):
        viame_rows(path)
