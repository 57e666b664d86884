"""Typed, validated settings of the comfort estimator and the car-body model.

One table, :data:`PARAMETERS`, lists every parameter of the package under its contract name
(``group.name_unit``, SI units), with its default, range and description. The ROS node declares
its parameters from it, the command line parses ``--set NAME=VALUE`` against it, the names of a
params file are checked against it (:func:`load_params_file`), and ``config/comfort.yaml``
mirrors it. The values themselves travel as frozen dataclasses, one per group
(:class:`CarParams`, :class:`SuspensionParams`, ...), gathered in :class:`Settings`.
Every constructor validates its values and raises :class:`~.errors.ParameterError` naming the
parameter and the offending value.
"""

from __future__ import annotations

import dataclasses
import math
import operator
import re
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, cast

from .errors import ParameterError
from .track_spectrum import OMEGA_C_RAD_M, OMEGA_R_RAD_M, ORE_MID_A_V_M_RAD

Value = float | int | bool | str | tuple[float, ...]


@dataclass(frozen=True)
class ParameterSpec:
    """Description and range of one parameter.

    ``kind`` is one of ``"float"``, ``"int"``, ``"bool"``, ``"str"``, ``"float_array"``.
    Ranges are inclusive unless ``exclusive_minimum`` is set; for arrays they bound each
    element, and ``length`` bounds the number of elements.
    """

    name: str
    kind: str
    default: Value
    description: str
    unit: str = ""
    minimum: float | None = None
    maximum: float | None = None
    exclusive_minimum: bool = False
    choices: tuple[str, ...] = ()
    length: tuple[int, int] = (0, 0)
    read_only: bool = False

    @property
    def group(self) -> str:
        return self.name.split(".")[0] if "." in self.name else ""

    @property
    def field_name(self) -> str:
        return self.name.split(".", 1)[1] if "." in self.name else self.name

    def coerce(self, value: Any) -> Value:
        """Return ``value`` converted to this parameter's type and checked against its range.

        Strings are parsed (``"0.02"``, ``"true"``, ``"[1, 30]"``), so that command-line
        values and YAML values go through the same path.
        """
        if self.kind == "bool":
            if isinstance(value, str) and value.strip().lower() in ("true", "false"):
                return value.strip().lower() == "true"
            if not isinstance(value, bool):
                raise ParameterError(self.name, value, "must be true or false")
            return value
        if self.kind == "str":
            if not isinstance(value, str):
                raise ParameterError(self.name, value, "must be a string")
            if self.choices and value not in self.choices:
                raise ParameterError(self.name, value, f"must be one of {list(self.choices)}")
            return value
        if self.kind == "float_array":
            items = _parse_array(self.name, value)
            lo, hi = self.length
            if not lo <= len(items) <= hi:
                raise ParameterError(
                    self.name, value, f"must have between {lo} and {hi} elements"
                )
            return tuple(self._check_number(_to_float(self.name, v), value) for v in items)
        if self.kind == "int":
            number = _to_int(self.name, value)
            return int(self._check_number(number, value))
        return self._check_number(_to_float(self.name, value), value)

    def _check_number(self, number: float, shown: Any) -> float:
        if not math.isfinite(number):
            raise ParameterError(self.name, shown, "must be a finite number")
        if self.minimum is not None:
            if self.exclusive_minimum and number <= self.minimum:
                raise ParameterError(self.name, shown, f"must be > {self.minimum:g}{self._u}")
            if number < self.minimum:
                raise ParameterError(self.name, shown, f"must be >= {self.minimum:g}{self._u}")
        if self.maximum is not None and number > self.maximum:
            raise ParameterError(self.name, shown, f"must be <= {self.maximum:g}{self._u}")
        return number

    @property
    def _u(self) -> str:
        return f" {self.unit}" if self.unit else ""


def _number_text(name: str, value: str, expected: str) -> str:
    """``value`` stripped, for ``float()`` or ``int()``, which both take ``1_3`` for 13.

    Raises
    ------
    ParameterError
        ``value`` holds a ``_``: on a command line or in a params file that is a typo (for
        ``1.3``, say), not a digit separator.
    """
    text = value.strip()
    if "_" in text:
        raise ParameterError(name, value, f"must be {expected} written without '_'")
    return text


def _to_float(name: str, value: Any) -> float:
    if isinstance(value, bool):
        raise ParameterError(name, value, "must be a number")
    if isinstance(value, str):
        text = _number_text(name, value, "a number")
        try:
            return float(text)
        except ValueError:
            raise ParameterError(name, value, "must be a number") from None
    if isinstance(value, int | float):
        return float(value)
    try:
        return float(value)  # numpy scalars
    except (TypeError, ValueError):
        raise ParameterError(name, value, "must be a number") from None


