"""The 3D leg in a Rerun recording: URDF geometry logged once, link poses as time columns.

The visual geometry is read from the URDF with Pinocchio, mesh paths confined to the URDF's folder
and the package's (:func:`~exo_pin.model.meshes.visual_geometry`):
cylinders, spheres and boxes become ``rr.Cylinders3D`` / ``rr.Ellipsoids3D`` / ``rr.Boxes3D``,
logged once (static) on the entity of the link they belong to. Links form an entity tree
following the kinematic tree (``leg/thigh/shank``); each link's pose relative to its parent is a
``Transform3D`` column: the joint placement times the rotation ``exp(axis q)``, evaluated for all
samples at once (no per-step forward kinematics), so animating the leg costs one
``send_columns`` per joint.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from typing import Any

import coal
import numpy as np
import pinocchio as pin
import rerun as rr

from exo_pin.exceptions import ModelError
from exo_pin.model.leg import ExoLegModel
from exo_pin.model.meshes import visual_geometry


@dataclass(frozen=True)
class LinkJoint:
    """A revolute joint and the link it moves.

    Attributes:
        path: Entity path of the link below the leg's root, e.g. ``"thigh/shank"``.
        translation: Joint placement in the parent link [m].
        quaternion: Joint placement rotation, xyzw.
        axis: Unit rotation axis in the joint frame.
        index: Column of the joint in ``q``.
    """

    path: str
    translation: np.ndarray
    quaternion: np.ndarray
    axis: np.ndarray
    index: int

    def quaternions(self, angle: np.ndarray) -> np.ndarray:
        """Rotation ``placement * exp(axis angle)`` for every angle [rad], shape (T, 4) xyzw."""
        s, c = np.sin(0.5 * angle), np.cos(0.5 * angle)
        bx, by, bz = self.axis[0] * s, self.axis[1] * s, self.axis[2] * s
        ax, ay, az, aw = self.quaternion
        return np.stack(
            [
                aw * bx + ax * c + ay * bz - az * by,
                aw * by - ax * bz + ay * c + az * bx,
                aw * bz + ax * by - ay * bx + az * c,
                aw * c - ax * bx - ay * by - az * bz,
            ],
            axis=1,
        )


_KINDS = {coal.Cylinder: "cylinder", coal.Sphere: "sphere", coal.Box: "box"}


class _Shapes:
    """Shapes of one kind on one link, gathered into one archetype (one instance each)."""

    def __init__(self) -> None:
        self.sizes: list[Any] = []
        self.centers: list[np.ndarray] = []
        self.quaternions: list[np.ndarray] = []
        self.colors: list[np.ndarray] = []

    def add(self, obj: pin.GeometryObject, color: np.ndarray) -> None:
        geom = obj.geometry
        if isinstance(geom, coal.Cylinder):
            self.sizes.append((2 * geom.halfLength, geom.radius))
        elif isinstance(geom, coal.Sphere):
            self.sizes.append([geom.radius] * 3)
        else:
            self.sizes.append(geom.halfSide)
        self.centers.append(obj.placement.translation)
        self.quaternions.append(pin.Quaternion(obj.placement.rotation).coeffs())
        self.colors.append(color)

    def archetype(self, kind: str) -> rr.Cylinders3D | rr.Ellipsoids3D | rr.Boxes3D:
        c, q, col = self.centers, self.quaternions, self.colors
        if kind == "cylinder":
            lengths, radii = zip(*self.sizes, strict=True)
            return rr.Cylinders3D(
                lengths=lengths, radii=radii, centers=c, quaternions=q, colors=col,
                fill_mode="solid",
            )  # fmt: skip
        if kind == "sphere":
            return rr.Ellipsoids3D(
                half_sizes=self.sizes, centers=c, quaternions=q, colors=col, fill_mode="solid"
            )
        return rr.Boxes3D(
            half_sizes=self.sizes, centers=c, quaternions=q, colors=col, fill_mode="solid"
        )


class RerunLeg:
    """Logs a leg model's geometry and animates it from joint angles.

    Args:
        leg: The model; its URDF gives the geometry, its Pinocchio model the kinematics.

    Raises:
        ModelError: a moving joint is not a one-axis revolute joint.
    """

    def __init__(self, leg: ExoLegModel) -> None:
        model = leg.model
        self.paths: dict[int, str] = {0: ""}
        self.joints: list[LinkJoint] = []
        data = model.createData()
        for j in range(1, model.njoints):
            joint, placement = model.joints[j], model.jointPlacements[j]
            q = pin.neutral(model)
            q[joint.idx_q] = 1.0
            pin.forwardKinematics(model, data, q)
            motion = placement.inverse() * data.liMi[j]
            axis = pin.log3(motion.rotation)
            pure_rotation = np.linalg.norm(motion.translation) < 1e-12
            if joint.nq != 1 or abs(np.linalg.norm(axis) - 1.0) > 1e-9 or not pure_rotation:
                raise ModelError(f"joint {model.names[j]!r} is not a one-axis revolute joint")
            bodies = [
                f.name for f in model.frames if f.parentJoint == j and f.type == pin.FrameType.BODY
            ]
            link = bodies[0] if bodies else model.names[j]
            self.paths[j] = f"{self.paths[model.parents[j]]}/{link}".lstrip("/")
            self.joints.append(
                LinkJoint(
                    path=self.paths[j],
                    translation=placement.translation.copy(),
                    quaternion=np.array(pin.Quaternion(placement.rotation).coeffs()),
                    axis=axis / np.linalg.norm(axis),
                    index=int(joint.idx_q),
                )
            )
        self.geometry = visual_geometry(
            leg.model, leg.urdf, leg.urdf_dir, leg.source
        )  # meshes confined to the allowed folders
        self._archetypes: dict[tuple[int, ...] | None, dict[int, list[Any]]] = {}

    def log_geometry(
        self,
        rec: rr.RecordingStream,
        root: str,
        tint: tuple[int, ...] | None = None,
        root_transform: rr.Transform3D | None = None,
    ) -> None:
        """Log the visual geometry once (static) on the link entities under ``root``.

        Each link's shapes go on the link's own entity (the one its ``Transform3D`` moves), one
        ``rec.log`` call per link, placed by their URDF origins (``centers``, ``quaternions``).

        Args:
            rec: The stream.
            root: Entity path of the leg, e.g. ``/controllers/pd/leg``.
            tint: RGB(A) 0-255 colour for every part; default the URDF's material colours.
            root_transform: Static pose of the leg's root, logged with the root link's shapes.
        """
        key = None if tint is None else tuple(int(c) for c in tint)
        archetypes = self._archetypes.get(key)
        if archetypes is None:
            archetypes = self._archetypes[key] = self._build_archetypes(tint)
        for j, shapes in archetypes.items():
            parts: list[Any] = [root_transform] if j == 0 and root_transform is not None else []
            parts += shapes
            if parts:
                rec.log("/".join(p for p in (root, self.paths[j]) if p), *parts, static=True)

    def _build_archetypes(self, tint: tuple[int, ...] | None) -> dict[int, list[Any]]:
        """The shape archetypes of each link (built once per tint: they do not change)."""
        shapes: dict[int, dict[str, _Shapes]] = {j: {} for j in self.paths}
        for obj in self.geometry.geometryObjects:
            kind = _KINDS.get(type(obj.geometry))
            if kind is None:
                warnings.warn(
                    f"geometry {obj.name!r} ({type(obj.geometry).__name__}) is not drawn in "
                    "Rerun (cylinders, spheres and boxes are)",
                    stacklevel=3,
                )
                continue
            rgba = np.clip(np.asarray(obj.meshColor, dtype=float), 0.0, 1.0)
            color = (rgba * 255).round().astype(np.uint8) if tint is None else np.array(tint)
            shapes[obj.parentJoint].setdefault(kind, _Shapes()).add(obj, color)
        return {
            j: [group.archetype(kind) for kind, group in kinds.items()]
            for j, kinds in shapes.items()
        }

    def send(self, rec: rr.RecordingStream, root: str, index: rr.TimeColumn, q: np.ndarray) -> None:
        """Send every link's pose for all samples of ``q`` (T, nq) [rad] on ``index``."""
        for joint in self.joints:
            rec.send_columns(
                f"{root}/{joint.path}",
                indexes=[index],
                columns=rr.Transform3D.columns(
                    translation=np.broadcast_to(joint.translation, (q.shape[0], 3)),
                    quaternion=joint.quaternions(q[:, joint.index]),
                ),
            )
