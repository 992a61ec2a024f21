"""Progress callbacks, cancellation (a callback's return or exception, Ctrl-C) and threads
(ctypes releases the GIL during calls: Python threads keep running)."""
import os
import signal
import threading
import time

import numpy as np
import pytest

import layermesh as lm


def test_progress_fractions(low, horse):
    seen = []
    r = lm.metro(low, horse, samples=100_000, progress=seen.append)
    assert r.forward.samples > 100_000
    assert len(seen) >= 2 and seen[-1] == 1.0
    assert all(0.0 <= f <= 1.0 for f in seen) and seen == sorted(seen)
    assert all(isinstance(f, float) for f in seen)


def test_progress_of_every_kind_of_call(small):
    for run in (
        lambda cb: lm.simplify(small, 2000, fold_samples=1000, metro=False, progress=cb),
        lambda cb: lm.Param.build(small, small, progress=cb),
    ):
        seen = []
        run(seen.append)
        assert seen and seen[-1] == 1.0 and seen == sorted(seen)


def test_true_return_cancels(low, horse):
    calls = []

    def cb(f):
        calls.append(f)
        return len(calls) >= 2  # non-zero cancels, as in C

    with pytest.raises(lm.CancelledError) as e:
        lm.metro(low, horse, samples=5_000_000, progress=cb)
    assert e.value.status == 6 and "cancel" in str(e.value).lower()
    assert len(calls) == 2  # no call after the one that cancelled


def test_exception_in_callback_propagates(small):
    class Stop(Exception):
        pass

    def cb(f):
        if f > 0:
            raise Stop("from the callback")

    with pytest.raises(Stop, match="from the callback"):
        lm.simplify(small, 100, progress=cb)
    # the callback's KeyboardInterrupt (what Ctrl-C raises in it) cancels too
    with pytest.raises(KeyboardInterrupt):
        lm.Param.build(small, small, progress=lambda f: (_ for _ in ()).throw(KeyboardInterrupt()))


def _sigint_after(seconds):
    t = threading.Timer(seconds, os.kill, (os.getpid(), signal.SIGINT))
    t.start()
    return t


def test_ctrl_c_cancels_a_long_call(low, horse):
    # Metro at 200 M samples takes minutes; SIGINT must stop it within a fraction of a second,
    # with or without a Python callback (the trampoline is always given to C).
    for progress in (None, lambda f: None):
        t0 = time.perf_counter()
        timer = _sigint_after(0.3)
        with pytest.raises(KeyboardInterrupt):
            lm.metro(low, horse, samples=200_000_000, progress=progress)
        timer.join()
        assert time.perf_counter() - t0 < 3.0
        assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # restored
    # and the library is fine afterwards
    assert lm.metro(low, low, samples=1000).hausdorff < 1e-12


def _spin_rate(seconds):
    """Pure-Python loop iterations per second over `seconds`."""
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        n += 1
    return n / (time.perf_counter() - t0)


def test_gil_is_released(low, horse):
    """While a thread is inside a long C call (one worker thread), Python code in the main
    thread runs at close to its full speed: the GIL is released for the call."""
    alone = _spin_rate(0.3)
    done = threading.Event()
    result = {}

    def work():
        result["r"] = lm.metro(low, horse, samples=400_000, threads=1)
        done.set()

    th = threading.Thread(target=work)
    th.start()
    time.sleep(0.05)
    during = _spin_rate(0.5)
    busy_during = not done.is_set()
    th.join()
    assert busy_during and result["r"].forward.samples > 400_000
    # A held GIL would stop the main thread for the whole call (tried with ctypes.PyDLL: it
    # even deadlocks, a worker's progress callback waiting for the GIL); 10 % of the rate
    # alone leaves room for a machine loaded by other work.
    if (os.cpu_count() or 1) >= 2:
        assert during > 0.1 * alone, (during, alone)


def test_concurrent_calls_match_serial(low, horse):
    """Calls from several Python threads at once give the results of serial calls. (Calls
    with the same `threads` count share the library's worker pool for that count, so they
    queue on it; with different counts they run side by side.)"""
    kw = dict(samples=40_000)
    serial = [lm.metro(low, horse, seed=s, threads=1 + s % 2, **kw) for s in range(4)]
    out = [None] * 4

    def run(i):
        out[i] = lm.metro(low, horse, seed=i, threads=1 + i % 2, **kw)

    ths = [threading.Thread(target=run, args=(i,)) for i in range(4)]
    for t in ths:
        t.start()
    for t in ths:
        t.join()
    assert out == serial


def test_errors_are_per_thread(low):
    """The library's message is thread-local; each thread gets its own."""
    msgs = {}

    def bad(i):
        v = np.zeros((4, 3), np.float32)
        v[i, 0] = np.nan
        try:
            lm.Mesh.from_arrays(v, [[0, 1, 2]])
        except lm.InvalidArgument as e:
            msgs[i] = str(e)

    ths = [threading.Thread(target=bad, args=(i,)) for i in range(4)]
    for t in ths:
        t.start()
    for t in ths:
        t.join()
    assert all(f"positions[{i}].x is not finite" in msgs[i] for i in range(4))
