"""The MuJoCo scene of a scenario: tissue, instruments through their trocars, the scope and its light.

Frames and conventions
----------------------
Everything is placed in the robot base frame ``{0}`` (m). The tissue is the scenario's
tissue (plane or sphere) with a small relief (a heightfield of a few mm about the plane,
so that the analytic surface the safety layer uses stays the mean surface) under a
procedural organ texture (:mod:`scopepilot.render.texture`).

Instrument ``i`` enters through its trocar point ``base_p_trocar_i`` and its tip follows the
scenario trajectory; the shaft lies on the line trocar → tip. **Default trocars** (the
seeds give none): on the abdominal wall at the height of the scope's RCM, ``trocar_radius``
(130 mm) from it horizontally, fanned over ``trocar_fan_deg`` (140°) about the horizontal
direction from the RCM to the instruments' mean tip. Each instrument's body frame has its
origin at the tip and ``+z`` pointing back along the shaft to the trocar.

**The tip is the centre of the jaws**, half a ``jaw_length`` behind their apex: the jaws
hinge ``jaw_length / 2`` behind it, reach ``jaw_length / 2`` ahead of it, and open and close
periodically. The jaws are the *tip region* (what the detector boxes), and the tip is the
point whose image Algorithm B's barycenter (DESIGN §4, Eq. 12–13, a reconstruction **[R]**) measures; with the apex
as the tip instead, the barycenter sits 10 px behind it by construction (measured with
true boxes on scenario IV-C), an offset no detector can remove. The scenario trajectory,
the keypoint of a data set and the ground truth of the vision loop are all this point.

The scope body carries the endoscope camera and a spotlight (the scope's light, falling
off with distance as ``1 / (a0 + a1·d + a2·d²)``). Its pose is set every frame from the
robot's forward kinematics (``base_T_cam``, OpenCV convention) by the renderer.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from scopepilot.render.gl import GL_BACKEND  # noqa: F401  (before mujoco)

import mujoco  # noqa: E402
import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from scopepilot.render.texture import organ_texture
from scopepilot.sim.scenario import Scenario
from scopepilot.sim.tissue import TissuePlane, TissueSphere

#: Instrument classes, as in the perception module (seed 001 Table II has two classes).
CLASS_NAMES: tuple[str, ...] = ("grasper", "scissors")

#: rotation from the OpenCV camera frame (x right, y down, z forward) to MuJoCo's (x right, y up, looks −z)
CV_R_MJ = np.diag([1.0, -1.0, -1.0])


class SceneConfig(BaseModel):
    """How a scenario is dressed for rendering (SI units; every field has a documented default)."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)  # NaN/inf refused, naming the field

    texture_seed: int = 0
    texture_size: int = Field(1024, ge=32, le=2048)
    tissue_extent: float = Field(0.30, gt=0.0, description="side of the tissue patch (m)")
    relief: float = Field(0.004, ge=0.0, le=0.03, description="peak-to-peak tissue relief (m)")
    trocars: list[tuple[float, float, float]] | None = Field(
        None, description="trocar point per instrument, base frame (m); default: fanned around the RCM")
    trocar_radius: float = Field(0.13, gt=0.0)
    trocar_fan_deg: float = Field(140.0, ge=0.0, le=360.0)
    classes: list[str] | None = Field(None, description="class per instrument; default alternates grasper/scissors")
    shaft_radius: float = Field(0.0025, gt=0.0)
    jaw_length: float = Field(0.015, gt=0.0, description="jaw length (m); 15 mm, as a 5 mm grasper")
    jaw_open_deg: float = Field(20.0, ge=0.0, le=60.0, description="largest half-opening of the jaws")
    jaw_period: float = Field(2.0, gt=0.0, description="open-close period (s)")
    light_cutoff_deg: float = Field(55.0, gt=0.0, le=90.0)
    light_attenuation: tuple[float, float, float] = (0.3, 0.0, 60.0)
    tissue_specular: float = Field(0.35, ge=0.0, le=1.0)
    markers: list[tuple[float, float, float]] = Field(
        default_factory=list, description="calibration spheres (base frame, m), e.g. to check the intrinsics")
    marker_radius: float = Field(0.001, gt=0.0)
    msaa_samples: int = Field(
        4, ge=0, le=16, description="multisample anti-aliasing of the colour pass (MuJoCo's offsamples); "
        "4 renders every shipped data set, 0 is about a third faster on a software renderer")


