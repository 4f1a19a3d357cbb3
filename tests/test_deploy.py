"""``deploy/ray-cluster.yaml``: what ``ray up`` checks, and that the nodes run this repository.

:func:`check_ray_up_config` runs Ray's own preparation and validation of a
cluster config (``prepare_config`` then ``validate_config``, as ``ray up`` does;
the schema is ``ray/autoscaler/ray-schema.json``, no network needed), parses
every ``ray start`` with Ray's own command line, and checks that every node gets
the repository at one path and a venv with it installed whose ``ray`` starts the
node. The broken variants below must each fail it.
"""

from __future__ import annotations

import copy
import importlib
import shlex
from pathlib import Path

import pytest

pytest.importorskip("ray.autoscaler", reason="ray is not installed (pip install -e '.[rllib]')")
yaml = pytest.importorskip("yaml")

from train.runs.layout import REPO_ROOT  # noqa: E402

CLUSTER_YAML = REPO_ROOT / "deploy" / "ray-cluster.yaml"


def shell_commands(line: str) -> list[list[str]]:
    """The simple commands of a shell line (split at ``;`` and ``&&``), each as words."""
    commands, words = [], []
    for word in shlex.split(line.replace(";", " ; ")):
        if word in (";", "&&"):
            commands.append(words)
            words = []
        else:
            words.append(word)
    return [c for c in commands + [words] if c]


def ray_start(commands: list[str]) -> tuple[Path, dict]:
    """The one ``<venv>/bin/ray start ...`` among ``commands``: its venv's bin folder and the
    options as Ray's own ``ray start`` command line parses them (unknown flags raise)."""
    from ray.scripts.scripts import start

    found = [words for line in commands for words in shell_commands(line)
             if len(words) > 1 and Path(words[0]).name == "ray" and words[1] == "start"]
    if len(found) != 1:
        raise ValueError(f"expected one 'ray start' in {commands}, found {len(found)}")
    (words,) = found
    context = start.make_context("ray start", words[2:])
    return Path(words[0]).parent, context.params


def check_ray_up_config(config: dict) -> dict:
    """Raise unless ``config`` is a cluster config ``ray up`` accepts that runs this repository.

    Returns the prepared config (defaults filled in by Ray).
    """
    from ray.autoscaler._private.util import prepare_config, validate_config

    prepared = prepare_config(copy.deepcopy(config))
    validate_config(prepared)
    mounts = {remote: local for remote, local in prepared["file_mounts"].items()
              if (REPO_ROOT / local).resolve() == REPO_ROOT}
    if len(mounts) != 1:
        raise ValueError(f"file_mounts must put the repository ('.') at one remote path, "
                         f"not {prepared['file_mounts']}")
    (repo,) = mounts
    installs = [words for line in prepared["setup_commands"] for words in shell_commands(line)
                if words[1:3] == ["install", "-e"] and Path(words[0]).name == "pip"]
    cds = [words for line in prepared["setup_commands"] for words in shell_commands(line)
           if words[:2] == ["cd", repo]]
    if not installs or not cds or not any(".[" in w and "rllib" in w for w in installs[0]):
        raise ValueError(f"setup_commands must 'cd {repo}' and 'pip install -e' the "
                         f"repository with its rllib extra: {prepared['setup_commands']}")
    venv_bin = Path(installs[0][0]).parent
    head_bin, head = ray_start(prepared["head_start_ray_commands"])
    worker_bin, worker = ray_start(prepared["worker_start_ray_commands"])
    if not head["head"] or worker["head"]:
        raise ValueError("the head must 'ray start --head', the workers join it")
    if head_bin != venv_bin or worker_bin != venv_bin:
        raise ValueError(f"'ray start' must be the ray of the venv the setup installs into "
                         f"({venv_bin}), not {head_bin} / {worker_bin}")
    if worker["address"] != f"$RAY_HEAD_IP:{head['port']}":
        raise ValueError(f"the workers must join $RAY_HEAD_IP:{head['port']}, "
                         f"not {worker['address']}")
    return prepared