def _to_int(name: str, value: Any) -> int:
    """The value of an integer parameter, from ``--set`` text or a params file alike.

    A float is refused even when whole (``6.0``), as rclpy refuses a double for an integer
    parameter and ``int("6.0")`` fails for the command line.

    Raises
    ------
    ParameterError
        ``value`` is not an integer (or the text of one), naming the parameter and the value.
    """
    if isinstance(value, str):
        text = _number_text(name, value, "an integer")
        try:
            return int(text)
        except ValueError:
            raise ParameterError(name, value, "must be an integer") from None
    if isinstance(value, bool):
        raise ParameterError(name, value, "must be an integer")
    try:
        return operator.index(value)  # int and numpy integers; not floats
    except TypeError:
        raise ParameterError(name, value, "must be an integer") from None


def _parse_array(name: str, value: Any) -> list[Any]:
    if isinstance(value, str):
        text = value.strip().removeprefix("[").removesuffix("]").strip()
        if not text:
            return []
        items = [p.strip() for p in text.split(",")]
        if not all(items):
            raise ParameterError(name, value, "has an empty item (two commas in a row, or one "
                                 "at an end)")
        return items
    if isinstance(value, Iterable):
        return list(value)
    raise ParameterError(name, value, "must be a list of numbers")


def _spec(name: str, kind: str, default: Value, description: str, **kw: Any) -> ParameterSpec:
    return ParameterSpec(name=name, kind=kind, default=default, description=description, **kw)


def default_positions_m(length_m: float, points: int = 9) -> tuple[float, ...]:
    """The default comfort positions: ``points`` evenly spaced from 0 to ``length_m``."""
    return tuple(length_m * i / (points - 1) for i in range(points))


DEFAULT_POSITIONS_M: tuple[float, ...] = default_positions_m(13.0)
#: Highest speed the package takes for a train, m/s (720 km/h; the fastest rail vehicles run
#: below 170 m/s): the ceiling of ``speed.fixed_mps``; segments at a higher measured or
#: delay-estimated speed are not used (``"high_speed"``).
MAX_SPEED_MPS = 200.0

#: Every parameter of the package, by contract name (SPEC section 4), in declaration order.
PARAMETERS: dict[str, ParameterSpec] = {
    s.name: s
    for s in (
        _spec("car.length_m", "float", 13.0, "Distance l between the two supports (bogie "
              "pivots) of the car body, modelled as a free-free beam", unit="m",
              minimum=1.0, maximum=100.0),
        _spec("car.mass_kg", "float", 13370.0, "Car-body mass m, uniformly distributed",
              unit="kg", minimum=100.0, maximum=1.0e6),
        _spec("suspension.bounce_frequency_hz", "float", 1.3, "Rigid bounce frequency f_b "
              "of the body on its suspension; sets k = m (2 pi f_b)^2 / 2 per end", unit="Hz",
              minimum=0.05, maximum=20.0),
        _spec("suspension.damping_ratio", "float", 0.05, "Bounce damping ratio xi_b; sets "
              "c = xi_b sqrt(2 k m) per end", minimum=0.001, maximum=2.0),
        _spec("structure.rigid", "bool", False, "Rigid car body: drop all bending modes"),
        _spec("structure.first_bending_frequency_hz", "float", 8.0, "First free-free "
              "bending frequency f3 of the body; sets the second moment of area", unit="Hz",
              minimum=0.5, maximum=1.0e7),
        _spec("structure.storage_modulus_pa", "float", 70.0e9, "Storage modulus E_r of the "
              "structural material", unit="Pa", minimum=1.0e6, maximum=1.0e13),
        _spec("structure.loss_factor", "float", 0.01, "Structural loss factor eta "
              "(E = E_r (1 + i eta))", minimum=0.0, maximum=2.0),
        _spec("structure.flexible_modes", "int", 6, "Number of free-free bending modes kept",
              minimum=0, maximum=40),
        _spec("structure.damping_model", "str", "complex", "Structural damping model: "
              "complex modulus or equivalent viscous (Kelvin-Voigt)",
              choices=("complex", "viscous")),
        _spec("track.a_v_m_rad", "float", ORE_MID_A_V_M_RAD, "ORE track level A_v used by studies "
              "(not by the live estimate)", unit="m rad", minimum=0.0, maximum=1.0e-3,
              exclusive_minimum=True),
        _spec("track.omega_c_rad_m", "float", OMEGA_C_RAD_M,
              "ORE corner spatial frequency Omega_c",
              unit="rad/m", minimum=0.0, maximum=100.0, exclusive_minimum=True),
        _spec("track.omega_r_rad_m", "float", OMEGA_R_RAD_M,
              "ORE corner spatial frequency Omega_r",
              unit="rad/m", minimum=0.0, maximum=100.0, exclusive_minimum=True),
        _spec("comfort.positions_m", "float_array", DEFAULT_POSITIONS_M, "Positions along "
              "the car (from the front support) where c_I is predicted", unit="m",
              minimum=0.0, maximum=100.0, length=(1, 101)),
        _spec("comfort.f_max_hz", "float", 30.0, "Upper limit of the comfort integral",
              unit="Hz", minimum=1.0, maximum=100.0),
        _spec("comfort.n_mv_window_s", "float", 300.0, "Window of the EN 12299 vertical N_MV "
              "(95th percentile of the 5 s rms values of the last n_mv_window_s)", unit="s",
              minimum=5.0, maximum=3600.0),
        _spec("estimation.segment_s", "float", 4.0, "Welch segment length", unit="s",
              minimum=0.25, maximum=120.0, read_only=True),
        _spec("estimation.overlap", "float", 0.5, "Welch overlap fraction of consecutive "
              "segments", minimum=0.0, maximum=0.9, read_only=True),
        _spec("estimation.window_s", "float", 60.0, "Averaging window: segments of the last "
              "window_s seconds make the estimate", unit="s", minimum=1.0, maximum=3600.0),
        _spec("estimation.band_hz", "float_array", (1.0, 30.0), "Temporal-frequency band "
              "[low, high] of the A_v fit", unit="Hz", minimum=0.01, maximum=1000.0,
              length=(2, 2)),
        _spec("estimation.min_speed_mps", "float", 5.0, "Segments slower than this are not "
              "used", unit="m/s", minimum=0.0, maximum=MAX_SPEED_MPS),
        _spec("speed.source", "str", "topic", "Where the speed comes from: the speed topic, "
              "speed.fixed_mps, or the front/rear delay", choices=("topic", "fixed", "delay")),
        _spec("speed.fixed_mps", "float", 83.333, "Speed when speed.source is fixed, and for "
              "studies", unit="m/s", minimum=0.0, maximum=MAX_SPEED_MPS, exclusive_minimum=True),
        _spec("car_body.positions_m", "float_array", (), "Positions (from the front "
              "support) of the car-body accelerometers car_body/imu_<i>; empty: none",
              unit="m", minimum=0.0, maximum=100.0, length=(0, 16), read_only=True),
        _spec("car_body.validation_tolerance", "float", 0.2, "Predicted over measured c_I "
              "farther than this from 1 at a car-body position makes the validation WARN",
              minimum=0.0, maximum=10.0, exclusive_minimum=True),
        _spec("car_body.use_identified", "bool", False, "Predict with the car identified from "
              "the car-body accelerometers instead of the configured one"),
        _spec("publish_period_s", "float", 1.0, "Output period (data time)", unit="s",
              minimum=0.05, maximum=60.0),
        _spec("sections.length_m", "float", 200.0, "Length of the sections of sections.csv "
              "written by replay (the EN 13848-5 section is 200 m)", unit="m", minimum=1.0,
              maximum=1.0e6),
    )
}


