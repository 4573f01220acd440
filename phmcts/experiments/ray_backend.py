"""``--backend ray``: an experiment's jobs as Ray tasks (optional extra ``phmcts[ray]``).

Without ``--address`` a local Ray instance is started with ``--workers`` CPUs and shut
down afterwards; with ``--address ADDR`` (``ray://host:10001`` or ``auto``) the jobs go
to a running cluster, each task taking one CPU; every node needs this project installed
(the same version) and the data at the same ``--data-root``. A task whose worker dies
(a killed process, a lost node) is run again, up to :data:`RETRIES` times; an exception
inside a job is not retried (it is bad input or a bug, and would fail again). Jobs are
deterministic given their fields, so the records, and ``results.json``, equal those of
``--workers``; each record reaches the run's journal as its task finishes.
"""

from __future__ import annotations

import logging

from data.errors import DataError

from .common import collect

RETRIES = 3
CONNECT_TIMEOUT_S = 3.0


def _ray():
    try:
        import ray
    except ImportError:
        raise DataError("--backend ray needs Ray: pip install 'phmcts[ray]'") from None
    return ray


def check_address(address: str, timeout_s: float = CONNECT_TIMEOUT_S) -> None:
    """Refuses a ``--address`` that is not ``auto``, ``host:port`` or
    ``ray://host:port``, or where nothing accepts a connection within ``timeout_s``
    (Ray itself would wait for minutes), before any output is made."""
    import socket
    if address == "auto":
        return  # the local cluster's own file names it; ray.init reports its absence
    host, sep, port = address.removeprefix("ray://").rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise DataError(f"--address {address!r}: expected auto, host:port or "
                        "ray://host:port")
    try:
        socket.create_connection((host, int(port)), timeout=timeout_s).close()
    except OSError as e:
        raise DataError(f"--address {address}: nothing answers at {host}:{port} within "
                        f"{timeout_s:g} s ({e.strerror or e})") from None


def _call(fn, job: dict) -> dict:
    return fn(job)


def run_ray(fn, jobs: list[dict], workers: int, desc: str, on_done=None,
            address: str | None = None) -> list[dict]:
    """``fn(job) -> dict`` over the jobs as Ray tasks (see
    :func:`~phmcts.experiments.common.collect`)."""
    ray = _ray()
    started = not ray.is_initialized()
    if started:
        try:
            ray.init(address=address, num_cpus=None if address else workers,
                     include_dashboard=False, log_to_driver=False,
                     logging_level=logging.WARNING,
                     runtime_env={"env_vars": {"OMP_NUM_THREADS": "1"}})
        except ConnectionError as e:
            raise DataError(f"--address {address}: cannot reach a Ray cluster ({e})") \
                from None
    try:
        task = ray.remote(num_cpus=1, max_retries=RETRIES, retry_exceptions=False)(_call)
        fn_ref = ray.put(fn)
        refs = {task.remote(fn_ref, j): k for k, j in enumerate(jobs)}

        def finished():
            pending = list(refs)
            while pending:
                ready, pending = ray.wait(pending, num_returns=1)
                for ref in ready:
                    yield refs[ref], ray.get(ref)

        return collect(finished(), jobs, desc, on_done)
    finally:
        if started:
            ray.shutdown()
