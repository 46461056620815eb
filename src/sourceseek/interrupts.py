"""The signal policy of every command that runs work in parallel (``reproduce``, sweeps).

* The **first** Ctrl-C (SIGINT) or SIGTERM raises :class:`StopRequested` in the main thread. The
  code that owns the workers catches it, cancels the queued work, stops its workers (SIGTERM, then
  SIGKILL after ``grace_s``) and raises :class:`sourceseek.errors.RunInterrupted`, whose message
  says what finished and how to resume. Finished work is kept: every result is written atomically
  and marked done last, so a rerun continues where this one stopped.
* A **second** Ctrl-C or SIGTERM while stopping kills the workers at once (SIGKILL) and exits the
  process immediately with status 128 + signal number.
* **No worker outlives its parent**: :func:`worker_initializer` (the ``initializer`` of a
  ``ProcessPoolExecutor`` or ``multiprocessing.Pool``) makes a worker ignore SIGINT (a terminal
  sends Ctrl-C to the whole process group; only the parent decides), turns SIGTERM into a clean
  exit (temporary files are removed on the way out), and asks the kernel to send it SIGTERM when
  its parent dies (``prctl(PR_SET_PDEATHSIG)`` on Linux; a watchdog thread polling the parent id
  elsewhere), so even ``kill -9`` of the parent leaves no orphan behind.

Usage (a process pool; ``dask`` users register ``client.cancel`` / ``cluster.close`` instead)::

    with StopOnSignal() as stop, ProcessPoolExecutor(initializer=worker_initializer,
                                                     initargs=(os.getpid(),)) as pool:
        stop.add_cleanup(stop_children_of(pool_children))
        try:
            ... wait for futures ...
        except StopRequested as exc:
            ... raise RunInterrupted(...) from None
"""

from __future__ import annotations

import ctypes
import multiprocessing
import os
import signal
import sys
import threading
import time
from typing import Callable, Iterable

__all__ = ["StopRequested", "StopOnSignal", "worker_initializer", "in_worker_job", "stop_processes",
           "signal_exit_code"]


class StopRequested(KeyboardInterrupt):
    """Raised in the main thread by the first SIGINT/SIGTERM under :class:`StopOnSignal`.
    A KeyboardInterrupt, so code that knows nothing of the policy still unwinds as for Ctrl-C."""

    def __init__(self, signum: int):
        self.signum = int(signum)
        self.signal_name = signal.Signals(signum).name
        super().__init__(self.signal_name)


def signal_exit_code(signum: int) -> int:
    """The shell's exit status of a process ended by ``signum`` (128 + n: 130 for SIGINT, 143 for SIGTERM)."""
    return 128 + int(signum)


class StopOnSignal:
    """Context manager: the first SIGINT/SIGTERM raises :class:`StopRequested`; the second runs
    the registered cleanups with ``force=True`` and exits at once. Outside the main thread (where
    Python cannot install handlers) it installs nothing and Ctrl-C behaves as usual.

    ``add_cleanup(fn)``: ``fn(force: bool)`` stops the workers; it is run by :meth:`stop` (first
    signal, force False) and by the second signal (force True)."""

    def __init__(self, *, signals: Iterable[int] = (signal.SIGINT, signal.SIGTERM), announce: bool = True):
        self.signals = tuple(signals)
        self.announce = announce
        self.requested: StopRequested | None = None
        self._cleanups: list[Callable[[bool], None]] = []
        self._previous: dict[int, object] = {}

    def add_cleanup(self, fn: Callable[[bool], None]) -> None:
        self._cleanups.append(fn)

    def _handler(self, signum, frame):
        if self.requested is None:
            self.requested = StopRequested(signum)
            if self.announce:
                _say(f"\n{self.requested.signal_name} received: cancelling queued work and stopping the workers "
                     "(press Ctrl-C again to exit at once)")
            raise self.requested
        if self.announce:
            _say(f"\nsecond {signal.Signals(signum).name}: killing the workers and exiting now")
        for fn in self._cleanups:
            try:
                fn(True)
            except Exception:
                pass
        os._exit(signal_exit_code(self.requested.signum))

    def stop(self) -> None:
        """Run the cleanups (force False): cancel queued work, stop the workers, wait for them."""
        for fn in list(self._cleanups):
            fn(False)

    def __enter__(self) -> "StopOnSignal":
        if threading.current_thread() is threading.main_thread():
            for s in self.signals:
                self._previous[s] = signal.signal(s, self._handler)
        return self

    def __exit__(self, *exc) -> None:
        for s, prev in self._previous.items():
            signal.signal(s, prev)
        self._previous.clear()


def _say(text: str) -> None:
    try:
        sys.stderr.write(text + "\n")
        sys.stderr.flush()
    except Exception:
        pass


# ------------------------------------------------------------------ worker side

_PR_SET_PDEATHSIG = 1
_IN_JOB = threading.Event()


class _WorkerStop(SystemExit):
    pass


def _worker_sigterm(signum, frame):
    if _IN_JOB.is_set():
        raise _WorkerStop(signal_exit_code(signum))  # unwind the job: atomic writers remove their temp files
    os._exit(signal_exit_code(signum))


def _set_parent_death_signal(parent_pid: int) -> None:
    if sys.platform.startswith("linux"):
        try:
            libc = ctypes.CDLL(None, use_errno=True)
            if libc.prctl(_PR_SET_PDEATHSIG, int(signal.SIGTERM), 0, 0, 0) == 0:
                if os.getppid() != parent_pid:  # the parent died before prctl took effect
                    os._exit(signal_exit_code(signal.SIGTERM))
                return
        except (OSError, AttributeError):
            pass

    def watchdog():
        while True:
            if os.getppid() != parent_pid:
                os.kill(os.getpid(), signal.SIGTERM)
                return
            time.sleep(1.0)

    threading.Thread(target=watchdog, name="sourceseek-parent-watchdog", daemon=True).start()


def worker_initializer(parent_pid: int | None = None) -> None:
    """Initializer of a worker process: ignore SIGINT, exit cleanly on SIGTERM, die with the parent."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, _worker_sigterm)
    _set_parent_death_signal(os.getppid() if parent_pid is None else int(parent_pid))


class in_worker_job:
    """Context manager around one job in a worker: a SIGTERM inside it unwinds the job (cleanup
    runs) and then ends the worker process at once instead of letting it take the next job."""

    def __enter__(self):
        _IN_JOB.set()
        return self

    def __exit__(self, exc_type, exc, tb):
        _IN_JOB.clear()
        if exc_type is not None and issubclass(exc_type, _WorkerStop):
            os._exit(exc.code)
        return False


def stop_processes(procs: Iterable[multiprocessing.Process], *, grace_s: float = 3.0, force: bool = False) -> None:
    """SIGTERM each live process (SIGKILL when ``force``), wait up to ``grace_s`` seconds, SIGKILL the rest."""
    procs = [p for p in procs if p.is_alive()]
    for p in procs:
        try:
            os.kill(p.pid, signal.SIGKILL if force else signal.SIGTERM)
        except (ProcessLookupError, TypeError):
            pass
    deadline = time.monotonic() + (0.0 if force else grace_s)
    for p in procs:
        p.join(max(0.0, deadline - time.monotonic()))
    for p in procs:
        if p.is_alive():
            try:
                os.kill(p.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            p.join(1.0)
