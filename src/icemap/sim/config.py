"""Every effect of the simulator as a parameter, and the presets that switch groups of them on.

A simulation is a :class:`~icemap.sim.mission.MissionParams` (the path and the video) plus a
:class:`SimConfig`: one frozen section per group of effects, validated like icemap's analysis
configuration (:mod:`icemap.config`). Every default is "off", so that the defaults give today's
mission (the ``paper`` preset); a preset is a set of values on top of them, and a TOML file
given to ``icemap simulate --config`` overrides any of them (``[mission]`` and the sections
below). Sources name where a value comes from: real footage ("footage": what a lamp-lit AUV video
under an ice shelf and the WARM buoys' under-ice stills show, docs/simulator.md) or icemap's
choice.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

from icemap.errors import ConfigError
from icemap.fields import Section as _Section
from icemap.fields import choice as _choice
from icemap.fields import flag as _flag
from icemap.fields import load_toml as _load_toml
from icemap.fields import num as _num
from icemap.fields import plain as _plain
from icemap.fields import replace_sections
from icemap.fields import sections_markdown as _sections_markdown
from icemap.fields import sections_toml as _sections_toml
from icemap.fields import text as _text
from icemap.fields import toml_value as _toml_value
from icemap.sim.mission import MissionParams

# Sources of the values that are icemap's own choice, with the reason.
_OFF = "icemap's choice: off, as in the paper's mission"
_MID_GREY = "icemap's choice: a little below mid-grey, as cameras keep room for highlights"
_ONE_SECOND = ("icemap's choice: about a second, so that exposure visibly pumps as the "
               "scene changes")
_ONE_LEG = ("icemap's choice: inside the bottom leg, so that the bloom grows and fades "
            "along one straight leg")


@dataclass(frozen=True)
class LampParams(_Section):
    """The vehicle's lamps instead of even light: a cone with a hot spot, warm, falling off."""

    section = "lamps"
    enabled: bool = _flag(False, source=_OFF, doc="light the ice with the vehicle's lamps")
    centre_corner_ratio: float = _num(
        4.0, 1.0, 100.0, source="footage",
        doc="light at the hot spot's centre over the mean light in the four corners (lamps, "
            "ambient and vignetting together, at the 4 m reference range)")
    hotspot_x: float = _num(0.55, 0.0, 1.0, source="footage",
                            doc="hot spot centre, share of the frame width from the left")
    hotspot_y: float = _num(0.45, 0.0, 1.0, source="footage",
                            doc="hot spot centre, share of the frame height from the top")
    hotspot_width: float = _num(0.35, 0.05, 2.0, source="footage",
                                doc="half-width of the light cone, share of the frame diagonal")
    warmth: float = _num(0.75, 0.0, 1.0, source="footage",
                         doc="lamp colour: 0 = white, 1 = the yellow of a 2700 K halogen lamp")
    ambient: float = _num(0.15, 0.0, 1.0, source="footage",
                          doc="blue-green daylight through the ice, relative to the lamps at "
                              "the hot spot: what lights the corners")
    falloff_exponent: float = _num(2.0, 0.0, 4.0, source="inverse-square law",
                                   doc="lamp light on the ice falls as range ** -exponent")
    auto_exposure: float = _num(0.7, 0.0, 1.0, source="footage",
                                doc="share of a change of scene brightness the camera's "
                                    "auto-exposure takes out (0 = fixed gain)")
    exposure_target: float = _num(0.42, 0.05, 0.95, source=_MID_GREY,
                                  doc="mean frame brightness the auto-exposure aims at, 0..1")
    exposure_time_s: float = _num(1.0, 0.0, 60.0, source=_ONE_SECOND,
                                  doc="time constant of the auto-exposure, s")
    lit_share: float = _num(0.5, 0.0, 1.0, source="icemap's choice: the cone's half maximum",
                            doc="the 'lit region' of the truth: pixels lit above this share of "
                                "the hot spot's light")


