"""Load the exoskeleton leg into Pinocchio and expose its rigid-body dynamics.

``load_model`` accepts nothing (the committed default URDF), a URDF path, URDF text, or a
:class:`~exo_pin.model.parameters.LegParameters` (optionally with a device). It validates the URDF
(well-formed XML, exactly two revolute joints named ``hip_flexion`` and ``knee_flexion`` about
parallel sagittal axes, everything else fixed) and returns an :class:`ExoLegModel`.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin

from exo_pin.conventions import JOINTS
from exo_pin.exceptions import ModelError, ParameterError, ShapeError
from exo_pin.model.meshes import confine_meshes
from exo_pin.model.parameters import DeviceParameters, LegParameters, default_subject
from exo_pin.model.text_files import URDF_MAX_BYTES, read_text
from exo_pin.model.urdf_checks import (
    check_inertials,
    check_limits_are_radians,
    check_origins,
    parse_float,
)
from exo_pin.model.urdf_gen import (
    ANKLE_FRAME,
    HIP_AXIS,
    HIP_JOINT,
    KNEE_AXIS,
    KNEE_JOINT,
    generate_urdf,
)

#: The committed default URDF (regenerate with ``exo urdf``).
DEFAULT_URDF = Path(__file__).resolve().parents[2] / "urdf" / "exo_leg.urdf"
#: Parameters file the default URDF is generated from.
DEFAULT_PARAMETERS = Path(__file__).resolve().parents[2] / "urdf" / "default.toml"

JOINT_NAMES = (HIP_JOINT, KNEE_JOINT)


def as_joint_vector(name: str, value: object) -> np.ndarray:
    """Return ``value`` as a fresh float64 array of shape (2,), or raise :class:`ShapeError`.

    Integers and floats are accepted; booleans, strings, complex numbers and objects are not
    (``np.array(["1", "2"], float)`` would silently parse text, ``[None, 1]`` would become NaN).
    """
    raw = np.asarray(value)
    if raw.dtype.kind not in "iuf":
        raise ShapeError(
            f"{name}={value!r} has dtype {raw.dtype}; expected real numbers (hip, knee)"
        )
    arr = np.array(raw, dtype=np.float64)
    if arr.shape != (2,):
        raise ShapeError(f"{name} has shape {arr.shape}; expected (2,) in joint order (hip, knee)")
    if not np.all(np.isfinite(arr)):
        raise ShapeError(f"{name}={arr.tolist()} contains non-finite values")
    return arr


def _parse_urdf(text: str) -> tuple[ET.Element, DeviceParameters]:
    try:
        root = ET.fromstring(text)
    except ET.ParseError as exc:
        raise ModelError(f"malformed URDF: {exc}") from exc
    if root.tag != "robot":
        raise ModelError(f"malformed URDF: root element is <{root.tag}>, expected <robot>")
    joints = {j.get("name"): j for j in root.findall("joint")}
    for name in JOINT_NAMES:
        if name not in joints:
            raise ModelError(
                f"URDF lacks the {name!r} joint; joints present: {sorted(str(n) for n in joints)}"
            )
        jtype = joints[name].get("type")
        if jtype != "revolute":
            raise ModelError(f"joint {name!r} has type {jtype!r}; expected 'revolute'")
    extra = [n for n, j in joints.items() if n not in JOINT_NAMES and j.get("type") != "fixed"]
    if extra:
        raise ModelError(
            f"URDF has extra actuated joints {extra}; only {list(JOINT_NAMES)} may move "
            "(make the others 'fixed')"
        )
    lower: list[float] = []
    upper: list[float] = []
    effort: list[float] = []
    velocity: list[float] = []
    damping: list[float] = []
    friction: list[float] = []
    for name in JOINT_NAMES:
        limit = joints[name].find("limit")
        if limit is None:
            raise ModelError(
                f"joint {name!r} has no <limit>; expected lower, upper, effort, velocity"
            )
        for key, out in (
            ("lower", lower),
            ("upper", upper),
            ("effort", effort),
            ("velocity", velocity),
        ):
            out.append(parse_float(f"joint {name!r} <limit {key}>", limit.get(key), "nan"))
        dyn = joints[name].find("dynamics")
        for key, out in (("damping", damping), ("friction", friction)):
            out.append(
                parse_float(f"joint {name!r} <dynamics {key}>", dyn.get(key), "0")
                if dyn is not None
                else 0.0
            )
    ratios = [1.0, 1.0]
    for trans in root.findall("transmission"):
        joint = trans.find("joint")
        reduction = trans.find("actuator/mechanicalReduction")
        if joint is not None and reduction is not None and joint.get("name") in JOINT_NAMES:
            ratios[JOINT_NAMES.index(str(joint.get("name")))] = parse_float(
                f"transmission of {joint.get('name')!r} <mechanicalReduction>", reduction.text, ""
            )
    values = {"lower": lower, "upper": upper, "effort": effort, "velocity": velocity}
    for key, vals in values.items():
        if not all(math.isfinite(v) for v in vals):
            raise ModelError(f"<limit {key}> missing or non-finite in URDF: {vals}")
    check_limits_are_radians(JOINT_NAMES, lower, upper)
    check_origins(root)
    check_inertials(root)
    try:
        device = DeviceParameters(
            transmission_ratio=(ratios[0], ratios[1]),
            max_torque=(effort[0], effort[1]),
            max_velocity=(velocity[0], velocity[1]),
            rom_lower=(lower[0], lower[1]),
            rom_upper=(upper[0], upper[1]),
            damping=(damping[0], damping[1]),
            friction=(friction[0], friction[1]),
        )
    except ParameterError as exc:
        raise ModelError(f"URDF joint limits or transmissions are invalid: {exc}") from exc
    return root, device


@dataclass(frozen=True)
class JointLimits:
    """Joint limits read from the URDF, joint order (hip, knee).

    Attributes:
        lower: Range of motion, lower end [rad].
        upper: Range of motion, upper end [rad].
        effort: Maximum torque [N m].
        velocity: Maximum angular velocity [rad/s].
    """

    lower: np.ndarray
    upper: np.ndarray
    effort: np.ndarray
    velocity: np.ndarray


class ExoLegModel:
    """The exoskeleton leg as a Pinocchio model, with validated dynamics calls.

    Attributes:
        model: The Pinocchio model (2 revolute joints, fixed base).
        data: A Pinocchio data buffer owned by this object.
        urdf: The URDF text the model was built from.
        urdf_dir: The URDF file's folder (``None`` for text): meshes resolve relative to it and
            must lie in it or in the package's folders (:mod:`exo_pin.model.meshes`).
        device: Limits, damping and transmission ratios read from the URDF.
        parameters: Leg parameters read back from the URDF's inertials and joint placements.
    """

    def __init__(
        self, urdf_text: str, source: str = "<text>", urdf_dir: str | Path | None = None
    ) -> None:
        try:
            root, device = _parse_urdf(urdf_text)
        except ModelError as exc:
            raise ModelError(f"{source}: {exc}") from None
        self.urdf_dir = None if urdf_dir is None else Path(urdf_dir)
        confine_meshes(root, self.urdf_dir, source)  # refuse meshes outside the allowed folders
        try:
            model = pin.buildModelFromXML(urdf_text)
        except (RuntimeError, ValueError) as exc:
            raise ModelError(f"{source}: Pinocchio could not build the URDF: {exc}") from exc
        if model.nq != 2 or model.nv != 2:
            raise ModelError(f"{source}: expected nq = nv = 2, got nq={model.nq}, nv={model.nv}")
        self.hip_id = model.getJointId(HIP_JOINT)
        self.knee_id = model.getJointId(KNEE_JOINT)
        if model.parents[self.knee_id] != self.hip_id:
            raise ModelError(f"{source}: {KNEE_JOINT!r} must be the child of {HIP_JOINT!r}")
        for jid, name, expected in (
            (self.hip_id, HIP_JOINT, HIP_AXIS),
            (self.knee_id, KNEE_JOINT, KNEE_AXIS),
        ):
            axis = self._joint_axis(model, jid)
            if not np.allclose(axis, expected, rtol=0.0, atol=1e-9):
                raise ModelError(
                    f"{source}: joint {name!r} axis {np.round(axis, 12).tolist()} (base frame, "
                    f"q = 0) must be {list(expected)}: hip flexion is positive about -y, knee "
                    "flexion about +y (x forward, y left, z up)"
                )
        if not model.existFrame(ANKLE_FRAME):
            raise ModelError(f"{source}: URDF lacks the {ANKLE_FRAME!r} link at the shank's end")
        ankle_parent = model.frames[model.getFrameId(ANKLE_FRAME)].parentJoint
        if ankle_parent != self.knee_id:
            raise ModelError(
                f"{source}: the {ANKLE_FRAME!r} frame must be fixed to the shank (child of "
                f"{KNEE_JOINT!r}), not to joint {model.names[ankle_parent]!r}"
            )
        self.model = model
        self.data = model.createData()
        self.urdf = urdf_text
        self.source = source
        self.device = device
        #: Sign of each joint's flexion relative to the URDF axis; always (1, 1) once validated.
        self.axis_sign = np.ones(2)
        self.parameters = self._read_parameters()

    @staticmethod
    def _joint_axis(model: pin.Model, jid: int) -> np.ndarray:
        data = model.createData()
        pin.forwardKinematics(model, data, pin.neutral(model), np.eye(model.nv)[jid - 1])
        return np.asarray(data.oMi[jid].rotation @ data.v[jid].angular)

    def _read_parameters(self) -> LegParameters:
        """Read the paper's parameters from the model at ``q = 0``, in the base frame.

        Raises:
            ModelError: the leg does not hang along ``-z`` at ``q = 0`` (a joint, the ankle or a
                centre of mass is off the segment's line in the sagittal plane by more than
                1e-9 m), or the values read back are not a valid :class:`LegParameters`.
        """
        model, data = self.model, self.model.createData()
        pin.forwardKinematics(model, data, pin.neutral(model))
        hip, knee = data.oMi[self.hip_id], data.oMi[self.knee_id]
        ankle = model.frames[model.getFrameId(ANKLE_FRAME)].placement.translation
        values: dict[str, float] = {}
        # Each segment's far end relative to its joint, in the base frame (no subtraction: exact).
        segments = (
            (
                "thigh",
                self.hip_id,
                hip,
                model.jointPlacements[self.knee_id].translation,
                ("m_t", "l_t", "l_ct", "I_t"),
            ),
            ("shank", self.knee_id, knee, ankle, ("m_s", "l_s", "l_cs", "I_s")),
        )
        for segment, jid, origin, end, (m, length, lc, inertia) in segments:
            body = model.inertias[jid]
            if not body.mass > 0.0:
                raise ModelError(
                    f"{self.source}: the {segment}'s {m}={body.mass!r} must be > 0 [kg]"
                )
            com, tip = origin.rotation @ body.lever, origin.rotation @ end
            for what, vec in (("far end", tip), ("centre of mass", com)):
                if abs(vec[0]) > 1e-9 or vec[2] >= 0.0:
                    raise ModelError(
                        f"{self.source}: the {segment}'s {what} lies at (x, z) = "
                        f"({vec[0]:.6g}, {vec[2]:.6g}) m from its joint at q = 0; the leg model "
                        "needs it on the segment, straight below the joint (x = 0, z < 0)"
                    )
            values[m] = float(body.mass)
            values[length] = float(-tip[2])
            values[lc] = float(-com[2])
            values[inertia] = float((origin.rotation @ body.inertia @ origin.rotation.T)[1, 1])
        try:
            return LegParameters(**values, name=f"read from {self.source}")
        except ParameterError as exc:
            raise ModelError(
                f"{self.source}: the URDF's inertials are not a valid leg: {exc}"
            ) from exc

    # --- limits -----------------------------------------------------------------------------
    @property
    def limits(self) -> JointLimits:
        """Joint limits from the URDF (fresh arrays)."""
        d = self.device
        return JointLimits(d.lower, d.upper, d.torque_limit, d.velocity_limit)

    # --- dynamics ---------------------------------------------------------------------------
    def forward_dynamics(self, q: object, v: object, tau: object) -> np.ndarray:
        """Joint accelerations [rad/s^2] from Pinocchio's ABA, ``M^-1 (tau - C v - G)``."""
        q, v, tau = as_joint_vector("q", q), as_joint_vector("v", v), as_joint_vector("tau", tau)
        return np.array(pin.aba(self.model, self.data, q, v, tau))

    def inverse_dynamics(self, q: object, v: object, a: object) -> np.ndarray:
        """Joint torques [N m] from Pinocchio's RNEA, ``M a + C v + G``."""
        q, v, a = as_joint_vector("q", q), as_joint_vector("v", v), as_joint_vector("a", a)
        return np.array(pin.rnea(self.model, self.data, q, v, a))

    def mass_matrix(self, q: object) -> np.ndarray:
        """Joint-space inertia matrix ``M(q)`` [kg m^2] from CRBA (full, symmetric)."""
        q = as_joint_vector("q", q)
        M = np.array(pin.crba(self.model, self.data, q))
        return np.triu(M) + np.triu(M, 1).T

    def coriolis_matrix(self, q: object, v: object) -> np.ndarray:
        """Coriolis matrix ``C(q, v)`` [N m s/rad], with ``dM/dt - 2C`` skew-symmetric."""
        q, v = as_joint_vector("q", q), as_joint_vector("v", v)
        return np.array(pin.computeCoriolisMatrix(self.model, self.data, q, v))

    def gravity(self, q: object) -> np.ndarray:
        """Generalised gravity torque ``G(q)`` [N m]."""
        q = as_joint_vector("q", q)
        return np.array(pin.computeGeneralizedGravity(self.model, self.data, q))

    def nonlinear_effects(self, q: object, v: object) -> np.ndarray:
        """``C(q, v) v + G(q)`` [N m]."""
        q, v = as_joint_vector("q", q), as_joint_vector("v", v)
        return np.array(pin.nonLinearEffects(self.model, self.data, q, v))

    def energy(self, q: object, v: object) -> float:
        """Total mechanical energy, kinetic plus gravitational potential [J]."""
        q, v = as_joint_vector("q", q), as_joint_vector("v", v)
        kinetic = pin.computeKineticEnergy(self.model, self.data, q, v)
        potential = pin.computePotentialEnergy(self.model, self.data, q)
        return float(kinetic + potential)

    def torque_regressor(self, q: object, v: object, a: object) -> np.ndarray:
        """Joint torque regressor ``Y(q, v, a)`` (2 x 20): ``Y @ dynamic_parameters() = tau``."""
        q, v, a = as_joint_vector("q", q), as_joint_vector("v", v), as_joint_vector("a", a)
        return np.array(pin.computeJointTorqueRegressor(self.model, self.data, q, v, a))

    def dynamic_parameters(self) -> np.ndarray:
        """The model's 20 inertial parameters (10 per link), Pinocchio's ordering."""
        return np.concatenate(
            [self.model.inertias[j].toDynamicParameters() for j in (self.hip_id, self.knee_id)]
        )

    def points(self, q: object) -> np.ndarray:
        """Sagittal positions (x forward, z up) [m] of hip, knee and ankle, shape (3, 2)."""
        q = as_joint_vector("q", q)
        pin.forwardKinematics(self.model, self.data, q)
        pin.updateFramePlacements(self.model, self.data)
        ankle = self.data.oMf[self.model.getFrameId(ANKLE_FRAME)].translation
        pts = [
            self.data.oMi[self.hip_id].translation,
            self.data.oMi[self.knee_id].translation,
            ankle,
        ]
        return np.array([[p[0], p[2]] for p in pts])

    def summary(self) -> str:
        """A human-readable summary of the model and its limits."""
        p, d = self.parameters, self.device
        lines = [f"exo leg model from {self.source}"]
        for seg, m, ln, lc, inertia in (
            ("thigh", p.m_t, p.l_t, p.l_ct, p.I_t),
            ("shank", p.m_s, p.l_s, p.l_cs, p.I_s),
        ):
            s = seg[0]
            lines.append(
                f"  {seg}: m_{s}={m:.3f} kg  l_{s}={ln:.3f} m  l_c{s}={lc:.3f} m  "
                f"I_{s}={inertia:.4f} kg m^2"
            )
        for i, joint in enumerate(JOINTS):
            lo, hi = math.degrees(d.rom_lower[i]), math.degrees(d.rom_upper[i])
            lines.append(
                f"  {joint}: ROM [{lo:.0f}, {hi:.0f}] deg, max torque {d.max_torque[i]:.1f} N m, "
                f"max velocity {d.max_velocity[i]:.2f} rad/s, ratio {d.transmission_ratio[i]:.2f}"
            )
        return "\n".join(lines)


