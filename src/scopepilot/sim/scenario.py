"""Scenario files: the data that defines a closed-loop run (DESIGN.md §10).

A scenario is YAML. ``units: mm`` (the seeds' unit) means every length in the file is
in millimetres and every linear speed in mm/s; it is converted to SI on load. Angles
are radians unless the key ends in ``_deg``. The six scenarios of seed 001 Appendix F
ship with the package (``scopepilot simulate --scenario NAME``); a user's own file is
loaded with :func:`load_scenario`.

A malformed or physically impossible file raises :class:`ScenarioError`, whose message
names the file, the field and what is wrong.
"""

from __future__ import annotations

import math
from importlib import resources
from pathlib import Path
from typing import Any, Literal

import numpy as np
import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from scopepilot.camera.pinhole import PinholeCamera
from scopepilot.control.registry import CONTROLLERS, ControllerParams
from scopepilot.control.space_vector_controller import SpaceVectorControllerParams
from scopepilot.robot.rcm import RcmGeometry, b4_axes
from scopepilot.robot.safety import SafetyLimits
from scopepilot.sim.tissue import Tissue
from scopepilot.sim.trajectory import Trajectory

#: Dotted paths of every length (or linear speed) in a scenario file; ``*`` is any list index.
LENGTH_PATHS: tuple[str, ...] = (
    "rcm",
    "initial_flange_pose.translation",
    "laparoscope.length",
    "tissue.point",
    "tissue.centre",
    "tissue.radius",
    "instruments.*.trajectory.x.offset",
    "instruments.*.trajectory.y.offset",
    "instruments.*.trajectory.z.offset",
    "instruments.*.trajectory.x.terms.*.amplitude",
    "instruments.*.trajectory.y.terms.*.amplitude",
    "instruments.*.trajectory.z.terms.*.amplitude",
    "instruments.*.trajectory.points.*.xyz",
    *(f"{root}.{leaf}" for root in ("controller", "alternatives.space-vector", "alternatives.aehr", "alternatives.ibvs")
      for leaf in ("tracking.profile.v_max", "depth.L1", "depth.F1", "depth.v_max", "depth.zoom.speed",
                   "depth.zoom.min_clearance", "depth.zoom.taper", "definition.d_foc", "definition.v_max",
                   "safe_band.d_safe_min", "safe_band.d_safe_max", "safe_band.v_max", "depth_estimate", "v_max")),
    "safety.insertion_min",
    "safety.insertion_max",
    "safety.tissue_clearance",
    "safety.lens_speed_max",
    "safety.rcm_tolerance",
    "safety.rcm_alarm",
)

BUILTIN_SCENARIOS = ("F2", "IV-A", "IV-B", "IV-C", "IV-D", "IV-E")


class ScenarioError(ValueError):
    """A scenario file is malformed or physically impossible; the message says where and why."""


class CameraConfig(BaseModel):
    """Camera intrinsics: size and horizontal field of view (square pixels, centred)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    width: int = Field(640, gt=0)
    height: int = Field(480, gt=0)
    hfov_deg: float = Field(70.0, gt=0.0, lt=180.0)

    def pinhole(self) -> PinholeCamera:
        return PinholeCamera.from_hfov(self.width, self.height, math.radians(self.hfov_deg))


class LaparoscopeConfig(BaseModel):
    """The scope: flange-to-lens length ``L`` (**[R]** 0.2 m; the seed gives none) and viewing angle."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    length: float = Field(0.2, gt=0.0)
    scope_angle_deg: float = Field(0.0, ge=0.0, lt=90.0)


class FlangePose(BaseModel):
    """Initial ``T_EEF^0``: rotation (3×3, rows as printed) and translation."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    rotation: tuple[tuple[float, float, float], tuple[float, float, float], tuple[float, float, float]]
    translation: tuple[float, float, float]

    @field_validator("rotation")
    @classmethod
    def _proper_rotation(cls, R):
        M = np.asarray(R, dtype=float)
        if not np.allclose(M @ M.T, np.eye(3), atol=1e-6) or np.linalg.det(M) < 0:
            raise ValueError("must be a proper rotation matrix (orthonormal rows, determinant +1)")
        return R

    def matrix(self) -> np.ndarray:
        T = np.eye(4)
        T[:3, :3] = self.rotation
        T[:3, 3] = self.translation
        return T


class InstrumentConfig(BaseModel):
    """One instrument: its tip trajectory (base frame) and class priority for the γ weights."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    name: str
    trajectory: Trajectory
    priority: float = Field(1.0, ge=0.0)


