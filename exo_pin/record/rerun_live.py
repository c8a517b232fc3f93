"""A live view of the runtime: its signals streamed to a Rerun viewer while the loop runs.

``exo run --live URL`` (``rerun+http://HOST:PORT/proxy``, a viewer started with ``rerun`` or
``rerun --serve-grpc``) connects a recording stream to the viewer and, every ``every`` control
cycles (default 10: 50 Hz), logs the device's measured angles beside the desired ones and the
controller's torque beside the one the supervisor sent, in the layout of the recordings
(:mod:`exo_pin.record.rerun_layout`): ``/controllers/<name>/<joint>/angle`` holds ``[q_des, q]``,
``/controllers/<name>/<joint>/torque`` ``[command, applied]``, on :data:`TIMELINE` (the run's
time), with the default blueprint. The loop calls it after the cycle's commands are sent, so
its cost is outside the cycle's compute (it comes out of the slack before the next deadline).
"""

from __future__ import annotations

import uuid
from collections.abc import Sequence

import numpy as np
import rerun as rr

from exo_pin.conventions import JOINTS
from exo_pin.exceptions import ParameterError
from exo_pin.record.rerun_layout import APPLICATION_ID, ROOT, TIMELINE, build_blueprint

#: Control cycles between two logged samples (50 Hz at the 500 Hz control rate).
LIVE_EVERY = 10


class LiveView:
    """A recording stream connected to a viewer, fed by the runtime loop.

    Args:
        url: The viewer's gRPC address, ``rerun+http://HOST:PORT/proxy``.
        name: The controller's entity name under ``/controllers``.
        every: Log one cycle in ``every``.

    Raises:
        ParameterError: a URL that is not a Rerun gRPC address, or ``every`` < 1.
    """

    def __init__(self, url: str, name: str, every: int = LIVE_EVERY) -> None:
        if not (isinstance(url, str) and url.startswith(("rerun://", "rerun+http://"))):
            raise ParameterError(
                f"live view address {url!r}: expected a Rerun gRPC URL such as "
                "rerun+http://127.0.0.1:9876/proxy"
            )
        if isinstance(every, bool) or not isinstance(every, int) or every < 1:
            raise ParameterError(f"every={every!r} must be an integer >= 1")
        self.url, self.name, self.every = url, name, every
        self.samples = 0
        self._rec = rr.RecordingStream(APPLICATION_ID, recording_id=str(uuid.uuid4()))
        self._rec.connect_grpc(url, default_blueprint=build_blueprint([name]))
        self._paths = [
            (f"{ROOT}/{name}/{joint}/angle", f"{ROOT}/{name}/{joint}/torque") for joint in JOINTS
        ]

    def __call__(
        self,
        k: int,
        t: float,
        q: Sequence[float] | np.ndarray,
        q_des: Sequence[float] | np.ndarray,
        tau_cmd: Sequence[float] | np.ndarray,
        tau_sent: Sequence[float] | np.ndarray,
    ) -> None:
        """Cycle ``k`` at run time ``t`` [s]: logged if ``k`` is a multiple of ``every``."""
        if k % self.every:
            return
        rec = self._rec
        rec.set_time(TIMELINE, duration=float(t))
        for j, (angle, torque) in enumerate(self._paths):
            rec.log(angle, rr.Scalars([float(q_des[j]), float(q[j])]))
            rec.log(torque, rr.Scalars([float(tau_cmd[j]), float(tau_sent[j])]))
        self.samples += 1

    def close(self) -> None:
        """Send what is buffered and disconnect (the viewer keeps the recording)."""
        self._rec.flush()
        self._rec.disconnect()
