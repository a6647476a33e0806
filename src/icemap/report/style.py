"""Colours and labels shared by the maps, the annotated frames and the HTML report.

One colour per anomaly method everywhere, so a green box in a frame, a green tick in the time
series and a green swatch in the report all mean the same method: the colours and labels are
those of the method registry (:mod:`icemap.methods`).
"""

from __future__ import annotations

from icemap.methods import METHODS

# Methods the registry does not know (tables of another icemap version) get stable colours
# from a spare palette.
_EXTRA_COLOURS = ("#0072B2", "#D55E00", "#56B4E9", "#F0E442", "#000000")

# Keypoints on the annotated frames (Fig. 7 left): GFTT filled dots, SURF open circles.
# Every figure of the report: its resolution and matplotlib settings.
DPI = 130
RC_PARAMS = {
    "font.size": 10,
    "axes.titlesize": 12,
    "axes.labelsize": 10,
    "figure.facecolor": "white",
    "savefig.facecolor": "white",
}

GFTT_COLOUR = "#FFE14D"
SURF_COLOUR = "#FF4040"

TEXTURE_LABEL = "texture: point cover, % of valid image area"
NONICE_LABEL = "non-ice colour, % of valid image area"


def method_colour(method: str) -> str:
    """Hex colour of ``method`` (the registry's; a spare palette's for unknown names)."""
    if method in METHODS:
        return METHODS[method].colour
    return _EXTRA_COLOURS[sum(map(ord, method)) % len(_EXTRA_COLOURS)]


def method_label(method: str) -> str:
    """Legend text of ``method`` (the registry's; the name itself for unknown names)."""
    return METHODS[method].label if method in METHODS else method


def hex_to_bgr(colour: str) -> tuple[int, int, int]:
    """``"#RRGGBB"`` -> OpenCV's (B, G, R)."""
    c = colour.lstrip("#")
    r, g, b = (int(c[i:i + 2], 16) for i in (0, 2, 4))
    return b, g, r
