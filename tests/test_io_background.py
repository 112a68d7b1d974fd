"""eskf.io._background: worker-thread prefetch and writes keep order, errors and bounded queues."""

from __future__ import annotations

import threading
import time

import pytest

from eskf.errors import InputError
from eskf.io._background import BackgroundCalls, prefetch


def test_prefetch_yields_everything_in_order():
    assert list(prefetch(iter(range(1000)), depth=3)) == list(range(1000))
    assert list(prefetch([], depth=1)) == []


def test_prefetch_raises_where_the_producer_failed():
    def gen():
        yield 1
        yield 2
        raise InputError("bad row", file="imu.csv", line=17)

    got = []
    with pytest.raises(InputError, match="imu.csv") as ei:
        for x in prefetch(gen(), depth=4):
            got.append(x)
    assert got == [1, 2]  # the items before the error, nothing after it
    assert ei.value.line == 17


def test_prefetch_runs_ahead_by_at_most_depth_and_stops_when_closed():
    produced = []

    def gen():
        for i in range(100):
            produced.append(i)
            yield i

    it = prefetch(gen(), depth=2)
    assert next(it) == 0
    time.sleep(0.2)  # the worker fills the queue, then blocks
    assert len(produced) <= 1 + 2 + 1  # the yielded item, the queue, the one being put
    it.close()  # stops and joins the worker
    n = len(produced)
    time.sleep(0.1)
    assert len(produced) == n < 100
    assert not [t for t in threading.enumerate() if t.name == "eskf-prefetch"]


def test_background_calls_in_order_and_close_waits():
    out = []
    with BackgroundCalls(lambda x: (time.sleep(0.001), out.append(x)), depth=2) as bc:
        for i in range(50):
            bc.submit(i)
    assert out == list(range(50))


def test_background_calls_error_surfaces_and_later_calls_do_not_run():
    ran = []

    def fn(x):
        if x == 3:
            raise OSError("disk full")
        ran.append(x)

    bc = BackgroundCalls(fn, depth=1)
    with pytest.raises(OSError, match="disk full"):
        for i in range(100):
            bc.submit(i)
            time.sleep(0.002)
    bc.cancel()
    assert ran == [0, 1, 2]

    bc = BackgroundCalls(fn, depth=8)
    for i in range(5):
        bc.submit(i)
    with pytest.raises(OSError, match="disk full"):
        bc.close()
    assert ran[3:] == [0, 1, 2]


def test_background_calls_cancel_on_exception_in_the_block():
    ran = []
    with pytest.raises(KeyError):
        with BackgroundCalls(lambda x: (time.sleep(0.01), ran.append(x)), depth=100) as bc:
            for i in range(100):
                bc.submit(i)
            raise KeyError("caller failed")
    assert len(ran) < 100  # pending calls were dropped, the worker is gone
    assert not [t for t in threading.enumerate() if t.name == "eskf-writer"]
