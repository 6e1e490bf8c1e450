"""Per-step cost of a learned policy against the NMPC expert, on the same episodes.

Method: ``policies.learning.evaluation.evaluate`` (closed loop in ``JacoReach-v0``, episode ``i``
reset with seed ``--seed + i``, the wall time of every ``predict`` call) for the learned
policy (``policies.learning.learned.load_policy``; the shipped ``dagger_reach`` by default) and
for the warm-started NMPC with each QP back end (``riccati``, the default, and
``condensed``), as ``benchmarks.train_dagger`` evaluates its result. Pin it to one core
(``taskset -c 1``); compare figures of one run only.

    python -m benchmarks.policy_speed [--policy dagger_reach] [--episodes 50] [--out F]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import gymnasium as gym

import jaco_env  # noqa: F401 - registers the environments
from benchmarks._machine import machine_info, machine_line
from policies.learning.evaluation import evaluate
from policies.learning.learned import load_policy
from policies.nmpc_expert import NMPCConfig, NMPCExpert


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--policy", default="dagger_reach", help="learned policy to load")
    parser.add_argument(
        "--trust-checkpoint",
        action="store_true",
        help="load an SB3 --policy with SB3's own (unpickling) load: only for files you trust",
    )
    parser.add_argument("--env-id", default="JacoReach-v0", help="environment id")
    parser.add_argument("--episodes", type=int, default=50, help="episodes per policy")
    parser.add_argument("--seed", type=int, default=100_000, help="first reset seed")
    parser.add_argument("--out", default=None, help="optional JSON output path")
    ns = parser.parse_args(argv)
    env = gym.make(ns.env_id)
    print(f"machine: {machine_line()}")
    candidates = {
        f"learned {ns.policy}": load_policy(ns.policy, trusted=ns.trust_checkpoint),
        "NMPC riccati": NMPCExpert(NMPCConfig(default_mode="autonomous_fast")),
        "NMPC condensed": NMPCExpert(
            NMPCConfig(default_mode="autonomous_fast", qp_solver="condensed")
        ),
    }
    rows = {}
    for name, policy in candidates.items():
        rows[name] = evaluate(env, policy, ns.episodes, seed=ns.seed)
    learned_ms = rows[f"learned {ns.policy}"]["predict_ms"]
    print(f"{ns.env_id}, {ns.episodes} episodes from seed {ns.seed}")
    for name, r in rows.items():
        ratio = r["predict_ms"] / learned_ms
        print(
            f"{name:<28} success {r['success_rate']:.2f}  final error "
            f"{1e3 * r['final_position_error_m']:.1f} mm  predict {r['predict_ms']:.3f} ms "
            f"({ratio:.1f}x the learned policy)"
        )
    result = {"machine": machine_info(), "args": vars(ns), "results": rows}
    if ns.out:
        Path(ns.out).write_text(json.dumps(result, indent=2))
        print(f"wrote {ns.out}")
    return result


if __name__ == "__main__":
    main()
