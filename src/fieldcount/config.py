"""Settings: frozen dataclasses, loaded from TOML and validated.

Every setting is a field made with :func:`setting`, which records its allowed range or choices.
Validation runs on construction (``__post_init__``), so a Python caller building a dataclass by
hand gets the same checks as a TOML file. :func:`from_mapping` turns a parsed TOML table into a
dataclass, refusing unknown keys and naming the file and the dotted key in every message.
"""

from __future__ import annotations

import dataclasses
import json
import math
import tomllib
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, TypeVar

from .errors import ConfigError
from .inputs import read_input_bytes

__all__ = [
    "setting",
    "Validated",
    "from_mapping",
    "read_toml",
    "to_toml",
    "MountConfig",
    "BoresightConfig",
    "CameraConfig",
    "DetectionConfig",
    "TrackingConfig",
    "GeolocationConfig",
    "SurveyConfig",
    "OutputConfig",
    "ZoneRule",
    "ZoneConfig",
    "Settings",
    "load_settings",
    "load_preset",
    "load_camera",
    "looks_like_path",
    "shipped_or_path",
    "load_zones",
    "resource_path",
]

T = TypeVar("T")

# the detection backends (detect/): the seed paper's chain, and the shipped network
DetectorBackend = Literal["classical", "learned"]


def setting(
    default: Any = dataclasses.MISSING,
    *,
    lo: float | None = None,
    hi: float | None = None,
    choices: tuple[Any, ...] | None = None,
    length: tuple[int, ...] | None = None,
    doc: str = "",
) -> Any:
    """A dataclass field with validation metadata.

    ``lo``/``hi`` bound numbers (inclusive; for tuples, every element), ``choices`` lists the
    allowed values (for tuples, of every element), ``length`` the allowed tuple lengths.
    """
    meta = {"lo": lo, "hi": hi, "choices": choices, "length": length, "doc": doc}
    if isinstance(default, list | dict):
        raise TypeError("use a tuple or a default_factory for mutable defaults")
    return field(default=default, metadata=meta)


class _FieldError(ConfigError):
    """A field-level problem; the loader adds the file name and the key's full path."""

    def __init__(self, key: str, expected: str, got: Any):
        self.key, self.expected, self.got = key, expected, got
        super().__init__(f"key '{key}': expected {expected}, got {got!r}")


def _describe_range(meta: dict[str, Any]) -> str:
    lo, hi = meta.get("lo"), meta.get("hi")
    if lo is not None and hi is not None:
        return f" in [{lo}, {hi}]"
    if lo is not None:
        return f" >= {lo}"
    if hi is not None:
        return f" <= {hi}"
    return ""


def _type_name(tp: Any) -> str:
    origin = typing.get_origin(tp)
    if origin is Literal:
        return "one of " + ", ".join(repr(a) for a in typing.get_args(tp))
    if origin is tuple:
        return "an array"
    if dataclasses.is_dataclass(tp):
        return "a table"
    return {bool: "true or false", int: "an integer", float: "a number", str: "a string"}.get(
        tp, str(tp)
    )


def _strip_optional(tp: Any) -> tuple[Any, bool]:
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        if len(args) == 1:
            return args[0], True
    return tp, False


def _check_scalar(key: str, tp: Any, value: Any, meta: dict[str, Any]) -> Any:
    """Check (and normalise: int to float) one scalar value; returns the value to store."""
    origin = typing.get_origin(tp)
    if origin is Literal:
        allowed = typing.get_args(tp)
        if value not in allowed or isinstance(value, bool) != isinstance(allowed[0], bool):
            raise _FieldError(key, "one of " + ", ".join(repr(a) for a in allowed), value)
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise _FieldError(key, "true or false", value)
        return value
    if tp is int:
        if not isinstance(value, int) or isinstance(value, bool):
            raise _FieldError(key, "an integer" + _describe_range(meta), value)
    elif tp is float:
        if not isinstance(value, int | float) or isinstance(value, bool):
            raise _FieldError(key, "a number" + _describe_range(meta), value)
        value = float(value)
        if not math.isfinite(value):
            raise _FieldError(key, "a finite number" + _describe_range(meta), value)
    elif tp is str and not isinstance(value, str):
        raise _FieldError(key, "a string", value)
    if tp in (int, float):
        lo, hi = meta.get("lo"), meta.get("hi")
        if (lo is not None and value < lo) or (hi is not None and value > hi):
            kind = "an integer" if tp is int else "a number"
            raise _FieldError(key, kind + _describe_range(meta), value)
    choices = meta.get("choices")
    if choices is not None and value not in choices:
        raise _FieldError(key, "one of " + ", ".join(repr(c) for c in choices), value)
    return value


