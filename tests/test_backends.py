"""Execution backends: every backend gives the local run's results (the benchmark's
episodes.csv outside the timing columns, the expert datasets array for array), a lost
worker's job is rerun and counted once, and --backend ray without Ray says how to
install it."""

from __future__ import annotations

import csv
import os
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

from benchmarks import _backends, reaching
from benchmarks._backends import LocalBackend, RayBackend
from benchmarks.compare_runs import differences, episode_rows
from benchmarks.train_dagger import stateless_nmpc
from policies.learning.dagger import DAggerConfig, TrainConfig, dagger
from policies.learning.dataset import Recipe, collect, reveal_true_goal

ray = pytest.importorskip("ray")

QUICK = ["--episodes", "1", "--users", "goal_directed", "noisy", "--no-learned"]
QUICK += ["--policies", "autonomous", "hindsight", "--max-steps", "120", "--no-plots"]


@pytest.fixture(scope="module")
def ray_instance():
    """A local Ray instance of 2 CPUs for this module; RayBackend() connects to it."""
    ray.init(
        num_cpus=2,
        include_dashboard=False,
        object_store_memory=100 * 1024**2,
        logging_level="WARNING",
        log_to_driver=False,
    )
    yield
    ray.shutdown()


def test_benchmark_is_the_same_on_every_backend(tmp_path, ray_instance):
    runs = {
        "local1": ["--workers", "1"],
        "local2": ["--workers", "2"],
        "ray": ["--backend", "ray"],
    }
    docs = {
        n: reaching.main([*QUICK, *extra, "--out", str(tmp_path / n)]) for n, extra in runs.items()
    }
    rows = {n: episode_rows(tmp_path / n / "episodes.csv") for n in runs}
    assert len(rows["local1"]) == 4
    assert rows["local2"] == rows["local1"] and rows["ray"] == rows["local1"]
    assert differences(rows["ray"], rows["local1"]) == []
    changed = {k: {**v, "success": "x"} for k, v in rows["ray"].items()}
    assert [cols for _, cols in differences(changed, rows["local1"])] == [["success"]] * 4
    assert docs["ray"]["meta"]["backend"] == "ray" and docs["ray"]["meta"]["workers"] == 2
    # The rows are in the deterministic order (policy, user, seed), whatever completed first.
    with open(tmp_path / "ray" / "episodes.csv", encoding="utf-8") as f:
        order = [(r["policy"], r["user"]) for r in csv.DictReader(f)]
    assert order == [
        (p, u) for p in ("autonomous", "hindsight") for u in ("goal_directed", "noisy")
    ]
    assert ray.is_initialized()  # the backend left the test's instance running


def _assert_same(a, b):
    assert a.obs.keys() == b.obs.keys()
    for k in a.obs:
        np.testing.assert_array_equal(a.obs[k], b.obs[k])
    for name in ("actions", "episode_index", "step_index", "expert_acted"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))


def test_expert_labels_are_the_same_on_every_backend(ray_instance):
    # The shared-autonomy env with the privileged NMPC expert, DART noise: the dataset
    # of the serial loop, on 2 processes and on Ray.
    env = gym.make("JacoSharedAutonomy-v0", user="noisy", max_episode_steps=150)
    expert = Recipe(stateless_nmpc, ("autonomous_fast", 1, True))
    kwargs = {"seed": 5, "progress": False, "action_noise": 0.05, "expert_obs_fn": reveal_true_goal}
    serial = collect(env, expert, 500, **kwargs)
    assert len(serial) == 500 and serial.meta["episodes"] == int(serial.episode_index[-1]) + 1
    assert serial.episode_index[-1] >= 3  # several episodes, the last one cut
    for backend in (LocalBackend(2), RayBackend()):
        with backend:
            _assert_same(serial, collect(env, expert, 500, backend=backend, **kwargs))


