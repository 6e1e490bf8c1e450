"""Execution backends: where the benchmark's episodes and the expert labelling run.

Every backend answers :meth:`Backend.map_unordered`: ``fn`` applied to each job, the
pairs ``(index, result)`` yielded as the jobs complete, at most ``window`` jobs in
flight, the jobs pulled lazily from any iterable (so a caller can stop early; the
jobs still in flight are then cancelled). A job whose worker is lost is run again,
and its index is yielded once, so a caller that keys results by index never loses
nor counts an episode twice.

- :class:`LocalBackend` ``(workers)``: this process for 1 worker, else a pool of
  spawned processes on this machine (a lost process: the pool is rebuilt and the
  unfinished jobs resubmitted).
- :class:`RayBackend` ``(address)``: one Ray task per job on a local Ray instance
  (``address=None``) or a cluster (``"auto"``, ``"ray://host:10001"``, ...); a lost
  worker is retried by Ray (``max_retries``). Ray is the optional extra
  ``jaco-env[cluster]``.

The functions and jobs must be picklable (module-level functions, dataclasses);
each worker process keeps what it builds (envs, NMPCs) between jobs, and the NMPC's
compiled code comes from the disk cache (``$JACO_ENV_CACHE`` or ``~/.cache/jaco_env``,
safe under concurrent builds), so it is compiled once per machine.
"""

from __future__ import annotations

import multiprocessing as mp
import os
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from typing import Any

#: Names of ``--backend``.
BACKENDS = ("local", "ray")
#: How to get the Ray backend.
CLUSTER_HINT = "pip install 'jaco-env[cluster]' (or: pip install 'ray>=2.9')"
#: Object store of a Ray instance this module starts (MiB): results are small.
RAY_OBJECT_STORE_MB = 128


class BackendUnavailable(ImportError):
    """The backend's optional dependency is missing; the message says how to install it."""


class Backend:
    """Runs picklable jobs; subclasses say how to submit, wait and cancel."""

    #: Jobs that can run at once (processes, Ray CPUs).
    workers: int = 1
    #: Exceptions of a job's handle that mean its worker was lost (the job is rerun).
    lost: tuple[type[BaseException], ...] = ()
    #: Times a job is rerun after its worker was lost, before the error is raised.
    max_retries: int = 0

    @property
    def in_process(self) -> bool:
        """Whether the jobs run in this process (callers may then use live objects)."""
        return False

    def map_unordered(
        self, fn: Callable[[Any], Any], jobs: Iterable, window: int | None = None
    ) -> Iterator[tuple[int, Any]]:
        """Yield ``(i, fn(job_i))`` for every job, in order of completion.

        Args:
            fn: picklable function of one job.
            jobs: the jobs, pulled lazily (a generator may decide on the fly how many).
            window: most jobs in flight (default ``2 * workers``).

        Raises:
            Whatever ``fn`` raised, and the backend's error once a job's worker was
            lost more than ``max_retries`` times.
        """
        window = max(1, window or 2 * self.workers)
        source = enumerate(jobs)
        task = self._prepare(fn)
        pending: dict[Any, tuple[int, Any, int]] = {}  # handle -> (index, job, reruns)
        exhausted = False
        try:
            while True:
                while not exhausted and len(pending) < window:
                    item = next(source, None)
                    if item is None:
                        exhausted = True
                    else:
                        pending[self._submit(task, item[1])] = (*item, 0)
                if not pending:
                    return
                for handle in self._wait(list(pending)):
                    index, job, reruns = pending.pop(handle)
                    try:
                        result = self._result(handle)
                    except self.lost:
                        if reruns >= self.max_retries:
                            raise
                        task = self._recover(fn, task, handle)
                        pending[self._submit(task, job)] = (index, job, reruns + 1)
                        continue
                    yield index, result
        finally:
            if pending:
                self._cancel(list(pending))

    def close(self) -> None:
        """Release the workers (the backend can be used again; it starts new ones)."""

    def __enter__(self) -> Backend:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- what a backend implements ---------------------------------------------------
    def _prepare(self, fn: Callable) -> Any:
        """What ``_submit`` sends for ``fn`` (once per ``map_unordered`` call)."""
        return fn

    def _submit(self, task: Any, job: Any) -> Any:
        raise NotImplementedError

    def _wait(self, handles: list) -> list:
        """Some completed handles among ``handles`` (at least one)."""
        raise NotImplementedError

    def _result(self, handle: Any) -> Any:
        raise NotImplementedError

    def _recover(self, fn: Callable, task: Any, handle: Any) -> Any:
        """Make the backend usable after ``handle``'s worker was lost; the new ``task``."""
        return task

    def _cancel(self, handles: list) -> None:
        """Stop the jobs of ``handles`` (best effort; their results are dropped)."""