@dataclass(frozen=True)
class InstrumentGeometry:
    """Where instrument ``index`` enters and which geoms are its tip region."""

    index: int
    name: str
    class_id: int
    base_p_trocar: np.ndarray
    tip_geoms: tuple[int, ...]  # the jaws: the tip region a detector should box
    all_geoms: tuple[int, ...]


def default_trocars(scenario: Scenario, radius: float, fan_deg: float) -> list[np.ndarray]:
    """Trocar points on the abdominal wall, fanned about the direction to the mean tip (see module doc)."""
    rcm = np.asarray(scenario.rcm, dtype=float)
    mean_tip = np.mean([inst.trajectory.positions(np.array([0.0]))[0] for inst in scenario.instruments], axis=0)
    off = mean_tip[:2] - rcm[:2]
    a0 = math.atan2(off[1], off[0]) if np.linalg.norm(off) > 0.01 else 0.0
    n = len(scenario.instruments)
    step = math.radians(fan_deg) / max(n - 1, 1)
    out = []
    for i in range(n):
        a = a0 + (i - (n - 1) / 2) * step if n > 1 else a0
        out.append(rcm + np.array([radius * math.cos(a), radius * math.sin(a), 0.0]))
    return out


def _frame_from_z(z: np.ndarray) -> np.ndarray:
    """A rotation whose third column is the unit vector ``z``."""
    z = z / np.linalg.norm(z)
    helper = np.array([0.0, 0.0, 1.0]) if abs(z[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    return np.column_stack([x, np.cross(z, x), z])


def _quat(R: np.ndarray) -> np.ndarray:
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(R, dtype=float).ravel())
    return q


def _fmt(v) -> str:
    return " ".join(f"{float(c):.9g}" for c in v)


class EndoscopeScene:
    """A compiled MuJoCo model of a scenario, posed kinematically (no dynamics).

    Parameters
    ----------
    scenario : Scenario
        Tissue, instruments and camera come from here.
    config : SceneConfig, optional

    Raises
    ------
    ValueError
        When ``config.trocars`` or ``config.classes`` does not have one entry per instrument,
        or a trocar is below the tissue.
    """

    def __init__(self, scenario: Scenario, config: SceneConfig | None = None) -> None:
        self.scenario = scenario
        self.config = cfg = config or SceneConfig()
        n = len(scenario.instruments)
        if cfg.trocars is not None and len(cfg.trocars) != n:
            raise ValueError(f"scene.trocars: give one trocar per instrument ({n}), got {len(cfg.trocars)}")
        classes = cfg.classes or [CLASS_NAMES[i % len(CLASS_NAMES)] for i in range(n)]
        if len(classes) != n:
            raise ValueError(f"scene.classes: give one class per instrument ({n}), got {len(classes)}")
        for c in classes:
            if c not in CLASS_NAMES:
                raise ValueError(f"scene.classes: unknown class {c!r}; choose from {list(CLASS_NAMES)}")
        trocars = ([np.asarray(t, float) for t in cfg.trocars] if cfg.trocars is not None
                   else default_trocars(scenario, cfg.trocar_radius, cfg.trocar_fan_deg))
        tissue = scenario.tissue
        for i, t in enumerate(trocars):
            if _below_tissue(tissue, t):
                raise ValueError(f"scene.trocars[{i}]: {np.round(t * 1e3, 1).tolist()} mm lies inside the tissue; "
                                 "put the trocar on the abdominal wall above it")
        self.model = mujoco.MjModel.from_xml_string(self._mjcf(classes))
        self._fill_assets()
        self.data = mujoco.MjData(self.model)
        m = self.model
        self.camera_id = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_CAMERA, "endoscope")
        self.scope_mocap = m.body_mocapid[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "scope")]
        self.instruments: list[InstrumentGeometry] = []
        for i, inst in enumerate(scenario.instruments):
            tip_geoms, all_geoms = [], []
            for g in range(m.ngeom):
                name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g) or ""
                if name.startswith(f"inst{i}_"):
                    all_geoms.append(g)
                    if "_jaw" in name:
                        tip_geoms.append(g)
            self.instruments.append(InstrumentGeometry(i, inst.name, CLASS_NAMES.index(classes[i]), trocars[i],
                                                       tuple(tip_geoms), tuple(all_geoms)))
        #: (N, 3) the instruments' own trocars (m), the default of :meth:`pose`
        self.base_p_trocars = np.array([ins.base_p_trocar for ins in self.instruments])
        self._inst_mocap = [m.body_mocapid[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, f"inst{i}")]
                            for i in range(n)]
        self._jaw_qpos = [(m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, f"inst{i}_jawA")],
                           m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, f"inst{i}_jawB")])
                          for i in range(n)]
        self.geom_instrument = np.full(m.ngeom, -1, dtype=np.int32)
        for ins in self.instruments:
            self.geom_instrument[list(ins.all_geoms)] = ins.index
        self.geom_is_tip = np.zeros(m.ngeom, dtype=bool)
        for ins in self.instruments:
            self.geom_is_tip[list(ins.tip_geoms)] = True
        self.marker_geoms = tuple(mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f"marker{k}")
                                  for k in range(len(cfg.markers)))
        self.tissue_material = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_MATERIAL, "organ")

    # ------------------------------------------------------------------ model text
    def _mjcf(self, classes: list[str]) -> str:
        cfg = self.config
        tissue = self.scenario.tissue
        rcm = np.asarray(self.scenario.rcm, float)
        ext = cfg.tissue_extent
        a0, a1, a2 = cfg.light_attenuation
        if isinstance(tissue, TissuePlane):
            nrm = np.asarray(tissue.normal, float)
            p = np.asarray(tissue.point, float)
            centre = rcm - ((rcm - p) @ nrm) * nrm  # the RCM's foot on the plane
            R = _frame_from_z(nrm)
            pos = centre - 0.5 * cfg.relief * nrm  # relief spans ±relief/2 about the plane
            tissue_xml = (f'<geom name="tissue" type="hfield" hfield="tissue" material="organ" '
                          f'pos="{_fmt(pos)}" quat="{_fmt(_quat(R))}"/>')
            tex_type = "2d"
        elif isinstance(tissue, TissueSphere):
            tissue_xml = (f'<geom name="tissue" type="sphere" size="{tissue.radius:.9g}" material="organ" '
                          f'pos="{_fmt(tissue.centre)}"/>')
            tex_type = "cube"
        else:  # pragma: no cover - the union has two members
            raise ValueError(f"scene: unsupported tissue kind {type(tissue).__name__}")
        s = cfg.texture_size
        inst_xml = []
        for i, c in enumerate(classes):
            r = cfg.shaft_radius
            jl = cfg.jaw_length
            h = 0.5 * jl  # the hinge: the tip (body origin) is the centre of the jaws
            if c == "grasper":  # blunt parallel jaws and a dark ring
                jaw = f'type="box" size="{0.45 * r:.6g} {0.35 * r:.6g} {0.5 * jl:.6g}" pos="0 0 {-0.5 * jl:.6g}"'
                ring = f'<geom name="inst{i}_ring" type="cylinder" size="{1.05 * r:.6g} 0.0015" pos="0 0 {h + 0.006:.6g}" material="ring"/>'
            else:  # long pointed blades
                jaw = f'type="capsule" fromto="0 0 0 0 0 {-jl:.6g}" size="{0.3 * r:.6g}"'
                ring = ""
            inst_xml.append(f"""
    <body name="inst{i}" mocap="true">
      <geom name="inst{i}_shaft" type="cylinder" fromto="0 0 {h + 0.004:.6g} 0 0 0.45" size="{r:.6g}" material="metal"/>
      <geom name="inst{i}_collar" type="cylinder" fromto="0 0 {h:.6g} 0 0 {h + 0.004:.6g}" size="{1.15 * r:.6g}" material="collar"/>
      {ring}
      <body name="inst{i}_jawA" pos="0 {0.4 * r:.6g} {h:.6g}">
        <joint name="inst{i}_jawA" type="hinge" axis="1 0 0" range="-1.2 1.2"/>
        <geom name="inst{i}_jawA" {jaw} material="metal"/>
      </body>
      <body name="inst{i}_jawB" pos="0 {-0.4 * r:.6g} {h:.6g}">
        <joint name="inst{i}_jawB" type="hinge" axis="1 0 0" range="-1.2 1.2"/>
        <geom name="inst{i}_jawB" {jaw} material="metal"/>
      </body>
    </body>""")
        markers = "".join(f'<geom name="marker{k}" type="sphere" size="{cfg.marker_radius:.6g}" pos="{_fmt(p)}" '
                          f'rgba="0.1 0.9 0.2 1"/>' for k, p in enumerate(cfg.markers))
        cam = self.scenario.camera
        return f"""<mujoco model="scopepilot-{self.scenario.name}">
  <visual>
    <global offwidth="{max(cam.width, 640)}" offheight="{max(cam.height, 480)}"/>
    <headlight ambient="0.04 0.03 0.03" diffuse="0 0 0" specular="0 0 0"/>
    <map znear="0.005" zfar="20"/>
    <quality shadowsize="0" offsamples="{cfg.msaa_samples}"/>
    <rgba haze="0.12 0.03 0.03 1"/>
  </visual>
  <statistic extent="0.5" center="{_fmt(rcm)}"/>
  <asset>
    <hfield name="tissue" nrow="65" ncol="65" size="{ext / 2:.6g} {ext / 2:.6g} {max(cfg.relief, 1e-5):.6g} 0.005"/>
    <texture name="organ" type="{tex_type}" builtin="flat" width="{s}" height="{s}" rgb1="0.8 0.3 0.3"/>
    <material name="organ" texture="organ" specular="{cfg.tissue_specular:.3g}" shininess="0.6" reflectance="0"/>
    <material name="metal" rgba="0.58 0.6 0.63 1" specular="0.9" shininess="0.8"/>
    <material name="collar" rgba="0.25 0.25 0.28 1" specular="0.5" shininess="0.5"/>
    <material name="ring" rgba="0.08 0.08 0.1 1" specular="0.2" shininess="0.3"/>
  </asset>
  <worldbody>
    {tissue_xml}
    <body name="scope" mocap="true">
      <camera name="endoscope" pos="0 0 0" fovy="60"/>
      <light name="scope_light" mode="fixed" pos="0 0 0" dir="0 0 -1" directional="false" castshadow="false"
             cutoff="{cfg.light_cutoff_deg:.4g}" exponent="3" attenuation="{a0:.6g} {a1:.6g} {a2:.6g}"
             diffuse="1.4 1.36 1.3" specular="0.6 0.6 0.6" ambient="0.05 0.05 0.05"/>
    </body>
    {"".join(inst_xml)}
    {markers}
  </worldbody>
</mujoco>"""

    def _fill_assets(self) -> None:
        """Write the procedural texture and the relief into the compiled model (before any upload)."""
        m = self.model
        cfg = self.config
        self.set_texture(organ_texture(cfg.texture_seed, cfg.texture_size))
        rng = np.random.default_rng(cfg.texture_seed + 7919)
        nr, nc = int(m.hfield_nrow[0]), int(m.hfield_ncol[0])
        import cv2

        coarse = rng.random((6, 6)).astype(np.float32)
        h = cv2.resize(coarse, (nc, nr), interpolation=cv2.INTER_CUBIC)
        h = (h - h.min()) / max(float(h.max() - h.min()), 1e-9)
        adr = int(m.hfield_adr[0])
        m.hfield_data[adr:adr + nr * nc] = h.ravel()

    def set_texture(self, rgb: np.ndarray) -> None:
        """Replace the tissue texture (``size × size × 3`` uint8); the renderer re-uploads it."""
        m = self.model
        tid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_TEXTURE, "organ")
        w, h = int(m.tex_width[tid]), int(m.tex_height[tid])
        if rgb.shape != (w, w, 3):
            raise ValueError(f"texture: expected a {w}x{w}x3 image, got {rgb.shape}")
        data = rgb if h == w else np.concatenate([rgb] * (h // w), axis=0)  # cube maps: six faces
        adr = int(m.tex_adr[tid])
        m.tex_data[adr:adr + data.size] = data.ravel()
        self.texture_id = tid

    # ------------------------------------------------------------------ posing
    def jaw_opening(self, t: float, index: int) -> float:
        """Half-opening of instrument ``index``'s jaws at time ``t`` (rad), phase-shifted per instrument."""
        cfg = self.config
        phase = 2 * math.pi * (t / cfg.jaw_period + 0.37 * index)
        return math.radians(cfg.jaw_open_deg) * 0.5 * (1 - math.cos(phase))

    def pose(self, base_T_cam: np.ndarray, base_p_tips: np.ndarray, t: float = 0.0,
             jaw_openings: np.ndarray | None = None, base_p_trocars: np.ndarray | None = None) -> None:
        """Place the scope (OpenCV ``base_T_cam``) and the instrument tips ``(N, 3)`` (m), then run kinematics.

        ``base_p_trocars`` ``(N, 3)`` (m) moves the trocars for this pose only (the data sets'
        geometry randomization); by default each instrument enters through its own trocar.
        """
        m, d = self.model, self.data
        tips = np.asarray(base_p_tips, float)
        if tips.shape != (len(self.instruments), 3):
            raise ValueError(f"scene: expected {len(self.instruments)} tip positions (N, 3), got {tips.shape}")
        trocars = self.base_p_trocars if base_p_trocars is None else np.asarray(base_p_trocars, float)
        if trocars.shape != tips.shape:
            raise ValueError(f"scene: expected {len(self.instruments)} trocar points (N, 3), got {trocars.shape}")
        d.mocap_pos[self.scope_mocap] = base_T_cam[:3, 3]
        d.mocap_quat[self.scope_mocap] = _quat(base_T_cam[:3, :3] @ CV_R_MJ)
        for ins, mid, (qa, qb) in zip(self.instruments, self._inst_mocap, self._jaw_qpos):
            axis = trocars[ins.index] - tips[ins.index]
            d.mocap_pos[mid] = tips[ins.index]
            d.mocap_quat[mid] = _quat(_frame_from_z(axis))
            a = self.jaw_opening(t, ins.index) if jaw_openings is None else float(jaw_openings[ins.index])
            d.qpos[qa] = a  # jaw A sits on +y: a positive hinge angle about x opens it outward
            d.qpos[qb] = -a
        mujoco.mj_kinematics(m, d)
        mujoco.mj_camlight(m, d)


def _below_tissue(tissue, p: np.ndarray) -> bool:
    if isinstance(tissue, TissuePlane):
        return float((p - np.asarray(tissue.point)) @ np.asarray(tissue.normal)) <= 0.0
    return float(np.linalg.norm(p - np.asarray(tissue.centre))) <= tissue.radius
