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