@dataclass(frozen=True)
class SedimentParams(_Section):
    """Sediment-laden basal ice as a fifth background ice type."""

    section = "sediment"
    enabled: bool = _flag(False, source=_OFF,
                          doc="lay sediment-laden basal ice along the right leg and the start "
                              "of the bottom leg, with gradual transitions")
    load: float = _num(0.75, 0.0, 1.0, source="footage",
                       doc="how brown the ice is where it holds most sediment, 0..1")
    band_spacing_m: float = _num(0.45, 0.02, 10.0, source="footage",
                                 doc="spacing of the layered sediment bands, m")
    band_contrast: float = _num(0.6, 0.0, 1.0, source="footage",
                                doc="how much the sediment load varies between bands, 0..1")
    particles_per_m2: float = _num(15.0, 0.0, 10_000.0, source="footage",
                                   doc="dark grains frozen into the ice, per square metre")


@dataclass(frozen=True)
class AlgaeParams(_Section):
    """Green ice algae on the ice underside: a background that grows and fades along the track."""

    section = "algae"
    peak_coverage: float = _num(0.0, 0.0, 1.0, source="WARM buoys",
                                doc="share of the ice the algal background covers at the bloom's "
                                    "peak (0 = no algal background)")
    bloom_start: float = _num(0.56, 0.0, 1.0, source=_ONE_LEG,
                              doc="where along the track (share of the path) the bloom starts")
    bloom_end: float = _num(0.76, 0.0, 1.0, source=_ONE_LEG,
                            doc="where along the track the bloom has faded again")
    patch_m: float = _num(0.5, 0.02, 20.0, source="WARM buoys",
                          doc="size of the algal background's blotches, m")
    optical_density: float = _num(
        0.45, 0.0, 3.0, source="WARM buoys",
        doc="how much light the algal layer absorbs at the blue peak of its pigments (base-10 "
            "optical density; green 0.15 and red 0.55 of it): the ice's own colour filtered "
            "to teal-green, its shading showing through")
    mottle: float = _num(0.05, 0.0, 0.7, source="WARM buoys",
                         doc="how much the optical density varies within the algae, share")

    def _check_relations(self) -> None:
        if self.bloom_end <= self.bloom_start:
            raise ConfigError(f"algae.bloom_end must be after bloom_start ({self.bloom_start}), "
                              f"got {self.bloom_end}")


@dataclass(frozen=True)
class WaterParams(_Section):
    """Murky water: attenuation with range, backscatter haze, turbidity, particles."""

    section = "water"
    turbidity_per_m: float = _num(0.0, 0.0, 5.0, source=_OFF,
                                  doc="extra beam attenuation of green light by particles in "
                                      "the water, 1/m: contrast falls as exp(-c k r) per "
                                      "channel (0 = clear water)")
    turbidity_blue: float = _num(
        1.15, 0.1, 5.0, source="particle optics",
        doc="k of blue: the particles' attenuation of blue light over green's (suspended "
            "particles attenuate almost evenly, slightly more at short wavelengths, about as "
            "wavelength ** -1; the water's own red loss is the paper's attenuation)")
    turbidity_red: float = _num(0.9, 0.1, 5.0, source="particle optics",
                                doc="k of red: the particles' attenuation of red light over "
                                    "green's")
    haze: float = _num(0.55, 0.0, 1.0, source="footage",
                       doc="brightness of the backscatter the lost contrast turns into, 0..1")
    turbidity_swing: float = _num(0.0, 0.0, 0.95, source=_OFF,
                                  doc="turbidity varies along the track by this share either side")
    snow_per_frame: int = _num(0, 0, 5000, integer=True, source="MBARI clips",
                               doc="marine-snow particles in view (drifting, lit by the lamps)")
    bubbles: int = _num(0, 0, 100, integer=True, source=_OFF,
                        doc="bubbles rising through the view at once")

    @property
    def turbidity_shape(self) -> tuple[float, float, float]:
        """k per channel (BGR): turbidity attenuates channel ``i`` as exp(-c k[i] r)."""
        return (self.turbidity_blue, 1.0, self.turbidity_red)