def _check_value(key: str, tp: Any, value: Any, meta: dict[str, Any]) -> Any:
    tp, optional = _strip_optional(tp)
    if value is None:
        if optional:
            return None
        raise _FieldError(key, _type_name(tp), value)
    if isinstance(tp, type) and dataclasses.is_dataclass(tp):
        if not isinstance(value, tp):
            raise _FieldError(key, f"a {tp.__name__}", value)
        return value
    if typing.get_origin(tp) is tuple:
        args = typing.get_args(tp)
        if not isinstance(value, tuple | list):
            raise _FieldError(key, "an array", value)
        value = tuple(value)
        if len(args) == 2 and args[1] is Ellipsis:
            elem_types = [args[0]] * len(value)
            allowed = meta.get("length")
            if allowed is not None and len(value) not in allowed:
                lens = " or ".join(str(n) for n in allowed)
                raise _FieldError(key, f"an array of {lens} values", list(value))
        else:
            if len(value) != len(args):
                raise _FieldError(key, f"an array of {len(args)} values", list(value))
            elem_types = list(args)
        out = []
        for i, (et, v) in enumerate(zip(elem_types, value, strict=True)):
            out.append(_check_scalar(f"{key}[{i}]", et, v, meta))
        return tuple(out)
    return _check_scalar(key, tp, value, meta)


class Validated:
    """Mixin for frozen settings dataclasses: checks every field on construction.

    Subclasses may define ``_check(self)`` for rules across fields; raise :func:`problem`.
    """

    def __post_init__(self) -> None:
        hints = typing.get_type_hints(type(self))
        for f in dataclasses.fields(self):  # type: ignore[arg-type]
            value = getattr(self, f.name)
            checked = _check_value(f.name, hints[f.name], value, dict(f.metadata))
            if checked is not value:
                object.__setattr__(self, f.name, checked)
        check = getattr(self, "_check", None)
        if check is not None:
            check()


def problem(key: str, expected: str, got: Any) -> ConfigError:
    """The error for a rule across fields, for ``_check`` methods to raise."""
    return _FieldError(key, expected, got)


def from_mapping(cls: type[T], data: Any, *, source: str = "<settings>", prefix: str = "") -> T:
    """Build the dataclass ``cls`` from a parsed TOML table, validating everything.

    Raises ConfigError with one line: ``SOURCE: key 'a.b': expected ..., got ...`` or
    ``SOURCE: unknown key 'a.c' (allowed: ...)``.
    """
    where = prefix.rstrip(".")
    if not isinstance(data, dict):
        raise ConfigError(f"{source}: key '{where}': expected a table, got {data!r}")
    parse_hook = getattr(cls, "_parse", None)
    if parse_hook is not None:
        data = parse_hook(data, source=source, prefix=prefix)
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    unknown = sorted(set(data) - set(fields))
    if unknown:
        allowed = ", ".join(sorted(fields))
        raise ConfigError(f"{source}: unknown key '{prefix}{unknown[0]}' (allowed: {allowed})")
    kwargs: dict[str, Any] = {}
    for name, value in data.items():
        tp, _ = _strip_optional(hints[name])
        if isinstance(tp, type) and dataclasses.is_dataclass(tp) and not isinstance(value, tp):
            kwargs[name] = from_mapping(tp, value, source=source, prefix=f"{prefix}{name}.")
        else:
            kwargs[name] = value
    try:
        return cls(**kwargs)
    except _FieldError as exc:
        raise ConfigError(
            f"{source}: key '{prefix}{exc.key}': expected {exc.expected}, got {exc.got!r}"
        ) from None
    except TypeError as exc:  # a required key is missing
        missing = [n for n, f in fields.items() if _is_required(f) and n not in kwargs]
        if missing:
            raise ConfigError(
                f"{source}: missing key '{prefix}{missing[0]}' ({_type_name(hints[missing[0]])})"
            ) from None
        raise ConfigError(f"{source}: table '{where}': {exc}") from None


