"""Every tunable of icemap, with the paper's defaults, in one place.

Each algorithm has a frozen parameter dataclass; :class:`AnalysisConfig` groups them and loads
from TOML, one table per field of it (``icemap config`` prints them all; a method's section is
the ``section`` of its :data:`~icemap.methods.METHODS` entry). Every field names where its
default comes from: a paper
section/figure/equation, or "icemap" (icemap's choice, with its reason) where the paper leaves it
open ("tuned": measured for icemap's own methods).
An unknown key or an out-of-range value raises :class:`~icemap.errors.ConfigError` naming the key
and what is allowed.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

from icemap.errors import ConfigError
from icemap.fields import Section as _Section
from icemap.fields import choice as _choice
from icemap.fields import load_toml as _load_toml
from icemap.fields import num as _num
from icemap.fields import plain as _plain
from icemap.fields import replace_sections
from icemap.fields import sections_markdown as _sections_markdown
from icemap.fields import sections_toml as _sections_toml
from icemap.fields import text as _text
from icemap.fields import texts as _texts
from icemap.fields import toml_value as _toml_value
from icemap.methods import METHODS, default_methods, hue_methods, model_methods, primary_default


# --------------------------------------------------------------------------- point features
@dataclass(frozen=True)
class GFTTParams(_Section):
    """Shi-Tomasi "good features to track" (paper III.A; the paper gives no values: icemap's)."""

    section = "gftt"
    max_corners: int = _num(3000, 1, 1_000_000, integer=True,
                            source="icemap: frazil must reach ~95 % cover (Table I)",
                            doc="most corners kept per frame (high: frazil reaches ~95 % cover)")
    quality_level: float = _num(0.01, 0.0, 1.0, lo_open=True,
                                source="icemap: OpenCV's documented example",
                                doc="minimum corner quality relative to the best corner")
    min_distance: float = _num(10.0, 0.0, 1000.0,
                               source="icemap: a third of the 30 px anomaly box (III.B)",
                               doc="minimum distance between corners, px")
    block_size: int = _num(3, 1, 31, integer=True, source="icemap: OpenCV's default",
                           doc="neighbourhood for the corner covariance, px")


@dataclass(frozen=True)
class SURFParams(_Section):
    """Fast-Hessian (SURF detector), laid out as OpenCV's ``SURF_create``: pip's OpenCV has no
    SURF, and the paper uses only the keypoints' locations."""

    section = "surf"
    hessian_threshold: float = _num(
        400.0, 0.0, None, source="icemap: calibrated on the simulator to the paper's counts "
                                 "(docs/algorithms.md)",
        doc="minimum det(H) response, same meaning as OpenCV's hessianThreshold")
    n_octaves: int = _num(4, 1, 6, integer=True, source="OpenCV SURF_create default",
                          doc="octaves of filter sizes (9 + 6 l) << octave")
    n_octave_layers: int = _num(3, 1, 6, integer=True, source="OpenCV SURF_create default",
                                doc="layers per octave searched for maxima (+2 computed)")
    backend: str = _choice("icemap", ("icemap", "opencv"),
                           source="icemap: works with every OpenCV build",
                           doc="icemap's own detector, or cv2.xfeatures2d where a build has it")


# --------------------------------------------------------------------------- texture
@dataclass(frozen=True)
class TextureParams(_Section):
    """Point-cover texture estimate (paper III.A, Fig. 1)."""

    section = "texture"
    radius_px: int = _num(20, 1, 1000, integer=True, source="paper III.A",
                          doc="radius of the coverage disk around each keypoint, px")
    combine: str = _choice("and", ("and", "or", "gftt", "surf"), source="paper Fig. 1",
                           doc="how the GFTT and SURF cover masks are combined")


# --------------------------------------------------------------------------- point anomalies
@dataclass(frozen=True)
class PointAnomalyParams(_Section):
    """Point-feature anomaly detection by k-means density (paper III.B, Eq. 1-2, Fig. 2)."""

    section = "points"
    corners_per_cluster: int = _num(20, 1, 100_000, integer=True, source="paper Eq. 1",
                                    doc="k = floor(points / corners_per_cluster)")
    pct_per_cluster: float = _num(0.8, 0.0, 1.0, source="paper Eq. 2",
                                  doc="paper rule: box count > k * pct; ratio rule: share >= pct")
    box_px: int = _num(30, 1, 10_000, integer=True, source="paper III.B",
                       doc="side of the square box centred on each cluster mean, px")
    rule: str = _choice("paper", ("paper", "ratio"), source="paper Eq. 2 (prose: ratio)",
                        doc="'paper' = Eq. 2 and Fig. 2; 'ratio' = the prose's 80 % of the cluster")
    min_cluster_points: int = _num(10, 1, 100_000, integer=True,
                                   source="icemap: a ratio of few points means nothing",
                                   doc="ratio rule only: smallest cluster that can be an anomaly")
    detectors: tuple = _choice(("gftt", "surf"), ("gftt", "surf"), multi=True,
                               source="paper III.B (Table IV says SURF)",
                               doc="which keypoints are clustered")
    kmeans_max_iter: int = _num(100, 1, 10_000, integer=True,
                                source="icemap: bounds the work per frame",
                                doc="k-means iterations at most (k-means++, seeded per frame)")
    kmeans_epsilon: float = _num(0.01, 0.0, None,
                                 source="icemap: far below a pixel",
                                 doc="k-means stops when no centre moves more than this, px")


# --------------------------------------------------------------------------- colour
@dataclass(frozen=True)
class ColorParams(_Section):
    """Non-ice colour estimate (paper III.C, Fig. 4)."""

    section = "color"
    hue_low: int = _num(82, 0, 179, integer=True, source="paper III.C",
                        doc="lowest hue (OpenCV 0..179) of the blue ice/water band, inclusive")
    hue_high: int = _num(151, 0, 179, integer=True, source="paper III.C",
                         doc="highest hue of the blue band, inclusive")
    min_saturation: int = _num(40, 0, 255, integer=True,
                               source="icemap: greys have no hue (paper: filtered, not how)",
                               doc="pixels less saturated than this are achromatic: not counted")
    min_value: int = _num(40, 0, 255, integer=True,
                          source="icemap: black has no hue (paper: ignored, not how)",
                          doc="pixels darker than this are achromatic: not counted")

    def _check_relations(self):
        if self.hue_low > self.hue_high:
            raise ConfigError(f"color.hue_low ({self.hue_low}) must be <= color.hue_high "
                              f"({self.hue_high})")


@dataclass(frozen=True)
class HueAnomalyParams(_Section):
    """Hue-based anomaly detection, local-maximum and blue-threshold (paper III.D, Fig. 5)."""

    section = "hue"
    stop_low: int = _num(82, 1, 178, integer=True, source="paper Fig. 5 (i > 81)",
                         doc="first histogram bin of the band-stop, inclusive")
    stop_high: int = _num(150, 1, 178, integer=True, source="paper Fig. 5 (i < 151)",
                          doc="last histogram bin of the band-stop, inclusive")
    max_peak_fraction: float = _num(0.1, 0.0, 1.0, source="paper III.D",
                                    doc="a peak holding more of the image than this is background")
    min_peak_fraction: float = _num(0.0001, 0.0, 1.0, source="paper III.D",
                                    doc="a peak holding less of the image than this is noise")
    morph_iterations: int = _num(4, 0, 100, integer=True, source="paper Fig. 5",
                                 doc="dilations, then as many erosions, 3x3 square kernel")
    min_area_fraction: float = _num(0.0003, 0.0, 1.0, source="paper III.D (MIN_PIX)",
                                    doc="components of at most this share of the image are noise")

    def _check_relations(self):
        if self.stop_low > self.stop_high:
            raise ConfigError(f"hue.stop_low ({self.stop_low}) must be <= hue.stop_high "
                              f"({self.stop_high})")
        if self.min_peak_fraction > self.max_peak_fraction:
            raise ConfigError("hue.min_peak_fraction must be <= hue.max_peak_fraction")


@dataclass(frozen=True)
class FusionParams(_Section):
    """icemap's fusion of colour and texture detections (beyond the paper: its section V.C
    future work). Not one of the paper's methods: they stay unchanged beside it."""

    section = "fusion"
    hue_method: str = _choice(hue_methods()[0], hue_methods(),
                              source="icemap: fewer false detections in the paper (Fig. 14)",
                              doc="hue method whose detections are always kept")
    max_texture_pct: float = _num(
        15.0, 0.0, 100.0, source="icemap: measured on the simulator (docs/results.md)",
        doc="point-feature detections count only in frames whose point cover is at most this, "
            "%: in textured ice the texture hides anomalies (paper V.C)")
    min_points_score: float = _num(0.0, 0.0, 1.0, source="icemap: keep them all by default",
                                   doc="point-feature detections need at least this score")


# --------------------------------------------------------------------------- adaptive
@dataclass(frozen=True)
class AdaptiveParams(_Section):
    """icemap's ``adaptive`` method: novelty against a background learned from the run itself
    (beyond the paper; docs/algorithms.md). "icemap" as a source means icemap's choice, with its
    reason in the doc; "tuned" means measured on the simulator presets and the real footage."""

    section = "adaptive"
    sensitivity: float = _num(
        1.0, 0.1, 10.0, source="icemap",
        doc="one knob: every novelty threshold is divided by it (2 = twice as sensitive: more "
            "recall, less precision; 0.5 = half)")
    sample_frames: int = _num(
        40, 1, 1000, integer=True, source="icemap: fit <= 5 % of a 1080p run",
        doc="frames spread over the input that the background is fitted on")
    grid_width: int = _num(
        320, 16, 4096, integer=True,
        source="icemap: the smallest kept component (0.0003 of the frame) spans ~17 cells",
        doc="novelty is computed on a grid this many cells wide (frames are averaged down)")
    novelty_threshold: float = _num(
        5.0, 0.5, 100.0, source="tuned",
        doc="a cell is novel when no background mode explains it within this many robust "
            "standard deviations (colour: Mahalanobis in CIELAB; texture: log gradient energy)")
    hysteresis: float = _num(
        0.6, 0.1, 1.0, source="icemap",
        doc="a novel region grows into neighbouring cells above this share of the threshold")
    min_area_fraction: float = _num(
        0.0003, 0.0, 1.0, source="paper III.D (MIN_PIX), as hue.min_area_fraction",
        doc="novel regions of at most this share of the valid image are noise")
    fringe_cells: int = _num(
        3, 1, 64, integer=True,
        source="icemap: an edge blurs over a cell or two of the grid (lens, compression)",
        doc="at least half of a novel region must lie within this many cells of its cells "
            "above the threshold: an object's edge is sharp, a residue of the illumination "
            "rises slowly")
    common_share: float = _num(
        0.1, 0.0, 1.0,
        source="icemap: more than any group of objects covers in one view, less than a bloom",
        doc="a region novel in colour, of another chromaticity than its surround, whose "
            "chromaticity covers at least this share of the frame's valid cells outside it and "
            "every novel region is a patch of the frame's own background (ice algae in patches, "
            "a stain), not an object (1 = off)")
    colour_floor: float = _num(
        2.0, 0.1, 50.0, source="icemap: compression and sensor noise of a cell, CIELAB units",
        doc="smallest standard deviation of a background colour mode on each CIELAB axis")
    texture_floor: float = _num(
        0.25, 0.01, 10.0, source="tuned",
        doc="smallest standard deviation of a background mode's log gradient energy")
    shading_floor: float = _num(
        0.05, 0.001, 10.0, source="icemap: the slope of L* that 8-bit quantisation leaves",
        doc="smallest spread of a background mode's shading (slope of L*, per cell): a "
            "bump or dip in the ice is lighter on one flank, darker on the other")
    min_lightness: float = _num(
        12.0, 0.0, 100.0, source="icemap: below this CIELAB L* a colour is sensor noise",
        doc="darker cells have no colour: they count for brightness and texture only")
    exposure_gain_max: float = _num(
        2.0, 1.0, 16.0, source="icemap: as the flat field's cap (beyond it colours are noise)",
        doc="each frame is scaled to the run's exposure level (median grey after the flat "
            "field) by at most this gain either way: auto-exposure and the range to the ice "
            "change a frame's brightness, not its content (1 = off)")
    max_kinds: int = _num(6, 1, 32, integer=True, source="icemap",
                          doc="most scene kinds the background is split into")
    kind_radius: float = _num(
        10.0, 0.1, 1000.0, source="tuned",
        doc="scene kinds are added until every sampled frame's median colour (CIELAB) and "
            "texture (x 10) lie within this distance of its kind's centre")
    max_modes: int = _num(3, 1, 16, integer=True, source="icemap",
                          doc="colour/texture modes of each scene kind's background")
    min_mode_share: float = _num(
        0.12, 0.0, 1.0, source="icemap: an anomaly covers less of its kind's sample than this",
        doc="a mode holding less of its kind's sampled cells than this is not background")
    flat_degree: int = _num(
        3, 0, 6, integer=True, source="icemap: vignetting and a lamp hot spot are smooth",
        doc="degree of the 2-D polynomial fitted to the log illumination (0 = no flat field)")
    static_width: int = _num(
        480, 16, 4096, integer=True, source="icemap: 4 px at 1080p keeps 2-px text strokes",
        doc="the static mask is found on frames averaged down to this width")
    static_tolerance: float = _num(
        10.0, 0.0, 255.0, source="icemap: above H.264 noise of averaged pixels",
        doc="a pixel is steady between two sampled frames when no channel changes more, DN")
    static_contrast: float = _num(
        30.0, 0.0, 255.0, source="icemap",
        doc="a static pixel differs from the frame's median colour by more than this, DN")
    static_scene_change: float = _num(
        6.0, 0.0, 255.0, source="icemap",
        doc="two sampled frames tell static from scene only when the scene changed by more "
            "than this between them (a tenth of the pixels, smoothed, DN)")
    static_edge_slope: float = _num(
        2.0, 0.0, 255.0,
        source="icemap: 2.5-5x the fixed slope a changing scene leaves at 19 of 20 pixels "
               "over a 40-frame sample (0.4 DN/px on the paper and sediment presets, "
               "0.55-0.8 on the WARM buoys)",
        doc="a static region grows over joined pixels whose grey slope (median over the sample, "
            "DN per pixel at static_width) is steeper than this: its own blurred edge")
    static_min_share: float = _num(
        0.3, 0.0, 1.0, source="icemap: a caption shown for a third of the run is masked",
        doc="a pixel is static when it is steady and distinct in at least this share of the "
            "informative sampled pairs in which the scene round it moved")
    static_min_run: int = _num(
        5, 2, 1000, integer=True,
        source="icemap: an eighth of a 40-frame sample; a moving animal is never steady so long",
        doc="a pixel is also static when it is steady and distinct in this many informative "
            "sampled pairs in a row (text shown for a stretch of the run)")
    static_max_share: float = _num(
        0.1, 0.0, 1.0,
        source="icemap: text, a tether or a vehicle part cover a few per cent of a view",
        doc="a static mask larger than this share of the frame must be steady in twice "
            "static_min_share of its pairs (or twice static_min_run in a row), and the run "
            "warns")
    optics_dark: float = _num(
        16.0, 0.0, 255.0,
        source="icemap: video black (16 of limited range, decoded to 0) and its noise",
        doc="pixels darker than this (grey, DN) in all but one in fifty sampled frames, in "
            "regions holding three or four corners of the frame, are the optics' (vignetted "
            "corners, a fisheye's outside): left out, written apart (optics_mask.png)")
    optics_saturated: float = _num(
        250.0, 0.0, 255.0, source="icemap: within 2 % of the sensor's top",
        doc="pixels at least this bright (grey, DN) in nine of ten sampled frames are the "
            "optics' (a blown-out lamp glare)")


# --------------------------------------------------------------------------- mapping
@dataclass(frozen=True)
class CameraParams(_Section):
    """Camera model used to put frames and detections on the map (paper V.A-V.D)."""

    section = "camera"
    model: str = _choice("up", ("up", "down", "forward"), source="paper II (upward camera)",
                         doc="'up': pinhole looking up at the ice; 'down': looking down at the "
                             "sea floor, range = the nav's altitude; 'forward': at the vehicle")
    hfov_deg: float = _num(80.0, 0.0, 179.0, lo_open=True,
                           source="icemap: a typical underwater camera; set yours",
                           doc="horizontal field of view, degrees")
    vfov_deg: float = _num(50.0, 0.0, 179.0, lo_open=True,
                           source="icemap: a typical underwater camera; set yours",
                           doc="vertical field of view, degrees")
    image_top: str = _choice("forward", ("forward", "aft", "port", "starboard"),
                             source="icemap: the usual mounting",
                             doc="vehicle direction shown at the top of the image")
    image_right: str = _choice("port", ("forward", "aft", "port", "starboard"),
                               source="icemap: looking up, right is port",
                               doc="vehicle direction shown at the image's right side "
                                   "(port when looking up with top = forward; with model "
                                   "'down' this default pair reads as top forward, right "
                                   "starboard)")
    default_range_m: float = _num(None, 0.0, None, lo_open=True, optional=True,
                                  source="icemap: no guess unless asked",
                                  doc="range to ice when the nav has none, m")

    def _check_relations(self):
        if self.model == "down" and (self.image_top, self.image_right) == ("forward", "port"):
            # a camera looking down sees the floor unmirrored: right of forward is starboard
            object.__setattr__(self, "image_right", "starboard")
        axis = {"forward": 0, "aft": 0, "port": 1, "starboard": 1}
        if axis[self.image_top] == axis[self.image_right]:
            raise ConfigError(
                f"camera.image_top ({self.image_top}) and camera.image_right "
                f"({self.image_right}) must be perpendicular vehicle directions")


_COLUMN = "icemap: short names with their units"


@dataclass(frozen=True)
class NavParams(_Section):
    """Navigation log columns and coordinate reference (column names: icemap's, short and
    with their units)."""

    section = "nav"
    time: str = _text("time", source=_COLUMN,
                      doc="time column: seconds since video start, Unix epoch or ISO")
    x: str = _text("x", source=_COLUMN, doc="easting column, m (local or in nav.crs)")
    y: str = _text("y", source=_COLUMN, doc="northing column, m (local or in nav.crs)")
    lat: str = _text("lat", source=_COLUMN, doc="latitude column, WGS84 degrees")
    lon: str = _text("lon", source=_COLUMN, doc="longitude column, WGS84 degrees")
    range: str = _text("range_m", source=_COLUMN, doc="range from camera to ice column, m")
    heading: str = _text("heading_deg", source=_COLUMN, doc="heading column, deg clockwise from N")
    depth: str = _text("depth_m", source=_COLUMN,
                       doc="vehicle depth column, m (range = depth - draft)")
    draft: str = _text("ice_draft_m", source=_COLUMN, doc="per-row ice draft column, m")
    date: str = _text("date", source=_COLUMN,
                      doc="date column, joined with a time column that holds times of day")
    timezone: str = _text(None, optional=True, source="icemap: UTC unless told",
                          doc="time zone of nav times without an offset: an IANA name "
                              "('America/Los_Angeles') or '+HH:MM'; unset = UTC")
    ice_draft_m: float = _num(None, 0.0, None, optional=True,
                              source="icemap: no guess unless asked",
                              doc="constant ice draft when the nav has no draft column, m")
    crs: str = _text(None, optional=True, source="icemap: local metres unless declared",
                     doc="CRS of x/y (e.g. 'EPSG:3031'); unset = local metric frame")
    max_gap_s: float = _num(None, 0.0, None, lo_open=True, optional=True,
                            source="icemap: interpolate across any gap unless asked",
                            doc="frames farther than this from any fix get no position "
                                "(unset = no limit)")


# --------------------------------------------------------------------------- pipeline
# The method the outputs lead with unless pipeline.primary says otherwise (its registry entry).
PRIMARY_DEFAULT = primary_default()


@dataclass(frozen=True)
class PipelineParams(_Section):
    """How a mission is analysed: which methods, chunking, frames of interest."""

    section = "pipeline"
    methods: tuple = _choice(default_methods(), METHODS.keys(), multi=True,
                             source="paper III (its three methods); icemap's adaptive "
                                    "beside them",
                             doc="anomaly detection methods that run (the paper's three and "
                                 "icemap's adaptive; add 'fusion' for icemap's combination)")
    chunk_frames: int = _num(120, 1, 100_000, integer=True,
                             source="icemap: a few seconds of work, little lost to a crash",
                             doc="frames per work unit (written atomically, resumable)")
    foi_height_sigma: float = _num(5.0, 0.0, None,
                                   source="icemap: rare peaks only (paper V.A, V.D)",
                                   doc="a texture/colour peak must rise this many robust standard "
                                       "deviations above the series' running median")
    foi_baseline_s: float = _num(30.0, 0.0, None, lo_open=True,
                                 source="icemap: longer than a passing feature",
                                 doc="window of the running median the peaks rise above, s")
    foi_min_separation_s: float = _num(2.0, 0.0, None,
                                       source="icemap: one frame per passing feature",
                                       doc="peaks of one series closer than this are merged, s")
    link_max_gap_frames: int = _num(3, 0, 10_000, integer=True,
                                    source="icemap: bridges a few missed frames",
                                    doc="detections this many frames apart may be one anomaly")
    link_max_distance_px: float = _num(10.0, 0.0, None,
                                       source="icemap: the GFTT spacing",
                                       doc="without positions: boxes whose centres are closer "
                                           "than their half-diagonals plus this link, px")
    link_max_distance_m: float = _num(0.05, 0.0, None,
                                      source="icemap: about the navigation's drift in a few frames",
                                      doc="with positions: detections whose world centres are "
                                          "closer than their half-diagonals plus this link, m")
    static_min_fraction: float = _num(0.5, 0.0, 1.0,
                                      source="icemap: in view most of the run: not the ice",
                                      doc="an anomaly at the same pixels in more than this share "
                                          "of analysed frames (and in 3 or more) is linked as "
                                          "static, and flagged static on evidence it is in view "
                                          "and fixed")
    link_revisit_size_ratio: float = _num(
        2.0, 1.0, None, source="icemap's choice: a box of the same object measured twice "
        "differs by well under 2x, two objects told apart by size by more",
        doc="a revisit links two detections only when their sizes (box sides, m) differ by at "
            "most this factor; sides cut by the frame edge are not compared")
    link_revisit_colour_de: float = _num(
        25.0, 0.0, None, source="icemap's choice: colours under ~10 CIELAB units "
        "apart look alike; 25 allows for the lamp and the ice inside the box",
        doc="a revisit links two detections only when their mean colours (mean_l, mean_a, "
            "mean_b) differ by at most this CIELAB distance")
    link_revisit_hue: float = _num(
        15.0, 0.0, 90.0, source="icemap's choice: 15 of 180 hue steps (30 degrees) "
        "tells a yellow sponge from a red one and allows for the lamp",
        doc="hue methods: a revisit links two detections only when their mean hues differ by "
            "at most this (OpenCV 0..179)")
    primary: str = _choice(PRIMARY_DEFAULT, METHODS.keys(),
                           source="icemap's choice: the method that suits real footage best",
                           doc="the method anomalies.csv, frames_of_interest.csv, the report "
                               "and the exports lead with (the default gives way to the first "
                               "of pipeline.methods when it does not run)")
    transition_min_dwell_s: float = _num(
        3.0, 0.0, None, source="icemap's choice: longer than a passing shadow or a turn of the "
        "lamp, shorter than a patch of another ice type",
        doc="a change of scene kind is a 'transition' frame of interest once the new kind "
            "lasts this long, s (shorter flickers do not count)")
    auto_mask: str = _choice(model_methods()[0], model_methods() + ("all", "off"),
                             source="icemap's choice: the paper's methods stay the paper's",
                             doc="the methods the run's static mask (OUT/static_mask.png) is "
                                 "applied to, with --mask: one method with a run model only "
                                 "(the default), 'all' methods (and the texture and colour "
                                 "columns), or 'off'")

    def _check_relations(self) -> None:
        if self.primary != PRIMARY_DEFAULT and self.primary not in self.methods:
            raise ConfigError(f"pipeline.primary = {self.primary!r} does not run: add it to "
                              f"pipeline.methods ({', '.join(self.methods)})")

    @property
    def lead(self) -> str:
        """The primary method of the run: ``primary``, or the first method when the default
        primary does not run."""
        return self.primary if self.primary in self.methods else self.methods[0]


# --------------------------------------------------------------------------- evaluation
@dataclass(frozen=True)
class MatchRules(_Section):
    """How ``icemap evaluate`` matches detections to the truth (docs/evaluation.md). The paper
    does not state its matching; each rule is icemap's choice, with its reason."""

    section = "match"
    min_visible_fraction: float = _num(
        0.0003, 0.0, 1.0, source="icemap: the hue methods' smallest component (paper III.D)",
        doc="an anomaly showing less of the frame than this is a sliver: don't care")
    grow_px: int = _num(15, 0, 10_000, integer=True,
                        source="icemap: boxes are not pixel-exact; half the 30 px point box",
                        doc="a detection box matches visible pixels this close, px (square "
                            "growth)")
    straddle_min_share: float = _num(
        0.1, 0.0, 1.0, source="icemap: a tenth of the view is clearly a second type",
        doc="a frame whose second ice type covers this share of it straddles two types")
    colour_tolerance_pp: float = _num(
        1.0, 0.0, 100.0, source="icemap: small on the series' 0-100 % scale",
        doc="nonice_pct within this many percentage points of the truth is right")


# --------------------------------------------------------------------------- report
@dataclass(frozen=True)
class ReportParams(_Section):
    """What the report offers the analyst and how its GIS rasters are gridded (docs/report.md)."""

    section = "report"
    review_classes: tuple = _texts(
        ("animal", "algae", "crack", "hole", "sediment", "vehicle", "other"),
        source="icemap: what under-ice dives show",
        doc="classes the analyst can give a candidate in the report's review")
    raster_cell_m: float = _num(None, 0.0, None, lo_open=True, optional=True,
                                source="icemap: about the detections' size",
                                doc="cell size of the GeoTIFFs in OUT/maps, m (unset = a quarter "
                                    "of the median footprint's short side)")
    max_tiles: int = _num(200, 0, None, integer=True,
                          source="icemap: a page that opens fast on a long dive, and a 5-minute "
                                 "busy run's folder under 1,500 pictures",
                          doc="anomaly thumbnails and chips drawn per method, best score "
                              "first; the rest are listed (icemap report --tiles-for METHOD "
                              "draws them all)")


# --------------------------------------------------------------------------- all of it
@dataclass(frozen=True)
class AnalysisConfig:
    """All parameters of an icemap run; the defaults are the paper's (or icemap's, where
    marked)."""

    gftt: GFTTParams = field(default_factory=GFTTParams)
    surf: SURFParams = field(default_factory=SURFParams)
    texture: TextureParams = field(default_factory=TextureParams)
    points: PointAnomalyParams = field(default_factory=PointAnomalyParams)
    color: ColorParams = field(default_factory=ColorParams)
    hue: HueAnomalyParams = field(default_factory=HueAnomalyParams)
    fusion: FusionParams = field(default_factory=FusionParams)
    adaptive: AdaptiveParams = field(default_factory=AdaptiveParams)
    camera: CameraParams = field(default_factory=CameraParams)
    nav: NavParams = field(default_factory=NavParams)
    pipeline: PipelineParams = field(default_factory=PipelineParams)
    match: MatchRules = field(default_factory=MatchRules)
    report: ReportParams = field(default_factory=ReportParams)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], *, base: AnalysisConfig | None = None
                  ) -> AnalysisConfig:
        """Build a config from nested ``{section: {key: value}}``, on top of ``base``."""
        return replace_sections(base or cls(), data, _SECTIONS)

    def with_values(self, **dotted: Any) -> AnalysisConfig:
        """Return a copy with ``section__key=value`` overrides (``None`` values are skipped)."""
        nested: dict[str, dict[str, Any]] = {}
        for name, value in dotted.items():
            if value is None:
                continue
            section, _, key = name.partition("__")
            nested.setdefault(section, {})[key] = value
        return self.from_dict(nested, base=self)

    def as_dict(self) -> dict[str, dict[str, Any]]:
        return {name: getattr(self, name).as_dict() for name in _SECTIONS}

    def differences(self) -> dict[str, tuple[Any, Any]]:
        """``{"section.key": (default, value)}`` for every value that is not the default."""
        default = AnalysisConfig().as_dict()
        mine = self.as_dict()
        return {
            f"{s}.{k}": (default[s][k], v)
            for s, values in mine.items()
            for k, v in values.items()
            if default[s][k] != v
        }

    def to_toml(self) -> str:
        """The configuration as TOML that :func:`load_config` reads back."""
        lines: list[str] = []
        for section, values in self.as_dict().items():
            lines.append(f"[{section}]")
            for key, value in values.items():
                if value is not None:
                    lines.append(f"{key} = {_toml_value(value)}")
            lines.append("")
        return "\n".join(lines)