def _default(name: str) -> Any:
    """The default of parameter ``name``, as the table states it (the group dataclasses take
    their field defaults from here, so that each default is written once)."""
    return PARAMETERS[name].default


def _fields(group: str) -> dict[str, ParameterSpec]:
    return {s.field_name: s for s in PARAMETERS.values() if s.group == group}


class _Group:
    """Mixin: validate every field of a frozen group dataclass against :data:`PARAMETERS`."""

    _group: str = ""

    def __post_init__(self) -> None:
        for name, spec in _fields(self._group).items():
            object.__setattr__(self, name, spec.coerce(getattr(self, name)))


@dataclass(frozen=True)
class CarParams(_Group):
    """Car-body geometry and mass."""

    _group = "car"
    length_m: float = _default("car.length_m")
    mass_kg: float = _default("car.mass_kg")

    @property
    def mass_per_length_kg_m(self) -> float:
        return self.mass_kg / self.length_m


@dataclass(frozen=True)
class SuspensionParams(_Group):
    """Secondary suspension, one spring and damper at each end."""

    _group = "suspension"
    bounce_frequency_hz: float = _default("suspension.bounce_frequency_hz")
    damping_ratio: float = _default("suspension.damping_ratio")

    def stiffness_n_m(self, mass_kg: float) -> float:
        """k = m (2 pi f_b)^2 / 2 per support."""
        return mass_kg * (2.0 * math.pi * self.bounce_frequency_hz) ** 2 / 2.0

    def damping_n_s_m(self, mass_kg: float) -> float:
        """c = xi_b sqrt(2 k m) per support."""
        return self.damping_ratio * math.sqrt(2.0 * self.stiffness_n_m(mass_kg) * mass_kg)


@dataclass(frozen=True)
class StructureParams(_Group):
    """Car-body structure: bending stiffness and structural damping."""

    _group = "structure"
    rigid: bool = _default("structure.rigid")
    first_bending_frequency_hz: float = _default("structure.first_bending_frequency_hz")
    storage_modulus_pa: float = _default("structure.storage_modulus_pa")
    loss_factor: float = _default("structure.loss_factor")
    flexible_modes: int = _default("structure.flexible_modes")
    damping_model: str = _default("structure.damping_model")

    def __post_init__(self) -> None:
        super().__post_init__()
        if not self.rigid and self.flexible_modes == 0:
            raise ParameterError(
                "structure.flexible_modes", 0, "a flexible car (structure.rigid=false) "
                "needs at least one bending mode",
            )

    @property
    def bending_modes(self) -> int:
        """Number of bending modes actually used (0 for a rigid car)."""
        return 0 if self.rigid else self.flexible_modes


