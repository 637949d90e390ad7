"""SIGINT and SIGTERM for every long-running command: the first one stops it, at any instant of its life.

The CLI installs the handler first of all (:func:`installed`, before any command module is imported), so there is
no window in which a signal finds Python's defaults (SIGTERM kills without cleanup; SIGINT's KeyboardInterrupt
traceback) or an inherited ``SIG_IGN`` (a shell starts a script's ``cmd &`` with SIGINT ignored).

- **Start-up** (no stop callback registered): the first signal raises :class:`Interrupted` (a
  ``KeyboardInterrupt``) in the main thread, so whatever blocking start-up step is under way (imports, the numba
  cache, waiting for a vehicle, opening a zenoh session) unwinds through its ``with``/``finally`` at once. Where
  Python cannot raise it (the handler ran inside a weakref callback or a ``__del__``, e.g. importlib's module-lock
  callback: Python would print "Exception ignored" and go on), the unraisable hook takes it and delivers the
  signal once more, so it is raised at the next instruction outside that callback.
- **Running** (the command called :func:`on_stop` with its loop's stop callback): the first signal calls it; the
  loop ends and the command shuts down its own way.
- **Shutting down** (any signal after the first): noted on stderr with ``os.write`` (no buffered I/O inside a
  signal handler: a print interrupted by a print is a ``RuntimeError: reentrant call``) and otherwise ignored,
  so a second signal never interrupts the writing of outputs or the stopping of children.

The commands' children (fly's, ``sitl --processes``' workers) also end when their parent dies, however it dies:
:mod:`flycam_sitl.apps.parent_death`.
"""

from __future__ import annotations

import contextlib
import os
import signal
import sys
import threading
from collections.abc import Callable, Iterator
from types import FrameType
from typing import Any

SIGNALS = (signal.SIGINT, signal.SIGTERM)
REDELIVER_S = 0.01  # s after a swallowed Interrupted (see _unraisable) its signal is delivered again


class Interrupted(KeyboardInterrupt):
    """The first SIGINT/SIGTERM during a command's start-up; ``signum`` says which."""

    def __init__(self, signum: int) -> None:
        self.signum = signum
        super().__init__(signal.Signals(signum).name)


class _State:
    def __init__(self) -> None:
        self.first: int | None = None  # the first stop signal received
        self.callback: Callable[[int], None] | None = None  # the running command's stop; None: raise Interrupted
        self.prog = "flycam-sitl"
        self.redeliver = False  # the first signal's Interrupted was swallowed (unraisable): raise it once more


_state = _State()


def _handler(signum: int, _frame: FrameType | None) -> None:
    st = _state
    if st.redeliver:  # the first signal, delivered again (see _unraisable)
        st.redeliver = False
    elif st.first is not None:  # shutting down already: never interrupt it
        with contextlib.suppress(OSError):
            os.write(2, f"{st.prog}: {signal.Signals(signum).name} while stopping: ignored\n".encode())
        return
    else:
        st.first = signum
    callback = st.callback
    if callback is None:
        raise Interrupted(signum)
    with contextlib.suppress(OSError):  # a note on a closed stderr
        callback(signum)


def _unraisable(unraisable: Any) -> None:
    """``sys.unraisablehook``: an :class:`Interrupted` raised where Python cannot propagate it (a weakref callback,
    a ``__del__``) is not lost: the same signal is delivered once more, and raised outside that callback."""
    st = _state
    if isinstance(unraisable.exc_value, Interrupted) and st.first is not None and st.callback is None:
        st.redeliver = True
        signum, pid = st.first, os.getpid()
        # from another thread, a moment later: delivered now, the handler would run inside this hook (unraisable
        # again); the main thread runs it at its first instruction after the callback
        again = threading.Timer(REDELIVER_S, lambda: os.kill(pid, signum))
        again.daemon = True
        again.start()
        return
    _previous_hook(unraisable)


_previous_hook: Callable[[Any], object] = sys.unraisablehook


def requested() -> int | None:
    """The signal that asked this process to stop (None: none yet)."""
    return _state.first


def on_stop(callback: Callable[[int], None] | None) -> None:
    """From now on the first signal calls ``callback(signum)`` instead of raising (``None``: raise again). A
    signal that came before the call is not lost: ``callback`` runs at once."""
    _state.callback = callback
    if callback is not None and _state.first is not None:
        callback(_state.first)


@contextlib.contextmanager
def running(callback: Callable[[int], None]) -> Iterator[None]:
    """:func:`on_stop` for the body of a ``with``; afterwards a first signal raises again."""
    on_stop(callback)
    try:
        yield
    finally:
        _state.callback = None


def stop_event() -> threading.Event:
    """An event set by the first signal (registered as the stop callback; set at once if one came already)."""
    ev = threading.Event()
    on_stop(lambda _signum: ev.set())
    return ev


@contextlib.contextmanager
def installed(prog: str = "flycam-sitl", restore: bool = True) -> Iterator[None]:
    """The handler for SIGINT and SIGTERM while the body runs; then, with ``restore``, the previous handlers again
    (the CLI's ``main`` called in a test's process). A program keeps it to its end (``restore=False``): a signal
    while the interpreter finalizes (zenoh's threads, the last flushes) must not find the defaults again. Only in
    the main thread (elsewhere signals cannot be handled): a no-op."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    global _previous_hook
    old = {s: signal.signal(s, _handler) for s in SIGNALS}
    _state.first, _state.callback, _state.prog, _state.redeliver = None, None, prog, False
    hook = sys.unraisablehook
    if hook is not _unraisable:  # installed twice (a test calling the CLI's main): keep the first one's previous
        _previous_hook, sys.unraisablehook = hook, _unraisable
    try:
        yield
    finally:
        _state.callback = None if restore else _exiting  # exiting: a first signal now has nothing left to stop
        if restore:
            for s, h in old.items():
                signal.signal(s, h)
            if hook is not _unraisable:
                sys.unraisablehook = _previous_hook


def _exiting(_signum: int) -> None:
    pass


def exit_code(signum: int) -> int:
    """A command stopped by ``signum`` during its start-up exits with 128 + signum, as the shell reports it."""
    return 128 + int(signum)


def say(line: str) -> None:
    """Print ``line`` on stdout (flushed); a reader that is gone (a parent that died: a broken pipe) is no error:
    stdout goes to /dev/null from then on, so the interpreter's own last flush is quiet too."""
    try:
        print(line, flush=True)
    except (BrokenPipeError, ValueError):  # ValueError: stdout closed
        with contextlib.suppress(OSError, ValueError):
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, sys.stdout.fileno())
            os.close(devnull)


def exit_now(code: int) -> None:
    """End the program with ``code`` once its work is done: flush the logs and stdio, run the atexit handlers,
    then ``os._exit``, skipping the interpreter's finalization. Python resets the signal handlers to the defaults
    there, so a second SIGTERM arriving while a process with zenoh threads finalizes (a second or more on a loaded
    machine) would kill it (exit -15 instead of its code); and a zenoh thread wanting the GIL during finalization
    can abort the process (agent/cli.py)."""
    import atexit
    import logging

    logging.shutdown()
    with contextlib.suppress(Exception):
        atexit._run_exitfuncs()
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(OSError, ValueError):
            stream.flush()
    os._exit(code)