# Every section by its TOML table name: the fields of AnalysisConfig, each of its own class.
_SECTIONS = {f.name: f.default_factory for f in fields(AnalysisConfig)}


def load_config(source: str | Path | Mapping[str, Any] | None = None) -> AnalysisConfig:
    """Load an :class:`AnalysisConfig` from a TOML file, a mapping, or defaults for ``None``."""
    if source is None:
        return AnalysisConfig()
    if isinstance(source, Mapping):
        return AnalysisConfig.from_dict(source)
    return _load_toml(source, AnalysisConfig.from_dict)


def describe_defaults() -> list[dict[str, Any]]:
    """One row per parameter (section, key, default, source, doc) for docs and ``--help``."""
    rows = []
    for name, cls in _SECTIONS.items():
        for f in fields(cls):
            rows.append(dict(section=name, key=f.name, default=_plain(f.default),
                             source=f.metadata["source"], doc=f.metadata["doc"]))
    return rows


def defaults_toml() -> str:
    """The default configuration as commented TOML: a starting point for ``--config``."""
    return _sections_toml("icemap configuration: every key, its default, and where the default "
                          "comes from.\nKeep only the keys you change; unknown keys are an error.",
                          _SECTIONS, lambda name, f: f.default)


def defaults_markdown() -> str:
    """The table of ``docs/configuration.md`` (a test keeps the two identical)."""
    return _sections_markdown(_SECTIONS)