def _is_required(f: dataclasses.Field[Any]) -> bool:
    return f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING


def read_toml(path: str | Path) -> dict[str, Any]:
    """Parse a TOML file; a missing file or bad syntax is one line naming the file."""
    p = Path(path)
    data = read_input_bytes(p, "a TOML file")
    try:
        return tomllib.loads(data.decode("utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{p}: not valid TOML ({exc})") from None
    except UnicodeDecodeError:
        raise ConfigError(f"{p}: not valid TOML (not UTF-8 text)") from None


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int | float):
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, tuple | list):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    raise TypeError(f"cannot write {value!r} as TOML")


def to_toml(obj: Any, table: str = "") -> str:
    """Write a settings dataclass as TOML that :func:`from_mapping` reads back to an equal one.

    ``None`` fields are left out (TOML has no null; absent means None on reading).
    """
    scalars, tables = [], []
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        if value is None:
            continue
        name = f"{table}.{f.name}" if table else f.name
        if dataclasses.is_dataclass(value):
            tables.append(to_toml(value, name))
        elif isinstance(value, tuple) and value and dataclasses.is_dataclass(value[0]):
            for item in value:  # an array of tables
                body = to_toml(item, "x").split("\n", 1)[1] if to_toml(item, "x") else ""
                tables.append(f"[[{name}]]\n{body}".rstrip())
        else:
            scalars.append(f"{f.name} = {_toml_value(value)}")
    head = [f"[{table}]"] if table and scalars else []
    parts = ["\n".join(head + scalars)] if scalars else []
    return "\n\n".join(parts + [t for t in tables if t]) + ("\n" if not table else "")


# ---------------------------------------------------------------------------------------------
# The pipeline's settings


@dataclass(frozen=True)
class MountConfig(Validated):
    """How the camera is held. Angles follow the MAVLink gimbal convention, relative to the
    body: a frame whose x axis is the optical axis, rotated from the body by ZYX (yaw, pitch,
    roll); pitch -90 deg looks straight down with the image top toward the nose (= nadir)."""

    kind: Literal["nadir", "fixed", "gimbal"] = "nadir"
    roll_deg: float = setting(0.0, lo=-180.0, hi=180.0)
    pitch_deg: float = setting(-90.0, lo=-180.0, hi=180.0)
    yaw_deg: float = setting(0.0, lo=-180.0, hi=180.0)

    @classmethod
    def _parse(cls, data: dict[str, Any], **_: Any) -> dict[str, Any]:
        # a table with angles and no kind is a fixed mount
        if "kind" not in data and data:
            return {"kind": "fixed", **data}
        return data

    def _check(self) -> None:
        if self.kind != "fixed" and (self.roll_deg, self.pitch_deg, self.yaw_deg) != (
            0.0,
            -90.0,
            0.0,
        ):
            raise problem("kind", "'fixed' when mount angles are given", self.kind)


@dataclass(frozen=True)
class BoresightConfig(Validated):
    """Small misalignment of the camera in its mount (degrees, same axes as the mount)."""

    roll_deg: float = setting(0.0, lo=-10.0, hi=10.0)
    pitch_deg: float = setting(0.0, lo=-10.0, hi=10.0)
    yaw_deg: float = setting(0.0, lo=-10.0, hi=10.0)


