"""Checkpoints run no code and verify their bytes: SB3 archives load without unpickling
(``policies.learning.sb3_safe``), a damaged file is refused with its name."""

from __future__ import annotations

import base64
import contextlib
import json
import pickle
import shutil
import zipfile

import gymnasium as gym
import numpy as np
import pytest

import jaco_env  # noqa: F401
from policies.learning.learned import load_policy, shipped_checkpoint


class _Payload:
    """Unpickling it creates the file ``marker``: the proof that code ran."""

    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return (open, (self.marker, "w"))


def _rewrite_data(src, dst, edit):
    """Copy the SB3 archive ``src`` to ``dst`` with its ``data`` JSON passed through
    ``edit``."""
    with zipfile.ZipFile(src) as a, zipfile.ZipFile(dst, "w") as b:
        for item in a.infolist():
            blob = a.read(item.filename)
            if item.filename == "data":
                data = json.loads(blob)
                edit(data)
                blob = json.dumps(data).encode()
            b.writestr(item, blob)
    shutil.copy(src.with_suffix(".json"), dst.with_suffix(".json"))


def _poison(data, key, marker, keep_readable=True):
    payload = base64.b64encode(pickle.dumps(_Payload(marker))).decode()
    entry = data[key] if keep_readable else {":type:": data[key][":type:"]}
    data[key] = {**entry, ":serialized:": payload}


@pytest.mark.parametrize("key", ["observation_space", "policy_class", "lr_schedule"])
def test_a_crafted_sb3_zip_runs_no_code_unless_trusted(tmp_path, key):
    marker = tmp_path / "pwned"
    crafted = tmp_path / "model.zip"
    _rewrite_data(shipped_checkpoint("ppo_reach_position"), crafted,
                  lambda d: _poison(d, key, marker))  # fmt: skip
    policy = load_policy(crafted)  # the readable fields suffice: it loads ...
    assert not marker.exists()  # ... and the payload never ran
    obs = gym.make("JacoReachPosition-v0").reset(seed=1)[0]
    assert policy.predict(obs)[0].shape == (7,)
    with contextlib.suppress(ValueError):  # SB3's own load runs it (the test can fail)
        load_policy(crafted, trusted=True)
    assert marker.exists()


def test_a_zip_that_only_a_pickle_describes_is_refused_naming_the_field(tmp_path):
    marker = tmp_path / "pwned"
    crafted = tmp_path / "model.zip"
    _rewrite_data(
        shipped_checkpoint("ppo_reach_position"),
        crafted,
        lambda d: _poison(d, "policy_class", marker, keep_readable=False),
    )
    with pytest.raises(ValueError, match=r"model\.zip.*policy_class.*trusted=True"):
        load_policy(crafted)
    assert not marker.exists()


@pytest.mark.parametrize(
    "name,env_id,kwargs",
    [
        ("sac_her_reach_position", "JacoReachPosition-v0", {}),
        ("ppo_reach_position", "JacoReachPosition-v0", {}),
        ("residual_laggy_noisy", "JacoSharedAutonomy-v0", {"user": "laggy+noisy"}),
    ],
)
def test_shipped_zips_load_safely_and_act_bitwise_like_sb3s_load(name, env_id, kwargs):
    safe, trusted = load_policy(name), load_policy(name, trusted=True)
    env = gym.make(env_id, **kwargs)
    obs, _ = env.reset(seed=3)
    for i in range(25):
        start = np.array([i == 0])
        a, _ = safe.predict(obs, episode_start=start)
        b, _ = trusted.predict(obs, episode_start=start)
        np.testing.assert_array_equal(a, b)
        obs, *_ = env.step(a)


def _damage(path, entry=None):
    """Overwrite 64 bytes in the middle of the stored bytes of ``entry`` (the largest
    entry by default)."""
    with zipfile.ZipFile(path) as archive:
        infos = archive.infolist()
        info = (
            max(infos, key=lambda i: i.compress_size) if entry is None else archive.getinfo(entry)
        )
    raw = bytearray(path.read_bytes())
    header = 30 + int.from_bytes(raw[info.header_offset + 26 : info.header_offset + 28], "little")
    header += int.from_bytes(raw[info.header_offset + 28 : info.header_offset + 30], "little")
    start = info.header_offset + header + info.compress_size // 2
    raw[start : start + 64] = bytes((b + 1) % 256 for b in raw[start : start + 64])
    path.write_bytes(bytes(raw))
    return info.filename


@pytest.mark.parametrize("name", ["dagger_reach", "ppo_reach_position"])
def test_a_checkpoint_with_64_damaged_bytes_is_refused_naming_the_file(tmp_path, name):
    src = shipped_checkpoint(name)
    path = tmp_path / src.name
    shutil.copy(src, path)
    shutil.copy(src.with_suffix(".json"), path.with_suffix(".json"))
    entry = _damage(path)
    with pytest.raises(ValueError, match=rf"{path.name}.*{entry.split('/')[-1]}.*CRC"):
        load_policy(path)


def test_the_reaching_cli_runs_no_code_from_a_policy_file_unless_told_to_trust_it(tmp_path):
    from benchmarks.reaching import parse_args, policy_specs

    marker = tmp_path / "pwned"
    crafted = tmp_path / "model.zip"
    _rewrite_data(shipped_checkpoint("ppo_reach_position"), crafted,
                  lambda d: _poison(d, "observation_space", marker))  # fmt: skip
    specs = policy_specs(parse_args(["--policy", str(crafted)]))
    assert f"learned:{tmp_path.name}" in specs and not marker.exists()
    with contextlib.suppress(ValueError):
        policy_specs(parse_args(["--policy", str(crafted), "--trust-checkpoint"]))
    assert marker.exists()
