"""Show the leg in the browser with Meshcat (Pinocchio's ``MeshcatVisualizer``), animate rollouts.

:class:`MeshcatServer` starts its own meshcat server (``python -m meshcat.servers.zmqserver``,
loopback only) as a subprocess and always stops it (context manager). Every request to the server
has a timeout, so an unreachable or dead server gives a :class:`ViewerError` instead of a hang.
:class:`LegViewer` loads the URDF's geometry (Pinocchio's, with mesh paths confined to the URDF's
folder and the package's: :func:`~exo_pin.model.meshes.visual_geometry`) into a
``MeshcatVisualizer``, shows a configuration, turns a rollout's ``q`` into a meshcat animation and
exports the scene as one standalone HTML page (``static_html()``).

Example::

    with MeshcatServer() as server:
        viewer = LegViewer(server.connect())
        viewer.animate(rollout)
        Path("leg.html").write_text(viewer.static_html())
"""

from __future__ import annotations

import os
import select
import subprocess
import sys
import time
import warnings
from pathlib import Path
from types import TracebackType

import numpy as np
import pinocchio as pin
import umsgpack
import zmq

from exo_pin.exceptions import ExoPinError, ParameterError, ShapeError
from exo_pin.io import atomic_write_text
from exo_pin.model.leg import ExoLegModel, load_model
from exo_pin.model.meshes import visual_geometry
from exo_pin.record.rollout import Rollout

with warnings.catch_warnings():
    # meshcat.visualizer imports its server module, which imports the deprecated
    # zmq.eventloop.ioloop; the warning is meshcat's, not ours.
    warnings.simplefilter("ignore", DeprecationWarning)
    import meshcat
    import meshcat.animation
    from meshcat.visualizer import ViewerWindow
    from pinocchio.visualize import MeshcatVisualizer

#: Seconds to wait for the server to start, and for each answer from it.
DEFAULT_TIMEOUT = 10.0
#: Frames per second of exported animations.
DEFAULT_FPS = 50.0
#: Background colour (RGB 0-1) of the scene.
BACKGROUND = (1.0, 1.0, 1.0)
#: Camera position (meshcat's z-up world) [m]; it looks at the origin, the middle of the leg,
#: from the wearer's right side, so flexion is in the picture plane (forward is to the right).
CAMERA_POSITION = (0.0, -2.0, 0.0)
_FOREVER = 1_000_000  # three.js counts repetitions; 0 would not play at all


def _translation(xyz: tuple[float, float, float]) -> np.ndarray:
    matrix = np.eye(4)
    matrix[:3, 3] = xyz
    return matrix


class ViewerError(ExoPinError, RuntimeError):
    """The meshcat server could not be started or did not answer in time."""


