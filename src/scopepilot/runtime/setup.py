"""The setup file of ``scopepilot run``: which arm, which camera, which trocar, which controller, which limits.

A setup is YAML, in SI units (``units: mm`` scales every length and linear speed, as a
scenario does). Every section but ``backend``, ``camera`` and ``trocar`` has defaults::

    units: m
    backend:                     # the arm
      kind: simulated            # or mycobot (host, port: its ElephantRobot server); ur (host, robot ur3e or ur3,
                                 # ur: driver options, robot.ur_options; a UR arm starts where it stands)
      robot: ur3                 # the simulated arm's model: ur3, mycobot_pro600
      initial_joints_deg: [...]  # or initial_flange_pose: {rotation, translation}, as in a scenario
    camera:
      source: digital-twin       # or an OpenCV device index (0), a URL (rtsp://…), a video file or
                                 # an image folder (played at its frame rate)
      intrinsics: cameras/twin-640x480.yaml   # a camera file, relative to this file
      fps: 30                    # an image folder's rate; the digital twin's render rate
      scenario: IV-D             # digital-twin: whose instruments drive the twin's tips
      perception: detector       # or mask (digital-twin only: the rendered segmentation)
      model: null                # the detector (a name or an ONNX file); default the shipped one
      tracks: {hold_s: 0.3}      # tips held between frames (scopepilot.vision.tip_tracks)
      realtime_priority: null    # SCHED_FIFO for perception (below control's; a camera, not the twin)
    trocar: {rcm: [x, y, z], scope_length: 0.2, scope_angle_deg: 0, roll_reference_deg: 0}
    tissue: {kind: plane, point: [0, 0, -0.25], normal: [0, 0, 1]}     # or none
    cavity: {L1: 0.05, safety_ratio: 0.8}        # the band [L1, λ·r] every controller keeps; or none
    controller: {kind: space-vector, ...}        # a scenario's controller section
    limits: {insertion_min: 0.02, ...}           # robot.safety.SafetyLimits
    control: {rate_hz: 500, watchdog_s: 0.01, jog_speed: 0.01, realtime_priority: null}
    supervisor: {stale_frame_s: 0.2, lost_tips_hold_s: 0.5, lost_tips_disable_s: 5.0}
    operator: {required: [pedal], ...}            # runtime.operator_input.OperatorInputConfig,
                                                  # plus auto_enable (a simulated arm only)
    log: {path: run.mcap, frame_rate_hz: 5}       # or none; relative to the working directory

The camera file is separate so that a calibration's output drops in::

    width: 640
    height: 480
    hfov_deg: 70              # or fu, fv (px); u0, v0 default to the image centre
    distortion: [0, 0, 0, 0, 0]   # OpenCV k1 k2 p1 p2 k3 (…); detected tips are undistorted
    distortion_model: standard    # or rational (8 coefficients), fisheye (k1..k4)

``scopepilot calibrate camera`` writes this file; ``calibrate hand-eye`` and ``calibrate rcm``
add the measured mount (``trocar.flange_T_cam``, ``trocar.flange_T_shaft``) and the trocar
point to a copy of the setup (docs/calibration.md).

A malformed file raises :class:`SetupError`, one line per problem, each naming the file
and the field (``setup.yaml: control.rate_hz: …``).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Literal

import numpy as np
from pydantic import Field, ValidationError, field_validator, model_validator

from scopepilot.camera.pinhole import PinholeCamera
from scopepilot.config import (ConfigModel, Degrees, Hertz, Meters, MetersPerSecond, Pixels, Point3, Ratio, Seconds,
                               mapping_in_si)
from scopepilot.control.depth import Cavity
from scopepilot.control.registry import CONTROLLERS, ControllerParams
from scopepilot.control.space_vector_controller import SpaceVectorControllerParams
from scopepilot.robot.rcm import RcmGeometry
from scopepilot.robot.safety import SafetyLimits
from scopepilot.robot.ur_options import URDriverOptions
from scopepilot.runtime.operator_input import OperatorInputConfig
from scopepilot.runtime.supervisor_config import SupervisorConfig
from scopepilot.sim.scenario import FlangePose
from scopepilot.sim.tissue import Tissue
from scopepilot.yaml_files import YamlFileError, load_yaml

#: control rates of the arms scopepilot knows (Hz)
CONTROL_RATES = {"ur-e-series": 500.0, "ur-cb3": 125.0}
#: backend kinds the setup names but no driver serves yet (none: simulated, ur and mycobot all have one)
NOT_YET: dict[str, str] = {}


class SetupError(ValueError):
    """A setup (or its camera file) is malformed; the message names the file and the field."""


# ------------------------------------------------------------------ the camera file
class CameraFile(ConfigModel):
    """Intrinsics of the laparoscope's camera (px), the file ``camera.intrinsics`` names.

    Give either ``hfov_deg`` (square pixels, principal point at the centre unless given)
    or ``fu`` and ``fv``.
    """

    width: int = Field(gt=0, le=8192)
    height: int = Field(gt=0, le=8192)
    hfov_deg: Degrees | None = Field(None, gt=0.0, lt=180.0)
    fu: Pixels | None = Field(None, gt=0.0)
    fv: Pixels | None = Field(None, gt=0.0)
    u0: Pixels | None = None
    v0: Pixels | None = None
    distortion: tuple[Ratio, ...] = Field((), max_length=14, description="OpenCV coefficients k1 k2 p1 p2 k3 …")
    distortion_model: Literal["standard", "rational", "fisheye"] = Field(
        "standard", description="OpenCV's model of the coefficients (fisheye: cv2.fisheye's k1..k4)")

    @model_validator(mode="after")
    def _one_model(self) -> "CameraFile":
        if (self.hfov_deg is None) == (self.fu is None):
            raise ValueError("give either hfov_deg or fu (and fv), not both and not neither")
        if self.fu is not None and self.fv is None:
            raise ValueError("fv: give it with fu (px)")
        return self

    @model_validator(mode="after")
    def _distortion_count(self) -> "CameraFile":
        from scopepilot.calibration.distortion import MODEL_LENGTHS

        allowed = MODEL_LENGTHS[self.distortion_model]
        if any(c != 0.0 for c in self.distortion) and len(self.distortion) not in allowed:
            raise ValueError(f"distortion: the {self.distortion_model} model takes "
                             f"{' or '.join(map(str, allowed))} coefficients, got {len(self.distortion)}")
        return self

    def pinhole(self) -> PinholeCamera:
        """The intrinsics; a :class:`~scopepilot.calibration.distortion.LensCamera` when the lens distorts."""
        if self.hfov_deg is not None:
            cam = PinholeCamera.from_hfov(self.width, self.height, math.radians(self.hfov_deg), self.u0, self.v0)
        else:
            cam = PinholeCamera(self.width, self.height, self.fu, self.fv,
                                0.5 * self.width if self.u0 is None else self.u0,
                                0.5 * self.height if self.v0 is None else self.v0)
        if not any(c != 0.0 for c in self.distortion):
            return cam
        from scopepilot.calibration.distortion import LensCamera

        return LensCamera(cam.width, cam.height, cam.fu, cam.fv, cam.u0, cam.v0,
                          distortion=tuple(self.distortion), distortion_model=self.distortion_model)


# ------------------------------------------------------------------ the sections
class BackendSetup(ConfigModel):
    """The arm: ``simulated`` now; ``ur`` and ``mycobot`` come with their drivers."""

    kind: Literal["simulated", "ur", "mycobot"] = "simulated"
    robot: str = Field("ur3", description="the simulated arm's model (robot registry name)")
    initial_joints_deg: tuple[Degrees, Degrees, Degrees, Degrees, Degrees, Degrees] | None = None
    initial_flange_pose: FlangePose | None = None
    host: str | None = Field(None, description="the controller's address (a real arm)")
    port: int | None = Field(None, ge=1, le=65535, description="mycobot: the ElephantRobot server's port (5001)")
    reply_timeout_s: Seconds | None = Field(None, gt=0.0, le=1.0, description=(
        "mycobot: the longest wait for the arm's replies in one reading or command (s); default 1/50 Hz; at most "
        "the control period, so that a dead link is a fault within one period"))
    ur: URDriverOptions | None = Field(None, description="ur: the driver's options (robot.ur_options)")

    @model_validator(mode="after")
    def _known(self) -> "BackendSetup":
        if self.kind in NOT_YET:
            raise ValueError(f"kind: '{self.kind}' is not yet supported: {NOT_YET[self.kind]} comes with the next "
                             "issue; use 'simulated' (the digital twin runs the whole live path without hardware)")
        from scopepilot.robot.registry import ROBOTS

        if self.kind == "mycobot" and not self.host:
            raise ValueError("host: a myCobot is reached at its address (the ElephantRobot server, port 5001); "
                             "give host, e.g. 127.0.0.3 for `scopepilot emulate mycobot`")
        if self.kind == "mycobot" and self.robot != "mycobot_pro600":
            raise ValueError(f"robot: a myCobot backend drives the mycobot_pro600 model, got {self.robot!r}")
        if self.kind != "mycobot" and (self.port is not None or self.reply_timeout_s is not None):
            raise ValueError("port, reply_timeout_s: options of a myCobot (kind: mycobot); this backend has none")
        if self.robot not in ROBOTS:
            raise ValueError(f"robot: unknown robot {self.robot!r}; choose one of {sorted(ROBOTS)}")
        if self.ur is not None and self.kind != "ur":
            raise ValueError("ur: driver options for a UR arm; this backend is not kind: ur")
        if self.kind == "ur":
            _check_ur_backend(self)
        elif (self.initial_joints_deg is None) == (self.initial_flange_pose is None):
            raise ValueError("a simulated arm starts somewhere: give initial_joints_deg or initial_flange_pose "
                             "(exactly one)")
        return self


def _check_ur_backend(b: "BackendSetup") -> None:
    from scopepilot.robot.ur_options import SERIES

    if not b.host:
        raise ValueError("host: a UR arm is reached at its controller's address; give host, e.g. 127.0.0.2 for "
                         "`scopepilot emulate ur`")
    if b.robot not in SERIES:
        raise ValueError(f"robot: the ur driver drives {' or '.join(sorted(SERIES))}, got {b.robot!r}")
    if b.initial_joints_deg is not None or b.initial_flange_pose is not None:
        raise ValueError("initial_joints_deg: a UR arm starts where it stands (its joints are read at connect); "
                         "remove initial_joints_deg / initial_flange_pose")


class CameraSetup(ConfigModel):
    """Where the frames come from, the intrinsics file, and the perception run on them."""

    source: str | int = Field(description="digital-twin, a device index, a URL, a video file or an image folder")
    intrinsics: str = Field(description="the camera file (YAML), relative to the setup file")
    fps: Hertz | None = Field(None, gt=0.0, le=240.0, description="frame rate (Hz) of an image folder or the twin")
    scenario: str | None = Field(None, description="digital-twin: a built-in scenario name or a scenario file")
    perception: Literal["detector", "mask"] = "detector"
    model: str | None = Field(None, description="the detector: a model name or an ONNX file")
    tracks: dict[str, Any] = Field(default_factory=dict, description="tip tracks (hold_s, gate_px, …)")
    ego_motion_depth: Meters | Literal["auto"] | None = Field("auto", description=(
        "move each result's tips to where the lens' own motion since the capture puts them, taking them at "
        "this depth along their rays (m, 0.005-1; a scope's working distance); auto: 0.08 m for a camera on "
        "the arm (the twin, a device, a URL), none for a video file or an image folder, whose frames do not "
        "move with the arm; none: act on the pixels as perceived"))
    realtime_priority: int | None = Field(None, ge=1, le=98, description=(
        "SCHED_FIFO priority of the perception process, below control.realtime_priority (Linux, needs root "
        "or CAP_SYS_NICE); none: the normal scheduler, niced below the control loop"))

    @field_validator("source")
    @classmethod
    def _source(cls, v):
        if isinstance(v, int) and v < 0:
            raise ValueError(f"a device index is ≥ 0, got {v}")
        if isinstance(v, str) and not v.strip():
            raise ValueError("empty; give digital-twin, a device index, a URL, a video file or an image folder")
        return v

    @field_validator("ego_motion_depth", mode="before")
    @classmethod
    def _ego_motion_word(cls, v):
        if isinstance(v, str) and v.strip().lower() not in ("auto", "none"):
            raise ValueError(f"a depth in metres, auto or none, got {v!r}")
        return None if isinstance(v, str) and v.strip().lower() == "none" else v

    @field_validator("ego_motion_depth")
    @classmethod
    def _ego_motion_depth(cls, v):
        if isinstance(v, float) and not 0.005 <= v <= 1.0:
            raise ValueError(f"a depth in [0.005, 1] m, auto or none, got {v}")
        return v

    @field_validator("tracks")
    @classmethod
    def _tracks(cls, v):
        from scopepilot.vision.tip_tracks import TipTrackConfig

        TipTrackConfig.from_mapping(v)  # its errors name tracks.<field>
        return v

    @model_validator(mode="after")
    def _twin(self) -> "CameraSetup":
        if self.is_twin and self.scenario is None:
            raise ValueError("scenario: the digital twin needs the scenario whose instruments drive its tips "
                             "(a built-in name such as IV-D, or a scenario file)")
        if self.realtime_priority is not None and self.is_twin:
            raise ValueError("realtime_priority: the digital twin renders in the perception process and needs the "
                             "cores it leaves; give real-time priority to a camera's perception only")
        if not self.is_twin and self.perception == "mask":
            raise ValueError("perception: 'mask' reads the rendered segmentation, so it works on the digital twin "
                             "only; use 'detector'")
        return self

    @property
    def is_twin(self) -> bool:
        return self.source == "digital-twin"

    @property
    def ego_depth(self) -> float | None:
        """The depth (m) of the ego-motion compensation, ``auto`` resolved by the source's kind."""
        if self.ego_motion_depth != "auto":
            return self.ego_motion_depth
        return None if self.kind in ("video", "images") else 0.08

    @property
    def kind(self) -> str:
        """``digital-twin``, ``device``, ``url``, ``video`` or ``images``."""
        if self.is_twin:
            return "digital-twin"
        if isinstance(self.source, int) or str(self.source).isdigit():
            return "device"
        if "://" in str(self.source):
            return "url"
        return "images" if Path(self.source).is_dir() else "video"