class _Done:
    """The handle of a job run in this process."""

    def __init__(self, value: Any):
        self.value = value


class LocalBackend(Backend):
    """This machine: this process (``workers=1``) or a pool of spawned processes.

    The processes are spawned, not forked: a fork after this process loaded a torch
    checkpoint can hang. The pool lives until :meth:`close`, so the workers keep what
    they built between calls (a DAgger iteration reuses the previous one's NMPCs).

    Args:
        workers: processes (0: one per CPU core; 1: run in this process).
        max_retries: reruns of a job whose process died.
    """

    lost = (BrokenProcessPool,)

    def __init__(self, workers: int = 0, max_retries: int = 2):
        self.workers = int(workers) or os.cpu_count() or 1
        self.max_retries = int(max_retries)
        self._pool: ProcessPoolExecutor | None = None

    def __repr__(self) -> str:
        return f"LocalBackend(workers={self.workers})"

    @property
    def in_process(self) -> bool:
        return self.workers <= 1

    def _executor(self) -> ProcessPoolExecutor:
        if self._pool is None:
            self._pool = ProcessPoolExecutor(self.workers, mp_context=mp.get_context("spawn"))
        return self._pool

    def map_unordered(self, fn, jobs, window=None):
        if self.in_process:
            return ((i, fn(job)) for i, job in enumerate(jobs))
        return super().map_unordered(fn, jobs, window)

    def _submit(self, task, job):
        pool = self._executor()
        try:
            future = pool.submit(task, job)
        except BrokenProcessPool:  # a process died since the last wait: a new pool
            pool.shutdown(wait=False, cancel_futures=True)
            self._pool = None
            pool = self._executor()
            future = pool.submit(task, job)
        future.pool = pool  # which pool to rebuild if this job's process dies
        return future

    def _wait(self, handles):
        return list(wait(handles, return_when=FIRST_COMPLETED).done)

    def _result(self, handle):
        return handle.result()

    def _recover(self, fn, task, handle):
        if self._pool is not None and handle.pool is self._pool:
            self._pool.shutdown(wait=False, cancel_futures=True)
            self._pool = None
        return task

    def _cancel(self, handles):
        for h in handles:
            h.cancel()

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None


def import_ray():
    """The ``ray`` module, or :class:`BackendUnavailable` saying how to install it."""
    try:
        import ray
    except ImportError as exc:
        raise BackendUnavailable(
            f"--backend ray needs Ray, which is not installed ({exc}); install it with "
            f"{CLUSTER_HINT}"
        ) from exc
    return ray


def _call(blob: bytes, job: Any) -> Any:
    """The Ray task: ``fn(job)``, ``fn`` unpickled from ``blob`` (Ray resolves it from
    the object store). Unpickled from bytes, not stored as an object, so that its
    arrays are writable: Ray's zero-copy arrays are read-only, and a policy that
    computes into its own buffers (``MLPPolicy``) would fail on them."""
    from ray import cloudpickle

    return cloudpickle.loads(blob)(job)


