"""Ray clusters of several nodes on this machine's loopback address, for the tests that run commands on a cluster."""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

from processes import descendants

from comocavs_sumo.base.cluster import LOOPBACK_RAY_ENV, use_loopback


@contextmanager
def loopback_cluster(workers: int = 1) -> Iterator[tuple[Any, list[Any]]]:
    """A head node and ``workers`` worker nodes of 1 CPU each, all at 127.0.0.1 and listening on loopback only:
    (the cluster, its worker nodes); shut down at the end, the environment as it was.

    Ray's own multi-node test cluster (``ray.cluster_utils.Cluster``: real GCS, raylets and workers) rather than
    two ``ray start`` calls, because Ray 2.60 cannot do that on loopback (measured): a node binds loopback only
    when its address is 127.0.0.1, which it takes only with ``RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER=0``, and then
    ``ray start --address`` refuses to add a second node; a node at any other address binds every interface.
    A driver on this machine joins the head node (Ray prefers it among nodes of one address), so a test may kill a
    worker node under a running command.
    """
    from ray._private import ray_constants
    from ray.cluster_utils import Cluster

    saved = {k: os.environ.get(k) for k in LOOPBACK_RAY_ENV}, ray_constants.ENABLE_RAY_CLUSTER
    use_loopback()
    nodes = Cluster(initialize_head=True, connect=False, head_node_args={"num_cpus": 1, "include_dashboard": False})
    try:
        added = [nodes.add_node(num_cpus=1) for _ in range(workers)]
        nodes.wait_for_nodes()
        assert nodes.address.startswith("127.0.0.1:")
        yield nodes, added
    finally:
        nodes.shutdown()
        for key, value in saved[0].items():
            if value is None:
                os.environ.pop(key, None)
            else:
                os.environ[key] = value
        ray_constants.ENABLE_RAY_CLUSTER = saved[1]


def raylet_pid(node: Any) -> int:
    """The process id of a node's raylet (its other processes, and its workers, are below it or beside it)."""
    from ray._private import ray_constants

    return node.all_processes[ray_constants.PROCESS_TYPE_RAYLET][0].process.pid


def workers_of(node: Any, title: str) -> list[int]:
    """The worker processes of ``node`` whose command line (Ray sets it to ``ray::TASK`` while a task runs)
    contains ``title``."""
    return [pid for pid, (_, command) in descendants(raylet_pid(node)).items() if title in command]