@dataclass(frozen=True)
class CameraConfig(Validated):
    """A camera profile: image size, intrinsics, distortion, mount (DESIGN contract)."""

    width: int = setting(lo=16, hi=20000, doc="pixels")
    height: int = setting(lo=16, hi=20000, doc="pixels")
    hfov_deg: float | None = setting(None, lo=1.0, hi=175.0)
    fx: float | None = setting(None, lo=1.0, hi=1e6)
    fy: float | None = setting(None, lo=1.0, hi=1e6)
    cx: float | None = setting(None, lo=-1e5, hi=1e5)
    cy: float | None = setting(None, lo=-1e5, hi=1e5)
    distortion: tuple[float, ...] = setting((), lo=-10.0, hi=10.0, length=(0, 4, 5, 8))
    mount: MountConfig = field(default_factory=MountConfig)
    boresight: BoresightConfig = field(default_factory=BoresightConfig)
    name: str = ""
    source: str = setting("", doc="where the sensor figures come from")

    @classmethod
    def _parse(cls, data: dict[str, Any], *, source: str, prefix: str) -> dict[str, Any]:
        mount = data.get("mount")
        if isinstance(mount, str):
            if mount not in ("nadir", "gimbal"):
                raise ConfigError(
                    f"{source}: key '{prefix}mount': expected 'nadir', 'gimbal' or a table "
                    f"with roll_deg/pitch_deg/yaw_deg, got {mount!r}"
                )
            data = {**data, "mount": {"kind": mount}}
        return data

    def _check(self) -> None:
        if self.hfov_deg is None and self.fx is None:
            raise problem("hfov_deg", "hfov_deg or fx (one of them)", None)
        if self.hfov_deg is not None and self.fx is not None:
            raise problem("fx", "either hfov_deg or fx, not both", self.fx)
        if self.fx is None and any(v is not None for v in (self.fy, self.cx, self.cy)):
            raise problem("fx", "fx when fy, cx or cy are given", None)


@dataclass(frozen=True)
class DetectionConfig(Validated):
    """Canopy detection: the backend, and the settings of each (see docs/detection.md)."""

    backend: DetectorBackend = "learned"
    weights: str = setting(
        "", doc="learned backend: an ONNX file; empty = the model shipped with fieldcount"
    )
    learned_threshold: float = setting(
        0.25, lo=0.01, hi=0.99, doc="learned backend: lowest centre-heatmap peak that is a crown"
    )
    learned_flips: bool = setting(
        False,
        doc="learned backend: average the heatmap over the image and its three mirror images "
        "(four times the network's time; for orthomosaics, where time matters less)",
    )
    index: Literal["exg", "exgr", "cive", "vari"] = "exg"
    threshold: Literal["otsu", "fixed"] = "otsu"
    threshold_value: float = setting(0.05, lo=-2.0, hi=2.0, doc="index units, for 'fixed'")
    clahe: bool = False  # chromatic ExG ignores brightness; CLAHE helps indices that do not
    clahe_clip: float = setting(2.0, lo=0.1, hi=40.0)
    denoise_ksize: int = setting(3, lo=0, hi=15, doc="median filter size, 0 = off")
    work_scale: float = setting(1.0, lo=0.05, hi=1.0, doc="largest resolution of the heavy steps")
    min_crown_px: float = setting(
        14.0, lo=4.0, hi=200.0, doc="work resolution: the smallest crown spans this many pixels"
    )
    separation: Literal["distance", "blob", "none"] = "distance"
    min_diameter_m: float = setting(0.7, lo=0.02, hi=50.0)
    max_diameter_m: float = setting(
        14.0,
        lo=0.05,
        hi=100.0,
        doc="largest crown: the real oil palm set's crowns are 8-10.6 m (5-95 %), up to 13 m, "
        "and the learned network was trained on them",
    )
    min_circularity: float = setting(0.3, lo=0.0, hi=1.0)
    min_solidity: float = setting(0.6, lo=0.0, hi=1.0)
    blob_min_spacing: float = setting(
        1.8, lo=0.5, hi=6.0, doc="blob mode: crown centres at least this many blob radii apart"
    )
    min_texture: float = setting(
        0.0,
        lo=0.0,
        hi=2.0,
        doc="brightness std / mean inside a crown; 0 = off (default: an evenly lit crown, an "
        "overcast day or a low-bitrate video has no texture)",
    )
    cover_margin: float | None = setting(
        None,
        lo=0.0,
        hi=1.0,
        doc="classical backend, a frame with a ground cover: how far the threshold reaches from "
        "the cover's upper edge (0) toward the cover's mean index (1); None: 0.5 in a video "
        "whose crown heights drop ground-level green (survey.min_height_m), 0 elsewhere",
    )
    edge_margin_px: int = setting(2, lo=0, hi=200)
    relief: bool = setting(
        True,
        doc="a video whose crown heights drop ground-level green (survey.min_height_m): "
        "each frame's heights above the ground from the motion parallax; each canopy "
        "carries its own (the survey drops green they read on the ground and counts a "
        "track seen in few frames that they read standing); classical: on a frame with a "
        "ground cover, canopy is also the vegetation that stands survey.min_height_m above "
        "the ground; learned: a weaker peak (down to 0.4 of learned_threshold) is a crown "
        "where it stands survey.min_height_m up",
    )

    def _check(self) -> None:
        if self.min_diameter_m >= self.max_diameter_m:
            raise problem(
                "max_diameter_m", f"> min_diameter_m ({self.min_diameter_m})", self.max_diameter_m
            )