class TrocarSetup(ConfigModel):
    """The trocar (RCM) and the scope it holds (base frame, SI)."""

    rcm: Point3
    scope_length: Meters = Field(gt=0.0, description="flange to lens along the shaft (m)")
    scope_angle_deg: Degrees = Field(0.0, ge=0.0, lt=90.0)
    roll_reference_deg: Degrees = Field(0.0, ge=-360.0, le=360.0, description="ψ_ref (deg)")
    flange_T_cam: FlangePose | None = Field(None, description="the camera's measured pose on the flange "
                                            "(calibrate hand-eye); default: from scope_length and scope_angle_deg")
    flange_T_shaft: FlangePose | None = Field(None, description="the shaft's axis on the flange (z along the shaft); "
                                              "default: the flange's own z axis")

    def geometry(self) -> RcmGeometry:
        shaft = np.eye(4) if self.flange_T_shaft is None else self.flange_T_shaft.matrix()
        if self.flange_T_cam is None:
            return RcmGeometry(p_rcm=np.asarray(self.rcm, float), L=self.scope_length,
                               scope_angle=math.radians(self.scope_angle_deg), f6_T_eef=shaft)
        # a measured mount (docs/calibration.md): the camera's pose at the lens, seen from the shaft
        from scopepilot.robot.rcm import rigid_inverse

        return RcmGeometry(p_rcm=np.asarray(self.rcm, float), L=self.scope_length,
                           scope_angle=math.radians(self.scope_angle_deg), f6_T_eef=shaft,
                           eef_T_cam=rigid_inverse(shaft) @ self.flange_T_cam.matrix())