def load_model(
    source: str | Path | LegParameters | None = None, device: DeviceParameters | None = None
) -> ExoLegModel:
    """Load the exoskeleton leg.

    Args:
        source: ``None`` for the committed default URDF (or, if absent, the default subject), a path
            to a URDF file, URDF text (a string starting with ``<``), or leg parameters.
        device: Device limits used when ``source`` is leg parameters (ignored otherwise: a URDF
            carries its own limits).

    Returns:
        The validated model.

    Raises:
        ModelError: the file is missing or the URDF is malformed or not an exoskeleton leg.
    """
    if source is None:
        if DEFAULT_URDF.is_file():
            return ExoLegModel(DEFAULT_URDF.read_text(), str(DEFAULT_URDF), DEFAULT_URDF.parent)
        return ExoLegModel(generate_urdf(default_subject(), device), source="default subject")
    if isinstance(source, LegParameters):
        return ExoLegModel(generate_urdf(source, device), source=f"parameters ({source.name})")
    if isinstance(source, str) and source.lstrip().startswith("<"):
        return ExoLegModel(source, source="<URDF text>")
    if isinstance(source, str | Path):
        path = Path(source)
        if not path.is_file():
            raise ModelError(f"URDF file {str(path)!r} does not exist")
        text = read_text(path, ModelError, "URDF", URDF_MAX_BYTES)
        return ExoLegModel(text, source=str(path), urdf_dir=path.parent)
    raise ModelError(
        f"source={source!r} ({type(source).__name__}) must be None, a URDF path, URDF text, or "
        "LegParameters"
    )
