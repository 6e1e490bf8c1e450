"""Every shipped checkpoint's sidecar says where it came from: its training seed, its
budget and what that costs one core (at most an hour, issue 22), the seeds it was
validated and reported on, and how the shipped weights were chosen."""

from __future__ import annotations

import json

import pytest

from policies.learning.learned import CHECKPOINT_DIR, OTHER_CHECKPOINTS, SHIPPED_CHECKPOINTS

ALL = {**SHIPPED_CHECKPOINTS, **OTHER_CHECKPOINTS}
KEYS = {
    "training_seed",
    "training_resets",
    "budget",
    "train_wall_s",
    "one_core_minutes",
    "one_core_minutes_note",
    "validation_seeds",
    "selection",
    "report_seeds",
}


@pytest.mark.parametrize("name", sorted(ALL))
def test_sidecar_names_seeds_budget_and_ranges(name):
    sidecar = json.loads((CHECKPOINT_DIR / ALL[name]).with_suffix(".json").read_text())
    prov = sidecar["provenance"]
    assert set(prov) >= KEYS, KEYS - set(prov)
    assert 0 < prov["one_core_minutes"] <= 60
    for key in ("validation_seeds", "report_seeds"):
        lo, hi = prov[key]
        assert isinstance(lo, int) and lo <= hi
    if prov["selection"].startswith("the best"):  # chosen on the validation seeds:
        v, r = prov["validation_seeds"], prov["report_seeds"]  # report on others
        assert v[1] < r[0] or r[1] < v[0]
