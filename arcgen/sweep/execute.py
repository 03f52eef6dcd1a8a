"""Where the batches run: Dask's local schedulers or a Dask distributed cluster.

`--scheduler`:
- `synchronous`, `threads`, `processes`: `dask.compute` over one delayed task per batch with
  that local scheduler (`processes`: one process per core);
- `local` (default): a `distributed.LocalCluster` in this process, one worker thread per core (the
  compiled loop runs without the GIL, so the threads run batches in parallel; the controllers are
  built, the plants derived and the loop libraries loaded once for all of them, where worker
  processes would each import, build and load their own);
  its own diagnostics, which no one sees without its dashboard, are turned down for its life
  (`LOCAL_CONFIG`: they cost half a CPU second every ten seconds of a sweep);
- `tcp://HOST:PORT`: a running `dask scheduler` and its workers (which must be able to import
  arcgen, the same version).
One `Executor` is opened per command, so `arcgen tune` evaluates every candidate on the same
cluster. Progress is one bar over batches on stderr.
"""

from __future__ import annotations

import ipaddress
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

from arcgen.hydraulics.model import printable

LOCAL_SCHEDULERS = ("synchronous", "threads", "processes")
SCHEDULERS = (*LOCAL_SCHEDULERS, "local")
# The in-process cluster's diagnostics, while it runs: the worker's statistical profiler (a sample of
# every worker thread's stack each 10 ms), the event loop's health check (each 20 ms), the system
# monitor (each 500 ms) and its GIL poll, and work stealing (one worker: none to steal from).
LOCAL_CONFIG = {
    "distributed.worker.profile.enabled": False,
    "distributed.admin.tick.interval": "1s",
    "distributed.admin.system-monitor.interval": "2s",
    "distributed.admin.system-monitor.gil.enabled": False,
    "distributed.scheduler.work-stealing": False,
}
# tcp://HOST:PORT: HOST a DNS name, an IPv4 address or an IPv6 address in brackets; PORT 1-65535
_ADDRESS = re.compile(r"tcp://(?P<host>\[(?P<ipv6>[0-9A-Fa-f:.]+)\]|[A-Za-z0-9](?:[A-Za-z0-9.\-]{0,252}[A-Za-z0-9])?)"
                      r":(?P<port>[0-9]{1,5})\Z")
_LABEL = re.compile(r"[A-Za-z0-9](?:[A-Za-z0-9\-]{0,61}[A-Za-z0-9])?\Z")


class SchedulerError(ValueError):
    """A scheduler that cannot be used; one line."""


class BatchError(RuntimeError):
    """A batch that failed where it ran; one line naming the error."""


def check_scheduler(text: str) -> str:
    """The scheduler text if it names one (module docstring), else `SchedulerError`."""
    if text in SCHEDULERS:
        return text
    match = _ADDRESS.match(text)
    problem = None
    if match is None:
        problem = "use one of " + ", ".join(SCHEDULERS) + " or tcp://HOST:PORT (an IPv6 HOST in brackets)"
    elif not 1 <= int(match["port"]) <= 65535:
        problem = f"port {int(match['port'])} is not within 1-65535"
    elif match["ipv6"] is not None:
        try:
            ipaddress.IPv6Address(match["ipv6"])
        except ValueError:
            problem = f"[{match['ipv6']}] is not an IPv6 address"
    elif not all(_LABEL.match(label) for label in match["host"].split(".")):
        problem = f"{match['host']} is not a host name or an IPv4 address"
    if problem is None:
        return text
    raise SchedulerError(f"--scheduler '{printable(text, 80)}': {problem}")


def connect_timeout() -> float:
    """Seconds a connection to a Dask scheduler may take, handshake included: Dask's
    `distributed.comm.timeouts.connect` (30 s unless configured)."""
    return float(dask.utils.parse_timedelta(dask.config.get("distributed.comm.timeouts.connect"), default="seconds"))


def _connect(address: str) -> Any:
    """A `distributed.Client` of the scheduler at `address`, or `SchedulerError` in one line within
    `connect_timeout()` seconds, whatever answers there. Dask bounds only the TCP connect: a server
    that accepts and stays silent holds its handshake forever, and one that answers anything but
    Dask's protocol makes it read a garbage frame length ("Unable to allocate 3.07 EiB")."""
    from distributed import Client

    timeout = connect_timeout()

    class BoundedClient(Client):
        def start(self, **kwargs: Any) -> None:
            try:  # the whole start, handshake included, within the timeout (distributed.utils.sync)
                super().start(callback_timeout=timeout, **kwargs)
            except BaseException:
                _quietly(self.close, timeout=1)
                raise

    quiet = logging.getLogger("distributed")
    level = quiet.level
    quiet.setLevel(logging.CRITICAL)  # its errors about the failed handshake: the one line below says it
    try:
        client = BoundedClient(address, timeout=timeout, set_as_default=False)
    except Exception as exc:  # noqa: BLE001 (a hostile server can make Dask raise anything)
        if isinstance(exc, (OSError, TimeoutError)) and not isinstance(exc, MemoryError):
            first = (str(exc).strip().splitlines() or [""])[0] or f"no answer within {timeout:g} s"
        else:
            first = f"it does not answer as a Dask scheduler ({type(exc).__name__})"
        raise SchedulerError(f"cannot reach the Dask scheduler at {address}: {printable(first, 160)}") from None
    finally:
        quiet.setLevel(level)
    return client


def _quietly(fn: Callable[..., Any], **kwargs: Any) -> None:
    try:
        fn(**kwargs)
    except Exception:  # noqa: BLE001, S110 (closing what never opened)
        pass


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
        self._config: Any = None

    def __enter__(self) -> Executor:
        from distributed import Client

        if isinstance(self.scheduler, Client):
            self.client = self.scheduler
        elif self.scheduler == "local":
            from distributed import LocalCluster

            self._config = dask.config.set(LOCAL_CONFIG)  # restored on exit
            try:
                with warnings.catch_warnings():  # "port 8787 in use": its health routes move to a free port
                    warnings.simplefilter("ignore", UserWarning)
                    cluster = LocalCluster(n_workers=1, threads_per_worker=self.n_workers, processes=False,
                                           dashboard_address=None, silence_logs=logging.CRITICAL)
                self._owned.append(cluster)
                self.client = Client(cluster)
                self._owned.insert(0, self.client)
            except BaseException:
                self.__exit__()
                raise
        elif isinstance(self.scheduler, str) and self.scheduler.startswith("tcp://"):
            self.client = _connect(check_scheduler(self.scheduler))
            self._owned.append(self.client)
        if self.client is not None:  # the threads of all workers
            workers = self.client.scheduler_info(n_workers=-1)["workers"].values()
            self.n_workers = max(1, sum(int(w.get("nthreads", 1)) for w in workers))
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
            if self._config is not None:
                self._config.__exit__(None, None, None)
                self._config = None

    def describe(self) -> str:
        if self.client is None:
            return f"dask {self.scheduler} scheduler, {self.n_workers} worker(s)"
        if self.scheduler == "local":
            return f"distributed.LocalCluster in this process, {self.n_workers} worker thread(s)"
        return f"Dask cluster {self.client.scheduler.address}, {self.n_workers} worker(s)"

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