class MeshcatServer:
    """A meshcat server subprocess on loopback, stopped on exit (use as a context manager).

    Args:
        timeout: Seconds to wait for the server to start and, later, for each of its answers [s].

    Attributes:
        zmq_url: Where the server takes commands (``tcp://127.0.0.1:PORT``).
        web_url: Where a browser shows the scene.
    """

    def __init__(self, timeout: float = DEFAULT_TIMEOUT) -> None:
        if not timeout > 0:
            raise ParameterError(f"timeout={timeout!r} must be > 0 seconds")
        self.timeout = float(timeout)
        self.process: subprocess.Popen[bytes] | None = None
        self.zmq_url = ""
        self.web_url = ""

    def start(self) -> MeshcatServer:
        """Start the server and wait for the lines announcing its URLs."""
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        self.process = subprocess.Popen(
            [sys.executable, "-u", "-m", "meshcat.servers.zmqserver"],
            stdout=subprocess.PIPE,
            stderr=subprocess.DEVNULL,
            stdin=subprocess.DEVNULL,
            env=env,
            start_new_session=True,
        )
        stdout = self.process.stdout
        if stdout is None:  # pragma: no cover - Popen(stdout=PIPE) always sets it
            raise ViewerError("meshcat server has no stdout pipe")
        deadline = time.monotonic() + self.timeout
        buffer = b""
        while not (b"zmq_url=" in buffer and b"web_url=" in buffer and buffer.endswith(b"\n")):
            left = deadline - time.monotonic()
            ready = select.select([stdout], [], [], max(left, 0.0))[0] if left > 0 else []
            chunk = os.read(stdout.fileno(), 4096) if ready else b""
            if not chunk:
                code = self.process.poll()
                self.stop()
                why = f"exited with code {code}" if code is not None else "did not answer"
                raise ViewerError(f"meshcat server {why} within {self.timeout} s")
            buffer += chunk
        for line in buffer.decode("utf-8", "replace").splitlines():
            key, _, value = line.strip().partition("=")
            if key == "zmq_url":
                self.zmq_url = value
            elif key == "web_url":
                self.web_url = value
        return self

    def stop(self) -> None:
        """Stop the server process (terminate, then kill after 5 s)."""
        proc, self.process = self.process, None
        if proc is None:
            return
        if proc.poll() is None:
            proc.terminate()
            try:
                proc.wait(timeout=5.0)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        if proc.stdout is not None:
            proc.stdout.close()

    def connect(self) -> meshcat.Visualizer:
        """A meshcat visualizer talking to this server with timeouts (:func:`connect`)."""
        if self.process is None:
            raise ViewerError("the meshcat server is not running; call start() first")
        return connect(self.zmq_url, timeout=self.timeout)

    def __enter__(self) -> MeshcatServer:
        return self.start()

    def __exit__(
        self, kind: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.stop()


class _TimeoutWindow(ViewerWindow):
    """meshcat's ``ViewerWindow`` whose every request times out instead of blocking forever."""

    def __init__(self, zmq_url: str, timeout: float) -> None:
        self.server_proc = None
        self.zmq_url = zmq_url
        self.timeout_ms = int(timeout * 1000)
        self.context: zmq.Context = zmq.Context.instance()
        self.zmq_socket: zmq.Socket | None = None
        self.connect_zmq()
        self.web_url = self._request([b"url"]).decode("utf-8")
        self.connect_zmq()  # as meshcat does: reconnect after asking for the URL

    def connect_zmq(self) -> None:
        if self.zmq_socket is not None:
            self.zmq_socket.close(linger=0)
        socket = self.context.socket(zmq.REQ)
        for option in (zmq.RCVTIMEO, zmq.SNDTIMEO):
            socket.setsockopt(option, self.timeout_ms)
        socket.setsockopt(zmq.LINGER, 0)
        socket.connect(self.zmq_url)
        self.zmq_socket = socket

    def _request(self, frames: list[bytes]) -> bytes:
        if self.zmq_socket is None:
            raise ViewerError(f"the connection to the meshcat server at {self.zmq_url} is closed")
        try:
            self.zmq_socket.send_multipart(frames)
            return self.zmq_socket.recv()
        except zmq.Again as exc:
            self.zmq_socket.close(linger=0)
            self.zmq_socket = None
            raise ViewerError(
                f"meshcat server at {self.zmq_url} did not answer within "
                f"{self.timeout_ms / 1000:g} s (is it running?)"
            ) from exc

    def request_web_url(self) -> str:
        return self._request([b"url"]).decode("utf-8")

    def send(self, command: object) -> None:
        data = command.lower()  # type: ignore[attr-defined]
        self._request([data["type"].encode(), data["path"].encode(), umsgpack.packb(data)])

    def get_scene(self) -> str:
        return self._request([b"get_scene"]).decode("utf-8")

    def close(self) -> None:
        if self.zmq_socket is not None:
            self.zmq_socket.close(linger=0)
            self.zmq_socket = None


def connect(zmq_url: str, timeout: float = DEFAULT_TIMEOUT) -> meshcat.Visualizer:
    """Connect to a running meshcat server; every request times out after ``timeout`` [s].

    Raises:
        ViewerError: the server did not answer within ``timeout``.
    """
    if not timeout > 0:
        raise ParameterError(f"timeout={timeout!r} must be > 0 seconds")
    return meshcat.Visualizer(window=_TimeoutWindow(zmq_url, timeout))


class LegViewer:
    """The leg in a meshcat scene, drawn by Pinocchio's ``MeshcatVisualizer``.

    Args:
        visualizer: A connected meshcat visualizer (:meth:`MeshcatServer.connect`).
        model: The leg; default the committed URDF.
        root: Name of the scene node holding the leg.
    """

    def __init__(
        self,
        visualizer: meshcat.Visualizer,
        model: ExoLegModel | None = None,
        root: str = "exo_leg",
    ) -> None:
        self.leg = model if model is not None else load_model()
        model_ = self.leg.model
        leg = self.leg  # its meshes are confined to the allowed folders
        self.visual_model = visual_geometry(leg.model, leg.urdf, leg.urdf_dir, leg.source)
        self.visualizer = visualizer
        # Only the visual geometry is drawn (the collision shapes would be hidden duplicates).
        self.pin_viz = MeshcatVisualizer(model_, None, self.visual_model)
        self.pin_viz.initViewer(viewer=visualizer)
        self.pin_viz.loadViewerModel(rootNodeName=root)
        visualizer["/Background"].set_property("top_color", list(BACKGROUND))
        visualizer["/Background"].set_property("bottom_color", list(BACKGROUND))
        visualizer["/Axes"].set_property("visible", False)
        # Centre the hanging leg on the origin and put the grid (the floor) under its foot.
        height = float(-self.leg.points(np.zeros(2))[-1, 1])
        visualizer[root].set_transform(_translation((0.0, 0.0, 0.5 * height)))
        visualizer["/Grid"].set_transform(_translation((0.0, 0.0, -0.5 * height)))
        # The camera node is y-up inside meshcat's z-up world: world (x, y, z) = local (x, z, -y).
        x, y, z = CAMERA_POSITION
        visualizer["/Cameras/default/rotated/<object>"].set_property("position", [x, z, -y])
        self.show(np.zeros(self.leg.model.nq))

    def show(self, q: object) -> None:
        """Place the leg at joint angles ``q`` (hip, knee) [rad]."""
        q = np.asarray(q, dtype=np.float64)
        if q.shape != (self.leg.model.nq,) or not np.all(np.isfinite(q)):
            raise ShapeError(f"q={q.tolist()} must be {self.leg.model.nq} finite angles [rad]")
        self.pin_viz.display(q)

    def node_transforms(self, q: np.ndarray) -> dict[str, np.ndarray]:
        """Homogeneous transform (4x4, in the leg's root node) of each visual node at ``q``."""
        viz = self.pin_viz
        pin.forwardKinematics(viz.model, viz.data, q)
        pin.updateGeometryPlacements(viz.model, viz.data, viz.visual_model, viz.visual_data)
        return {
            viz.getViewerNodeName(obj, pin.GeometryType.VISUAL): viz.visual_data.oMg[i].homogeneous
            for i, obj in enumerate(viz.visual_model.geometryObjects)
        }

    def animate(
        self, rollout: Rollout, fps: float = DEFAULT_FPS, loop: bool = True
    ) -> meshcat.animation.Animation:
        """Play ``rollout.q`` in the scene at real-time speed, sampled at ``fps`` frames/s.

        Frame ``k`` shows the last sample at or before ``k / fps`` seconds after the start. The
        browser plays it at once, over and over if ``loop`` (its controls pause and scrub it).

        Returns:
            The animation sent (its clips hold one keyframe per frame).
        """
        if not (isinstance(fps, int | float) and 0 < fps <= 1000):
            raise ParameterError(f"fps={fps!r} must be in (0, 1000] frames per second")
        if len(rollout) == 0:
            raise ParameterError("rollout has no steps; nothing to animate")
        times = rollout.time - rollout.time[0]
        n_frames = int(np.floor(times[-1] * fps + 1e-9)) + 1
        steps = np.searchsorted(times, np.arange(n_frames) / fps + 1e-9, side="right") - 1
        animation = meshcat.animation.Animation(default_framerate=fps)
        for frame, step in enumerate(steps):
            with animation.at_frame(self.visualizer, frame) as target:
                for node, transform in self.node_transforms(rollout.q[step]).items():
                    target[node].set_transform(transform)
        self.show(rollout.q[0])
        self.visualizer.set_animation(animation, play=True, repetitions=_FOREVER if loop else 1)
        return animation

    def static_html(self) -> str:
        """The scene (and its animation) as one standalone HTML page."""
        return str(self.visualizer.static_html())


def check_pose(leg: ExoLegModel, q: object) -> np.ndarray:
    """``q`` (hip, knee) [rad] as an array, checked to lie inside ``leg``'s range of motion.

    Raises:
        ShapeError: not two finite angles.
        ParameterError: a joint outside its range of motion (the message gives degrees).
    """
    q = np.asarray(q, dtype=np.float64)
    if q.shape != (leg.model.nq,) or not np.all(np.isfinite(q)):
        raise ShapeError(f"q={q.tolist()} must be {leg.model.nq} finite angles [rad]")
    lower, upper = leg.device.lower, leg.device.upper
    if np.any((q < lower) | (q > upper)):
        deg, lo, hi = np.degrees(q), np.degrees(lower), np.degrees(upper)
        raise ParameterError(
            f"pose (hip, knee) = ({deg[0]:.4g}, {deg[1]:.4g}) deg is outside the leg's range of "
            f"motion: hip [{lo[0]:.4g}, {hi[0]:.4g}] deg, knee [{lo[1]:.4g}, {hi[1]:.4g}] deg"
        )
    return q


def export_html(
    path: str | Path,
    rollout: Rollout | None = None,
    *,
    q: object | None = None,
    model: ExoLegModel | None = None,
    fps: float = DEFAULT_FPS,
    timeout: float = DEFAULT_TIMEOUT,
) -> Path:
    """Write a standalone HTML page showing the leg, animated if a rollout is given.

    Starts a private meshcat server for the export and stops it afterwards. The page is written
    atomically (:func:`exo_pin.io.atomic_write_text`), so a failure leaves no partial file.

    Args:
        path: The ``.html`` file to write.
        rollout: Rollout to animate (its ``q``); if ``None`` the leg is still, at ``q``.
        q: Joint angles of a still leg [rad], inside the range of motion; default all zero
            (hanging down).
        model: The leg; default the committed URDF.
        fps: Frames per second of the animation.
        timeout: Seconds to wait for the server [s].
    """
    path = Path(path)
    if not path.parent.is_dir():
        raise ParameterError(f"cannot write {str(path)!r}: {str(path.parent)!r} does not exist")
    if rollout is not None and q is not None:
        raise ParameterError("give rollout= or q=, not both")
    model = model if model is not None else load_model()
    if q is not None:
        q = check_pose(model, q)
    with MeshcatServer(timeout=timeout) as server:
        viewer = LegViewer(server.connect(), model=model)
        if rollout is not None:
            viewer.animate(rollout, fps=fps)
        elif q is not None:
            viewer.show(q)
        html = viewer.static_html()
    atomic_write_text(path, html)
    return path
