"""Ctrl-C is remembered even where Python swallows the KeyboardInterrupt."""
import contextlib
import os
import signal
import sys
import time

from edmd.interrupts import sigint_flag


class _SignalsFromFinalizer:
    def __del__(self):
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(0.05)  # the handler runs here, inside __del__, where a raise is ignored


def test_ctrl_c_inside_a_finalizer_is_lost_as_an_exception_but_kept_by_the_flag(monkeypatch):
    swallowed = []
    monkeypatch.setattr(sys, "unraisablehook", lambda u: swallowed.append(u.exc_type))
    with sigint_flag() as stop:
        with contextlib.suppress(KeyboardInterrupt):
            _SignalsFromFinalizer()  # dropped at once
        assert stop.is_set()
    assert swallowed == [KeyboardInterrupt]  # Python ignored the exception: only the flag knows
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # restored


def test_ctrl_c_still_raises_keyboard_interrupt():
    raised = False
    with sigint_flag() as stop:
        try:
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(0.05)
        except KeyboardInterrupt:
            raised = True
    assert raised and stop.is_set()