@dataclass(frozen=True)
class OverlayParams(_Section):
    """What the recorder burns into the video, and vehicle parts in view."""

    section = "overlay"
    title: str = _text("", source="footage",
                       doc="burned-in title at the top left for the whole video ('' = none)")
    timestamp: bool = _flag(False, source="footage",
                            doc="burned-in date and time at the bottom right, every frame")
    caption: str = _text("", source="footage",
                         doc="caption that fades in part-way and stays ('' = none)")
    caption_start: float = _num(0.4, 0.0, 1.0, source="footage",
                                doc="where the caption starts to fade in, share of the video")
    caption_fade_s: float = _num(1.5, 0.0, 60.0, source="footage",
                                 doc="how long the caption takes to fade in, s")
    vehicle_part: str = _choice("none", ("none", "tether", "frame-edge"), source="WARM buoys",
                                doc="a vehicle part fixed in view: a tether across a corner or "
                                    "the vehicle's frame along the bottom edge")


@dataclass(frozen=True)
class ArtefactParams(_Section):
    """The camera's own colours and blur."""

    section = "artefacts"
    fringe_px: float = _num(0.0, 0.0, 10.0, source=_OFF,
                            doc="extra chromatic fringes: red/blue offset at the corners, px")
    demosaic: bool = _flag(False, source=_OFF,
                           doc="pass the frame through a Bayer mosaic and a bilinear demosaic: "
                               "false-colour specks on jagged ice")
    sharpen: float = _num(0.0, 0.0, 3.0, source=_OFF,
                          doc="the camera's unsharp-mask gain (raises the false colours)")
    motion_blur_px: float = _num(0.0, 0.0, 50.0, source=_OFF,
                                 doc="motion blur along the vehicle's motion, px at 1280 wide")
    defocus_px: float = _num(0.0, 0.0, 20.0, source="WARM buoys",
                             doc="soft focus: extra Gaussian blur, px at 1280 wide")


@dataclass(frozen=True)
class AnomalyParams(_Section):
    """Which anomalies the world holds beyond the paper's 24."""

    section = "anomalies"
    extra: bool = _flag(False, source=_OFF,
                        doc="add white and black anomalies, a crack the vehicle follows, "
                            "animals that move and small ones near the visibility limit")


_SIM_SECTIONS = {
    "mission": MissionParams,
    "lamps": LampParams,
    "sediment": SedimentParams,
    "algae": AlgaeParams,
    "water": WaterParams,
    "overlay": OverlayParams,
    "artefacts": ArtefactParams,
    "anomalies": AnomalyParams,
}


@dataclass(frozen=True)
class SimConfig:
    """All parameters of a simulation; the defaults are the ``paper`` preset."""

    mission: MissionParams = field(default_factory=MissionParams)
    lamps: LampParams = field(default_factory=LampParams)
    sediment: SedimentParams = field(default_factory=SedimentParams)
    algae: AlgaeParams = field(default_factory=AlgaeParams)
    water: WaterParams = field(default_factory=WaterParams)
    overlay: OverlayParams = field(default_factory=OverlayParams)
    artefacts: ArtefactParams = field(default_factory=ArtefactParams)
    anomalies: AnomalyParams = field(default_factory=AnomalyParams)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], *, base: SimConfig | None = None) -> SimConfig:
        """Build from nested ``{section: {key: value}}`` on top of ``base``."""
        return replace_sections(base or cls(), data, _SIM_SECTIONS, what="simulation",
                                keys=lambda section: {f.name for f in _documented(section)})

    def as_dict(self) -> dict[str, dict[str, Any]]:
        return {name: {f.name: _plain(getattr(getattr(self, name), f.name))
                       for f in _documented(_SIM_SECTIONS[name])} for name in _SIM_SECTIONS}

    @property
    def effects_on(self) -> bool:
        """Whether anything beyond the paper's mission is switched on."""
        return self.as_dict() | {"mission": {}} != SimConfig().as_dict() | {"mission": {}}


def _documented(cls):
    return fields(cls)


