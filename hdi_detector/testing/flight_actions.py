"""Actions for ``run_flight`` (``fn(group, node)``, run from the monitor node) that the flight tests and the
sysid benchmark share. It lived in ``nodes.sysid_node``; it is a test driver, not part of the node.
"""
from __future__ import annotations

from typing import Any


def start_action(replies: list) -> Any:
    """A ``run_flight`` action (``fn(group, node)``) that calls sysid/start once from the monitor node; the
    replies are appended to ``replies`` (the flight tests and the benchmark retry it at a few times)."""
    from std_srvs.srv import Trigger  # here: this package imports without ROS

    def start_identification(group, node) -> str:
        if any(r.success for r in replies):
            return 'already running'
        client = node.create_client(Trigger, 'sysid/start')
        client.wait_for_service(timeout_sec=5.0)
        client.call_async(Trigger.Request()).add_done_callback(lambda f: replies.append(f.result()))
        return 'sysid/start called'
    return start_identification