def test_cluster_yaml_is_valid():
    config = yaml.safe_load(CLUSTER_YAML.read_text())
    prepared = check_ray_up_config(config)
    assert prepared["provider"]["type"] == "local"
    (node_type,) = prepared["available_node_types"].values()
    assert node_type["min_workers"] == node_type["max_workers"] == len(
        config["provider"]["worker_ips"])
    _, head = ray_start(prepared["head_start_ray_commands"])
    assert head["num_cpus"] == 0  # the head runs the driver and its learner, no env runner


def _unknown_key(c):
    c["max_worker"] = 2


def _bad_type(c):
    c["idle_timeout_minutes"] = "five"


def _no_worker_ips(c):
    del c["provider"]["worker_ips"]


def _misspelt_flag(c):
    c["head_start_ray_commands"][-1] = c["head_start_ray_commands"][-1].replace("--port", "--prot")


def _wrong_port(c):
    c["worker_start_ray_commands"][-1] = c["worker_start_ray_commands"][-1].replace(":6379",
                                                                                    ":6380")


def _other_ray(c):
    c["worker_start_ray_commands"][-1] = c["worker_start_ray_commands"][-1].replace(
        "~/drubble-venv/bin/ray", "ray")


def _no_repository(c):
    c["file_mounts"] = {}


def _no_install(c):
    c["setup_commands"] = c["setup_commands"][:1]


@pytest.mark.parametrize("breaks, match", [
    (_unknown_key, "'max_worker' was unexpected"),
    (_bad_type, "'five' is not of type 'number'"),
    (_no_worker_ips, "supply a `head_ip` and list of `worker_ips`"),
    (_misspelt_flag, "No such option '--prot'"),
    (_wrong_port, "the workers must join"),
    (_other_ray, "must be the ray of the venv"),
    (_no_repository, "file_mounts must put the repository"),
    (_no_install, "pip install -e"),
])
def test_broken_cluster_yaml_fails(breaks, match):
    import click
    import jsonschema

    config = yaml.safe_load(CLUSTER_YAML.read_text())
    breaks(config)
    with pytest.raises((jsonschema.ValidationError, click.ClickException, ValueError),
                       match=match):
        check_ray_up_config(config)


# --------------------------------------------------------------------------- KubeRay


RAYJOB_YAML = REPO_ROOT / "deploy" / "rayjob.yaml"
DOCKERFILE = REPO_ROOT / "deploy" / "Dockerfile"


def pod_cpus(group: dict) -> float:
    """The CPUs the first container of a head or worker group's pod template is limited to."""
    (container, *_) = group["template"]["spec"]["containers"]
    cpu = str(container["resources"]["limits"]["cpu"])
    return float(cpu[:-1]) / 1000 if cpu.endswith("m") else float(cpu)


