"""Where the batches run: Dask's local schedulers or a Dask distributed cluster.

`--scheduler`:
- `synchronous`, `threads`, `processes`: `dask.compute` over one delayed task per batch with
  that local scheduler (`processes`: one process per core);
- `local` (default): a `distributed.LocalCluster` of one single-threaded worker process per core;
- `tcp://HOST:PORT`: a running `dask scheduler` and its workers (which must be able to import
  arcgen, the same version).
One `Executor` is opened per command, so `arcgen tune` evaluates every candidate on the same
cluster. Progress is one bar over batches on stderr.
"""

from __future__ import annotations

import logging
import os
import re
import sys
import warnings
from collections.abc import Callable, Sequence
from typing import Any

import dask
from dask.callbacks import Callback
from tqdm import tqdm

LOCAL_SCHEDULERS = ("synchronous", "threads", "processes")
SCHEDULERS = (*LOCAL_SCHEDULERS, "local")
_ADDRESS = re.compile(r"^tcp://[A-Za-z0-9.\-\[\]:]+:\d{1,5}$")


class SchedulerError(ValueError):
    """A scheduler that cannot be used; one line."""


class BatchError(RuntimeError):
    """A batch that failed where it ran; one line naming the error."""


def check_scheduler(text: str) -> str:
    """The scheduler text if it names one (module docstring), else `SchedulerError`."""
    if text in SCHEDULERS or _ADDRESS.match(text):
        return text
    raise SchedulerError(f"--scheduler {text!r}: use one of {', '.join(SCHEDULERS)} or tcp://HOST:PORT")


class _BatchBar(Callback):
    """Advances the bar when one of `keys` finishes (dask's local schedulers)."""

    def __init__(self, keys: set, bar: tqdm) -> None:
        super().__init__()
        self.keys = keys
        self.bar = bar

    def _posttask(self, key, result, dsk, state, worker_id) -> None:  # noqa: ANN001 (dask's signature)
        if key in self.keys:
            self.bar.update(1)


class Executor:
    """Runs a function over tasks on the chosen scheduler; a context manager (the cluster's life).

    `scheduler` is a text of `check_scheduler` or a `distributed.Client` that the caller owns.
    """

    def __init__(self, scheduler: Any = "local", progress: bool = True, workers: int | None = None) -> None:
        self.scheduler = scheduler
        self.progress = progress
        self.n_workers = workers or os.cpu_count() or 1
        self.client: Any = None
        self._owned: list[Any] = []

    def __enter__(self) -> Executor:
        from distributed import Client

        if isinstance(self.scheduler, Client):
            self.client = self.scheduler
        elif self.scheduler == "local":
            from distributed import LocalCluster

            with warnings.catch_warnings():  # "port 8787 in use": its health routes move to a free port
                warnings.simplefilter("ignore", UserWarning)
                cluster = LocalCluster(n_workers=self.n_workers, threads_per_worker=1, processes=True,
                                       dashboard_address=None, silence_logs=logging.CRITICAL)
            self._owned.append(cluster)
            self.client = Client(cluster)
            self._owned.insert(0, self.client)
        elif isinstance(self.scheduler, str) and self.scheduler.startswith("tcp://"):
            try:
                self.client = Client(self.scheduler, timeout=dask.config.get("distributed.comm.timeouts.connect"))
            except (OSError, TimeoutError) as exc:
                first = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
                raise SchedulerError(f"cannot reach the Dask scheduler at {self.scheduler}: {first}") from None
            self._owned.append(self.client)
        if self.client is not None:
            self.n_workers = max(1, len(self.client.scheduler_info(n_workers=-1)["workers"]))
        elif self.scheduler == "synchronous":
            self.n_workers = 1
        return self

    def __exit__(self, *exc: object) -> None:
        # A worker's last heartbeat may race the shutdown and log a closed stream: not news.
        quiet = logging.getLogger("distributed")
        level = quiet.level
        quiet.setLevel(logging.CRITICAL)
        try:
            for thing in self._owned:
                thing.close()
        finally:
            quiet.setLevel(level)
            self._owned.clear()

    def describe(self) -> str:
        if self.client is None:
            return f"dask {self.scheduler} scheduler, {self.n_workers} worker(s)"
        kind = "distributed.LocalCluster" if self.scheduler == "local" else f"Dask cluster {self.client.scheduler.address}"
        return f"{kind}, {self.n_workers} worker(s)"

    def map(self, fn: Callable[[Any], Any], tasks: Sequence[Any], desc: str) -> list[Any]:
        """fn(task) for every task, results in the order of `tasks`; `BatchError` if one fails."""
        try:
            return self._map(fn, tasks, desc)
        except (BatchError, KeyboardInterrupt):
            raise
        except Exception as exc:  # noqa: BLE001 (whatever a worker raised, as one line)
            first = (str(exc).strip().splitlines() or [""])[0]
            raise BatchError(f"a batch failed: {type(exc).__name__}: {first}") from None

    def _map(self, fn: Callable[[Any], Any], tasks: Sequence[Any], desc: str) -> list[Any]:
        with tqdm(total=len(tasks), desc=desc, unit="batch", file=sys.stderr, disable=not self.progress,
                  dynamic_ncols=True, leave=False) as bar:
            if self.client is not None:
                from distributed import as_completed

                futures = [self.client.submit(fn, task, pure=False) for task in tasks]
                for _ in as_completed(futures):
                    bar.update(1)
                return self.client.gather(futures)
            delayed = [dask.delayed(fn, pure=False)(task) for task in tasks]
            with _BatchBar({d.key for d in delayed}, bar):
                return list(dask.compute(*delayed, scheduler=self.scheduler, num_workers=self.n_workers))