@dataclass(frozen=True)
class TrackParams(_Group):
    """ORE B176 vertical irregularity spectrum."""

    _group = "track"
    a_v_m_rad: float = _default("track.a_v_m_rad")
    omega_c_rad_m: float = _default("track.omega_c_rad_m")
    omega_r_rad_m: float = _default("track.omega_r_rad_m")

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.omega_r_rad_m >= self.omega_c_rad_m:
            raise ParameterError(
                "track.omega_r_rad_m", self.omega_r_rad_m,
                f"must be below track.omega_c_rad_m={self.omega_c_rad_m:g}",
            )


@dataclass(frozen=True)
class ComfortParams(_Group):
    """Where and how the comfort index is evaluated."""

    _group = "comfort"
    positions_m: tuple[float, ...] = _default("comfort.positions_m")
    f_max_hz: float = _default("comfort.f_max_hz")
    n_mv_window_s: float = _default("comfort.n_mv_window_s")


#: fewest Welch segments, of the two journal boxes together, that make an estimate
MIN_SEGMENTS = 3

#: segments of one journal box for :data:`MIN_SEGMENTS` of the two
_SEGMENTS_PER_BOX = math.ceil(MIN_SEGMENTS / 2)

#: The rules between parameters that the settings' checks below enforce, in words, on each
#: parameter they involve (what ``ros2 param describe`` shows beside its own range).
CROSS_RULES: dict[str, str] = {
    "comfort.positions_m": "each position within [0, car.length_m], none given twice",
    "car_body.positions_m": "each position within [0, car.length_m], none given twice",
    "car.length_m": "at least the largest of comfort.positions_m and car_body.positions_m",
    "estimation.window_s": (f"long enough to hold {_SEGMENTS_PER_BOX} segments of each journal "
                            "box: at least estimation.segment_s x (1 + (1 - "
                            f"estimation.overlap) x {_SEGMENTS_PER_BOX - 1})"),
    "estimation.band_hz": "[low, high] with low < high",
    "track.omega_r_rad_m": "must be below track.omega_c_rad_m",
    "track.omega_c_rad_m": "must be above track.omega_r_rad_m",
    "structure.flexible_modes": "at least 1 unless structure.rigid is true",
}


@dataclass(frozen=True)
class EstimationParams(_Group):
    """Streaming Welch estimation and A_v fit."""

    _group = "estimation"
    segment_s: float = _default("estimation.segment_s")
    overlap: float = _default("estimation.overlap")
    window_s: float = _default("estimation.window_s")
    band_hz: tuple[float, ...] = _default("estimation.band_hz")
    min_speed_mps: float = _default("estimation.min_speed_mps")

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.window_s < self.min_data_s:
            # a shorter window could never hold the segments an estimate needs
            raise ParameterError(
                "estimation.window_s", self.window_s,
                f"must be at least {self.min_data_s:g} s: an estimate needs {MIN_SEGMENTS} "
                f"segments of the two journal boxes together, {self.segments_per_box} of one "
                f"box (estimation.segment_s={self.segment_s:g} s, one every {self.hop_s:g} s)",
            )
        if self.band_hz[0] >= self.band_hz[1]:
            raise ParameterError(
                "estimation.band_hz", list(self.band_hz), "low edge must be below high edge"
            )

    @property
    def hop_s(self) -> float:
        """Time between the starts of consecutive segments."""
        return self.segment_s * (1.0 - self.overlap)

    @property
    def segments_per_box(self) -> int:
        """Segments one journal box must give for :data:`MIN_SEGMENTS` of the two."""
        return _SEGMENTS_PER_BOX

    @property
    def segments_in_window(self) -> int:
        """Welch segments a full window holds, both journal boxes together."""
        per_box = max(1, int(math.floor((self.window_s - self.segment_s) / self.hop_s + 1e-9))
                      + 1)
        return 2 * per_box

    @property
    def min_data_s(self) -> float:
        """The data (of both boxes) that holds :attr:`segments_per_box` segments, s."""
        return self.segment_s + (self.segments_per_box - 1) * self.hop_s


@dataclass(frozen=True)
class SpeedParams(_Group):
    """Where the train speed comes from."""

    _group = "speed"
    source: str = _default("speed.source")
    fixed_mps: float = _default("speed.fixed_mps")


@dataclass(frozen=True)
class SectionsParams(_Group):
    """Sections along the line (replay's sections.csv)."""

    _group = "sections"
    length_m: float = _default("sections.length_m")


@dataclass(frozen=True)
class CarBodyParams(_Group):
    """Car-body accelerometers: where they are and what their measurements do."""

    _group = "car_body"
    positions_m: tuple[float, ...] = _default("car_body.positions_m")
    validation_tolerance: float = _default("car_body.validation_tolerance")
    use_identified: bool = _default("car_body.use_identified")


_GROUPS: dict[str, type[_Group]] = {
    "car": CarParams,
    "suspension": SuspensionParams,
    "structure": StructureParams,
    "track": TrackParams,
    "comfort": ComfortParams,
    "estimation": EstimationParams,
    "speed": SpeedParams,
    "sections": SectionsParams,
    "car_body": CarBodyParams,
}


