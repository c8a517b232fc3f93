"""The project's conventions in one place: joints, the paper's gains and bounds, rates, durations,
and the observation layout. Every other module imports these; none re-types them.

Units are SI and angles are radians in code (degrees only in reports). Joint order is
``(hip, knee)``; hip and knee flexion are positive, so the shank's absolute angle is
``hip - knee``.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache, cached_property
from typing import Any

from exo_pin.exceptions import CheckpointError, ParameterError

#: Joint names in the order of every per-joint array (reports, recordings, JSON keys).
JOINTS = ("hip", "knee")
#: Number of actuated joints.
N_JOINTS = len(JOINTS)
#: Joint names in the URDF, in the same order.
URDF_JOINTS = ("hip_flexion", "knee_flexion")

#: The paper's PD gains (eq. 7 and section 3.2): Kp [N m/rad], Kd [N m s/rad].
PAPER_KP = (100.0, 100.0)
PAPER_KD = (50.0, 50.0)
#: The paper's adapter bounds: PPO [0, 2], TD3 [-0.1, 2] (its "small trick").
PPO_BOUNDS = (0.0, 2.0)
TD3_BOUNDS = (-0.1, 2.0)

#: Leader IMU sample rate [Hz] (the paper's 50 Hz).
IMU_RATE = 50.0
#: Control rate [Hz] (10x the IMU rate, the paper's choice).
CONTROL_RATE = 500.0
#: Physics substeps per control step (2 kHz physics, the motor's sampling rate).
PHYSICS_SUBSTEPS = 4
#: Physics rate [Hz].
PHYSICS_RATE = CONTROL_RATE * PHYSICS_SUBSTEPS
#: Control steps per leader IMU sample: the sparse reward's period and the adapter's decision
#: period ("10 actions with one reward").
SPARSE_PERIOD = int(round(CONTROL_RATE / IMU_RATE))

#: Default stride (gait cycle) duration [s].
CYCLE_DURATION = 1.1
#: Stride durations accepted [s]: a walking stride lasts about 0.8 s (brisk) to 3 s (slow
#: hemiparetic gait); 0.5 s is running cadence, and the upper end admits the paper's eq. (8) as
#: printed (period 2 pi = 6.28 s, ``docs/errata.md``). Outside this a cycle is a unit mistake.
CYCLE_DURATION_RANGE = (0.5, 7.0)
#: Default episode duration [s] (four strides at the default cadence).
EPISODE_DURATION = 4.4
#: Longest episode accepted [s]: 10 minutes, 300,000 control steps at 500 Hz (a rollout of that
#: length holds about 55 MB); longer runs are split into episodes.
MAX_EPISODE_DURATION = 600.0

#: The paper's penalties: per joint per velocity-limit hit, and for leaving the range of motion.
VELOCITY_PENALTY = -100.0
ROM_PENALTY = -1000.0

#: Default preview of the desired trajectory in the observation: horizon [s] and sample count.
PREVIEW_HORIZON = 0.1
PREVIEW_POINTS = 6

#: Version of :class:`ObservationLayout`; bumped whenever the observation's meaning changes.
OBSERVATION_VERSION = 1


@dataclass(frozen=True)
class ObservationLayout:
    """Names, sizes and slices of the flat observation of the leader-follower environments.

    | name | size | meaning |
    |---|---|---|
    | ``q`` | 2 | joint angles as the encoders measure them [rad] |
    | ``v`` | 2 | joint velocities [rad/s] |
    | ``a`` | 2 | mean joint acceleration over the last control step [rad/s^2] |
    | ``q_des`` | 2P | desired angles at the preview offsets, (offset, joint) row-major [rad] |
    | ``v_des`` | 2P | desired velocities at the preview offsets [rad/s] |

    Args:
        preview_points: ``P``, the number of preview samples.
    """

    preview_points: int = PREVIEW_POINTS

    def __post_init__(self) -> None:
        p = self.preview_points
        if isinstance(p, bool) or not isinstance(p, int) or p < 1:
            raise ParameterError(f"preview_points={p!r} must be an integer >= 1")

    @cached_property
    def components(self) -> tuple[tuple[str, int], ...]:
        """``(name, size)`` of each component, in order."""
        p2 = N_JOINTS * self.preview_points
        return (("q", N_JOINTS), ("v", N_JOINTS), ("a", N_JOINTS), ("q_des", p2), ("v_des", p2))

    @cached_property
    def size(self) -> int:
        """Length of the flat observation."""
        return sum(n for _, n in self.components)

    @cached_property
    def measured_size(self) -> int:
        """Length of the measured part ``(q, v, a)`` at the front."""
        return 3 * N_JOINTS

    @cached_property
    def slices(self) -> dict[str, slice]:
        """Where each named component lies in the flat observation."""
        out: dict[str, slice] = {}
        start = 0
        for name, n in self.components:
            out[name] = slice(start, start + n)
            start += n
        return out

    @cached_property
    def q_des_now(self) -> slice:
        """The desired angles at the current step (the first preview sample)."""
        start = self.slices["q_des"].start
        return slice(start, start + N_JOINTS)

    @cached_property
    def v_des_now(self) -> slice:
        """The desired velocities at the current step (the first preview sample)."""
        start = self.slices["v_des"].start
        return slice(start, start + N_JOINTS)

    @staticmethod
    @cache
    def of(preview_points: int) -> ObservationLayout:
        """The layout for ``preview_points`` (one shared instance per size)."""
        return ObservationLayout(preview_points)

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready description (recorded in every checkpoint)."""
        return {
            "version": OBSERVATION_VERSION,
            "preview_points": self.preview_points,
            "components": [{"name": name, "size": n} for name, n in self.components],
        }

    def check_matches(self, recorded: dict[str, Any] | None, source: str) -> None:
        """Refuse a policy whose recorded layout differs from this one.

        Args:
            recorded: The layout a checkpoint recorded (``as_dict()``), or ``None`` for a
                checkpoint from before layouts were recorded (accepted when its preview size
                matches, which the caller checks through the network's shapes).
            source: The checkpoint's name, for the error message.

        Raises:
            CheckpointError: Naming both layouts when they differ.
        """
        if recorded is None:
            return
        expected = self.as_dict()
        if recorded != expected:
            raise CheckpointError(
                f"{source}: observation layout {recorded} differs from the environment's "
                f"{expected}; retrain the policy for this observation"
            )