@dataclass(frozen=True)
class TrackingConfig(Validated):
    """Kalman filter bank, association and track life cycle."""

    motion: Literal["telemetry", "image", "both", "none"] = "both"
    process_noise_px: float = setting(2.0, lo=0.0, hi=1000.0, doc="white-noise accel, px/s^2")
    measurement_sigma_px: float = setting(1.5, lo=0.01, hi=1000.0)
    motion_sigma_px: float = setting(
        3.0, lo=0.0, hi=1000.0, doc="error of the camera-motion warp per frame, px"
    )
    gate: Literal["mahalanobis", "metric"] = "mahalanobis"
    gate_chi2: float = setting(13.8, lo=0.1, hi=1000.0, doc="2-dof chi-square gate")
    gate_px: float = setting(40.0, lo=0.5, hi=5000.0, doc="for gate = 'metric'")
    max_skipped: int = setting(8, lo=0, hi=10000)
    min_hits: int = setting(3, lo=1, hi=1000)
    ground_rules: bool = True  # use the detections' geotags (re-identification, pieces)
    remove_drift: bool = False  # align each frame's geotags to the tracks first (poor GNSS)
    reid_s: float = setting(
        3.0, lo=0.0, hi=60.0, doc="a lost track is found again by ground position this long; 0 off"
    )
    reid_gate_m: float = setting(
        0.5, lo=0.0, hi=50.0, doc="ground gate of re-identification, at least (else half a crown)"
    )
    min_seen_rate: float = setting(
        0.6,
        lo=0.0,
        hi=1.0,
        doc="a track counts if detected in view this often, relative to the flight's median; 0 off",
    )


@dataclass(frozen=True)
class GeolocationConfig(Validated):
    """Ground model and the error budget of each geotag."""

    ground: Literal["flat", "constant", "dem"] = "flat"
    ground_alt_amsl_m: float | None = setting(None, lo=-500.0, hi=9000.0)
    dem_path: str = ""
    attitude_sigma_deg: float = setting(0.5, lo=0.0, hi=20.0)
    sync_sigma_s: float = setting(0.02, lo=0.0, hi=10.0)
    height_sigma_m: float = setting(0.3, lo=0.0, hi=100.0)
    max_pose_gap_s: float = setting(0.5, lo=0.01, hi=60.0)
    crown_height_m: float = setting(
        0.0, lo=0.0, hi=50.0, doc="geotag crowns on a plane this high above the ground; 0 = ground"
    )

    def _check(self) -> None:
        if self.ground == "constant" and self.ground_alt_amsl_m is None:
            raise problem("ground_alt_amsl_m", "a value when ground = 'constant'", None)
        if self.ground == "dem" and not self.dem_path:
            raise problem("dem_path", "a GeoTIFF path when ground = 'dem'", "")


