"""Ctrl-C and SIGTERM: an interrupt at any moment ends the command with exit 130 and one line, leaving
no staging folder and no half-written output (docs/conventions.md, "Interrupts").

Three things Python's default SIGINT handling gets wrong here, and what this module does instead:

* An interrupt raised *while a module is being imported* can be swallowed: trimesh (imported by
  yourdfpy) wraps its optional imports in ``except BaseException``, so a Ctrl-C in the first second
  of a run was lost and the run completed. While an import is under way the interrupt is deferred
  and raised as soon as the import has finished (a short SIGALRM timer polls for that).
* A second interrupt during cleanup (a double press) raised a second KeyboardInterrupt inside the
  first one's cleanup: a second traceback and possibly a staging folder left. Cleanup runs
  :func:`shielded`; and a repeat within :data:`REPEAT_S` of the one raised is not raised again.
* SIGTERM (``kill``, a job scheduler's timeout) killed the process without cleanup; it is handled
  like Ctrl-C.

:func:`handling` is used by the CLI only (a library must not take over a program's signals);
without it, :func:`shielded` and :func:`raise_pending` do nothing.
"""

from __future__ import annotations

import os
import signal
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from types import FrameType

# a second signal within this time of the one raised is taken as the same press (cleanup is under way)
REPEAT_S = 1.0
_POLL_S = 0.02  # how often a deferred interrupt checks whether the import has finished


class Interrupted(KeyboardInterrupt):
    """Ctrl-C or SIGTERM; ``signum`` says which (a KeyboardInterrupt, so every cleanup sees it as one)."""

    def __init__(self, signum: int) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


class _State:
    installed = False
    pending: int | None = None  # a signal received but not raised yet
    raised_at: float | None = None  # when the last interrupt was raised
    shield = 0  # depth of shielded() sections
    leaving = False  # ignore() was called: the program is exiting after an interrupt


def _in_import(frame: FrameType | None) -> bool:
    while frame is not None:
        if frame.f_code.co_filename.startswith("<frozen importlib"):
            return True
        frame = frame.f_back
    return False


def _deliver(frame: FrameType | None) -> None:
    """Raise the pending interrupt now, unless that is unsafe (cleanup, an import) or a repeat."""
    signum = _State.pending
    if signum is None or _State.shield:
        return
    if hasattr(signal, "setitimer") and _in_import(frame):
        signal.setitimer(signal.ITIMER_REAL, _POLL_S)
        return
    _State.pending = None
    now = time.monotonic()
    if _State.raised_at is not None and now - _State.raised_at < REPEAT_S:
        return
    _State.raised_at = now
    raise Interrupted(signum)


def _on_signal(signum: int, frame: FrameType | None) -> None:
    _State.pending = signum
    _deliver(frame)


def _on_alarm(signum: int, frame: FrameType | None) -> None:
    _deliver(frame)


@contextmanager
def handling() -> Iterator[None]:
    """Handle SIGINT and SIGTERM as described in the module doc while the block runs (the CLI's
    command); the previous handlers are restored after it."""
    if threading.current_thread() is not threading.main_thread():
        yield  # signals are the main thread's (signal.signal would raise): leave them as they are
        return
    names = [signal.SIGINT, signal.SIGTERM] + ([signal.SIGALRM] if hasattr(signal, "setitimer") else [])
    before = {s: signal.getsignal(s) for s in names}
    signal.signal(signal.SIGINT, _on_signal)
    signal.signal(signal.SIGTERM, _on_signal)
    if hasattr(signal, "setitimer"):
        signal.signal(signal.SIGALRM, _on_alarm)
    _State.installed, _State.pending, _State.raised_at, _State.shield, _State.leaving = True, None, None, 0, False
    try:
        yield
    finally:
        if hasattr(signal, "setitimer"):
            signal.setitimer(signal.ITIMER_REAL, 0)
        # after an interrupt the signals stay ignored: a second press while the process exits would
        # otherwise meet Python's default handler (a traceback, or death by SIGINT instead of exit 130)
        for s, h in before.items() if not _State.leaving else ():
            signal.signal(s, h)
        _State.installed, _State.pending = False, None


def pending() -> int | None:
    """The signal received but not raised (during a shielded section), if any."""
    return _State.pending


def ignore() -> None:
    """Ignore further interrupts (the program is reporting one and exiting; they stay ignored)."""
    if _State.installed:
        _State.leaving = True
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        if hasattr(signal, "setitimer"):
            signal.setitimer(signal.ITIMER_REAL, 0)


@contextmanager
def shielded() -> Iterator[None]:
    """A section an interrupt must not cut short (making or removing a staging folder, renaming a result
    into place): an interrupt arriving meanwhile waits, and is raised when the section ends (unless the
    section ends with an exception, which is then under way; :func:`raise_pending` raises it later)."""
    _State.shield += 1
    try:
        yield
    except BaseException:
        _State.shield -= 1
        raise
    _State.shield -= 1
    if _State.pending is not None and _State.installed:
        _deliver(None)


def raise_pending() -> None:
    """Raise an interrupt received during a shielded section or swallowed by a library, if any.

    Called before a result is committed, so that an interrupted run never leaves a result behind."""
    if _State.pending is not None and not _State.shield:
        _deliver(None)  # not inside an import: called from fg_calib's code
    elif _State.raised_at is not None and not _State.shield and _State.installed:
        # an interrupt was raised but the program went on: a library caught it; do not commit
        raise Interrupted(signal.SIGINT)


def early_exit() -> None:
    """Until :func:`handling` takes over, an interrupt exits at once with 130 and one line: the command is
    still importing its modules (nothing has been read or written yet). For the ``fgcalib`` program only."""

    def leave(signum: int, frame: FrameType | None) -> None:
        os.write(2, f"error: interrupted ({signal.Signals(signum).name})\n".encode())
        os._exit(130)

    signal.signal(signal.SIGINT, leave)
    signal.signal(signal.SIGTERM, leave)


def signal_name(err: BaseException) -> str:
    """'SIGINT' or 'SIGTERM' for an interrupt."""
    return signal.Signals(err.signum).name if isinstance(err, Interrupted) else "SIGINT"
