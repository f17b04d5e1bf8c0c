import os
import signal

import pytest
from tests.utils.signal_helpers import spin_until_handled as _spin

from parkour_torchrl.utils.signals import received_stop_signal, signals_deferred, stop_on_signals


def test_a_run_started_in_the_background_is_not_stopped_by_a_ctrl_c_and_is_by_sigterm(sigint_ignored):
    with pytest.raises(KeyboardInterrupt):
        with stop_on_signals():
            assert signal.getsignal(signal.SIGINT) == signal.SIG_IGN  # left as the shell set it
            os.kill(os.getpid(), signal.SIGINT)
            _spin()
            os.kill(os.getpid(), signal.SIGTERM)
            _spin()
    assert received_stop_signal() == signal.SIGTERM


def test_a_save_leaves_an_ignored_sigint_ignored(sigint_ignored):
    done = []
    with signals_deferred():
        os.kill(os.getpid(), signal.SIGINT)
        _spin()
        done.append("saved")
    _spin()
    assert done == ["saved"] and signal.getsignal(signal.SIGINT) == signal.SIG_IGN


def test_a_ctrl_c_during_a_save_is_raised_when_the_save_ends(ctrl_c_raises):
    done = []
    with pytest.raises(KeyboardInterrupt):
        with signals_deferred():
            os.kill(os.getpid(), signal.SIGINT)
            _spin()
            done.append("saved")
    assert done == ["saved"] and signal.getsignal(signal.SIGINT) is signal.default_int_handler


def test_signals_during_a_save_stop_the_run_once_with_the_first(ctrl_c_raises):
    stops = 0
    with stop_on_signals():
        try:
            with signals_deferred():
                for sig in (signal.SIGTERM, signal.SIGTERM, signal.SIGINT):
                    os.kill(os.getpid(), sig)
                    _spin()
        except KeyboardInterrupt:
            stops += 1
        _spin()  # nothing left pending to interrupt the wind-down
    assert stops == 1 and received_stop_signal() == signal.SIGTERM
