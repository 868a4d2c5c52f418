"""Fly a test module's lock-step flights two at a time (issue 17: the suite's time).

A lock-step flight is a chain of processes each waiting for the one before it, so it keeps about one of two cores
busy; two flights side by side keep both busy. Each flight has a ROS domain of its own (conftest.own_domain), and
its outcome does not depend on the load (lock-step), so flying it beside another changes nothing but its wall
time. A test asks for its flight by name; the flights are flown in the order they were added, and a flight that
failed raises its error in the test that asks for it (and only there).
"""
from __future__ import annotations

from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from typing import Any

from conftest import own_domain

FLIGHTS_AT_ONCE = 2


class FlightPool:
    """Named flights, ``FLIGHTS_AT_ONCE`` at a time; ``fly(domain_id)`` returns what the tests assert on."""

    def __init__(self, workers: int = FLIGHTS_AT_ONCE) -> None:
        self._pool = ThreadPoolExecutor(max_workers=workers, thread_name_prefix='flight')
        self._flights: dict[str, Future] = {}

    def add(self, name: str, fly: Callable[[int], Any]) -> None:
        """Queue flight ``name``: ``fly(domain_id)`` runs on a worker thread with a domain of its own."""
        def run() -> Any:
            with own_domain() as domain:
                return fly(domain)
        self._flights[name] = self._pool.submit(run)

    def result(self, name: str) -> Any:
        """What flight ``name`` returned (waits for it); re-raises its error."""
        return self._flights[name].result()

    def close(self) -> None:
        """Wait for the flights still running; drop those not started."""
        self._pool.shutdown(wait=True, cancel_futures=True)