@dataclass(frozen=True)
class SurveyConfig(Validated):
    """Trees from tracks, size classes, merging, grids."""

    small_max_m: float = setting(1.5, lo=0.05, hi=50.0, doc="below: 'small'")
    young_max_m: float = setting(2.5, lo=0.05, hi=50.0, doc="below: 'young', else 'large'")
    merge_radius_m: float | None = setting(None, lo=0.01, hi=50.0, doc="None: from uncertainty")
    min_observations: int = setting(3, lo=1, hi=100000)
    density_cell_m: float = setting(10.0, lo=0.5, hi=10000.0)
    parallax_height: bool = setting(
        True, doc="each crown's height from its motion parallax; geotag it on its own plane"
    )
    min_height_m: float | None = setting(
        0.4,
        lo=0.0,
        hi=50.0,
        doc="drop tracks whose crown is surely lower (ground-level green); None: keep all",
    )
    max_height_sd_m: float = setting(
        0.4, lo=0.01, hi=50.0, doc="a crown height with a larger standard deviation is not used"
    )
    heightless_share: float = setting(
        0.9,
        lo=0.0,
        hi=1.0,
        doc="where this share of trees has a height, drop those without, apart; 1: keep all",
    )

    def _check(self) -> None:
        if self.small_max_m >= self.young_max_m:
            raise problem("young_max_m", f"> small_max_m ({self.small_max_m})", self.young_max_m)

    @property
    def height_filter_m(self) -> float | None:
        """The threshold (m) where the crowns' parallax heights judge the tracks (ground-level
        green dropped): ``min_height_m`` with ``parallax_height`` on; None where they do not
        (``min_height_m`` None or 0: every track counts whatever its height, the user guide's
        way off)."""
        return self.min_height_m if self.parallax_height and self.min_height_m else None


OUTPUT_FORMATS = ("geojson", "csv", "gpkg", "kml", "geotiff", "html")


@dataclass(frozen=True)
class OutputConfig(Validated):
    """Which files the export writes."""

    formats: tuple[str, ...] = setting(OUTPUT_FORMATS, choices=OUTPUT_FORMATS)
    footprint_every: int = setting(5, lo=1, hi=100000, doc="write every Nth frame's footprint")


ZONE_CLASSES = ("small", "young", "large", "none")


@dataclass(frozen=True)
class ZoneRule(Validated):
    """One row of a management-zone rule table: cells that match get ``rate``.

    By density: ``min_per_ha <= density < max_per_ha`` (either bound may be left out). By size
    class: the cell's dominant class equals ``size_class`` ("none": a cell without trees). By
    height: ``min_height_m <= the median crown height of the cell's trees < max_height_m``
    (a cell without a crown height matches no height rule).
    """

    name: str = setting()
    rate: float = setting(lo=0.0, hi=1e9)
    min_per_ha: float | None = setting(None, lo=0.0, hi=1e7)
    max_per_ha: float | None = setting(None, lo=0.0, hi=1e7)
    size_class: str | None = setting(None, choices=ZONE_CLASSES)
    min_height_m: float | None = setting(None, lo=0.0, hi=200.0)
    max_height_m: float | None = setting(None, lo=0.0, hi=200.0)

    def _check(self) -> None:
        if not self.name.strip() or len(self.name) > 80:
            raise problem("name", "a name of 1 to 80 characters", self.name)
        for a, b in (("min_per_ha", "max_per_ha"), ("min_height_m", "max_height_m")):
            lo, hi = getattr(self, a), getattr(self, b)
            if lo is not None and hi is not None and lo >= hi:
                raise problem(b, f"> {a} ({lo})", hi)

    @property
    def by_height(self) -> bool:
        """A rule on the cell's crown height."""
        return self.min_height_m is not None or self.max_height_m is not None


