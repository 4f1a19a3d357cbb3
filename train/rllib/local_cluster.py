"""A Ray cluster of several nodes on this machine, for tests and sampling benchmarks.

:func:`local_cluster` starts a head node and worker nodes with
``ray.cluster_utils.Cluster`` (each node its own raylet, object store and
worker processes, with the CPUs and custom resources it is given) and removes
them all on exit. A driver joins it with ``--address`` set to the cluster's
``address``, e.g. ``python -m train --backend rllib --address <address>``.

Isolation from other Ray instances on the machine: the cluster's session folders
and its ``ray_current_cluster`` file live in a private temporary folder (through
``RAY_TMPDIR``, set while the cluster runs), so that a plain ``ray.init()``
elsewhere on the machine does not find this cluster and join it; the dashboard
(which serves Ray's state API, ``ray.util.state``) gets a free port; token
authentication is off (the cluster listens on this machine only for the
duration of the block). ``ray stop`` is never called: it would also stop every
other Ray instance of the user.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import socket
import tempfile
from collections.abc import Iterator
from typing import Any


def free_port() -> int:
    """A TCP port that is free on this machine at the time of the call."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@contextlib.contextmanager
def local_cluster(head: dict[str, Any], workers: list[dict[str, Any]]) -> Iterator[Any]:
    """A running ``ray.cluster_utils.Cluster``: a head node and one node per ``workers`` entry.

    ``head`` and every entry of ``workers`` are ``Cluster.add_node`` arguments,
    e.g. ``{"num_cpus": 1, "resources": {"sampler": 1}}``. Yields the cluster
    once every node has registered; its ``address`` is the head's GCS address,
    its ``head_node.node_id`` and ``worker_nodes`` identify the nodes. On exit
    every node's processes are killed, ``RAY_TMPDIR`` is restored and the private
    temporary folder is removed. Raises whatever Ray raises when a node cannot
    start (the caller decides whether that is a skip).
    """
    from ray.cluster_utils import Cluster

    tmp = tempfile.mkdtemp(prefix="ray-")  # short: Unix socket paths are limited to 107
    old = os.environ.get("RAY_TMPDIR")
    os.environ["RAY_TMPDIR"] = tmp
    cluster = None
    try:
        head_args = {"include_dashboard": True, "dashboard_port": free_port(),
                     "dashboard_agent_listen_port": None, **head}
        cluster = Cluster(initialize_head=True, head_node_args=head_args,
                          enable_token_auth=False)
        for node in workers:
            cluster.add_node(**node)
        cluster.wait_for_nodes()
        yield cluster
    finally:
        if cluster is not None:
            cluster.shutdown()
        if old is None:
            os.environ.pop("RAY_TMPDIR", None)
        else:
            os.environ["RAY_TMPDIR"] = old
        shutil.rmtree(tmp, ignore_errors=True)