def test_dagger_mixture_is_the_same_on_ray(ray_instance):
    # A DAgger iteration: the learner acts at random steps (beta), so the learner and
    # the draws travel with the episodes; Ray gives the serial learner and data.
    reach = gym.make("JacoReach-v0", max_episode_steps=100)
    expert = Recipe(stateless_nmpc, ("autonomous_fast", 1, True))
    schedule = {"initial_steps": 250, "iterations": 1, "steps_per_iteration": 250}
    config = DAggerConfig(**schedule, initial_epochs=2, epochs_per_iteration=1)
    serial = dagger(reach, expert, config, TrainConfig(), progress=False)
    with RayBackend() as backend:
        remote = dagger(reach, expert, config, TrainConfig(), progress=False, backend=backend)
    _assert_same(serial[1], remote[1])
    assert not serial[1].expert_acted.all()  # the learner did act
    obs, _ = reach.reset(seed=1)
    np.testing.assert_array_equal(serial[0].predict(obs)[0], remote[0].predict(obs)[0])


def test_a_parallel_collection_needs_a_picklable_expert():
    reach = gym.make("JacoReach-v0")
    with pytest.raises(TypeError, match="Recipe"):
        collect(reach, _Unpicklable(), 10, backend=LocalBackend(2), progress=False)


class _Unpicklable:
    def __reduce__(self):
        raise TypeError("not me")

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        return np.zeros(7, dtype=np.float32), state


# -- lost workers, lazy jobs ----------------------------------------------------------
def crash_once(job: tuple[str, int]) -> int:
    """``10 i``; the first attempt of job 1 kills its worker process."""
    marker, i = job
    if i == 1 and not os.path.exists(marker):
        Path(marker).touch()
        os._exit(1)
    return 10 * i


@pytest.mark.parametrize("kind", ["local", "ray"])
def test_a_lost_worker_is_retried_and_counted_once(tmp_path, kind, request):
    if kind == "ray":
        request.getfixturevalue("ray_instance")
        # The Ray workers cannot import this test module: send the function by value.
        ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])
    backend = LocalBackend(2) if kind == "local" else RayBackend(max_retries=2)
    jobs = [(str(tmp_path / "crashed"), i) for i in range(6)]
    try:
        with backend:
            out = list(backend.map_unordered(crash_once, jobs))
    finally:
        if kind == "ray":
            ray.cloudpickle.unregister_pickle_by_value(sys.modules[__name__])
    assert (tmp_path / "crashed").exists()  # job 1's first worker did die
    assert sorted(i for i, _ in out) == list(range(6))  # no job lost, none twice
    assert dict(out) == {i: 10 * i for i in range(6)}


def test_jobs_are_pulled_lazily_and_the_rest_cancelled():
    pulled = []

    def jobs():
        for i in range(1000):
            pulled.append(i)
            yield i

    backend = LocalBackend(1)
    assert backend.in_process and not LocalBackend(2).in_process
    for i, _ in backend.map_unordered(abs, jobs()):
        if i == 4:
            break
    assert pulled == [0, 1, 2, 3, 4]
    with LocalBackend(2) as pool:
        it = pool.map_unordered(abs, jobs(), window=3)
        first = next(it)
        it.close()  # the jobs in flight are cancelled, no more are pulled
    assert first[1] == first[0] and len(pulled) < 5 + 10


# -- without Ray ------------------------------------------------------------------------
def test_backend_ray_without_ray_says_how_to_install_it(monkeypatch, tmp_path):
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray -> ImportError
    with pytest.raises(_backends.BackendUnavailable, match=r"jaco-env\[cluster\]"):
        RayBackend()
    monkeypatch.chdir(tmp_path)
    from benchmarks import train_dagger

    for main, argv in ((reaching.main, ["--out", "res"]), (train_dagger.main, [])):
        with pytest.raises(SystemExit, match=r"pip install 'jaco-env\[cluster\]'"):
            main(["--backend", "ray", *argv])
    assert list(tmp_path.iterdir()) == []  # both stopped before any work
    with pytest.raises(SystemExit):
        reaching.parse_args(["--backend", "dask"])  # argparse lists the choices
    with pytest.raises(SystemExit, match="--address is for --backend ray"):
        reaching.main(["--address", "auto", "--out", "res"])