@dataclass(frozen=True)
class ZoneConfig(Validated):
    """Management zones: the grid cells classed by a rule table (``[[zones.rules]]``), each class
    a zone with a rate. No rules: no zones."""

    by: Literal["density", "size_class", "height"] = setting("density")
    unit: str = setting("L/ha", doc="unit of the rate, written beside it")
    default_rate: float = setting(0.0, lo=0.0, hi=1e9, doc="rate where no rule matches")
    rules: tuple[ZoneRule, ...] = setting(())

    @classmethod
    def _parse(cls, data: dict, *, source: str, prefix: str) -> dict:
        rules = data.get("rules")
        if rules is None:
            return data
        if not isinstance(rules, list | tuple):
            raise ConfigError(f"{source}: key '{prefix}rules': expected an array of tables")
        parsed = [
            r
            if isinstance(r, ZoneRule)
            else from_mapping(ZoneRule, r, source=source, prefix=f"{prefix}rules[{i}].")
            for i, r in enumerate(rules)
        ]
        return {**data, "rules": tuple(parsed)}

    def _check(self) -> None:
        names = [r.name for r in self.rules]
        for i, r in enumerate(self.rules):
            if not isinstance(r, ZoneRule):
                raise problem(f"rules[{i}]", "a table with name and rate", r)
            if self.by == "size_class" and r.size_class is None:
                raise problem(f"rules[{i}].size_class", "a size class (zones by size_class)", None)
            if self.by != "size_class" and r.size_class is not None:
                raise problem(
                    f"rules[{i}].size_class", f"no size class (zones by {self.by})", r.size_class
                )
            if self.by == "height" and not r.by_height:
                raise problem(f"rules[{i}].min_height_m", "a height bound (zones by height)", None)
            if self.by != "height" and r.by_height:
                raise problem(
                    f"rules[{i}].min_height_m",
                    f"no height bound (zones by {self.by})",
                    r.min_height_m if r.min_height_m is not None else r.max_height_m,
                )
        if len(set(names)) != len(names):
            raise problem("rules", "distinct rule names", names)


@dataclass(frozen=True)
class Settings(Validated):
    """All pipeline settings (a preset file); the camera comes from its own profile."""

    detection: DetectionConfig = field(default_factory=DetectionConfig)
    tracking: TrackingConfig = field(default_factory=TrackingConfig)
    geolocation: GeolocationConfig = field(default_factory=GeolocationConfig)
    survey: SurveyConfig = field(default_factory=SurveyConfig)
    output: OutputConfig = field(default_factory=OutputConfig)
    zones: ZoneConfig = field(default_factory=ZoneConfig)

    def for_video(self) -> Settings:
        """These settings as a video's frames use them: ``detection.cover_margin`` None made
        ``VIDEO_COVER_MARGIN`` where the crowns' parallax heights drop ground-level green
        (``survey.parallax_height`` on, ``survey.min_height_m`` above 0), else 0."""
        if self.detection.cover_margin is not None:
            return self
        margin = VIDEO_COVER_MARGIN if self.survey.height_filter_m is not None else 0.0
        return dataclasses.replace(
            self, detection=dataclasses.replace(self.detection, cover_margin=margin)
        )


# the classical threshold on a frame with a ground cover, in a video whose heights judge the
# tracks: halfway from the cover's upper edge to its mean index. At the upper edge a crown not
# much greener than the cover is lost (grass 102, classical: recall 0.77); below it the
# cover's brightest patches become blobs too, which stills cannot tell from crowns (the oil
# palm tiles: 12,813 -> 22,504 false detections) and a video's crown heights drop
VIDEO_COVER_MARGIN = 0.5


def resource_path(*parts: str) -> Path:
    """A file shipped with fieldcount (``configs/...``, ``sim_logs/...``).

    Looks in the installed package data first, then in the source checkout.
    """
    pkg = Path(__file__).resolve().parent
    for base in (pkg / "_data", pkg.parent.parent):
        candidate = base.joinpath(*parts)
        if candidate.exists():
            return candidate
    return pkg.parent.parent.joinpath(*parts)


