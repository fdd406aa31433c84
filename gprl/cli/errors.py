"""The command line's one error path: every failure ends in one line on stderr and an exit code.

* **Bad input** -- a file, field, row or argument gprl refuses (``ValueError``, ``TypeError``,
  ``LookupError``, ``OSError`` such as a missing file, a directory where a file was expected
  or a full disk, ``OverflowError``, ``RecursionError``, ``MemoryError``) -- prints
  ``gprl CMD: error: <what, where, what to do>`` and exits 2. Library messages already name
  the file and key; here they are cut to one line of at most :data:`MAX_MESSAGE` characters,
  so a bad value of kilobytes is not echoed back.
* **Anything else** is a defect of gprl or a plugin: one line naming the exception, exit 1,
  and the traceback only with ``-v`` (to attach to a bug report).
* Ctrl-C exits 130; SIGTERM (``kill``, a batch scheduler's time limit) ends a command the
  same way, through ``finally`` blocks (a reproduce still counts its wall time), and exits
  143 (:class:`Terminated`, raised by :func:`sigterm_as_interrupt`).
* A warning (misuse that still runs, e.g. action bounds taken from the data) prints
  ``gprl CMD: warning: <message>`` on one line, without the source line Python shows.
"""

from __future__ import annotations

import contextlib
import signal
import sys
import threading
import traceback
from collections.abc import Callable, Iterator

__all__ = ["INPUT_ERRORS", "MAX_MESSAGE", "Terminated", "report", "sigterm_as_interrupt", "warning_printer"]

INPUT_ERRORS = (ValueError, TypeError, LookupError, OSError, OverflowError, RecursionError, MemoryError, ImportError)
MAX_MESSAGE = 400


def one_line(error: BaseException) -> str:
    """The error's message on one line, shortened in the middle when it is long."""
    text = " ".join(str(error).split()) or type(error).__name__
    if isinstance(error, OSError) and error.filename is not None and str(error.filename) not in text:
        text = f"{text}: {error.filename}"
    if isinstance(error, RecursionError):
        text = f"input nested too deeply to process ({text})"
    elif isinstance(error, MemoryError):
        text = f"not enough memory for what the input asks for{f' ({text})' if str(error) else ''}; use smaller sizes"
    if len(text) > MAX_MESSAGE:
        half = MAX_MESSAGE // 2 - 3
        text = f"{text[:half]} ... {text[-half:]}"
    return text


class Terminated(KeyboardInterrupt):
    """The process was sent SIGTERM: unwound like Ctrl-C, reported with exit code 143 (128 + 15)."""


@contextlib.contextmanager
def sigterm_as_interrupt() -> Iterator[None]:
    """While inside, SIGTERM raises :class:`Terminated` in the main thread instead of ending
    the process at once, so that ``finally`` blocks and worker shutdown run.

    A handler someone else installed is left alone, and the previous one is restored on exit
    (``gprl.cli.main`` may be called in-process). Outside the main thread this does nothing:
    Python delivers signals to the main thread only.
    """
    if threading.current_thread() is not threading.main_thread() or \
            signal.getsignal(signal.SIGTERM) is not signal.SIG_DFL:
        yield
        return

    def terminate(number: int, frame: object) -> None:
        raise Terminated("terminated (SIGTERM)")

    signal.signal(signal.SIGTERM, terminate)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, signal.SIG_DFL)


def report(command: str, error: BaseException, *, verbose: bool) -> int:
    """Print the one line for ``error`` raised by ``gprl command`` and return the exit code."""
    if isinstance(error, Terminated):
        print(f"gprl {command}: terminated (SIGTERM)", file=sys.stderr)
        return 143
    if isinstance(error, KeyboardInterrupt):
        print(f"gprl {command}: interrupted", file=sys.stderr)
        return 130
    if isinstance(error, INPUT_ERRORS):
        print(f"gprl {command}: error: {one_line(error)}", file=sys.stderr)
        return 2
    print(f"gprl {command}: internal error: {type(error).__name__}: {one_line(error)}"
          + ("" if verbose else " (run with -v for the traceback, and please report it)"), file=sys.stderr)
    if verbose:
        traceback.print_exception(error, file=sys.stderr)
    return 1


def warning_printer(command: str, other: Callable[..., None]) -> Callable[..., None]:
    """A ``warnings.showwarning`` that prints gprl's advice (``UserWarning``) as
    ``gprl command: warning: <message>`` on one line, and hands other warnings to ``other``."""
    def show(message: Warning | str, category: type[Warning], filename: str, lineno: int, file=None, line=None) -> None:
        if not issubclass(category, UserWarning):
            other(message, category, filename, lineno, file, line)
            return
        print(f"gprl {command}: warning: {one_line(message) if isinstance(message, Warning) else message}",
              file=file or sys.stderr)

    return show
