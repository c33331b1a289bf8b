"""Fanning work out: a local process pool (`process_pool`) for the commands that run episodes or
trials in parallel, and a Ray session (dataset generation, Table I) — a local instance of N CPUs,
or the cluster at an address ('auto': the one `ray start` made on this machine). Ray is an
optional dependency (`pip install 'mmhri[ray]'`)."""

from __future__ import annotations

import concurrent.futures
import logging
import multiprocessing
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from types import ModuleType

from mmhri.errors import MmhriError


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


def process_pool(workers: int, **kwargs) -> concurrent.futures.ProcessPoolExecutor:
    """A local process pool whose workers start from a fresh interpreter ("forkserver"), not as
    forks of this one: a fork copies the parent's BLAS/OpenMP thread-pool state without its
    threads, and a LAPACK call in the child can then spin forever (seen: a trial worker stuck in
    `eigvalsh` for minutes). Tasks and initializer arguments are pickled, as with any pool."""
    context = multiprocessing.get_context("forkserver" if sys.platform.startswith("linux") else "spawn")
    return concurrent.futures.ProcessPoolExecutor(workers, mp_context=context, **kwargs)
