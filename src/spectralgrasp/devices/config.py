"""The hardware configuration: one TOML file that picks, per device, the simulator or a real driver.

    [camera]                       # the PRISM's line camera
    kind = "aravis"                # "sim" | "aravis" (GenICam: GigE Vision / USB3 Vision)
    device = "192.168.10.20"       # Aravis id, IP address or serial; omit for the first camera found
    pixel_format = "Mono12"
    region = [0, 0, 640, 224]      # offset_x, offset_y, width, height (height = number of bands)
    wavelength_range_nm = [935.0, 1720.0]   # or wavelength_nm = [...], one per band
    timestamp = "servo"            # "device" (PTP camera clock) | "host" | "servo" (host, mapped to the
                                   # servo controller's clock at connect: TcpScanServo.clock_offset_s)

    [servo]                        # the prism's servo + encoder
    kind = "tcp"                   # "sim" | "tcp" (SGSERVO/1)
    host = "192.168.10.30"
    port = 5020

    [suction]                      # the Bernoulli cup's valve
    kind = "modbus"                # "sim" | "modbus"
    url = "serial:///dev/ttyUSB0?baudrate=38400&parity=E"
    device_id = 1
    coil = 0
    part_present_input = 0         # optional: the cup's pressure switch on a digital input

    [prism]                        # optional: nominal geometry (cube/geometry.py) + acquisition
    working_height_mm = 348.0
    speed_rpm = 3.0

    [robot]                        # the arm
    kind = "tcp"                   # "sim" (the cell's simulated arm) | "tcp" (SGARM/1)
    host = "192.168.10.40"
    port = 5030
    calibration = "robot.json"     # table frame -> robot base (spectralgrasp calibrate robot); the
                                   # sorting loop (hw sort) refuses a real arm without it

Every section is optional (default: `kind = "sim"`). `load_config` reads and validates the file;
every error is a FieldError naming the key (`servo.port`), what is wrong, and the fix (for a
misspelt key, the key it probably meant). Nothing connects here: `open_device` builds a driver
from a validated section and `devices.check.check_devices` connects to each and reports.

The simulated camera and the simulated servo share one simulated clock, so they go together:
`camera.kind = "sim"` needs `servo.kind = "sim"` and the reverse.
"""

from __future__ import annotations

import difflib
import math
import os
import tomllib
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

from spectralgrasp.cube.geometry import WORKING_HEIGHT_MM
from spectralgrasp.errors import FieldError

SECTIONS = ("camera", "servo", "suction", "robot")
PRISM = "prism"  # optional: the rig's nominal geometry and the acquisition settings for `hw scan`


def _port(v: Any) -> str | None:
    return None if isinstance(v, int) and 0 < v < 65536 else "must be a TCP port, an int in 1..65535"


def _positive(limit: float) -> Callable[[Any], str | None]:
    def check(v: Any) -> str | None:
        return None if math.isfinite(v) and 0 < v <= limit else f"must be in (0, {limit:g}]"

    return check


def _int_range(lo: int, hi: int) -> Callable[[Any], str | None]:
    return lambda v: None if lo <= v <= hi else f"must be in {lo}..{hi}"


def _one_of(*allowed: str) -> Callable[[Any], str | None]:
    return lambda v: None if v in allowed else f"must be one of {', '.join(repr(a) for a in allowed)}"


def _finite(v: Any) -> str | None:
    return None if math.isfinite(v) else "must be a finite number"


def _region(v: Any) -> str | None:
    ok = (
        len(v) == 4
        and all(isinstance(x, int) and not isinstance(x, bool) and x >= 0 for x in v)
        and v[2] >= 1
        and v[3] >= 1
    )
    return None if ok else "must be [offset_x, offset_y, width, height], non-negative ints, width/height >= 1"


def _wl_range(v: Any) -> str | None:
    ok = len(v) == 2 and all(isinstance(x, (int, float)) and math.isfinite(x) for x in v) and 0 < v[0] < v[1]
    return None if ok else "must be [first_nm, last_nm] with 0 < first < last"


