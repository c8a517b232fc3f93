"""Mesh files a URDF may name, confined to known folders, and the visual geometry built from them.

A URDF's ``<mesh filename="...">`` is opened by Pinocchio (assimp) when the geometry is built, so a
hostile file could make a viewer read any path (``file:///etc/passwd``). Every mesh is therefore
resolved here first (symbolic links and ``..`` followed) and must lie inside an allowed folder:

* the URDF's own folder (a relative path is relative to it; a URDF given as text has no folder),
* this package's data folder (``exo_pin/data``) and the project's ``urdf/`` folder,
* example-robot-data's models (``package://example-robot-data/robots/...``), when it is installed.

Any other ``package://`` name, another URL scheme, a path outside these folders or a missing file
is refused with a :class:`~exo_pin.exceptions.ModelError` naming the mesh and the allowed folders.
:func:`visual_geometry` builds Pinocchio's visual model from the URDF with each mesh replaced by its
resolved absolute path, so Pinocchio never resolves a path itself.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from functools import cache
from pathlib import Path

import pinocchio as pin

from exo_pin.exceptions import ModelError

#: This package's data folder and the project's URDF folder (always allowed).
PACKAGE_MESH_ROOTS = (
    Path(__file__).resolve().parents[1] / "data",
    Path(__file__).resolve().parents[2] / "urdf",
)
#: The one ``package://`` name resolved: example-robot-data's (its ``robots`` folder's parent).
ERD_PACKAGE = "example-robot-data"


@cache
def _erd_share() -> Path | None:
    """example-robot-data's ``share/example-robot-data`` folder, or ``None`` if not installed."""
    try:
        from example_robot_data import getModelPath
    except ImportError:
        return None
    try:
        robots = Path(getModelPath("human_description/robots/human.urdf")).resolve()
    except OSError:
        return None
    return robots.parent if robots.name == "robots" else None


def allowed_roots(urdf_dir: Path | None) -> list[Path]:
    """The folders a mesh may lie in for a URDF in ``urdf_dir`` (``None``: given as text)."""
    roots = [] if urdf_dir is None else [Path(urdf_dir).resolve()]
    roots += [root.resolve() for root in PACKAGE_MESH_ROOTS]
    share = _erd_share()
    if share is not None:
        roots.append(share / "robots")
    return roots


def resolve_mesh(filename: str, urdf_dir: Path | None, source: str = "<URDF>") -> Path:
    """The absolute path of a URDF mesh ``filename``, checked to lie inside :func:`allowed_roots`.

    Raises:
        ModelError: an unknown package or URL scheme, a relative path without a URDF folder, a
            path outside the allowed folders, or a file that does not exist.
    """
    roots = allowed_roots(urdf_dir)
    allowed = f"allowed: {', '.join(str(r) for r in roots)}"
    if filename.startswith("package://"):
        package, _, rest = filename[len("package://") :].partition("/")
        share = _erd_share()
        if package != ERD_PACKAGE or share is None:
            raise ModelError(
                f"{source}: mesh {filename!r} names package {package!r}; only "
                f"package://{ERD_PACKAGE}/... (installed: {share is not None}) or a path relative "
                "to the URDF's folder can be resolved"
            )
        path = share / rest
    elif filename.startswith("file://"):
        path = Path(filename[len("file://") :])
    elif "://" in filename:
        raise ModelError(
            f"{source}: mesh {filename!r} has an unsupported URL scheme; give a path relative to "
            f"the URDF's folder or package://{ERD_PACKAGE}/..."
        )
    elif Path(filename).is_absolute():
        path = Path(filename)
    elif urdf_dir is None:
        raise ModelError(
            f"{source}: mesh {filename!r} is a relative path, but a URDF given as text has no "
            "folder to resolve it in; load the URDF from its file"
        )
    else:
        path = Path(urdf_dir) / filename
    resolved = path.resolve()
    if not any(resolved.is_relative_to(root) for root in roots):
        raise ModelError(
            f"{source}: mesh {filename!r} resolves to {str(resolved)!r}, outside the folders "
            f"meshes may come from ({allowed}); refusing to open it"
        )
    if not resolved.is_file():
        raise ModelError(f"{source}: mesh {filename!r} ({str(resolved)!r}) does not exist")
    return resolved


def confine_meshes(root: ET.Element, urdf_dir: Path | None, source: str = "<URDF>") -> int:
    """Resolve every ``<mesh>`` of the parsed URDF ``root`` in place (absolute, checked paths).

    Returns:
        The number of meshes.

    Raises:
        ModelError: a mesh without a filename, or one :func:`resolve_mesh` refuses.
    """
    meshes = list(root.iter("mesh"))
    for mesh in meshes:
        filename = mesh.get("filename")
        if not filename:
            raise ModelError(f"{source}: a <mesh> has no filename attribute")
        mesh.set("filename", str(resolve_mesh(filename, urdf_dir, source)))
    return len(meshes)


def visual_geometry(
    model: pin.Model, urdf: str, urdf_dir: Path | None, source: str
) -> pin.GeometryModel:
    """Pinocchio's visual geometry of a leg, every mesh path confined (:func:`confine_meshes`).

    Args:
        model: The leg's Pinocchio model (``ExoLegModel.model``).
        urdf: Its URDF text.
        urdf_dir: The folder its mesh paths are relative to (``None``: URDF text, no folder).
        source: The URDF's name, for messages.

    Raises:
        ModelError: a mesh is refused, or Pinocchio cannot read an allowed one.
    """
    root = ET.fromstring(urdf)
    confine_meshes(root, urdf_dir, source)
    text = ET.tostring(root, encoding="unicode")
    try:
        return pin.buildGeomFromUrdfString(model, text, pin.GeometryType.VISUAL)
    except (RuntimeError, ValueError) as exc:
        # coal's message spans lines (source file, function, message, hint): keep the message.
        lines = str(exc).split("message:", 1)[-1].splitlines()
        kept = [s.strip() for s in lines if s.strip() and not s.strip().startswith("Hint")]
        detail = " ".join(kept)
        raise ModelError(
            f"{source}: Pinocchio could not build the visual geometry: {detail}"
        ) from exc