@dataclass(frozen=True)
class Settings:
    """All settings of the package, validated, including cross-parameter checks."""

    car: CarParams = field(default_factory=CarParams)
    suspension: SuspensionParams = field(default_factory=SuspensionParams)
    structure: StructureParams = field(default_factory=StructureParams)
    track: TrackParams = field(default_factory=TrackParams)
    comfort: ComfortParams = field(default_factory=ComfortParams)
    estimation: EstimationParams = field(default_factory=EstimationParams)
    speed: SpeedParams = field(default_factory=SpeedParams)
    car_body: CarBodyParams = field(default_factory=CarBodyParams)
    publish_period_s: float = _default("publish_period_s")
    sections: SectionsParams = field(default_factory=SectionsParams)

    def __post_init__(self) -> None:
        object.__setattr__(
            self, "publish_period_s",
            PARAMETERS["publish_period_s"].coerce(self.publish_period_s),
        )
        length = self.car.length_m
        for name, positions in (("comfort.positions_m", self.comfort.positions_m),
                                ("car_body.positions_m", self.car_body.positions_m)):
            for i, x in enumerate(positions):
                if x > length:
                    raise ParameterError(
                        name, list(positions),
                        f"position {x:g} m lies outside the car [0, car.length_m={length:g}] m")
                if x in positions[:i]:
                    # each position is a column of the outputs (sections.csv, topics)
                    raise ParameterError(name, list(positions), f"position {x:g} m is given "
                                         "twice")

    def unused(self) -> list[str]:
        """Notes on parameters set away from their default that these settings do not use
        (``speed.fixed_mps`` unless ``speed.source`` is ``fixed``; the car-body settings
        without car-body positions; the bending parameters of a rigid car): a what-if that
        changes nothing should say so."""
        notes = []
        if self.speed.source != "fixed" and self.speed.fixed_mps != _default("speed.fixed_mps"):
            notes.append(f"speed.fixed_mps={self.speed.fixed_mps:g} is not used: speed.source "
                         f"is {self.speed.source!r} (speed.source=fixed uses it, and reads "
                         "the measured track at that speed)")
        if not self.car_body.positions_m:
            names = [n for n in ("car_body.validation_tolerance", "car_body.use_identified")
                     if self.get(n) != PARAMETERS[n].default]
            if names:
                notes.append(f"{', '.join(names)} not used: car_body.positions_m is empty "
                             "(no car-body accelerometer is analysed)")
        if self.structure.rigid:
            names = [n for n, spec in PARAMETERS.items()
                     if spec.group == "structure" and n != "structure.rigid"
                     and self.get(n) != spec.default]
            if names:
                notes.append(f"{', '.join(names)} not used: structure.rigid is true (no "
                             "bending modes)")
        return notes

    # -- flat (contract-name) view ---------------------------------------------------------
    def to_flat(self) -> dict[str, Value]:
        """Every parameter by contract name, arrays as lists."""
        out: dict[str, Value] = {}
        for name, spec in PARAMETERS.items():
            value = self.get(name)
            out[name] = list(value) if spec.kind == "float_array" else value  # type: ignore
        return out

    def get(self, name: str) -> Value:
        spec = _lookup(name)
        owner = getattr(self, spec.group) if spec.group else self
        return cast(Value, getattr(owner, spec.field_name))

    def replace(self, values: Mapping[str, Any]) -> Settings:
        """A copy with the given parameters (by contract name) changed, validated as a whole.

        Comfort positions left at their default (9 points from 0 to l) follow a change of
        ``car.length_m``; explicit positions are kept and checked against the new length.

        Raises
        ------
        ParameterError
            For an unknown name, a bad value, or a failed cross-parameter check.
        """
        groups: dict[str, dict[str, Any]] = {}
        top: dict[str, Any] = {}
        for name, value in values.items():
            spec = _lookup(name)
            coerced = spec.coerce(value)
            if spec.group:
                groups.setdefault(spec.group, {})[spec.field_name] = coerced
            else:
                top[spec.field_name] = coerced
        car = groups.get("car", {})
        if ("length_m" in car and "positions_m" not in groups.get("comfort", {})
                and self.comfort.positions_m == default_positions_m(self.car.length_m)):
            # Positions left at their default follow the car: 9 points from 0 to l.
            groups.setdefault("comfort", {})["positions_m"] = default_positions_m(
                car["length_m"])
        changes: dict[str, Any] = dict(top)
        for group, fields_ in groups.items():
            changes[group] = dataclasses.replace(getattr(self, group), **fields_)
        return dataclasses.replace(self, **changes)

    @classmethod
    def from_flat(cls, values: Mapping[str, Any]) -> Settings:
        """Defaults overridden by ``values`` (contract names)."""
        return cls().replace(values)

    def changed_groups(self, other: Settings) -> set[str]:
        """Names of the groups (``"car"``, ``"estimation"``, ...) that differ from ``other``."""
        names = {n for n in _GROUPS if getattr(self, n) != getattr(other, n)}
        if self.publish_period_s != other.publish_period_s:
            names.add("publish_period_s")
        return names


