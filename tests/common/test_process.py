"""common.process: SIGINT/SIGTERM set the stop event, a repeated one hurries, threads skip."""

from __future__ import annotations

import os
import signal
import threading
from collections.abc import Iterator

import pytest

from stair_grasp.common.process import STOP_SIGNALS, on_stop_signals, stop_event_on_signals


@pytest.fixture(autouse=True)
def restore_handlers() -> Iterator[None]:
    saved = {sig: signal.getsignal(sig) for sig in STOP_SIGNALS}
    yield
    for sig, handler in saved.items():
        signal.signal(sig, handler)


@pytest.mark.parametrize("sig", STOP_SIGNALS)
def test_a_stop_signal_sets_the_event(sig: signal.Signals) -> None:
    stop = stop_event_on_signals()
    assert not stop.is_set()
    os.kill(os.getpid(), sig)
    assert stop.wait(2.0)


def test_a_second_signal_calls_on_repeat_and_a_given_event_is_used() -> None:
    given, hurry = threading.Event(), threading.Event()
    assert stop_event_on_signals(given, on_repeat=hurry.set) is given
    os.kill(os.getpid(), signal.SIGTERM)
    assert given.wait(2.0) and not hurry.is_set()
    os.kill(os.getpid(), signal.SIGINT)
    assert hurry.wait(2.0)


def test_off_the_main_thread_nothing_is_installed() -> None:
    before = signal.getsignal(signal.SIGTERM)
    results: list[bool] = []
    thread = threading.Thread(target=lambda: results.append(on_stop_signals(lambda: None)))
    thread.start()
    thread.join()
    assert results == [False] and signal.getsignal(signal.SIGTERM) is before
