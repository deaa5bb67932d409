"""The executor of batches of simulation runs: in this process, on local worker processes, or on
a Ray cluster. experiments.campaign runs a campaign's points through it (one batch), and
experiments.calibration each evaluation of its fit (many small batches, one executor).

Local workers are spawned (concurrent.futures.ProcessPoolExecutor with the spawn context); Ray
needs the `ray` package and the project installed on the cluster's nodes. A batch's function
must be a module's top-level function (the workers import it by name) that never raises (a
failing run returns its row with an `error`).
"""

from __future__ import annotations

import concurrent.futures
import multiprocessing
from collections.abc import Callable
from typing import Any


class RayUnavailable(RuntimeError):
    """--ray was asked for, but the ray package is missing or the cluster cannot be reached."""


class Executor:
    """Runs a top-level function over batches of points: in this process (workers 1), on local
    worker processes (spawn), or on a Ray cluster (ray_address). The workers (or the Ray
    connection) are made on the first batch and kept until close(), so a caller with many
    small batches (a fit's evaluations) pays their start once. RayUnavailable when Ray is asked
    for and cannot be used. Use as a context manager."""

    def __init__(self, workers: int = 1, ray_address: str | None = None) -> None:
        if not (isinstance(workers, int) and not isinstance(workers, bool) and workers >= 1):
            raise ValueError(f"workers must be an int >= 1, got {workers!r}")
        self.workers = workers
        self.ray_address = ray_address
        self.kind = "ray" if ray_address is not None else "local"
        self._pool = None
        self._ray = None
        self._remote: dict[Callable, Any] = {}

    def __enter__(self) -> Executor:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def map(self, function: Callable[[dict], dict], points: list[dict],
            on_done: Callable[[dict], None] | None = None) -> list[dict]:
        """function(point) for every point, as rows in completion order; on_done(row) after each.
        function must be importable by name (a module's top-level function) and never raise."""
        done = on_done if on_done is not None else (lambda row: None)
        if self.kind == "ray":
            return self._map_ray(function, points, done)
        if self.workers == 1:
            rows = []
            for point in points:
                rows.append(function(point))
                done(rows[-1])
            return rows
        if self._pool is None:
            # spawn, not fork: the parent has threads (tqdm's monitor, the app's), and forking a
            # threaded process can deadlock the child.
            self._pool = concurrent.futures.ProcessPoolExecutor(
                max_workers=self.workers, mp_context=multiprocessing.get_context("spawn"))
        rows = []
        futures = [self._pool.submit(function, point) for point in points]
        for future in concurrent.futures.as_completed(futures):
            rows.append(future.result())
            done(rows[-1])
        return rows

    def _connect_ray(self):
        try:
            import ray
        except ImportError:
            raise RayUnavailable(
                "--ray needs the 'ray' package, which is not installed in this environment; install it "
                "(pip install 'ray[default]') or leave out --ray to use local worker processes"
            ) from None
        try:
            ray.init(address=self.ray_address, ignore_reinit_error=True, log_to_driver=False)
        except Exception as error:
            raise RayUnavailable(f"cannot connect to the Ray cluster at {self.ray_address!r}: {error}") from None
        self._ray = ray
        return ray

    def _map_ray(self, function: Callable[[dict], dict], points: list[dict], done: Callable[[dict], None]) -> list[dict]:
        ray = self._ray if self._ray is not None else self._connect_ray()
        remote = self._remote.get(function)
        if remote is None:
            remote = self._remote[function] = ray.remote(num_cpus=1)(function)
        pending = [remote.remote(point) for point in points]
        rows = []
        while pending:
            finished, pending = ray.wait(pending, num_returns=1)
            rows.append(ray.get(finished[0]))
            done(rows[-1])
        self.workers = int(ray.cluster_resources().get("CPU", 0))
        return rows

    def close(self) -> None:
        """Stop the worker processes, or disconnect from Ray. Idempotent."""
        pool, self._pool = self._pool, None
        if pool is not None:
            pool.shutdown(wait=True, cancel_futures=True)
        ray, self._ray = self._ray, None
        if ray is not None:
            self._remote.clear()
            ray.shutdown()