class ControlSetup(ConfigModel):
    """The control period and the watchdog."""

    rate_hz: Hertz | Literal["ur-e-series", "ur-cb3"] = Field(
        500.0, description="control rate (Hz): 500 on a UR e-Series, 125 on a CB3")
    watchdog_s: Seconds | None = Field(None, gt=0.0, le=1.0,
                                       description="the arm stops by itself without a kick for this long (s)")
    jog_speed: MetersPerSecond = Field(0.01, gt=0.0, le=0.1, description="lens speed of a jog (m/s)")
    realtime_priority: int | None = Field(None, ge=1, le=99, description=(
        "SCHED_FIFO priority of the control thread (Linux, needs root or CAP_SYS_NICE; "
        "scopepilot.runtime.realtime); none: the normal scheduler"))

    @field_validator("rate_hz")
    @classmethod
    def _rate(cls, v):
        hz = CONTROL_RATES[v] if isinstance(v, str) else v
        if not 1.0 <= hz <= 1000.0:
            raise ValueError(f"must be in [1, 1000] Hz, got {hz}")
        return hz

    @property
    def dt(self) -> float:
        """Control period (s)."""
        return 1.0 / float(self.rate_hz)

    @model_validator(mode="after")
    def _watchdog_after_period(self) -> "ControlSetup":
        if self.watchdog_s is not None and not self.watchdog_s > 2.0 / float(self.rate_hz):
            raise ValueError(f"watchdog_s ({self.watchdog_s} s) must exceed two control periods "
                             f"({2.0 / float(self.rate_hz)} s), or every jitter stops the arm")
        return self


