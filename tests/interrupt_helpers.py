"""Helpers of the tests that cut concurrency machinery with a signal (usd_io.interrupts)."""

import os
import signal
import threading


class CutAfterAcquire:
    """A threading.Condition (a Future's, a queue's) whose __enter__ (Python code in
    CPython's threading) is cut by a SIGTERM in the main thread just after it took the lock,
    once: the handler runs at the next bytecode, as it can for a signal that came while the
    lock was being taken."""

    def __init__(self, condition):
        self.condition, self.fired = condition, False

    def __enter__(self):
        entered = self.condition.__enter__()
        if threading.current_thread() is threading.main_thread() and not self.fired:
            self.fired = True
            os.kill(os.getpid(), signal.SIGTERM)
        return entered

    def __exit__(self, *exc):
        return self.condition.__exit__(*exc)

    def __getattr__(self, name):
        return getattr(self.condition, name)


def held_by_another_thread(condition) -> bool:
    """Whether `condition`'s lock is held: another thread cannot take it within 0.5 s."""
    got = []

    def probe():
        got.append(condition.acquire(timeout=0.5))
        if got[0]:
            condition.release()

    prober = threading.Thread(target=probe)
    prober.start()
    prober.join()
    return not got[0]