class Scenario(BaseModel):
    """A closed-loop scenario, in SI units (see the module docstring for the file format)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    name: str
    description: str = ""
    source: str = ""
    units: Literal["m"] = "m"
    robot: str = "ur3"
    rcm: tuple[float, float, float]
    initial_flange_pose: FlangePose
    initial_joints_deg: tuple[float, float, float, float, float, float] | None = None
    laparoscope: LaparoscopeConfig = Field(default_factory=LaparoscopeConfig)
    roll_reference_deg: float = 0.0
    camera: CameraConfig = Field(default_factory=CameraConfig)
    tissue: Tissue
    controller: ControllerParams = Field(default_factory=SpaceVectorControllerParams)
    #: parameters for the other controllers when ``--controller`` picks them (partial; the rest default,
    #: and the tracking profile r, R, V_max, K is inherited from ``controller``)
    alternatives: dict[Literal["space-vector", "aehr", "ibvs"], dict[str, Any]] = Field(default_factory=dict)
    safety: SafetyLimits = Field(default_factory=SafetyLimits)
    duration: float = Field(gt=0.0, le=3600.0, description="simulated time (s)")
    dt: float = Field(0.002, gt=0.0, le=0.1, description="control step (s); 2 ms is a UR e-series cycle")
    instruments: list[InstrumentConfig] = Field(min_length=1)

    @model_validator(mode="after")
    def _physically_possible(self) -> "Scenario":
        T = self.initial_flange_pose.matrix()
        z, p_eef = T[:3, 2], T[:3, 3]
        rcm = np.asarray(self.rcm)
        along = float((rcm - p_eef) @ z)
        miss = float(np.linalg.norm((rcm - p_eef) - along * z))
        if miss > 1e-3:
            raise ValueError(
                f"initial_flange_pose: the shaft (z axis of the pose) misses the RCM by {miss * 1e3:.1f} mm; "
                "the scope must pass through the trocar"
            )
        L = self.laparoscope.length
        if along >= L:
            raise ValueError(
                f"laparoscope.length: L = {L * 1e3:.0f} mm puts the lens above the RCM (the flange is "
                f"{along * 1e3:.0f} mm from it along the shaft); L must exceed {along * 1e3:.0f} mm"
            )
        if along <= 0:
            raise ValueError("initial_flange_pose: the flange is below the RCM; z_EEF must point into the patient")
        if self.safety.insertion_max >= L:
            raise ValueError(
                f"safety.insertion_max ({self.safety.insertion_max * 1e3:.0f} mm) must be shorter than "
                f"laparoscope.length ({L * 1e3:.0f} mm)"
            )
        l0 = L - along
        tissue_r = self.tissue.distance_along(rcm, z)
        if l0 >= tissue_r:
            raise ValueError(
                f"tissue: the initial lens ({l0 * 1e3:.0f} mm below the RCM) is inside the tissue "
                f"({tissue_r * 1e3:.0f} mm along the shaft)"
            )
        for kind in self.alternatives:
            self.controller_params(kind)  # every alternative must be valid too
        if self.duration / self.dt > 5_000_000:
            raise ValueError("duration/dt: more than 5 million steps; shorten the run or enlarge dt")
        return self

    # ---------------------------------------------------------------- derived objects
    def controller_params(self, kind: str | None = None):
        """Parameters of controller ``kind`` (default: the scenario's own controller).

        Another kind is built from ``alternatives[kind]``, inheriting the tracking profile of
        ``controller`` so that controllers compare on the same r, R, V_max and K.
        """
        if kind is None or kind == self.controller.kind:
            return self.controller
        if kind not in CONTROLLERS:
            raise ScenarioError(f"controller: unknown controller {kind!r}; choose one of {sorted(CONTROLLERS)}")
        raw = dict(self.alternatives.get(kind, {}))
        raw["kind"] = kind
        raw.setdefault("tracking", self.controller.tracking.model_dump())
        if kind == "ibvs":
            raw.setdefault("v_max", self.controller.tracking.profile.v_max)
        try:
            return CONTROLLERS[kind][0].model_validate(raw)
        except ValidationError as err:
            raise ScenarioError(_format_validation(err, f"scenario {self.name}: alternatives.{kind}")) from None

    @property
    def psi_ref(self) -> float:
        """Roll reference ψ_ref (rad)."""
        return math.radians(self.roll_reference_deg)

    def geometry(self) -> RcmGeometry:
        return RcmGeometry(p_rcm=np.asarray(self.rcm), L=self.laparoscope.length,
                           scope_angle=math.radians(self.laparoscope.scope_angle_deg))

    def initial_roll(self) -> float:
        """ψ of the printed initial pose (rad)."""
        T = self.initial_flange_pose.matrix()
        xb, yb = b4_axes(T[:3, 2])
        return math.atan2(float(T[:3, 0] @ yb), float(T[:3, 0] @ xb))

    def times(self) -> np.ndarray:
        n = int(round(self.duration / self.dt))
        return np.arange(n + 1) * self.dt


# -------------------------------------------------------------------- loading
def _scale(node: Any, parts: list[str], factor: float) -> None:
    """Multiply the value at a dotted path (``*`` for every list item) by ``factor`` in place."""
    if not parts or node is None:
        return
    key, rest = parts[0], parts[1:]
    if key == "*":
        if isinstance(node, list) and rest:
            for item in node:
                _scale(item, rest, factor)
        return
    if key == "xyz":  # waypoint rows (t, x, y, z): scale x, y, z only
        if isinstance(node, (list, tuple)) and len(node) == 4:
            node[1:4] = [v * factor if isinstance(v, (int, float)) else v for v in node[1:4]]
        return
    if not isinstance(node, dict) or key not in node:
        return
    if rest:
        _scale(node[key], rest, factor)
        return
    value = node[key]
    if isinstance(value, bool) or value is None:
        return
    if isinstance(value, (int, float)):
        node[key] = value * factor
    elif isinstance(value, list) and all(isinstance(v, (int, float)) for v in value):
        node[key] = [v * factor for v in value]


def _to_si(raw: dict) -> dict:
    units = raw.get("units", "m")
    if units not in ("m", "mm"):
        raise ScenarioError(f"units: must be 'm' or 'mm', got {units!r}")
    if units == "mm":
        for path in LENGTH_PATHS:
            _scale(raw, path.split("."), 1e-3)
    raw["units"] = "m"
    return raw


#: fields that are discriminated unions: pydantic puts the chosen tag in the error path; users never wrote it
_UNION_FIELDS = {"controller", "tissue", "trajectory"}


def _format_validation(err: ValidationError, where: str) -> str:
    lines = [f"{where}: invalid scenario"]
    for e in err.errors():
        parts = [str(p) for p in e["loc"]]
        parts = [p for i, p in enumerate(parts) if not (i and parts[i - 1] in _UNION_FIELDS and "." not in p
                                                         and p in {"space-vector", "aehr", "ibvs", "plane", "sphere",
                                                                   "sinusoids", "waypoints"})]
        loc = ".".join(parts) or "(top level)"
        msg = e["msg"].removeprefix("Value error, ")
        lines.append(f"  - {loc}: {msg}")
    return "\n".join(lines)


def scenario_from_dict(raw: dict, where: str = "scenario") -> Scenario:
    """Validate a scenario given as a dict in the file format (units converted here)."""
    if not isinstance(raw, dict):
        raise ScenarioError(f"{where}: a scenario is a YAML mapping of fields, got {type(raw).__name__}")
    import copy

    raw = _to_si(copy.deepcopy(raw))
    try:
        return Scenario.model_validate(raw)
    except ValidationError as err:
        raise ScenarioError(_format_validation(err, where)) from None


def load_scenario(path: str | Path) -> Scenario:
    """Load and validate a scenario YAML file."""
    path = Path(path)
    if not path.is_file():
        raise ScenarioError(f"{path}: no such scenario file")
    try:
        raw = yaml.safe_load(path.read_text())
    except yaml.YAMLError as err:
        raise ScenarioError(f"{path}: not valid YAML: {err}") from None
    return scenario_from_dict(raw, where=str(path))


def builtin_scenario_path(name: str) -> Path:
    if name not in BUILTIN_SCENARIOS:
        raise ScenarioError(f"scenario: unknown built-in scenario {name!r}; choose one of {', '.join(BUILTIN_SCENARIOS)}")
    return Path(str(resources.files("scopepilot.sim") / "scenarios" / f"{name}.yaml"))


def builtin_scenario(name: str) -> Scenario:
    """One of the six scenarios of seed 001 Appendix F (DESIGN.md §10)."""
    return load_scenario(builtin_scenario_path(name))