class OperatorSetup(OperatorInputConfig):
    """:class:`~scopepilot.runtime.operator_input.OperatorInputConfig`, plus ``auto_enable``.

    ``auto_enable: true`` lets the program consent by itself (enabled from the first
    period, enabled again after a long loss), in place of the required sources: for a
    simulated arm only (the digital-twin demo); a setup with a real arm refuses it.
    """

    auto_enable: bool = False


class LogSetup(ConfigModel):
    """The run log (MCAP, :mod:`scopepilot.runtime.log`)."""

    path: str = Field(description="the MCAP file (an output: relative to the working directory)")
    frame_rate_hz: Hertz | None = Field(None, gt=0.0, le=60.0,
                                        description="frames kept per second (none: patient video is not kept)")


class Setup(ConfigModel):
    """A ``scopepilot run`` setup (see the module docstring), in SI units."""

    units: Literal["m"] = "m"
    name: str = "setup"
    backend: BackendSetup
    camera: CameraSetup
    trocar: TrocarSetup
    tissue: Tissue | None = None
    #: the cavity (L1, λ): the safety layer's floor at L1 and ceiling at λ·r, read by every controller
    #: (as in a scenario); none: only limits.insertion_min/max bound the insertion
    cavity: Cavity | None = None
    controller: ControllerParams = Field(default_factory=SpaceVectorControllerParams)
    limits: SafetyLimits = Field(default_factory=SafetyLimits)
    control: ControlSetup = Field(default_factory=ControlSetup)
    supervisor: SupervisorConfig = Field(default_factory=SupervisorConfig)
    operator: OperatorSetup = Field(default_factory=OperatorSetup)
    log: LogSetup | None = None

    @model_validator(mode="after")
    def _consistent(self) -> "Setup":
        if self.operator.auto_enable and self.backend.kind != "simulated":
            raise ValueError("operator.auto_enable: only a simulated arm may enable itself; a real arm needs "
                             "the operator's consent (pedal or console)")
        rt_control, rt_camera = self.control.realtime_priority, self.camera.realtime_priority
        if rt_camera is not None and (rt_control is None or rt_camera >= rt_control):
            raise ValueError(f"camera.realtime_priority ({rt_camera}) must be below control.realtime_priority "
                             f"({rt_control}): the control period preempts perception, never the other way round")
        if self.backend.kind == "ur":
            from scopepilot.robot.ur_options import CONTROLLER_RATE_HZ, series_of

            hz = CONTROLLER_RATE_HZ[series_of(self.backend.robot)]
            if float(self.control.rate_hz) != hz:
                raise ValueError(f"control.rate_hz: the {self.backend.robot}'s controller runs at {hz:g} Hz "
                                 f"(ur-{'e-series' if hz == 500 else 'cb3'}); got {float(self.control.rate_hz):g}")
            if self.control.watchdog_s is None:
                raise ValueError("control.watchdog_s: a UR arm needs the watchdog (ur-rtde's speed thread keeps "
                                 "the last speed if the client dies); give e.g. 0.02")
        if self.backend.kind == "mycobot":
            from scopepilot.robot.mycobot_protocol import MAX_RATE_HZ

            if float(self.control.rate_hz) > MAX_RATE_HZ:
                raise ValueError(f"control.rate_hz: a myCobot sustains at most {MAX_RATE_HZ:g} Hz (three round trips "
                                 f"a period over its TCP server), got {float(self.control.rate_hz):g}")
            if self.backend.reply_timeout_s is not None and self.backend.reply_timeout_s > self.control.dt:
                raise ValueError(f"backend.reply_timeout_s ({self.backend.reply_timeout_s} s) must not exceed the "
                                 f"control period ({self.control.dt:g} s): a dead link must be a fault within one")
        if self.cavity is not None and self.cavity.L1 < self.limits.insertion_min:
            raise ValueError(f"cavity.L1 ({self.cavity.L1} m) lies below limits.insertion_min "
                             f"({self.limits.insertion_min} m): the hard limit would never let the lens reach it")
        if self.limits.insertion_max >= self.trocar.scope_length:
            raise ValueError(f"limits.insertion_max ({self.limits.insertion_max} m) must be shorter than "
                             f"trocar.scope_length ({self.trocar.scope_length} m)")
        return self

    @property
    def psi_ref(self) -> float:
        """Roll reference ψ_ref (rad)."""
        return math.radians(self.trocar.roll_reference_deg)