def _wl_list(v: Any) -> str | None:
    ok = (
        len(v) >= 1
        and all(isinstance(x, (int, float)) and math.isfinite(x) and x > 0 for x in v)
        and all(b > a for a, b in zip(v, v[1:]))
    )
    return None if ok else "must be a non-empty list of increasing wavelengths in nm"


@dataclass(frozen=True)
class _Key:
    types: tuple[type, ...]
    default: Any = None  # None: optional without default
    check: Callable[[Any], str | None] | None = None
    example: str = ""
    required: bool = False


_NUM = (int, float)
# (section, kind) -> its keys. `kind` itself is handled separately.
SCHEMA: dict[tuple[str, str], dict[str, _Key]] = {
    ("camera", "sim"): {
        "quick": _Key((bool,), False, None, "true (24 bands x 64 px) or false (the full VNIR camera)"),
        "seed": _Key((int,), 0, _int_range(0, 2**32 - 1), "0"),
    },
    ("camera", "aravis"): {
        "device": _Key((str,), None, None, '"192.168.10.20" (or omit: the first camera found)'),
        "pixel_format": _Key((str,), "Mono12", _one_of("Mono8", "Mono10", "Mono12", "Mono14", "Mono16"), '"Mono12"'),
        "region": _Key((list,), None, _region, "[0, 0, 640, 224]"),
        "wavelength_nm": _Key((list,), None, _wl_list, "[935.0, 938.5, ...] one per band"),
        "wavelength_range_nm": _Key((list,), None, _wl_range, "[935.0, 1720.0] (bands spread evenly)"),
        "timestamp": _Key((str,), "host", _one_of("device", "host", "servo"), '"servo"'),
        "timestamp_offset_s": _Key(_NUM, 0.0, _finite, "0.0"),
        "saturation_dn": _Key((int,), None, _int_range(1, 65535), "4095"),
    },
    ("servo", "sim"): {},
    ("servo", "tcp"): {
        "host": _Key((str,), None, None, '"192.168.10.30"', required=True),
        "port": _Key((int,), None, _port, "5020", required=True),
        "timeout_s": _Key(_NUM, 1.0, _positive(60.0), "1.0"),
    },
    ("suction", "sim"): {},
    ("suction", "modbus"): {
        "url": _Key(
            (str,),
            None,
            None,
            '"serial:///dev/ttyUSB0?baudrate=38400&parity=E" or "rtu+tcp://HOST:PORT"',
            required=True,
        ),
        "device_id": _Key((int,), 1, _int_range(1, 247), "1"),
        "coil": _Key((int,), 0, _int_range(0, 65535), "0"),
        "timeout_s": _Key(_NUM, 0.5, _positive(60.0), "0.5"),
        "retries": _Key((int,), 2, _int_range(0, 10), "2"),
        "part_present_input": _Key(
            (int,), None, _int_range(0, 65535), "0 (the board's digital input the cup's pressure switch is wired to)"
        ),
    },
    ("robot", "sim"): {},
    ("robot", "tcp"): {
        "host": _Key((str,), None, None, '"192.168.10.40"', required=True),
        "port": _Key((int,), None, _port, "5030", required=True),
        "timeout_s": _Key(_NUM, 0.5, _positive(60.0), "0.5"),
        "state_timeout_s": _Key(_NUM, 0.1, _positive(10.0), "0.1"),
        "calibration": _Key(
            (str,), None, None, '"robot.json" (from spectralgrasp calibrate robot; relative to this file)'
        ),
    },
}


# [prism]: PrismGeometry fields (width_px comes from the camera) and AcquisitionConfig fields.
PRISM_KEYS: dict[str, _Key] = {
    "facets": _Key((int,), None, _int_range(3, 64), "10"),
    "circumradius_mm": _Key(_NUM, None, _positive(2000.0), "73.5"),
    "camera_axis_height_mm": _Key(_NUM, None, _finite, "-51.97"),
    "camera_distance_mm": _Key(_NUM, None, _positive(10000.0), "150.0"),
    "working_height_mm": _Key(_NUM, None, _positive(10000.0), f"{WORKING_HEIGHT_MM}"),
    "nadir_pixel_mm": _Key(_NUM, None, _positive(100.0), "0.6067"),
    "optical_center_px": _Key(_NUM, None, _finite, "319.5 (default: the middle column)"),
    "rows": _Key((int,), None, _int_range(2, 1_000_000), "871"),
    "speed_rpm": _Key(_NUM, 3.0, _positive(60.0), "3.0"),
    "exposure_s": _Key(_NUM, 0.002, _positive(1.0), "0.002"),
    "n_dark": _Key((int,), 16, _int_range(1, 10000), "16"),
    "n_white": _Key((int,), 32, _int_range(1, 10000), "32"),
    "white_mode": _Key((str,), "static", _one_of("static", "sweep"), '"static"'),
}


