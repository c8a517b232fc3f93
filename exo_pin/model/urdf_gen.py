"""Generate the exoskeleton leg's URDF from leg and device parameters.

Frames (the URDF's, and Pinocchio's once loaded): ``x`` forward, ``y`` to the subject's left,
``z`` up; gravity along ``-z``. At ``q = 0`` the leg hangs straight down: the thigh from the hip
(``pelvis`` origin) to the knee at ``(0, 0, -l_t)``, the shank from the knee to the ``ankle``
frame at ``(0, 0, -l_t - l_s)``. Hip flexion (positive) swings the thigh forward, so the hip axis is
``-y``; knee flexion (positive) swings the shank backwards relative to the thigh, so the knee axis
is ``+y``. The shank's absolute angle from the vertical is therefore ``q_hip - q_knee``.
"""

from __future__ import annotations

from exo_pin.exceptions import ParameterError
from exo_pin.model.inertia import com_inertia_tensor
from exo_pin.model.parameters import DeviceParameters, LegParameters

#: Names used in the generated URDF (and required by :func:`exo_pin.load_model`).
HIP_JOINT = "hip_flexion"
KNEE_JOINT = "knee_flexion"
ANKLE_FRAME = "ankle"
BASE_LINK = "pelvis"
#: Joint axes of the generated URDF (see module docstring).
HIP_AXIS = (0.0, -1.0, 0.0)
KNEE_AXIS = (0.0, 1.0, 0.0)
#: Command recorded in the generated file's header.
GENERATOR_COMMAND = "exo urdf"


def _comment_text(text: str) -> str:
    """``text`` made safe inside an XML comment, which may not contain ``--`` nor end in ``-``."""
    while "--" in text:
        text = text.replace("--", "- -")
    return text + " " if text.endswith("-") else text


def _f(x: float) -> str:
    return f"{float(x):.12g}"


def _inertial(mass: float, com: float, inertia: float) -> str:
    tensor = com_inertia_tensor(inertia)
    return (
        "    <inertial>\n"
        f'      <origin xyz="0 0 {_f(-com)}" rpy="0 0 0"/>\n'
        f'      <mass value="{_f(mass)}"/>\n'
        f'      <inertia ixx="{_f(tensor[0, 0])}" ixy="0" ixz="0" iyy="{_f(tensor[1, 1])}" '
        f'iyz="0" izz="{_f(tensor[2, 2])}"/>\n'
        "    </inertial>\n"
    )


def _cylinder(length: float, radius: float, tag: str, material: str = "") -> str:
    return (
        f"    <{tag}>\n"
        f'      <origin xyz="0 0 {_f(-length / 2)}" rpy="0 0 0"/>\n'
        f'      <geometry><cylinder radius="{_f(radius)}" length="{_f(length)}"/></geometry>\n'
        f"{material}"
        f"    </{tag}>\n"
    )


def _joint(
    name: str,
    parent: str,
    child: str,
    z: float,
    axis: tuple[float, float, float],
    index: int,
    device: DeviceParameters,
) -> str:
    ax = " ".join(_f(a) for a in axis)
    return (
        f'  <joint name="{name}" type="revolute">\n'
        f'    <parent link="{parent}"/>\n'
        f'    <child link="{child}"/>\n'
        f'    <origin xyz="0 0 {_f(z)}" rpy="0 0 0"/>\n'
        f'    <axis xyz="{ax}"/>\n'
        f'    <limit lower="{_f(device.rom_lower[index])}" upper="{_f(device.rom_upper[index])}" '
        f'effort="{_f(device.max_torque[index])}" velocity="{_f(device.max_velocity[index])}"/>\n'
        f'    <dynamics damping="{_f(device.damping[index])}" '
        f'friction="{_f(device.friction[index])}"/>\n'
        "  </joint>\n"
    )


def _transmission(joint: str, motor: str, ratio: float) -> str:
    return (
        f'  <transmission name="{joint}_transmission">\n'
        "    <type>transmission_interface/SimpleTransmission</type>\n"
        f'    <joint name="{joint}">\n'
        "      <hardwareInterface>hardware_interface/EffortJointInterface</hardwareInterface>\n"
        "    </joint>\n"
        f'    <actuator name="{motor}">\n'
        f"      <mechanicalReduction>{_f(ratio)}</mechanicalReduction>\n"
        "    </actuator>\n"
        "  </transmission>\n"
    )