def check_rayjob(manifest: dict, dockerfile: str) -> dict:
    """Raise unless ``manifest`` is a KubeRay ``RayJob`` that trains this repository.

    Checks: ``ray.io/v1`` ``RayJob``; the entrypoint is ``python -m train --backend rllib
    --address auto ...`` and parses with the trainer's own command line; the head
    offers no CPU to Ray (``num-cpus: "0"``), every worker group offers its pods'
    CPUs and all of them hold the env runners; every pod runs one image, built by
    ``dockerfile`` from Ray's image of ``rayVersion``, which is the installed Ray's,
    and the entrypoint starts in the image's ``WORKDIR`` (the repository).
    Returns the parsed trainer arguments.
    """
    import ray

    from train import cli

    if (manifest.get("apiVersion"), manifest.get("kind")) != ("ray.io/v1", "RayJob"):
        raise ValueError(f"not a ray.io/v1 RayJob: {manifest.get('apiVersion')} "
                         f"{manifest.get('kind')}")
    spec = manifest["spec"]
    commands = shell_commands(spec["entrypoint"])
    argv = commands[-1]
    if argv[:3] != ["python", "-m", "train"]:
        raise ValueError(f"the entrypoint must end in 'python -m train ...': {argv}")
    verb, rest = cli.trainer_for(argv[3:])
    if verb is not cli.RLLIB:
        raise ValueError(f"the entrypoint must train with --backend rllib: {argv}")
    try:
        args = cli.parse(importlib.import_module(verb.module), rest, verb.entry)
    except SystemExit as exc:
        raise ValueError(f"the trainer refuses the entrypoint's flags {argv[3:]}") from exc
    if args.address != "auto":
        raise ValueError(f"the entrypoint must join its cluster (--address auto), "
                         f"not {args.address!r}")
    cluster = spec["rayClusterSpec"]
    if cluster["rayVersion"] != ray.__version__:
        raise ValueError(f"rayVersion {cluster['rayVersion']} is not ray {ray.__version__}")
    head = cluster["headGroupSpec"]
    if str(head["rayStartParams"].get("num-cpus")) != "0":
        raise ValueError("the head runs the driver and its learner: num-cpus must be '0'")
    groups = cluster["workerGroupSpecs"]
    worker_cpus = 0.0
    for group in groups:
        cpus = pod_cpus(group)
        if float(group["rayStartParams"].get("num-cpus", cpus)) > cpus:
            raise ValueError(f"group {group['groupName']} offers Ray more CPUs than its pods have")
        worker_cpus += group["minReplicas"] * float(group["rayStartParams"].get("num-cpus", cpus))
    if args.num_env_runners < 1 or args.num_env_runners > worker_cpus:
        raise ValueError(f"{args.num_env_runners} env runners for the workers' "
                         f"{worker_cpus:g} CPUs (one each)")
    images = {c["image"] for g in [head, *groups] for c in g["template"]["spec"]["containers"]}
    if len(images) != 1:
        raise ValueError(f"every pod must run the one image of deploy/Dockerfile, not {images}")
    base = [line.split()[1] for line in dockerfile.splitlines() if line.startswith("FROM ")]
    if base != [f"rayproject/ray:{ray.__version__}-py311-cpu"]:
        raise ValueError(f"the Dockerfile must build FROM Ray's {ray.__version__} image: {base}")
    workdir = [line.split()[1] for line in dockerfile.splitlines() if line.startswith("WORKDIR ")]
    if commands[:-1] != [["cd", *workdir]]:
        raise ValueError(f"the entrypoint must first cd to the image's repository {workdir}")
    return args


def test_rayjob_is_valid():
    args = check_rayjob(yaml.safe_load(RAYJOB_YAML.read_text()), DOCKERFILE.read_text())
    assert args.num_env_runners == 4 and args.env == "Drubble-v0"


def _kind(m):
    m["kind"] = "RayCluster"


def _local_ray(m):
    m["spec"]["entrypoint"] = m["spec"]["entrypoint"].replace("--address auto", "")


def _misspelt_trainer_flag(m):
    m["spec"]["entrypoint"] = m["spec"]["entrypoint"].replace("--num-env-runners",
                                                              "--env-runners")


def _sb3(m):
    m["spec"]["entrypoint"] = m["spec"]["entrypoint"].replace("--backend rllib", "")


def _head_samples(m):
    m["spec"]["rayClusterSpec"]["headGroupSpec"]["rayStartParams"]["num-cpus"] = "2"


def _too_many_runners(m):
    m["spec"]["entrypoint"] = m["spec"]["entrypoint"].replace("--num-env-runners 4",
                                                              "--num-env-runners 5")


def _two_images(m):
    group = m["spec"]["rayClusterSpec"]["workerGroupSpecs"][0]
    group["template"]["spec"]["containers"][0]["image"] = "rayproject/ray:2.61.0"


def _elsewhere(m):
    m["spec"]["entrypoint"] = m["spec"]["entrypoint"].replace("cd /home/ray/drubble-gym",
                                                              "cd /tmp")


def _old_ray(m):
    m["spec"]["rayClusterSpec"]["rayVersion"] = "2.9.0"


@pytest.mark.parametrize("breaks, match", [
    (_kind, "not a ray.io/v1 RayJob"),
    (_local_ray, "--address auto"),
    (_misspelt_trainer_flag, "refuses the entrypoint's flags"),
    (_sb3, "--backend rllib"),
    (_head_samples, "num-cpus must be '0'"),
    (_too_many_runners, "5 env runners"),
    (_two_images, "one image"),
    (_old_ray, "rayVersion 2.9.0"),
    (_elsewhere, "cd to the image's repository"),
])
def test_broken_rayjob_fails(breaks, match):
    manifest = yaml.safe_load(RAYJOB_YAML.read_text())
    breaks(manifest)
    with pytest.raises(ValueError, match=match):
        check_rayjob(manifest, DOCKERFILE.read_text())