def load_settings(path: str | Path | None = None) -> Settings:
    """Load a pipeline preset (TOML); ``None`` gives the defaults."""
    if path is None:
        return Settings()
    return from_mapping(Settings, read_toml(path), source=str(path))


def load_preset(preset: str | Path | None, backend: str | None = None) -> Settings:
    """The settings of a run: a preset by shipped name (``bare_soil``, ``palms``...) or file
    (None: the defaults), with ``backend`` ('classical' | 'learned') applied when given."""
    st = load_settings(None if preset is None else shipped_or_path(preset, ("configs",), "preset"))
    if backend is not None:
        if backend not in typing.get_args(DetectorBackend):
            raise ConfigError(
                f"detector backend {backend!r}: expected one of "
                f"{', '.join(typing.get_args(DetectorBackend))}"
            )
        det = dataclasses.replace(st.detection, backend=typing.cast(DetectorBackend, backend))
        st = dataclasses.replace(st, detection=det)
    return st


def load_zones(path: str | Path) -> ZoneConfig:
    """A management-zone rule table: a TOML file with a ``[zones]`` table (a preset works too)."""
    data = read_toml(path)
    if "zones" not in data:
        raise ConfigError(f"{path}: expected a [zones] table with [[zones.rules]]")
    return from_mapping(ZoneConfig, data["zones"], source=str(path), prefix="zones.")


def looks_like_path(name_or_path: str | Path) -> bool:
    """True when a command-line argument is meant as a file: it has a suffix (``x.toml``) or
    a folder separator (``./x``, ``a/b``). A bare word (``calm``) is a shipped name."""
    if isinstance(name_or_path, Path):
        return True
    p = Path(name_or_path)
    return p.suffix != "" or len(p.parts) != 1 or "/" in name_or_path or "\\" in name_or_path


def shipped_or_path(name_or_path: str | Path, folder: tuple[str, ...], what: str) -> Path:
    """Resolve a shipped resource name (``calm``, ``sony_dsc_h90``) or a file path.

    A bare word names the file ``<folder>/<word>.toml`` shipped with fieldcount, whatever
    folders or files of that name lie in the working directory (``fieldcount demo`` leaves a
    ``demo/`` folder behind, which must not hide the shipped ``demo`` scenario). A bare word
    that is both a shipped name and an existing file here is ambiguous: an error naming both.
    A bare word with no shipped file of that name is taken as a path (an extensionless file).
    """
    if looks_like_path(name_or_path):
        return Path(name_or_path)
    word = str(name_or_path)
    shipped = resource_path(*folder, f"{word}.toml")
    local = Path(word)
    if shipped.is_file():
        if local.is_file():
            raise ConfigError(
                f"{word}: ambiguous {what}: both the shipped {shipped} and the file ./{word}; "
                f"write ./{word} for the file"
            )
        return shipped
    if local.exists():
        return local
    names = sorted(q.stem for q in resource_path(*folder).glob("*.toml"))
    raise ConfigError(
        f"{word}: no shipped {what} of that name (shipped: {', '.join(names)}) and no such file"
    )


def load_camera(path_or_name: str | Path) -> CameraConfig:
    """Load a camera profile from a TOML file with a ``[camera]`` table, or by the name of a
    profile shipped in ``configs/cameras/`` (for example ``sony_dsc_h90``); see
    :func:`shipped_or_path` for how a bare word and a path are told apart."""
    p = shipped_or_path(path_or_name, ("configs", "cameras"), "camera profile")
    data = read_toml(p)
    if set(data) != {"camera"}:
        extra = sorted(set(data) - {"camera"})
        raise ConfigError(
            f"{p}: expected one [camera] table"
            + (f", found unknown key '{extra[0]}'" if extra else ", found none")
        )
    return from_mapping(CameraConfig, data["camera"], source=str(p), prefix="camera.")
