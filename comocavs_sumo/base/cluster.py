"""The one place that starts or joins Ray: an embedded Ray on this machine (loopback only), or a cluster's address.

Embedded, Ray takes 127.0.0.1 as this node's address, so every server it starts listens on
the loopback interface only (Ray does that when its "cluster" mode is off, which
``RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER=0`` sets). With an address, Ray joins that cluster as a
driver; the cluster's own ``ray start`` decided how its nodes listen.
"""

from __future__ import annotations

import os
import re
import socket
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

from comocavs_sumo.base.errors import ComocavsError

LOOPBACK_RAY_ENV = {"RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER": "0", "RAY_USAGE_STATS_ENABLED": "0"}
"""Environment for a Ray on this machine only: node address 127.0.0.1, servers on loopback, no usage reports."""
ADDRESS = re.compile(r"^(?P<host>[A-Za-z0-9.\-]+|\[[0-9A-Fa-f:]+\]):(?P<port>\d{1,5})$")
CONNECT_TIMEOUT_S = 5.0


def check_address(address: str) -> tuple[str, int]:
    """``HOST:PORT`` of a Ray cluster's head (its GCS), reachable from here; else one ComocavsError line."""
    match = ADDRESS.match(address)
    if match is None or not 0 < int(match["port"]) < 65536:
        raise ComocavsError(f"--address {address!r} is not HOST:PORT (the head node's GCS, e.g. 10.0.0.5:6379)")
    host, port = match["host"].strip("[]"), int(match["port"])
    try:
        with socket.create_connection((host, port), timeout=CONNECT_TIMEOUT_S):
            pass
    except OSError as exc:
        raise ComocavsError(
            f"--address {address}: no Ray cluster answers there ({exc.strerror or exc}); start one with "
            "`ray start --head` (see the documentation's 'Scale-out with Ray' page, docs/ray.md)"
        ) from None
    return host, port


def use_loopback() -> None:
    """Make Ray in this process, and every process it starts, take 127.0.0.1 as this node's address, so that its
    servers listen on loopback only. Ray reads the setting from the environment once, when it is imported, into
    ``ray._private.ray_constants.ENABLE_RAY_CLUSTER``, and reads that each time it works out a node's address: both
    are set, so it holds even when Ray was imported before (pinned Ray 2.60)."""
    os.environ.update(LOOPBACK_RAY_ENV)
    from ray._private import ray_constants

    ray_constants.ENABLE_RAY_CLUSTER = False


def cpu_count() -> int:
    """The CPUs this process may use (its affinity), which an embedded Ray offers to tasks."""
    return len(os.sched_getaffinity(0))


@contextmanager
def ray_session(address: str | None = None, num_cpus: int | None = None) -> Iterator[dict[str, Any]]:
    """Ray for the block: joined at ``address``, or embedded on this machine with ``num_cpus`` (default: every CPU
    of this process); shut down after the block. Yields the cluster's resources."""
    if address is None or check_address(address)[0] in ("127.0.0.1", "localhost", "::1"):
        use_loopback()  # embedded, or a cluster on this machine's loopback: be a node of it
    import ray

    if ray.is_initialized():
        raise ComocavsError("Ray is already running in this process; one session at a time")
    if address is not None:
        ray.init(address=address, log_to_driver=False, configure_logging=False)
    else:
        ray.init(
            address="local",  # a Ray of its own, even where a cluster runs on this machine (Ray would join that one)
            num_cpus=num_cpus or cpu_count(),
            include_dashboard=False,
            log_to_driver=False,
            configure_logging=False,
        )
    try:
        yield ray.cluster_resources()
    finally:
        ray.shutdown()
