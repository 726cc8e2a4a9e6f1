"""SIGINT and SIGTERM as exceptions, and critical sections they wait for.

A command installs the handlers (:func:`install_signal_handlers`; vbi_cli.main does for every
command): SIGINT raises KeyboardInterrupt, SIGTERM :class:`Terminated`
(a KeyboardInterrupt), so that every ``finally`` cleans up.  Inside
:func:`signals_held` a signal is only noted and raised when the section ends: what
creates a temporary and what removes it run there, so that an interrupt never falls
between a file's creation and the clean-up that knows of it.  Standard library only:
every package that writes files (the CLI's output units, the FMU builders) shares it.
"""

from __future__ import annotations

import contextlib
import signal

__all__ = ["Terminated", "install_signal_handlers", "signals_held", "uninterrupted"]

_SIGNALS = (signal.SIGINT, signal.SIGTERM)


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised like SIGINT's KeyboardInterrupt so that every ``finally`` cleans up."""


#: the signal handlers' state: inside a critical section (a commit, a clean-up) a signal is
#: only noted, and raised when the section ends
_CRITICAL = {"depth": 0, "pending": None}


def _raise_for(signum) -> None:
    for s in _SIGNALS:
        signal.signal(s, signal.SIG_IGN)  # a second signal during the clean-up of the first is ignored
    raise Terminated() if signum == signal.SIGTERM else KeyboardInterrupt()


def install_signal_handlers():
    """SIGINT and SIGTERM raise (KeyboardInterrupt, Terminated) — except inside a
    critical section (:func:`signals_held`), where they are raised at its end;
    a second signal during the clean-up of the first is ignored so the clean-up
    completes.  Returns the call that restores the previous handlers (a no-op
    off the main thread)."""
    import threading

    if threading.current_thread() is not threading.main_thread():
        return lambda: None

    def handler(signum, frame):
        if _CRITICAL["depth"]:
            _CRITICAL["pending"] = signum
            return
        _raise_for(signum)

    old = {s: signal.getsignal(s) for s in _SIGNALS}
    for s in _SIGNALS:
        signal.signal(s, handler)

    def restore():
        for s, h in old.items():
            signal.signal(s, h if h is not None else signal.SIG_DFL)
        _CRITICAL["pending"] = None

    return restore


@contextlib.contextmanager
def signals_held():
    """A critical section: SIGINT/SIGTERM are blocked and, should their Python
    handler run inside anyway (Python runs handlers between bytecodes, so a signal
    that arrived just before the block is handled just after it), only noted; a
    noted signal is raised on leaving."""
    _CRITICAL["depth"] += 1
    old = signal.pthread_sigmask(signal.SIG_BLOCK, _SIGNALS)
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)
        _CRITICAL["depth"] -= 1
        if not _CRITICAL["depth"] and _CRITICAL["pending"] is not None:
            signum, _CRITICAL["pending"] = _CRITICAL["pending"], None
            _raise_for(signum)


def uninterrupted(cleanup) -> None:
    """Run ``cleanup`` to its end: a signal that was already on its way when the
    signals were held (Python runs handlers between bytecodes) starts it again."""
    while True:
        try:
            with signals_held():
                cleanup()
            return
        except KeyboardInterrupt:
            continue