# ------------------------------------------------------------------ loading
class LoadedSetup:
    """A validated setup with the files it refers to resolved.

    Attributes
    ----------
    setup : Setup
    path : Path
        The setup file.
    camera : PinholeCamera
        From the camera file.
    scenario : Scenario or None
        The digital twin's scenario.
    source : str or int
        The camera source, a path resolved against the setup's folder.
    log_path : Path or None
    """

    def __init__(self, setup: Setup, path: Path, camera: PinholeCamera, scenario, source, log_path) -> None:
        self.setup, self.path, self.camera, self.scenario, self.source, self.log_path = (
            setup, path, camera, scenario, source, log_path)


def _format(err: ValidationError, where: str) -> str:
    lines = [f"{where}: invalid setup"]
    tags = {"space-vector", "aehr", "ibvs", "plane", "sphere", "float", "str", "int", "literal['ur-e-series','ur-cb3']",
            "function-after[_rate(), float]", "function-after[_source(), int]", "function-after[_source(), str]"}
    for e in err.errors():
        parts = [str(p) for p in e["loc"] if str(p) not in tags and not str(p).startswith("function-")]
        loc = ".".join(parts) or "(top level)"
        lines.append(f"  - {loc}: {e['msg'].removeprefix('Value error, ')}")
    return "\n".join(dict.fromkeys(lines))


