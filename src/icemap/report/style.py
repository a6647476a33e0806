"""Colours and labels shared by the maps, the annotated frames and the HTML report.

One colour per anomaly method everywhere, so a green box in a frame, a green tick in the time
series and a green swatch in the report all mean the same method.
"""

from __future__ import annotations

# Paper Fig. 11 draws point-feature detections in green; the hue methods get colours that stay
# visible on blue ice and apart from green for colour-blind readers (Okabe-Ito palette).
METHOD_COLOURS = {
    "points": "#009E73",
    "hue-peaks": "#E69F00",
    "hue-threshold": "#CC79A7",
}
_EXTRA_COLOURS = ("#0072B2", "#D55E00", "#56B4E9", "#F0E442", "#000000")

METHOD_LABELS = {
    "points": "point features (III.B)",
    "hue-peaks": "hue local maxima (III.D)",
    "hue-threshold": "blue thresholding (III.D)",
}

# Keypoints on the annotated frames (Fig. 7 left): GFTT filled dots, SURF open circles.
GFTT_COLOUR = "#FFE14D"
SURF_COLOUR = "#FF4040"

TEXTURE_LABEL = "texture: point cover, % of valid image area"
NONICE_LABEL = "non-ice colour, % of valid image area"


def method_colour(method: str) -> str:
    """Hex colour of ``method``; methods added later get stable colours from a spare palette."""
    if method in METHOD_COLOURS:
        return METHOD_COLOURS[method]
    return _EXTRA_COLOURS[sum(map(ord, method)) % len(_EXTRA_COLOURS)]


def method_label(method: str) -> str:
    return METHOD_LABELS.get(method, method)


def hex_to_bgr(colour: str) -> tuple[int, int, int]:
    """``"#RRGGBB"`` -> OpenCV's (B, G, R)."""
    c = colour.lstrip("#")
    r, g, b = (int(c[i:i + 2], 16) for i in (0, 2, 4))
    return b, g, r
