"""The actuator description: the paper's Table 1 inputs, validated, and the derived quantities.

Everything is SI. The TOML contract (table ``[actuator]``) uses the field names of
:class:`Actuator`; missing keys take Table 1 values only when ``preset = "table1"`` is given.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Annotated, Any, Literal, Mapping

import numpy as np
from pydantic import Field, ValidationError

from scipy.constants import epsilon_0 as EPSILON_0  # CODATA value of the installed SciPy

from .errors import InputError
from .inputs import Positive, Table, Whole, parse_toml, problem_lines, read_input

__all__ = ["Actuator", "ActuatorError", "TABLE1", "EPSILON_0", "load_actuator", "actuator_from_mapping", "check_input"]


class ActuatorError(InputError):
    """A bad actuator description; one line per problem, each naming the key and the reason."""

    def __init__(self, message: str, problems: list[str] | None = None):
        super().__init__(message)
        self.problems = problems if problems is not None else [message]


@dataclass(frozen=True)
class Actuator:
    """Inputs of the spring-roll model (paper Table 1), SI units.

    The derived properties are plain arithmetic, so a copy whose fields are numpy arrays
    (:func:`analysis.sweep.design_grid`) yields arrays: one formula for one design and a million.
    """

    spring_modulus: float  # E, Pa
    spring_poisson: float  # ν
    shear_modulus: float  # μ, Pa (neo-Hookean film)
    prestretch_long: float  # λ1p
    prestretch_circ: float  # λ2p
    precompression: float  # λs
    film_thickness: float  # d0 = L3, m
    spring_free_length: float  # L0, m
    spring_outer_radius: float  # r, m (outside radius)
    wire_diameter: float  # d, m
    coils: float  # n
    active_layers: int  # N
    relative_permittivity: float  # ε/ε0
    breakdown_field: float  # Ec, V/m
    stretch_limit: float  # λm
    spring_rate: float | None = None  # k, N/m: overrides the coil-spring formula
    spring_bending_stiffness: float | None = None  # B0, N·m²: overrides eq. 19
    gent_limit: float | None = None  # Jm of a Gent film (analysis.gent); None: the default when Gent is asked for

    # ---- derived quantities (the notes' "Derived quantities") ----
    @property
    def permittivity(self) -> float:
        return self.relative_permittivity * EPSILON_0

    @property
    def mean_coil_diameter(self) -> float:
        return 2.0 * self.spring_outer_radius - self.wire_diameter

    @property
    def k(self) -> float:
        """Axial spring rate, N/m (given, or E d⁴ / [16 n (1+ν)(2r−d)³])."""
        if self.spring_rate is not None:
            return self.spring_rate
        d, D = self.wire_diameter, self.mean_coil_diameter
        return self.spring_modulus * d**4 / (16.0 * self.coils * (1.0 + self.spring_poisson) * D**3)

    @property
    def B0(self) -> float:
        """Equivalent beam bending stiffness of the free spring, N·m² (eq. 19, or given)."""
        if self.spring_bending_stiffness is not None:
            return self.spring_bending_stiffness
        d, D = self.wire_diameter, self.mean_coil_diameter
        return (self.spring_modulus * d**4 * self.spring_free_length
                / (32.0 * self.coils * (2.0 + self.spring_poisson) * D))

    @property
    def c(self) -> float:
        return self.film_thickness / (self.spring_outer_radius * self.prestretch_long * self.prestretch_circ)

    @property
    def S0(self) -> float:
        """Σ_{n=0}^{N+1} (1 + n c), in closed form."""
        N = self.active_layers
        return (N + 2) + self.c * ((N + 1) * (N + 2) / 2.0)

    @property
    def S1(self) -> float:
        """Σ_{n=1}^{N} (1 + n c), in closed form."""
        N = self.active_layers
        return N + self.c * (N * (N + 1) / 2.0)

    @property
    def alpha_k(self) -> float:
        return (self.k * self.precompression * self.prestretch_circ * self.spring_free_length
                / (2.0 * self.shear_modulus * math.pi * self.spring_outer_radius
                   * self.film_thickness * self.prestretch_long))

    @property
    def alpha_B(self) -> float:
        return (self.B0 * self.precompression * self.prestretch_circ
                / (4.0 * math.pi * self.shear_modulus * self.spring_outer_radius**3
                   * self.film_thickness * self.prestretch_long))

    @property
    def L1(self) -> float:
        """Reference length of the innermost layer, m (eq. 1)."""
        return self.precompression * self.spring_free_length / self.prestretch_long

    @property
    def L2(self) -> float:
        """Reference circumferential width of the innermost layer, m (eq. 2)."""
        return math.pi * self.spring_outer_radius / self.prestretch_circ

    @property
    def lambda_free(self) -> float:
        return self.prestretch_long / self.precompression

    @property
    def voltage_scale(self) -> float:
        """Φ = Φ̃ · voltage_scale, V (eq. 22's normalisation)."""
        return self.film_thickness * np.sqrt(self.shear_modulus / self.permittivity)

    @property
    def breakdown_field_tilde(self) -> float:
        """Dimensionless breakdown field Ẽc = Ec √(ε/μ)."""
        return self.breakdown_field * np.sqrt(self.permittivity / self.shear_modulus)

    @property
    def angle_scale(self) -> float:
        """θ = (λ − λ1i) · angle_scale, rad (eq. 6)."""
        return self.L1 / (2.0 * self.spring_outer_radius)

    def with_(self, **changes: Any) -> "Actuator":
        """A validated copy with some inputs changed."""
        # every field is a number (asdict's deep copy, a tenth of a fit's time, adds nothing)
        return actuator_from_mapping({**{f.name: getattr(self, f.name) for f in fields(self)}, **changes})

    def to_toml(self) -> str:
        lines = ["[actuator]"]
        for f in fields(self):
            v = getattr(self, f.name)
            if v is not None:
                lines.append(f"{f.name} = {v!r}")
        return "\n".join(lines) + "\n"


TABLE1 = Actuator(
    spring_modulus=1.9e9,  # as printed (see docs/model.md: physically inconsistent)
    spring_poisson=0.3,
    shear_modulus=36e3,
    prestretch_long=2.5,
    prestretch_circ=2.75,
    precompression=0.65,
    film_thickness=1e-3,
    spring_free_length=0.1,
    spring_outer_radius=10e-3,
    wire_diameter=0.9e-3,
    coils=27.0,
    active_layers=10,
    relative_permittivity=4.7,  # not in the paper; VHB 4910 4.5-4.8
    breakdown_field=50e6,
    stretch_limit=5.0,
)

PRESETS = {"table1": TABLE1}

class ActuatorTable(Table):
    """``[actuator]`` as written: every key optional here, because ``preset`` may fill them in."""

    preset: Literal["table1"] | None = None
    spring_modulus: Positive | None = None
    spring_poisson: Annotated[float, Field(gt=-1.0, le=0.5, allow_inf_nan=False)] | None = None
    shear_modulus: Positive | None = None
    prestretch_long: Positive | None = None
    prestretch_circ: Positive | None = None
    precompression: Annotated[float, Field(gt=0, le=1.0, allow_inf_nan=False)] | None = None
    film_thickness: Positive | None = None
    spring_free_length: Positive | None = None
    spring_outer_radius: Positive | None = None
    wire_diameter: Positive | None = None
    coils: Positive | None = None
    active_layers: Annotated[Whole, Field(ge=1)] | None = None
    relative_permittivity: Annotated[float, Field(ge=1.0, allow_inf_nan=False)] | None = None
    breakdown_field: Positive | None = None
    stretch_limit: Annotated[float, Field(gt=1.0, allow_inf_nan=False)] | None = None
    spring_rate: Positive | None = None
    spring_bending_stiffness: Positive | None = None
    gent_limit: Positive | None = None


_OPTIONAL = ("spring_rate", "spring_bending_stiffness", "gent_limit")


def _cross_checks(v: dict[str, Any]) -> list[str]:
    out = []
    if v["wire_diameter"] >= v["spring_outer_radius"]:
        out.append("actuator.wire_diameter: must be smaller than spring_outer_radius "
                   f"(got d = {v['wire_diameter']!r} m, r = {v['spring_outer_radius']!r} m)")
    if v["coils"] * v["wire_diameter"] >= v["spring_free_length"]:
        out.append("actuator.coils: the solid length coils × wire_diameter "
                   f"({v['coils'] * v['wire_diameter']:.4g} m) must be below spring_free_length "
                   f"({v['spring_free_length']:.4g} m)")
    return out


def _raise(lines: list[str]) -> None:
    raise ActuatorError("\n".join(lines), lines)


def check_input(a: "Actuator") -> "Actuator":
    """What an actuator *file* must also satisfy, beyond what the model can compute: a prestretch
    below 1 would be a compressed film, which buckles (the model's hard cases still explore it)."""
    bad = [f"actuator.{name}: a prestretch must be >= 1 (below 1 the film is compressed and buckles), got "
           f"{getattr(a, name)!r}" for name in ("prestretch_long", "prestretch_circ") if getattr(a, name) < 1.0]
    if bad:
        _raise(bad)
    return a


def actuator_from_mapping(data: Mapping[str, Any]) -> Actuator:
    """Build and validate an Actuator from a mapping (the TOML ``[actuator]`` table); every problem
    is reported at once, one ``actuator.key: message`` line each."""
    try:
        t = ActuatorTable.model_validate(dict(data))
    except ValidationError as exc:
        lines = problem_lines(exc, ActuatorTable, "actuator")
        _raise([ln.replace("is not one of 'table1'", "is an unknown preset (known: table1)") for ln in lines])
    merged = {**(asdict(PRESETS[t.preset]) if t.preset else {}),
              **t.model_dump(exclude={"preset"}, exclude_none=True)}
    missing = [f"actuator.{f.name}: missing (give it, or set preset = \"table1\")"
               for f in fields(Actuator) if merged.get(f.name) is None and f.name not in _OPTIONAL]
    if missing:
        _raise(missing)
    values = {f.name: (float(merged[f.name]) if merged.get(f.name) is not None else None) for f in fields(Actuator)}
    values["active_layers"] = int(merged["active_layers"])
    bad = _cross_checks(values)
    if bad:
        _raise(bad)
    return Actuator(**values)


def load_actuator(path: str | Path) -> Actuator:
    """Read an actuator TOML file (table ``[actuator]``), with clear errors for bad files."""
    p = Path(path)
    try:
        text = read_input(p)
    except OSError as exc:
        raise ActuatorError(f"{p}: cannot read ({exc.strerror or exc})") from None
    return actuator_from_toml(text, source=str(p))


def actuator_from_toml(text: str, source: str = "<toml>") -> Actuator:
    try:
        doc = parse_toml(text)
    except tomllib.TOMLDecodeError as exc:
        raise ActuatorError(f"{source}: not valid TOML ({exc})") from None
    table = doc.get("actuator")
    if not isinstance(table, dict):
        raise ActuatorError(f"{source}: no [actuator] table")
    extra = sorted(set(doc) - {"actuator"})
    try:
        if extra:
            _raise([f"[{k}]: unknown table (an actuator file holds [actuator] only)" for k in extra])
        return check_input(actuator_from_mapping(table))
    except ActuatorError as exc:  # name the file on every line
        _raise([f"{source}: {ln}" for ln in exc.problems])