class RayBackend(Backend):
    """One Ray task per job, streamed back with ``ray.wait`` as the tasks complete.

    Connects to the Ray instance this process already initialised, else to
    ``address``, else starts a local instance of ``workers`` CPUs (no dashboard, a
    :data:`RAY_OBJECT_STORE_MB` object store) and shuts it down on :meth:`close`.
    ``fn`` is pickled and put in the object store once per :meth:`map_unordered`
    call; the results come back as Ray objects (their arrays read-only).

    Args:
        address: Ray cluster address (``"auto"``: the cluster ``ray start`` started on
            this machine; ``"ray://head:10001"``: Ray Client); None: local instance.
        workers: CPUs of a local instance (0: every core); ignored on a cluster,
            whose CPUs are counted instead.
        max_retries: Ray reruns of a task whose worker or node died.
        runtime_env: Ray runtime environment (e.g. ``{"working_dir": "."}`` for a
            cluster whose nodes do not have the package installed).

    Raises:
        BackendUnavailable: Ray is not installed.
    """

    def __init__(
        self,
        address: str | None = None,
        workers: int = 0,
        max_retries: int = 3,
        runtime_env: dict | None = None,
    ):
        self._ray = import_ray()
        self.address = address
        self.max_retries = int(max_retries)
        self._local_cpus = int(workers) or os.cpu_count() or 1
        self._runtime_env = runtime_env
        self._owns = False
        self._remote = None
        self.workers = self._local_cpus if address is None else 1

    def __repr__(self) -> str:
        if self.address is not None and self._remote is None:
            return f"RayBackend(address={self.address!r})"  # CPUs known once connected
        return f"RayBackend(address={self.address!r}, workers={self.workers})"

    def _connect(self) -> None:
        ray = self._ray
        if not ray.is_initialized():
            common = {"logging_level": "WARNING", "log_to_driver": False}
            if self._runtime_env is not None:
                common["runtime_env"] = self._runtime_env
            if self.address is None:
                ray.init(
                    num_cpus=self._local_cpus,
                    include_dashboard=False,
                    object_store_memory=RAY_OBJECT_STORE_MB * 1024**2,
                    **common,
                )
            else:
                ray.init(address=self.address, **common)
            self._owns = True
        self.workers = max(1, int(ray.cluster_resources().get("CPU", 1)))
        self._remote = ray.remote(max_retries=self.max_retries)(_call)

    def _prepare(self, fn):
        if self._remote is None:
            self._connect()
        return self._ray.put(self._ray.cloudpickle.dumps(fn))

    def map_unordered(self, fn, jobs, window=None):
        if self._remote is None:
            self._connect()  # before the window is sized by the cluster's CPUs
        return super().map_unordered(fn, jobs, window)

    def _submit(self, task, job):
        return self._remote.remote(task, job)

    def _wait(self, handles):
        return self._ray.wait(handles, num_returns=1)[0]

    def _result(self, handle):
        return self._ray.get(handle)

    def _cancel(self, handles):
        for h in handles:
            self._ray.cancel(h, force=False)

    def close(self) -> None:
        if self._owns and self._ray.is_initialized():
            self._ray.shutdown()
        self._owns, self._remote = False, None


def make_backend(name: str, workers: int = 0, address: str | None = None) -> Backend:
    """The backend of ``--backend name`` (``local``: ``workers`` processes; ``ray``: Ray
    at ``address``, a local instance of ``workers`` CPUs when None).

    Raises:
        ValueError: an unknown name.
        BackendUnavailable: ``ray`` without Ray installed.
    """
    if name == "local":
        if address is not None:
            raise ValueError("--address is for --backend ray")
        return LocalBackend(workers)
    if name == "ray":
        return RayBackend(address, workers)
    raise ValueError(f"unknown backend {name!r}; choose from {', '.join(BACKENDS)}")


def cli_backend(name: str, workers: int = 0, address: str | None = None) -> Backend:
    """:func:`make_backend` for a command line: a missing Ray or a bad name exits with
    the message (how to install Ray)."""
    try:
        return make_backend(name, workers, address)
    except (BackendUnavailable, ValueError) as exc:
        raise SystemExit(str(exc)) from None


__all__ = [
    "BACKENDS",
    "CLUSTER_HINT",
    "Backend",
    "BackendUnavailable",
    "LocalBackend",
    "RayBackend",
    "cli_backend",
    "import_ray",
    "make_backend",
]
