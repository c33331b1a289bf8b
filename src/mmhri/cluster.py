"""Fanning work out: a local process pool (`process_pool`) for the commands that run episodes or
trials in parallel, and a Ray session (dataset generation, Table I) — a local instance of N CPUs,
or the cluster at an address ('auto': the one `ray start` made on this machine). Ray is an
optional dependency (`pip install 'mmhri[ray]'`)."""

from __future__ import annotations

import concurrent.futures
import ctypes
import functools
import logging
import multiprocessing
import os
import platform
from collections.abc import Iterator
from contextlib import contextmanager
from types import ModuleType

from mmhri.errors import MmhriError

WORKER_BLAS_THREADS = {"OPENBLAS_NUM_THREADS": "1"}


# glibc mallopt parameters (malloc.h)
_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3
HEAP_MMAP_THRESHOLD_BYTES = 64 << 20
HEAP_TRIM_THRESHOLD_BYTES = 256 << 20


@functools.cache
def keep_freed_memory() -> bool:
    """Let glibc's malloc keep freed blocks (up to `HEAP_MMAP_THRESHOLD_BYTES` each, up to
    `HEAP_TRIM_THRESHOLD_BYTES` unused) on its heap for the next allocation, instead of giving each
    big block back to the kernel and faulting its pages in again. A loop that makes megabytes of
    numpy temporaries per step spends a large share of its time in those page faults: the
    simulator (~25 MB a frame) ran 1.3x faster (`benchmarks/sim.py`), DRP training on the CPU
    1.09x (`benchmarks/train.py`). Process-wide, once; returns
    whether it took effect (False where the C library is not glibc)."""
    if platform.system() != "Linux" or platform.libc_ver()[0] != "glibc":
        return False
    try:
        libc = ctypes.CDLL(None)
        ok = libc.mallopt(_M_MMAP_THRESHOLD, HEAP_MMAP_THRESHOLD_BYTES) == 1
        return libc.mallopt(_M_TRIM_THRESHOLD, HEAP_TRIM_THRESHOLD_BYTES) == 1 and ok
    except (OSError, AttributeError):
        return False


def cpu_count() -> int:
    """The cores this process may run on (its affinity, e.g. a container's or a batch job's share)."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


@contextmanager
def ray_session(num_cpus: int, address: str | None = None) -> Iterator[ModuleType]:
    """Yield the `ray` module with a session started (and shut down after), or the caller's own
    session when one is already running."""
    try:
        import ray
    except ImportError:
        raise MmhriError("this needs Ray: pip install 'mmhri[ray]'") from None
    started = not ray.is_initialized()
    if started:
        try:
            ray.init(
                address=address,
                num_cpus=None if address else max(1, num_cpus),
                include_dashboard=False,
                log_to_driver=False,
                logging_level=logging.ERROR,
            )
        except (ConnectionError, RuntimeError, ValueError) as e:
            raise MmhriError(f"cannot start or join Ray ({address or 'local'}): {str(e).splitlines()[0]}") from None
    try:
        yield ray
    finally:
        if started:
            ray.shutdown()


@contextmanager
def process_pool(workers: int, **kwargs) -> Iterator[concurrent.futures.ProcessPoolExecutor]:
    """A local process pool of fresh interpreters ("spawn") whose BLAS runs on one thread.

    Why both: a worker forked from a process that has loaded numpy inherits OpenBLAS's thread
    pool without its threads, and its first threaded LAPACK call can spin forever (seen: trial
    workers stuck for minutes in `eigvalsh`, forked by the CLI — and by a forkserver, which
    preloads the main module and so numpy). A pool of N workers on N cores gains nothing from
    threaded BLAS anyway. Tasks and initializer arguments are pickled, as with any pool."""
    saved = {k: os.environ.get(k) for k in WORKER_BLAS_THREADS}
    os.environ.update(WORKER_BLAS_THREADS)  # read by each worker's numpy as it starts
    try:
        context = multiprocessing.get_context("spawn")
        with concurrent.futures.ProcessPoolExecutor(workers, mp_context=context, **kwargs) as pool:
            yield pool
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