def _read(path: Path, what: str) -> Any:
    if not path.is_file():
        raise SetupError(f"{path}: no such {what} file" if not path.exists() else f"{path}: is a folder, not a file")
    try:
        return load_yaml(path, what)
    except YamlFileError as err:
        raise SetupError(str(err)) from None


def _alternative_model(field: str, key: str):
    return CONTROLLERS[key][0] if field == "alternatives" and key in CONTROLLERS else None


def setup_from_dict(raw: Any, where: str = "setup") -> Setup:
    """Validate a setup given as the file's mapping (``units: mm`` converted here)."""
    if not isinstance(raw, dict):
        raise SetupError(f"{where}: a setup is a YAML mapping of sections, got {type(raw).__name__}")
    try:
        raw = mapping_in_si(Setup, raw, _alternative_model)
    except ValueError as err:
        raise SetupError(f"{where}: {err}") from None
    try:
        return Setup.model_validate(raw)
    except ValidationError as err:
        raise SetupError(_format(err, where)) from None


def load_setup(path: str | Path) -> LoadedSetup:
    """Load a setup file and what it refers to (the camera file, the twin's scenario).

    Raises
    ------
    SetupError
        Naming the file and the field, for the setup or a file it refers to.
    """
    path = Path(path)
    setup = setup_from_dict(_read(path, "setup"), where=str(path))
    base = path.parent
    cam_path = base / setup.camera.intrinsics
    try:
        camera = CameraFile.model_validate(_read(cam_path, "camera") or {}).pinhole()
    except SetupError as err:
        raise SetupError(f"{path}: camera.intrinsics: {err}") from None
    except ValidationError as err:
        raise SetupError(_format(err, f"{path}: camera.intrinsics ({cam_path})").replace(": invalid setup", "")) from None
    scenario = None
    if setup.camera.is_twin:
        from scopepilot.sim.scenario import BUILTIN_SCENARIOS, ScenarioError, builtin_scenario, load_scenario

        name = setup.camera.scenario
        try:
            scenario = builtin_scenario(name) if name in BUILTIN_SCENARIOS else load_scenario(base / name)
        except ScenarioError as err:
            raise SetupError(f"{path}: camera.scenario: {err}") from None
    source = setup.camera.source
    kind = setup.camera.kind
    if kind in ("video", "images"):
        resolved = base / str(source)
        if not resolved.exists():
            raise SetupError(f"{path}: camera.source: {resolved} not found (a video file, an image folder, a "
                             "device index, a URL or digital-twin)")
        source = str(resolved)
    elif kind == "device":
        source = int(source)
    log_path = Path(setup.log.path) if setup.log is not None else None  # an output: where the user runs
    loaded = LoadedSetup(setup, path, camera, scenario, source, log_path)
    _check_start(loaded)
    return loaded


