"""Signals held back over calls into concurrency machinery that a signal's exception must not
cut halfway: a process pool's submit and shutdown, a Future's done() and result(), a Dask
client's waits.

The command line turns SIGINT, SIGTERM and SIGHUP into exceptions raised wherever Python
runs next (usd_io.cli), so that every clean-up runs. Raised inside a threading.Condition's
__enter__ (Python code, run after the lock is taken), such an exception leaves the lock
held, and the thread that needs it next (an executor's manager thread, Dask's event loop)
waits for ever; raised inside a pool's spawn, it loses track of a child process. Over
these calls the signals are recorded and delivered once the call has returned, and
blocking waits are made in slices of WAIT_SLICE seconds so that a signal still stops a
run within one.
"""

from __future__ import annotations

import contextlib
import signal
import threading

#: seconds a wait lasts with the signals held
WAIT_SLICE = 0.05
#: the signals a command stops on (SIGHUP where the platform has it)
HELD_SIGNALS = tuple(getattr(signal, name) for name in ("SIGINT", "SIGTERM", "SIGHUP") if hasattr(signal, name))


@contextlib.contextmanager
def signals_held():
    """Hold SIGINT, SIGTERM and SIGHUP back over the block, then deliver the first that came
    to the handler there was. A signal ignored stays ignored (processes started in the block
    inherit that: a batch starts its Dask workers with Ctrl-C ignored). Handlers can be set
    only on the main thread; elsewhere the block runs as it is."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    came: list[int] = []
    previous = {sig: signal.signal(sig, lambda signum, frame: came.append(signum)) for sig in HELD_SIGNALS
                if signal.getsignal(sig) != signal.SIG_IGN}
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, signal.SIG_DFL if handler is None else handler)
        if came:
            signal.raise_signal(came[0])