class UnknownParameterError(ParameterError):
    """A parameter name the package does not have; the message suggests the closest names
    (of ``known``, default every parameter)."""

    def __init__(self, name: str, known: Sequence[str] | None = None) -> None:
        import difflib

        names = list(PARAMETERS if known is None else known)
        close = difflib.get_close_matches(name, names, n=3, cutoff=0.6)
        if close:
            hint = "did you mean " + " or ".join(close) + "?"
        else:
            close = difflib.get_close_matches(name, names, n=3, cutoff=0.0)
            hint = "closest names: " + ", ".join(close) + " (all in config/comfort.yaml)"
        super().__init__(name, None, hint)
        self.suggestions = tuple(close)
        self.message = f"unknown parameter '{name}'; {hint}"
        self.args = (self.message,)

    def __str__(self) -> str:
        return self.message


def _lookup(name: str) -> ParameterSpec:
    try:
        return PARAMETERS[name]
    except KeyError:
        raise UnknownParameterError(name) from None


def parse_assignment(text: str, option: str = "--set") -> tuple[str, str]:
    """Split ``NAME=VALUE`` (the command line's ``--set``, or the ``option`` named) and
    check that NAME is known."""
    name, sep, value = text.partition("=")
    name = name.strip()
    if not sep:
        raise ParameterError(option, text, "expected NAME=VALUE")
    _lookup(name)
    return name, value.strip()


def flatten_ros_parameters(tree: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """Flatten nested ``{"car": {"length_m": 13}}`` into ``{"car.length_m": 13}``.

    An empty mapping stays as the value of its name (``{"car": {}}``), so that it cannot
    vanish unseen.
    """
    out: dict[str, Any] = {}
    for key, value in tree.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping) and value:
            out.update(flatten_ros_parameters(value, name + "."))
        else:
            out[name] = value
    return out


#: Parameters rclpy declares on every node itself: a params file for this node may set them,
#: although they are not settings of the package.
ROS_NODE_PARAMETERS: tuple[str, ...] = ("use_sim_time", "start_type_description_service")
#: Prefixes of the parameters rclpy declares for QoS overrides
#: (``qos_overrides./speed.subscription.depth``); accepted in a params file like the above.
ROS_PARAMETER_PREFIXES: tuple[str, ...] = ("qos_overrides.",)


def is_ros_parameter(name: str) -> bool:
    """Whether ``name`` is one of the parameters rclpy itself gives a node.

    Parameters
    ----------
    name : str
        A parameter name as a params file or ``-p`` gives it (dotted).

    Returns
    -------
    bool
        True for :data:`ROS_NODE_PARAMETERS` and names under :data:`ROS_PARAMETER_PREFIXES`.
    """
    return name in ROS_NODE_PARAMETERS or name.startswith(ROS_PARAMETER_PREFIXES)


def _type_name(value: object) -> str:
    """What a YAML value is, in words: ``a list ([1, 2])``, ``a string ('abc')``."""
    kinds = {list: "a list", str: "a string", bool: "a boolean", int: "an integer",
             float: "a number"}
    kind = kinds.get(type(value), f"a {type(value).__name__}")
    shown = repr(value)
    return f"{kind} ({shown if len(shown) <= 40 else shown[:37] + '...'})"


def _section_parameters(path: Path | str, key: object, section: Any,
                        option: str = "--params") -> dict[str, Any]:
    """The parameters of one ``ros__parameters`` section by dotted name, names checked.

    ``path`` and ``option`` name where the section comes from in the errors
    (``--params='car.yaml': ...``, ``--params-file='car.yaml': ...``, ``-p='name:=value': ...``).

    An empty section (every parameter commented out) and a group left without parameters
    (``car:`` alone) mean no overrides. A name the package does not know is refused, unless it
    is one of rclpy's own (:func:`is_ros_parameter`); in a wildcard section (``/**``,
    ``/ns/*``), which applies to every node, only names in one of the package's groups
    (``car.*``, ``structure.*``, ...) are checked, the others being left to the other nodes.

    Raises
    ------
    ParameterError
        ``section`` is not a mapping, or holds a name the package does not know (with the
        closest names, as ``--set`` gives them).
    """
    if section is None:
        return {}
    if not isinstance(section, Mapping):
        raise ParameterError(option, str(path),
                             f"'{key}': ros__parameters must map parameter names to values, "
                             f"found {_type_name(section)}")
    wildcard = str(key).strip("/").split("/")[-1] in ("*", "**")
    out: dict[str, Any] = {}
    for name, value in flatten_ros_parameters(section).items():
        if name in _GROUPS and (value is None or value == {}):
            continue  # a group whose parameters are all left out
        mapping = isinstance(value, Mapping)
        if ((name in PARAMETERS and not mapping) or is_ros_parameter(name)
                or (wildcard and name.split(".")[0] not in _GROUPS)):
            out[name] = value
            continue
        owner = next((p for p in PARAMETERS if name == p or name.startswith(p + ".")), None)
        if owner == name:
            raise ParameterError(option, str(path),
                                 f"{name} takes a value, not a mapping")
        note = (f" ({owner} takes a value, not a mapping)" if owner else
                f" ({name} is a group of parameters, not a parameter)" if name in _GROUPS
                else "")
        unknown = UnknownParameterError(name, [*PARAMETERS, *ROS_NODE_PARAMETERS])
        raise ParameterError(option, str(path), f"{unknown}{note}")
    return out


