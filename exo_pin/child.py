"""A worker process and the parent's end of its pipe, as the project's workers use them.

The simulated device's process (:mod:`exo_pin.device.process`) and TD3's collector process
(:mod:`controllers.learning.td3_pipeline`) follow one protocol: the child gets its end of a
pipe as its target's first argument, sends ``("ready", None)`` once it can work, then
``(kind, payload)`` messages; if the target raises, the child's entry sends ``("error",
traceback)`` before it ends.
:class:`ChildProcess` is the parent's side: start, wait for a message of a kind (raising the
caller's error type, with the child's traceback, on an error, an early end or a timeout), send,
stop.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import traceback
from collections.abc import Callable
from typing import Any

from exo_pin.exceptions import ExoPinError


class ChildProcess:
    """A daemon process running ``target(conn, *args)``, started and waited on until ready.

    Args:
        target: The child's function; its first argument is the child's end of the pipe.
        args: Its other arguments (picklable under ``method``).
        name: The process's name.
        method: The start method (``"spawn"``, ``"fork"``).
        error: The exception type raised for the child's failures.
        what: How messages name the child (``"the simulated device process"``).
        start_timeout: Seconds to wait for ``"ready"``.

    Raises:
        error: the child did not get ready (its traceback, if it sent one).
    """

    def __init__(
        self,
        target: Callable[..., None],
        args: tuple[Any, ...],
        *,
        name: str,
        method: str,
        error: type[ExoPinError],
        what: str,
        start_timeout: float,
    ) -> None:
        self.error, self.what = error, what
        #: Whether the child ended without a word (no message, the pipe closed: killed, out of
        #: memory), as :meth:`expect` found; not when it sent its traceback.
        self.ended_silently = False
        context: Any = multiprocessing.get_context(method)
        self._conn, child = context.Pipe()
        # a forked child inherits the parent's end too: it closes it, or its reads would never
        # see the end of the pipe when the parent dies (a spawned child is given only its own)
        inherited = self._conn if method == "fork" else None
        self.process = context.Process(
            target=_child_main, args=(target, inherited, child, *args), name=name, daemon=True
        )
        self.process.start()
        child.close()
        try:
            self.expect("ready", start_timeout)
        except error:
            self.process.kill()
            raise

    def expect(self, kind: str, timeout: float) -> Any:
        """The payload of the child's next message, which must be of ``kind``.

        Raises:
            error: nothing came within ``timeout`` s, the child ended, sent its traceback, or
                sent another kind.
        """
        if not self._conn.poll(timeout):
            raise self.error(
                f"{self.what} sent no {kind!r} within {timeout:g} s "
                f"(alive: {self.process.is_alive()})"
            )
        try:
            got, payload = self._conn.recv()
        except (EOFError, ConnectionResetError) as exc:  # the pipe closed under the read
            self.ended_silently = True
            raise self.error(
                f"{self.what} ended (exit code {self.process.exitcode}) before its {kind!r}"
            ) from exc
        if got == "error":
            raise self.error(f"{self.what} failed:\n{payload}")
        if got != kind:
            raise self.error(f"{self.what} sent {got!r}; expected {kind!r}")
        return payload

    def send(self, message: Any) -> None:
        """Send ``message`` to the child."""
        self._conn.send(message)

    def stop(self, wait: float) -> None:
        """Wait up to ``wait`` s for the child to exit, kill it if it has not, close the pipe."""
        if self.process.is_alive():
            self.process.join(wait)
        if self.process.is_alive():
            self.process.kill()
            self.process.join()
        self._conn.close()


def _child_main(target: Callable[..., None], inherited: Any, conn: Any, *args: Any) -> None:
    """The child's entry: close the parent's end it inherited (fork), run ``target``; on its
    exception send ``("error", traceback)`` (the parent raises it: a traceback printed here is
    lost), end quietly if the parent is gone, and close the pipe."""
    if inherited is not None:
        inherited.close()
    try:
        target(conn, *args)
    except (EOFError, BrokenPipeError, ConnectionResetError):  # the parent is gone
        pass
    except Exception:  # noqa: BLE001 (reported to the parent, which raises it)
        with contextlib.suppress(OSError):
            conn.send(("error", traceback.format_exc()))
    finally:
        conn.close()
