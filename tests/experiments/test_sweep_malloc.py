"""Sweep workers keep freed memory for reuse (sweep_rows.tune_malloc), even when started the way a dask nanny
starts them (MALLOC_TRIM_THRESHOLD_=65536, which freezes glibc's mmap threshold at 128 KiB): large temporaries
then come from the heap instead of fresh mmaps whose pages fault in on every use. Counted in page faults, not
timed."""

import subprocess
import sys

import pytest

SCRIPT = r"""
import resource, sys
import numpy as np
from sourceseek.experiments.sweep_rows import tune_malloc
tuned = tune_malloc() if sys.argv[1] == "1" else None
a = np.ones(1 << 19)  # 4 MiB, allocated and freed once first (glibc's dynamic threshold would adapt here)
del a
f0 = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
for _ in range(50):
    a = np.ones(1 << 19)  # 4 MiB, touched, then freed
    del a
print(tuned, resource.getrusage(resource.RUSAGE_SELF).ru_minflt - f0)
"""


def _faults(tune: bool) -> tuple[str, int]:
    env = {"MALLOC_TRIM_THRESHOLD_": "65536", "PATH": "/usr/bin:/bin"}
    env.update({k: v for k, v in __import__("os").environ.items() if k in ("PYTHONPATH", "HOME")})
    out = subprocess.run([sys.executable, "-c", SCRIPT, "1" if tune else "0"], env=env, capture_output=True,
                         text=True, check=True).stdout.split()
    return out[0], int(out[1])


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's mallopt")
def test_a_nanny_started_worker_reuses_freed_memory_after_tune_malloc():
    tuned, with_fix = _faults(True)
    if tuned != "True":
        pytest.skip("not glibc: mallopt unavailable")
    # the control: without the fix each 4 MiB array faults its ~1,024 pages in again. In about one process in
    # three (measured 2 of 6 on this machine) glibc serves the arrays from the heap even so (~150 faults), so the
    # control is retried: the problem must show in one of up to 6 processes (all 6 clean: ~0.1 %)
    without = 0
    for _ in range(6):
        without = max(without, _faults(False)[1])
        if without > 50 * 500:
            break
    assert without > 50 * 500
    assert with_fix < 50 * 20  # reused from the heap, every time
    assert max(_faults(True)[1] for _ in range(2)) < 50 * 20
