"""RLlib's sampled env steps per second with env runners on one node against two nodes.

Run: ``python benchmarks/bench_rllib_nodes.py [--env Drubble-v0]
[--num-envs-per-env-runner 1] [--rounds 5] [--batch 4000]``. Starts a local Ray
cluster of two nodes on this machine (``train.rllib.local_cluster``; the driver
joins the head, node 1) and builds, side by side in this one process, one PPO
algorithm per placement of its env runners:

- no env runner (the driver samples), the reference of the ratios;
- 1 runner on node 1, and 1 runner on node 2;
- 2 runners on node 1, and 2 runners spread over the two nodes (one each).

Custom resources put the runners there (``--custom-resources-per-env-runner``
of the trainer): node 1 offers ``node1`` and node 2 ``node2``, and each offers
one ``spread``. :func:`train.rllib.backend.measure_sampling` then times one
synchronous sample of ``--batch`` env steps per algorithm, round after round with
the placements alternating, and keeps each one's best round. The table has the
nodes every runner reported it ran on, and the load average before and after.

The two "nodes" share this machine's cores: they measure what a second raylet and
object store cost, not what a second machine adds.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from train.profiles.registry import check_env_id  # noqa: E402
from train.rllib import backend as rb  # noqa: E402
from train.rllib.local_cluster import local_cluster  # noqa: E402

#: (label, env runners, resources each runner requests)
PLACEMENTS = [
    ("driver only (node 1)", 0, None),
    ("1 runner on node 1", 1, {"node1": 1}),
    ("1 runner on node 2", 1, {"node2": 1}),
    ("2 runners on node 1", 2, {"node1": 1}),
    ("2 runners, one per node", 2, {"spread": 1}),
]
#: the nodes: enough logical CPUs and resources for every placement's runners at once
HEAD = {"num_cpus": 4, "resources": {"node1": 3, "spread": 1}}
WORKER = {"num_cpus": 2, "resources": {"node2": 1, "spread": 1}}


def measure(env_id: str, num_envs: int, batch: int, rounds: int) -> list[dict]:
    """Each placement's best rate, ratio to the driver alone and runner nodes."""
    rb.warm_numba_cache(env_id)
    with local_cluster(HEAD, [WORKER]) as cluster:
        (worker,) = cluster.worker_nodes
        names = {cluster.head_node.node_id: "node 1", worker.node_id: "node 2"}
        rb.init_ray(cluster.address)
        try:
            import ray

            driver_node = names[ray.get_runtime_context().get_node_id()]
            if driver_node != "node 1":
                raise RuntimeError(f"the driver joined {driver_node}, not the head")
            rows = rb.measure_sampling(env_id, [count for _, count, _ in PLACEMENTS], num_envs,
                                       batch=batch, rounds=rounds,
                                       custom_resources=[r for _, _, r in PLACEMENTS])
        finally:
            ray.shutdown()
    for (label, _, _), row in zip(PLACEMENTS, rows):
        row["label"] = label
        row["nodes"] = sorted(names[node_id] for node_id in row["node_ids"])
    return rows


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--env", default="Drubble-v0")
    p.add_argument("--num-envs-per-env-runner", type=int, default=1)
    p.add_argument("--batch", type=int, default=4000, help="env steps per sample")
    p.add_argument("--rounds", type=int, default=5, help="timed rounds (best kept)")
    args = p.parse_args(argv)
    for flag in ("num_envs_per_env_runner", "batch", "rounds"):
        if getattr(args, flag) < 1:
            p.error(f"--{flag.replace('_', '-')} must be >= 1")
    env_id = check_env_id(args.env)
    load_before = os.getloadavg()
    rows = measure(env_id, args.num_envs_per_env_runner, args.batch, args.rounds)
    load_after = os.getloadavg()
    print(f"{env_id}, {args.num_envs_per_env_runner} env(s) per runner, {args.batch} env "
          f"steps per sample, best of {args.rounds} rounds; load average (1, 5, 15 min) "
          f"before {', '.join(f'{x:.2f}' for x in load_before)}, "
          f"after {', '.join(f'{x:.2f}' for x in load_after)} on {os.cpu_count()} cores")
    print("| placement | runners' nodes | sampled env steps/s | ratio to the driver alone |")
    print("|---|---|---|---|")
    for row in rows:
        nodes = ", ".join(row["nodes"]) or "-"
        print(f"| {row['label']} | {nodes} | {row['env_steps_per_s']:,.0f} | "
              f"{row['ratio']:.2f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