def generate_urdf(
    leg: LegParameters,
    device: DeviceParameters | None = None,
    *,
    source: str = "default parameters",
    command: str = GENERATOR_COMMAND,
) -> str:
    """Return the URDF text of the exoskeleton leg.

    Args:
        leg: Combined human + exoskeleton segment parameters.
        device: Joint limits (range of motion [rad], effort [N m], velocity [rad/s]), damping and
            transmission ratios; default ``DeviceParameters()``.
        source: What the parameters came from (recorded in the header).
        command: The command that regenerates this file, recorded in the header comment or, when
            it contains ``--`` (which XML comments cannot hold), in a processing instruction
            ``<?exo-pin regenerate="..."?>`` right after the XML declaration.

    Returns:
        The URDF as a string. Deterministic: the same inputs give the same bytes.

    Raises:
        ParameterError: ``command`` contains ``?>``.
    """
    device = device if device is not None else DeviceParameters()
    if "?>" in command:
        raise ParameterError(f"command={command!r} cannot contain '?>' (it ends the header line)")
    if "--" in command or command.endswith("-"):
        # XML comments cannot contain "--": a processing instruction carries the exact command.
        prolog = f'<?exo-pin regenerate="{command}"?>\n'
        regenerate = "the command in the <?exo-pin regenerate ...?> line above"
    else:
        prolog, regenerate = "", command
    r = device.link_radius
    grey = '      <material name="frame"><color rgba="0.55 0.57 0.6 1"/></material>\n'
    blue = '      <material name="shell"><color rgba="0.2 0.45 0.8 1"/></material>\n'
    return (
        '<?xml version="1.0"?>\n'
        f"{prolog}"
        "<!-- GENERATED FILE: do not edit by hand.\n"
        f"     Regenerate with: {regenerate}\n"
        f"     Parameters: {_comment_text(source)}\n"
        f"     Subject: {_comment_text(leg.name)}\n"
        "     Frames: x forward, y left, z up; q = 0 is the leg hanging straight down.\n"
        "     Hip flexion positive about -y, knee flexion positive about +y"
        " (SI units, radians). -->\n"
        '<robot name="exo_leg">\n'
        f'  <link name="{BASE_LINK}">\n'
        "    <visual>\n"
        f'      <geometry><sphere radius="{_f(1.4 * r)}"/></geometry>\n'
        f"{grey}"
        "    </visual>\n"
        "  </link>\n"
        + _joint(HIP_JOINT, BASE_LINK, "thigh", 0.0, HIP_AXIS, 0, device)
        + '  <link name="thigh">\n'
        + _inertial(leg.m_t, leg.l_ct, leg.I_t)
        + _cylinder(leg.l_t, r, "visual", blue)
        + _cylinder(leg.l_t, r, "collision")
        + "  </link>\n"
        + _joint(KNEE_JOINT, "thigh", "shank", -leg.l_t, KNEE_AXIS, 1, device)
        + '  <link name="shank">\n'
        + _inertial(leg.m_s, leg.l_cs, leg.I_s)
        + _cylinder(leg.l_s, 0.8 * r, "visual", blue)
        + _cylinder(leg.l_s, 0.8 * r, "collision")
        + "  </link>\n"
        + f'  <joint name="{ANKLE_FRAME}_fixed" type="fixed">\n'
        + '    <parent link="shank"/>\n'
        + f'    <child link="{ANKLE_FRAME}"/>\n'
        + f'    <origin xyz="0 0 {_f(-leg.l_s)}" rpy="0 0 0"/>\n'
        + "  </joint>\n"
        + f'  <link name="{ANKLE_FRAME}"/>\n'
        + _transmission(HIP_JOINT, "hip_motor", device.transmission_ratio[0])
        + _transmission(KNEE_JOINT, "knee_motor", device.transmission_ratio[1])
        + "</robot>\n"
    )
