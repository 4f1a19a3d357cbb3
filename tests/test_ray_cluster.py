"""Two Ray nodes on one machine: ``python -m train --backend rllib --address`` samples on node 2.

A local cluster (``train.rllib.local_cluster``: a head node with one CPU and a
second node with one CPU and the custom resource ``drubble_sampler``) runs the
trainer as a subprocess whose EnvRunner requests that resource
(``--custom-resources-per-env-runner``). Ray's state API (``ray.util.state``,
served by the head's dashboard) then tells on which node every actor ran. The
run is resumed from its checkpoint on the same cluster.

The cluster and both runs are module-scoped (started once for all the checks
here); the tests that use them are marked ``ray_cluster`` (``-m "not
ray_cluster"`` leaves them out). They are skipped only when Ray cannot start the
two nodes.
"""

from __future__ import annotations

import contextlib
import csv
import os
import subprocess
import sys

import pytest

pytest.importorskip("ray.rllib", reason="ray[rllib] is not installed (pip install -e '.[rllib]')")
pytest.importorskip("aiohttp", reason="Ray's state API needs the dashboard of ray[default] "
                                      "(pip install -e '.[rllib]')")

from train import cli  # noqa: E402
from train.rllib import backend as rb  # noqa: E402
from train.rllib.local_cluster import local_cluster  # noqa: E402
from train.runs.layout import REPO_ROOT  # noqa: E402

SAMPLER = "drubble_sampler"
RUNNER_FLAGS = ["--num-env-runners", "1",
                "--custom-resources-per-env-runner", f'{{"{SAMPLER}": 1}}']
TINY = ["train_batch_size=400", "minibatch_size=100", "num_epochs=2", "checkpoint_every=1",
        "module={pi: [16, 16], vf: [16, 16]}", "num_envs_per_env_runner=4"]
#: seconds a driver may take before the test gives up on it (a stuck driver fails, not hangs)
DRIVER_TIMEOUT = 300


@pytest.fixture(scope="module")
def cluster():
    """The two-node cluster; a skip with Ray's reason when the nodes cannot start."""
    with contextlib.ExitStack() as stack:
        try:
            cluster = stack.enter_context(local_cluster(
                head={"num_cpus": 1},
                workers=[{"num_cpus": 1, "resources": {SAMPLER: 1}}]))
        except Exception as exc:  # noqa: BLE001 - any failure to start is the skip's reason
            pytest.skip(f"Ray cannot start two nodes on this machine: "
                        f"{type(exc).__name__}: {exc}")
        yield cluster


def driver(cluster, *args: str) -> subprocess.CompletedProcess:
    """``python -m train --backend rllib --address <cluster> ARGS`` from the repository root."""
    env = dict(os.environ)
    path = env.get("PYTHONPATH")
    env["PYTHONPATH"] = str(REPO_ROOT) if not path else f"{REPO_ROOT}{os.pathsep}{path}"
    cmd = [sys.executable, "-m", "train", "--backend", "rllib", "--address", cluster.address,
           *args]
    done = subprocess.run(cmd, cwd=REPO_ROOT, env=env, capture_output=True, text=True,
                          timeout=DRIVER_TIMEOUT)
    assert done.returncode == 0, f"{' '.join(cmd)}\n{done.stdout}\n{done.stderr[-4000:]}"
    return done


def actors_by_job(cluster) -> dict[str, list]:
    """Every actor the cluster has run (alive or dead), grouped by the job (driver) that made it."""
    from ray.util.state import list_actors

    jobs: dict[str, list] = {}
    for actor in list_actors(address=cluster.address, detail=True, limit=10_000,
                             raise_on_missing_output=True):
        jobs.setdefault(actor.job_id, []).append(actor)
    return jobs


def drivers(cluster) -> list:
    """The driver workers the cluster has seen, in the order they started."""
    from ray.util.state import list_workers

    found = list_workers(address=cluster.address, filters=[("worker_type", "=", "DRIVER")],
                         detail=True, limit=10_000, raise_on_missing_output=True)
    return sorted(found, key=lambda w: w.start_time_ms)


def read_progress(run):
    with open(run / "progress.csv", newline="") as f:
        return list(csv.DictReader(f))


