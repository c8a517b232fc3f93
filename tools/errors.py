"""How every ``exo`` command ends: one clear line on stderr and an exit code, never a traceback.

=========================================  =========  ==============================================
failure                                    exit code  what is printed on stderr
=========================================  =========  ==============================================
bad option (argparse)                      2          usage and ``exo CMD: error: ...``
:class:`~exo_pin.exceptions.ExoPinError`   2          ``error: <message>``
``OSError`` (missing file, full disk...)   2          ``error: <reason>: '<path>'``
non-UTF-8 text input (``UnicodeError``)    2          ``error: a text input is not UTF-8 ...``
``MemoryError``                            2          ``error: out of memory ...``
``Ctrl-C`` (``SIGINT``)                    130        ``exo CMD: interrupted``
``SIGTERM``                                143        ``exo CMD: terminated``
anything else (a bug)                      1          ``exo CMD: internal error: <type>: <message>``
                                                      and where to report it
=========================================  =========  ==============================================

``SIGTERM`` is turned into an exception while a command runs, so the ``finally`` blocks run and
outputs being written (:mod:`exo_pin.io`) leave no temporary file. The traceback of an internal
error is printed with ``--debug`` (anywhere on the command line) or ``EXO_DEBUG=1``.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import signal
import sys
import traceback
from collections.abc import Callable
from types import FrameType

from exo_pin.exceptions import ExoPinError

#: Where an internal error should be reported.
REPORT_HINT = (
    "this is a bug in exo-pin: please report it (an issue on the exo-pin tracker) with the "
    "command line; rerun with --debug or EXO_DEBUG=1 for the traceback"
)

#: Exit codes.
EXIT_BAD_INPUT = 2
EXIT_INTERNAL = 1
EXIT_INTERRUPTED = 130
EXIT_TERMINATED = 143


class Terminated(BaseException):  # noqa: N818 - a signal, like KeyboardInterrupt
    """Raised in the main thread on ``SIGTERM`` while a command runs."""


def pop_debug(argv: list[str]) -> tuple[list[str], bool]:
    """``argv`` without its ``--debug`` flags (before any ``--``), and whether debug is on.

    Debug is also on when the environment variable ``EXO_DEBUG`` is set to a non-empty value
    other than ``0``.
    """
    end = argv.index("--") if "--" in argv else len(argv)
    head = [a for a in argv[:end] if a != "--debug"]
    debug = len(head) != end or os.environ.get("EXO_DEBUG", "") not in ("", "0")
    return head + argv[end:], debug


def describe_os_error(exc: OSError) -> str:
    """An ``OSError`` as one line naming the path(s): ``No such file or directory: 'x.csv'``."""
    reason = exc.strerror or str(exc) or type(exc).__name__
    if exc.filename is not None:
        text = f"{reason}: {str(exc.filename)!r}"
        if exc.filename2 is not None:
            text += f" -> {str(exc.filename2)!r}"
        return text
    return reason


def _on_sigterm(signum: int, frame: FrameType | None) -> None:
    raise Terminated


def _one_line(text: str) -> str:
    return " ".join(text.split())


def call(prog: str, fn: Callable[[], int], debug: bool = False) -> int:
    """Run ``fn`` (a command's work) and turn every failure into one line and an exit code.

    Args:
        prog: The command's name for messages (``"exo evaluate"``).
        fn: The work; returns the exit code.
        debug: Print the traceback of an internal error.

    Returns:
        ``fn``'s exit code, or the code of the failure (table in the module docstring).
    """
    try:
        previous = signal.signal(signal.SIGTERM, _on_sigterm)
    except ValueError:  # not the main thread: leave signals alone
        previous = None
    try:
        return int(fn())
    except KeyboardInterrupt:
        print(f"{prog}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except Terminated:
        print(f"{prog}: terminated", file=sys.stderr)
        return EXIT_TERMINATED
    except ExoPinError as exc:
        print(f"error: {_one_line(str(exc))}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except OSError as exc:
        print(f"error: {describe_os_error(exc)}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except UnicodeError as exc:
        print(
            f"error: a text input is not UTF-8 (binary file, or another encoding: save it as "
            f"UTF-8): {_one_line(str(exc))}",
            file=sys.stderr,
        )
        return EXIT_BAD_INPUT
    except MemoryError as exc:
        detail = f": {_one_line(str(exc))}" if str(exc) else ""
        print(
            f"error: out of memory{detail}; the input or the requested size is too large",
            file=sys.stderr,
        )
        return EXIT_BAD_INPUT
    except Exception as exc:
        if debug:
            traceback.print_exc()
        message = _one_line(str(exc))[:500]
        print(f"{prog}: internal error: {type(exc).__name__}: {message}", file=sys.stderr)
        print(f"{prog}: {REPORT_HINT}", file=sys.stderr)
        return EXIT_INTERNAL
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)
        with contextlib.suppress(OSError, ValueError):
            sys.stdout.flush()


def main_for(
    prog: str,
    build_parser: Callable[[], argparse.ArgumentParser],
    run: Callable[[argparse.Namespace], int],
    argv: list[str] | None = None,
) -> int:
    """A tool module's ``main(argv)``: parse ``argv`` and :func:`call` ``run``."""
    args_list, debug = pop_debug(list(sys.argv[1:] if argv is None else argv))
    return call(prog, lambda: run(build_parser().parse_args(args_list)), debug)