@dataclass(frozen=True)
class DeviceConfig:
    """One validated section: which driver (`kind`) and its settings (defaults filled in)."""

    section: str
    kind: str
    settings: Mapping[str, Any] = field(default_factory=lambda: MappingProxyType({}))

    def get(self, key: str) -> Any:
        return self.settings.get(key)


@dataclass(frozen=True)
class HardwareConfig:
    camera: DeviceConfig = DeviceConfig("camera", "sim", MappingProxyType({"quick": False, "seed": 0}))
    servo: DeviceConfig = DeviceConfig("servo", "sim")
    suction: DeviceConfig = DeviceConfig("suction", "sim")
    robot: DeviceConfig = DeviceConfig("robot", "sim")
    source: str = "(defaults)"
    prism: Mapping[str, Any] = field(
        default_factory=lambda: MappingProxyType({k: v.default for k, v in PRISM_KEYS.items() if v.default is not None})
    )

    def devices(self) -> tuple[DeviceConfig, ...]:
        return (self.camera, self.servo, self.suction, self.robot)


def _suggest(word: str, options) -> str:
    close = difflib.get_close_matches(word, list(options), n=1)
    return f"did you mean '{close[0]}'? " if close else ""


def _type_name(types: tuple[type, ...]) -> str:
    names = {bool: "true/false", int: "an integer", float: "a number", str: "a string", list: "a list"}
    return " or ".join(dict.fromkeys(names.get(t, t.__name__) for t in types))


def _section(src: str, name: str, raw: Any) -> DeviceConfig:
    if not isinstance(raw, dict):
        raise FieldError(src, name, f"is {type(raw).__name__}, expected a table", f'write it as [{name}] kind = "sim"')
    kinds = sorted(k for s, k in SCHEMA if s == name)
    kind = raw.get("kind", "sim")
    if not isinstance(kind, str) or (name, kind) not in SCHEMA:
        hint = _suggest(kind, kinds) if isinstance(kind, str) else ""
        raise FieldError(
            src,
            f"{name}.kind",
            f"{kind!r} is not a known {name} driver",
            f"{hint}use one of {', '.join(repr(k) for k in kinds)}",
        )
    settings = _settings(src, name, kind, SCHEMA[(name, kind)], raw)
    if kind == "aravis":
        _check_camera(src, settings)
    if kind == "modbus":
        from spectralgrasp.devices.suction_modbus import parse_modbus_url

        parse_modbus_url(settings["url"], src, "suction.url")
    return DeviceConfig(name, kind, MappingProxyType(settings))


def _settings(src: str, name: str, kind: str | None, keys: dict[str, _Key], raw: dict) -> dict[str, Any]:
    """Validate one table's keys against `keys`; fill in defaults."""
    settings: dict[str, Any] = {}
    for key, value in raw.items():
        if key == "kind" and kind is not None:
            continue
        if key not in keys:
            other = [k for (s, kd), ks in SCHEMA.items() if s == name and kd != kind for k in ks if k == key]
            why = f"belongs to another kind of {name}; " if other else _suggest(key, keys)
            allowed = ", ".join(keys) or "none besides kind"
            where = f"for {name}.kind = {kind!r}" if kind is not None else f"in [{name}]"
            raise FieldError(src, f"{name}.{key}", f"unknown key {where}", f"{why}keys here: {allowed}")
        spec = keys[key]
        is_bool = isinstance(value, bool)
        if not isinstance(value, spec.types) or (is_bool and bool not in spec.types):
            raise FieldError(
                src,
                f"{name}.{key}",
                f"{value!r} is {type(value).__name__}, expected {_type_name(spec.types)}",
                f"e.g. {key} = {spec.example}",
            )
        problem = spec.check(value) if spec.check else None
        if problem:
            raise FieldError(src, f"{name}.{key}", f"{value!r} {problem}", f"e.g. {key} = {spec.example}")
        settings[key] = value
    for key, spec in keys.items():
        if key not in settings:
            if spec.required:
                raise FieldError(
                    src, f"{name}.{key}", f"missing (needed for {name}.kind = {kind!r})", f"add {key} = {spec.example}"
                )
            if spec.default is not None:
                settings[key] = spec.default
    return settings