@pytest.fixture(scope="module")
def runs(cluster, tmp_path_factory):
    """Two iterations of 400 env steps on the cluster, then resumed there to 1,200."""
    out = tmp_path_factory.mktemp("ray_cluster") / "run"
    first = driver(cluster, "--env", "Drubble-v0", "--out", str(out), "--timesteps", "800",
                   "--final-eval-seeds", "1", *RUNNER_FLAGS, "--hyperparams", *TINY)
    after_first = {job: list(actors) for job, actors in actors_by_job(cluster).items()}
    first_progress = read_progress(out)
    resumed = driver(cluster, "--resume", str(out), "--timesteps", "1200",
                     "--final-eval-seeds", "0", *RUNNER_FLAGS)
    return {"out": out, "first": first, "resumed": resumed, "after_first": after_first,
            "first_progress": first_progress, "actors": actors_by_job(cluster),
            "drivers": drivers(cluster)}


@pytest.mark.ray_cluster
def test_the_cluster_has_two_nodes(cluster):
    from ray.util.state import list_nodes

    nodes = {n.node_id: n for n in list_nodes(address=cluster.address, detail=True)}
    assert len(nodes) == 2 and all(n.state == "ALIVE" for n in nodes.values())
    (worker,) = cluster.worker_nodes
    assert nodes[cluster.head_node.node_id].is_head_node
    assert nodes[worker.node_id].resources_total.get(SAMPLER) == 1
    assert SAMPLER not in nodes[cluster.head_node.node_id].resources_total


@pytest.mark.ray_cluster
def test_env_runners_ran_on_the_second_node(cluster, runs):
    (worker,) = cluster.worker_nodes
    jobs = runs["actors"]
    # one job per driver (the first run, the resume), each with its one EnvRunner and no
    # other actor: the learner (num_learners=0) lives in the driver process
    assert len(jobs) == 2, jobs
    assert len(runs["after_first"]) == 1
    for actors in jobs.values():
        assert [a.class_name for a in actors] == ["SingleAgentEnvRunner"], actors
        (runner,) = actors
        assert runner.node_id == worker.node_id != cluster.head_node.node_id
        assert runner.state == "DEAD" and runner.num_restarts == 0
    # both drivers (and with them the learner) ran on the head node
    assert [d.node_id for d in runs["drivers"]] == [cluster.head_node.node_id] * 2


@pytest.mark.ray_cluster
def test_resume_on_the_cluster_continues_from_the_checkpoint(runs):
    out = runs["out"]
    assert [int(r["env_steps"]) for r in runs["first_progress"]] == [400, 800]
    assert "resumed from" in runs["resumed"].stdout
    assert "at 800 env steps" in runs["resumed"].stdout
    rows = read_progress(out)
    assert [int(r["iteration"]) for r in rows] == [1, 2, 3]
    assert [int(r["env_steps"]) for r in rows] == [400, 800, 1200]
    assert rb.checkpoint_progress(rb.latest_checkpoint(out)) == {"iteration": 3,
                                                                 "env_steps": 1200}


@pytest.mark.parametrize("text, message", [
    ("{sampler: 1}", "not JSON"),
    ('["sampler"]', "expected a JSON object"),
    ('{"CPU": 1}', "not a custom resource name"),
    ('{"sampler": -1}', "non-negative number"),
    ('{"sampler": "one"}', "non-negative number"),
])
def test_bad_runner_resources_are_refused(text, message, capsys):
    with pytest.raises(SystemExit):
        cli.main(["--backend", "rllib", "--custom-resources-per-env-runner", text])
    assert message in capsys.readouterr().err


def test_runner_resources_reach_the_config():
    cfg = rb.hyperparams_for("Drubble-v0")
    config = rb.build_config("Drubble-v0", cfg, num_env_runners=2,
                             custom_resources_per_env_runner={SAMPLER: 1})
    assert config.custom_resources_per_env_runner == {SAMPLER: 1}
    assert rb.build_config("Drubble-v0", cfg).custom_resources_per_env_runner == {}
    args = rb.build_parser().parse_args(RUNNER_FLAGS)
    assert args.custom_resources_per_env_runner == {SAMPLER: 1.0}
