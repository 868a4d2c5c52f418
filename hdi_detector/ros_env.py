"""Environment for every process the project starts: DDS traffic stays on loopback.

Fast DDS multicasts discovery on every interface unless told otherwise; the tests,
the demo and CI must never leak traffic off this machine.
"""
from __future__ import annotations

import os
from collections.abc import Mapping

LOCALHOST_ENV = {'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST'}
# The values rmw accepts for ROS_AUTOMATIC_DISCOVERY_RANGE (Jazzy).
DISCOVERY_RANGES = ('LOCALHOST', 'SUBNET', 'SYSTEM_DEFAULT', 'OFF')


def loopback_env(domain_id: int | None = None, base: Mapping[str, str] | None = None) -> dict[str, str]:
    """Return a copy of ``base`` (default ``os.environ``) with discovery limited to localhost.

    ``domain_id`` sets ``ROS_DOMAIN_ID`` (0..101 on Linux with Fast DDS's default ports).
    """
    return discovery_env('LOCALHOST', domain_id, base)


def discovery_env(discovery_range: str, domain_id: int | None = None,
                  base: Mapping[str, str] | None = None) -> dict[str, str]:
    """A copy of ``base`` (default ``os.environ``) with ``ROS_AUTOMATIC_DISCOVERY_RANGE`` set to
    ``discovery_range`` (one of DISCOVERY_RANGES; ValueError otherwise) and, if given, ``ROS_DOMAIN_ID``.

    A vehicle whose ground station must see its topics chooses SUBNET; anyone on that subnet can then publish
    to it too (doc/security.md)."""
    if discovery_range not in DISCOVERY_RANGES:
        raise ValueError(f'discovery range must be one of {", ".join(DISCOVERY_RANGES)}, got {discovery_range!r}')
    env = dict(os.environ if base is None else base)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = discovery_range
    env.pop('ROS_LOCALHOST_ONLY', None)  # deprecated in Jazzy; the range variable replaces it
    if domain_id is not None:
        if not 0 <= domain_id <= 101:
            raise ValueError(f'ROS_DOMAIN_ID must be in 0..101, got {domain_id}')
        env['ROS_DOMAIN_ID'] = str(domain_id)
    return env


def enforce_loopback() -> None:
    """Set the loopback discovery range in this process's environment (before rclpy.init())."""
    os.environ.update(LOCALHOST_ENV)
    os.environ.pop('ROS_LOCALHOST_ONLY', None)