_HARD_TITLE = "ICEMAP AUV-2  DIVE 07  UNDER-ICE SURVEY"
PRESETS: dict[str, dict[str, dict[str, Any]]] = {
    "paper": {},
    "lit": {"lamps": {"enabled": True}},
    "sediment": {"sediment": {"enabled": True}},
    "algae": {"algae": {"peak_coverage": 0.6}},
    "murky": {"water": {"turbidity_per_m": 0.08, "turbidity_swing": 0.4, "snow_per_frame": 150,
                        "bubbles": 3}},
    "overlay": {"overlay": {"title": _HARD_TITLE, "timestamp": True,
                            "caption": "approaching the ice shelf", "vehicle_part": "tether"}},
    "artefacts": {"artefacts": {"fringe_px": 2.0, "demosaic": True, "sharpen": 1.0,
                                "motion_blur_px": 4.0, "defocus_px": 0.8},
                  "mission": {"crf": 33}},
}
"""Each preset's values on top of the defaults; every preset but ``paper`` adds the extra
anomalies, ``hard`` is all of them at once (but ``hover``) with x264's default keyframe
interval, and ``hover`` stops the vehicle over a still animal."""
for _name in list(PRESETS):
    if _name != "paper":
        PRESETS[_name]["anomalies"] = {"extra": True}
PRESETS["hard"] = {"mission": {"keyint": 250}}
for _name, _values in list(PRESETS.items()):
    if _name not in ("paper", "hard"):
        for _section, _kv in _values.items():
            PRESETS["hard"].setdefault(_section, {}).update(_kv)
PRESETS["hard"]["mission"]["keyint"] = 250
# A hovering ROV (or a buoy's fixed view) over a still animal - the purple sponge of the bottom
# leg - for 5 s: not in `hard`, whose figures stay comparable with earlier runs.
PRESETS["hover"] = {"mission": {"hover_s": 5.0, "hover_at": 0.75}, "anomalies": {"extra": True}}
PRESET_NAMES = tuple(PRESETS)


def preset_config(name: str = "paper", *, overrides: Mapping[str, Any] | None = None,
                  mission: Mapping[str, Any] | None = None) -> SimConfig:
    """The configuration of preset ``name``, then ``overrides`` (nested), then ``mission`` keys."""
    if name not in PRESETS:
        raise ConfigError(f"unknown preset {name!r}: choose one of {', '.join(PRESET_NAMES)}")
    cfg = SimConfig.from_dict(PRESETS[name])
    if overrides:
        cfg = SimConfig.from_dict(overrides, base=cfg)
    if mission:
        cfg = SimConfig.from_dict({"mission": dict(mission)}, base=cfg)
    return cfg


def load_sim_config(path: str | Path) -> dict[str, Any]:
    """The nested table of a simulation TOML file (validated when applied)."""
    def checked(data: dict[str, Any]) -> dict[str, Any]:
        SimConfig.from_dict(data)
        return data
    return _load_toml(path, checked)


def sim_config_toml(cfg: SimConfig) -> str:
    """A configuration as commented TOML that ``icemap simulate --config`` reads back."""
    return _sections_toml("icemap simulate configuration: every key, with where its default "
                          "comes from.\nKeep only the keys you change; unknown keys are an error.",
                          _SIM_SECTIONS, lambda name, f: getattr(getattr(cfg, name), f.name))


def sim_defaults_markdown() -> str:
    """The parameter table of docs/simulator.md (a test keeps the two identical)."""
    return _sections_markdown(_SIM_SECTIONS)


def presets_markdown() -> str:
    """The preset table of docs/simulator.md: what each preset sets."""
    lines = ["| preset | sets |", "|---|---|"]
    for name, values in PRESETS.items():
        sets = "; ".join(f"`{s}.{k} = {_toml_value(_plain(v))}`" for s, kv in values.items()
                         for k, v in kv.items()) or "nothing: today's mission"
        lines.append(f"| `{name}` | {sets} |")
    return "\n".join(lines) + "\n"