def _check_camera(src: str, s: dict[str, Any]) -> None:
    has_list, has_range = "wavelength_nm" in s, "wavelength_range_nm" in s
    if has_list == has_range:
        raise FieldError(
            src,
            "camera.wavelength_nm",
            "give exactly one of wavelength_nm and wavelength_range_nm"
            if has_list
            else "missing: GenICam does not report the bands' wavelengths",
            "copy them from the camera's calibration sheet: wavelength_nm = [...] (one per band) or "
            "wavelength_range_nm = [first, last] with region's height bands",
        )
    if has_range and "region" not in s:
        raise FieldError(
            src,
            "camera.region",
            "missing: wavelength_range_nm needs the number of bands",
            "add region = [offset_x, offset_y, width, n_bands]",
        )
    if has_list and "region" in s and s["region"][3] != len(s["wavelength_nm"]):
        raise FieldError(
            src,
            "camera.wavelength_nm",
            f"{len(s['wavelength_nm'])} wavelengths for a region {s['region'][3]} rows high",
            "one wavelength per band (region's height)",
        )


def parse_config(doc: Any, source: str = "hardware configuration") -> HardwareConfig:
    """Validate a parsed TOML document; FieldError names the first bad key."""
    if not isinstance(doc, dict):
        raise FieldError(source, "(top level)", "is not a table", "start with [camera], [servo], ...")
    for name in doc:
        if name not in SECTIONS + (PRISM,):
            raise FieldError(
                source,
                name or '""',
                "unknown section",
                f"{_suggest(name, SECTIONS + (PRISM,))}sections: {', '.join(SECTIONS + (PRISM,))}",
            )
    got: dict[str, Any] = {name: _section(source, name, doc[name]) for name in SECTIONS if name in doc}
    if PRISM in doc:
        if not isinstance(doc[PRISM], dict):
            raise FieldError(
                source,
                PRISM,
                f"is {type(doc[PRISM]).__name__}, expected a table",
                "write it as [prism] working_height_mm = 348.0 ...",
            )
        got["prism"] = MappingProxyType(_settings(source, PRISM, None, PRISM_KEYS, doc[PRISM]))
    cfg = HardwareConfig(**got, source=source)
    if (cfg.camera.kind == "sim") != (cfg.servo.kind == "sim"):
        sim, real = ("camera", "servo") if cfg.camera.kind == "sim" else ("servo", "camera")
        raise FieldError(
            source,
            f"{real}.kind",
            f"the simulated {sim} needs the simulated {real} (they share one simulated clock)",
            'set both camera.kind and servo.kind to "sim", or both to real drivers',
        )
    return cfg


def load_config(path: str | os.PathLike) -> HardwareConfig:
    """Read and validate a hardware configuration TOML file."""
    src = str(path)
    try:
        with open(path, "rb") as f:
            doc = tomllib.load(f)
    except FileNotFoundError:
        raise FieldError(
            src, "(file)", "does not exist", "pass the path of your hardware TOML (see docs/hardware.md for an example)"
        ) from None
    except IsADirectoryError:
        raise FieldError(src, "(file)", "is a folder", "pass the TOML file itself") from None
    except OSError as e:
        raise FieldError(src, "(file)", f"cannot be read ({e.strerror})", "check its permissions") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
        raise FieldError(
            src, "(syntax)", f"not valid TOML: {e}", "fix the line it names (strings need quotes)"
        ) from None
    return parse_config(doc, src)