#: The tags YAML 1.1 gives a plain scalar it reads as a number.
_YAML_NUMBER_TAGS = ("tag:yaml.org,2002:int", "tag:yaml.org,2002:float")


def load_yaml(text: str) -> Any:
    """``yaml.safe_load`` of ``text``, except that a number written with ``_`` stays a string.

    YAML 1.1 (PyYAML) reads ``1_3`` as 13 and ``[1, 2_5]`` as ``[1, 25]``; rcl's parser,
    which reads the node's ``--params-file`` and ``-p``, gives the strings ``'1_3'`` and
    ``'2_5'``. Kept as strings here too, they reach the parameter's converter, which refuses
    them as it refuses them from ``--set``: offline and the node agree.

    Parameters
    ----------
    text : str
        A YAML document.

    Returns
    -------
    object
        The document's data, ``None`` for an empty document.

    Raises
    ------
    yaml.YAMLError
        ``text`` is not valid YAML.
    """
    import yaml

    loader = yaml.SafeLoader(text)
    try:
        root = loader.get_single_node()
        if root is None:
            return None
        nodes, seen = [root], set()
        while nodes:  # the values of the document (not the keys); aliases visited once
            node = nodes.pop()
            if id(node) in seen:
                continue
            seen.add(id(node))
            if isinstance(node, yaml.ScalarNode):
                if node.tag in _YAML_NUMBER_TAGS and "_" in node.value:
                    node.tag = "tag:yaml.org,2002:str"
            elif isinstance(node, yaml.SequenceNode):
                nodes.extend(node.value)
            elif isinstance(node, yaml.MappingNode):
                nodes.extend(value for _, value in node.value)
        return loader.construct_document(root)
    finally:
        loader.dispose()


def load_params_file(path: str | Path, node_name: str = "beam_comfort") -> dict[str, Any]:
    """Read a ROS 2 params file and return this node's parameters by contract name.

    A top-level key applies when its last name is the node's (any namespace: ``beam_comfort``,
    ``/train/beam_comfort``, ``/**/beam_comfort``) or a wildcard (``/**``, ``/ns/*``); nested or
    dotted parameter names under ``ros__parameters``. Sections for other nodes beside the
    node's are skipped, as ROS does. The parameters rclpy gives every node (``use_sim_time``,
    ``start_type_description_service``, ``qos_overrides.*``: :func:`is_ros_parameter`) are
    returned too, and so are, in a wildcard section, names outside the package's groups (the
    parameters of other nodes); callers that build :class:`Settings` keep only the names of
    :data:`PARAMETERS`. An empty ``ros__parameters`` section means no overrides.

    Parameters
    ----------
    path : str or Path
        The params file (UTF-8 YAML).
    node_name : str
        The node's name, without namespace.

    Returns
    -------
    dict
        Parameter values by dotted name, as the file gives them (not yet validated; a number
        written with ``_`` as a string, see :func:`load_yaml`).

    Raises
    ------
    ParameterError
        The file cannot be read (or is not UTF-8 text) or parsed, a section of the node has no
        ``ros__parameters`` or one that is not a mapping, a name in it is not a parameter of
        the package (the message names it and the closest names: a misspelt name would
        otherwise leave its parameter at the default without a word), or no top-level key
        applies to the node (the message names the node names found: the node itself only
        warns, as rclpy would take nothing from such a file; offline a run on the defaults
        would look like a run on the file).
    """
    doc = _params_doc(path, "--params")
    out, matched = _applying_parameters(
        path, doc, lambda key: key.strip("/").split("/")[-1] in (node_name, "*", "**"),
        "--params")
    if not matched:
        found = ", ".join(f"'{k}'" for k in doc) or "none"
        raise ParameterError("--params", str(path),
                             f"holds parameters for other nodes ({found}), none for "
                             f"'{node_name}': write them under '{node_name}:' or '/**:'")
    return out


