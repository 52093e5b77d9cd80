"""Ctrl-C that cannot be lost.

Python delivers SIGINT as a KeyboardInterrupt raised wherever the main thread happens to
be. If that is a weakref callback or a ``__del__`` (the process pool and h5py run both),
Python prints "Exception ignored" and carries on, and a long run would simply finish. The
guard below keeps the usual KeyboardInterrupt and also sets a flag that the runners poll
after every unit or chunk, so the request to stop is remembered even when the exception
was swallowed.
"""
from __future__ import annotations

import contextlib
import signal
import threading
from typing import Iterator


@contextlib.contextmanager
def sigint_flag() -> Iterator[threading.Event]:
    """Yield an event that is set on Ctrl-C (which still raises KeyboardInterrupt).

    Only Python's default handler is replaced, and only in the main thread; elsewhere (an
    embedding application with its own handler, a worker thread) the event never sets and
    behaviour is unchanged.
    """
    hit = threading.Event()
    if threading.current_thread() is not threading.main_thread() or \
            signal.getsignal(signal.SIGINT) is not signal.default_int_handler:
        yield hit
        return

    def handler(signum, frame):
        hit.set()
        raise KeyboardInterrupt

    signal.signal(signal.SIGINT, handler)
    try:
        yield hit
    finally:
        signal.signal(signal.SIGINT, signal.default_int_handler)