def _check_start(loaded: LoadedSetup) -> None:
    """The simulated arm's start must put the scope through the trocar, inside the hard band.

    A UR arm starts where it stands: :class:`~scopepilot.runtime.live.LiveRun` checks its
    measured joints with :func:`check_start` once connected.
    """
    s = loaded.setup
    if s.backend.kind == "ur":
        return
    from scopepilot.robot.registry import get_robot

    robot = get_robot(s.backend.robot)
    check_start(s, robot, initial_joints(s, robot), f"{loaded.path}: backend", "initial")


def check_start(s: Setup, robot, q: np.ndarray, where: str, which: str = "measured") -> None:
    """``q`` (rad) must put the scope through the trocar, inside the hard band; else :class:`SetupError`."""
    geometry = s.trocar.geometry()
    lens = geometry.lens_state(robot.fkine(q))
    if lens.rcm_error > s.limits.rcm_alarm:
        raise SetupError(f"{where}: the scope's shaft passes {lens.rcm_error * 1e3:.1f} mm from trocar.rcm at the "
                         f"{which} joints; the arm must start with the scope through the trocar")
    if not s.limits.insertion_min <= lens.insertion <= s.limits.insertion_max:
        raise SetupError(f"{where}: the {which} insertion ({lens.insertion * 1e3:.1f} mm) lies outside "
                         f"limits.insertion_min..insertion_max")


def initial_joints(setup: Setup, robot) -> np.ndarray:
    """The simulated arm's initial joints (rad): given, or the IK branch nearest home for the flange pose."""
    b = setup.backend
    if b.initial_joints_deg is not None:
        return np.radians(b.initial_joints_deg)
    sol = robot.ikine_nearest(b.initial_flange_pose.matrix(), robot.home)
    if not sol.success:
        raise SetupError(f"backend.initial_flange_pose: out of reach of {robot.name} ({sol.reason})")
    return sol.q


__all__ = ["CONTROL_RATES", "SetupError", "CameraFile", "BackendSetup", "CameraSetup", "TrocarSetup", "ControlSetup",
           "OperatorSetup", "LogSetup", "Setup", "LoadedSetup", "setup_from_dict", "load_setup", "initial_joints",
           "check_start"]