def _params_doc(path: str | Path, option: str) -> Mapping[Any, Any]:
    """The document of a params file; a file that cannot be read, is not UTF-8 text, is not
    valid YAML or is not a mapping is refused naming ``option`` and the file."""
    import yaml

    path = Path(path)
    try:
        doc = load_yaml(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise ParameterError(option, str(path), f"cannot read params file: {exc}") from None
    except UnicodeDecodeError as exc:
        raise ParameterError(option, str(path),
                             f"cannot read params file: not UTF-8 text (byte "
                             f"0x{exc.object[exc.start]:02x} at offset {exc.start})") from None
    except yaml.YAMLError as exc:
        raise ParameterError(option, str(path),
                             f"cannot read params file: {_yaml_problem(exc)}") from None
    if not isinstance(doc, Mapping):
        raise ParameterError(option, str(path), "not a ROS 2 params file (no mapping)")
    return doc


def _holds_ros_parameters(body: Any) -> bool:
    """Whether a section of a params file holds ``ros__parameters`` at some depth."""
    return isinstance(body, Mapping) and ("ros__parameters" in body or any(
        _holds_ros_parameters(v) for v in body.values()))


def _applying_parameters(path: str | Path, doc: Mapping[Any, Any],
                         applies: Callable[[str], bool], option: str,
                         prefix: str = "") -> tuple[dict[str, Any], bool]:
    """The parameters of the sections of ``doc`` whose node name ``applies``, names checked
    (:func:`_section_parameters`), and whether any section applied.

    A section whose body has no ``ros__parameters`` of its own but holds some deeper is a
    namespace (rcl's nested form, ``/**: {other_node: {ros__parameters: ...}}`` or ``ns:
    {beam_comfort: ...}``): its keys are joined to it with ``/``. A section that applies and
    holds none at any depth is refused (a forgotten ``ros__parameters`` level)."""
    out: dict[str, Any] = {}
    matched = False
    for key, body in doc.items():
        name = f"{prefix}/{str(key).lstrip('/')}" if prefix else str(key)
        if (isinstance(body, Mapping) and "ros__parameters" not in body
                and _holds_ros_parameters(body)):
            inner, hit = _applying_parameters(path, body, applies, option, name)
            out.update(inner)
            matched = matched or hit
            continue
        if not applies(name):
            continue
        matched = True
        if not isinstance(body, Mapping) or "ros__parameters" not in body:
            raise ParameterError(option, str(path), f"'{name}' has no ros__parameters")
        out.update(_section_parameters(path, name, body["ros__parameters"], option))
    return out, matched


def node_pattern(key: str) -> re.Pattern[str]:
    """The node names a top-level key of a params file (or the node prefix of ``-p
    NODE:NAME:=VALUE``) applies to, as rcl matches them: a name without a leading ``/`` gets
    one, ``/*`` stands for one name and ``/**`` for any number of them (``/**`` alone: every
    node)."""
    key = key if key.startswith("/") else "/" + key
    parts = re.split(r"(/\*\*|/\*)", key)
    regex = "".join("(/[^/]+)*" if part == "/**" else "/[^/]+" if part == "/*"
                    else re.escape(part) for part in parts)
    return re.compile(regex)


def check_node_params_file(path: str | Path, node_fqn: str,
                           option: str = "--params-file") -> dict[str, Any]:
    """Check the names a params file gives the running node ``node_fqn``, as
    :func:`load_params_file` checks them offline, and return its parameters for the node.

    Only the sections whose top-level key applies to the node's fully qualified name, as rcl
    matches them (:func:`node_pattern`: ``/beam_comfort``, ``/**``, ``/ns/*``), are read; a file
    with none is not refused here (the node warns about it). Errors name ``option`` and the
    file.

    Raises
    ------
    ParameterError
        As :func:`load_params_file`, except for a file without a section for the node.
    """
    doc = _params_doc(path, option)
    out, _ = _applying_parameters(path, doc,
                                  lambda key: bool(node_pattern(key).fullmatch(node_fqn)), option)
    return out


def check_node_assignment(text: str, node_fqn: str, option: str = "-p") -> str | None:
    """Check the name of a ROS ``-p [NODE:]NAME:=VALUE`` argument for the node ``node_fqn``.

    Without a node prefix the assignment applies to every node of the process (rcl files it
    under ``/**``) and is checked like a wildcard section of a params file: names in the
    package's groups (``car.*``, ...) must be parameters of the package. With a prefix that
    names this node it is checked like the node's own section; with another node's prefix it
    is not for this node.

    Returns
    -------
    str or None
        The parameter name, None when the assignment is not for this node (or not an
        assignment: rcl refuses those itself).

    Raises
    ------
    ParameterError
        The name is not a parameter of the package (with the closest names), naming
        ``option`` and the argument.
    """
    target, sep, value = text.partition(":=")
    if not sep:
        return None
    prefix, colon, name = target.rpartition(":")
    if colon and not node_pattern(prefix).fullmatch(node_fqn):
        return None
    _section_parameters(text, prefix if colon else "/**", {name: value}, option)
    return name


def _yaml_problem(exc: Exception) -> str:
    """One line for a YAML parse error: where (line, column, 1-based) and what."""
    mark = getattr(exc, "problem_mark", None)
    problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
    where = f"line {mark.line + 1}, column {mark.column + 1}: " if mark is not None else ""
    context = getattr(exc, "context", None)
    cmark = getattr(exc, "context_mark", None)
    if context and cmark is not None:
        problem += f" ({context} at line {cmark.line + 1}, column {cmark.column + 1})"
    return f"not valid YAML, {where}{problem}"


def settings_from_params_file(path: str | Path) -> Settings:
    """:class:`Settings` from a params file (:func:`load_params_file`), ignoring the
    parameters the package does not own (rclpy's, other nodes' in a wildcard section)."""
    values = load_params_file(path)
    return Settings.from_flat({k: v for k, v in values.items() if k in PARAMETERS})
