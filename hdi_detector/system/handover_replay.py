"""What the vehicle would have done with the cup: the gripper's own handover logic on replayed detections.

``replay_eval`` (and :func:`handover_outcome`) feed the detector's per-step results and the estimator's
velocity of one recorded flight into :class:`hdi_detector.gripper.handover.HandoverStateMachine`, the
class ``gripper_node`` runs, as the node would get them (odometry, then the detection of the same step,
on the detection's own clock, so no message is stale). The servo is the ideal one: connected and closed
at the first step (the flight starts CARRYING), nothing read back after the open command, because the
figure wanted is when the release is *commanded*.

Outcome of a flight (``HandoverOutcome.outcome``):

- ``kept``: no release commanded (right when nobody pulled; a missed pull when someone did);
- ``in_time``: released during a pull (from its onset to ``tolerance_s`` after its end) within
  ``budget_s`` of the pull's onset;
- ``late``: released during a pull, later than ``budget_s`` after its onset;
- ``premature``: released while nobody pulled (the cup dropped in wind, a twist, a push or at start-up).

Pull onsets and ends come from the simulator's ground-truth labels (``ground_truth/interaction``);
an unlabelled bag (a real flight) can only be ``kept`` or ``released`` (``premature`` is then not known
and the outcome says ``released``).
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from hdi_detector.gripper.backend import GripperStatus, ServoCommand
from hdi_detector.gripper.handover import DetectionInput, HandoverParams, HandoverState, HandoverStateMachine
from hdi_detector.interactions import Interaction

KEPT, IN_TIME, LATE, PREMATURE, RELEASED = 'kept', 'in_time', 'late', 'premature', 'released'
OUTCOMES = (KEPT, IN_TIME, LATE, PREMATURE, RELEASED)


@dataclass
class HandoverOutcome:
    """One flight's handover, decided by the gripper's state machine."""

    outcome: str
    release_s: float | None            # stamp of the step whose detection commanded the open (None: kept)
    pulls: list[tuple[float, float]] = field(default_factory=list)  # labelled pull (onset, end) [s]
    latency_s: float | None = None     # release - onset of the pull it answered (in_time / late)
    refusals: dict[str, int] = field(default_factory=dict)  # the state machine's refusals by reason
    labelled: bool = True

    @property
    def pull_missed(self) -> bool:
        """A labelled pull and no release at all."""
        return self.outcome == KEPT and bool(self.pulls)

    def describe(self) -> str:
        """One line: 'in_time 0.243 s after the pull at 21.30 s', 'premature at 7.91 s', 'kept (pull missed)'."""
        if self.outcome in (IN_TIME, LATE):
            return f'{self.outcome} {self.latency_s:.3f} s after the pull at {self.release_s - self.latency_s:.2f} s'
        if self.outcome in (PREMATURE, RELEASED):
            return f'{self.outcome} at {self.release_s:.2f} s'
        return 'kept (pull missed)' if self.pulls else 'kept'


def pull_windows(t_s: np.ndarray, labels: np.ndarray) -> list[tuple[float, float]]:
    """(onset, end) of every run of PULL labels [s]."""
    labels = np.asarray(labels)
    is_pull = labels == int(Interaction.PULL)
    if not is_pull.any():
        return []
    edges = np.flatnonzero(np.diff(np.r_[0, is_pull.astype(np.int8), 0]))
    return [(float(t_s[a]), float(t_s[b - 1])) for a, b in zip(edges[::2], edges[1::2])]


def run_state_machine(stamps_s: Sequence[float], detections: Sequence, velocities_mps: np.ndarray | None,
                      confirmation_steps: int, params: HandoverParams | None = None) -> tuple[float | None,
                                                                                              HandoverStateMachine]:
    """Feed one flight into a fresh HandoverStateMachine; (stamp of the step that commanded OPEN or None, it).

    ``detections``: per step a DetectionResult-like object (``interaction``, ``confirmed``,
    ``consecutive_steps``) or None (a step the detector rejected: nothing reaches the gripper);
    ``velocities_mps``: (N, 3) world velocity per step (None: treated as hovering).
    """
    n = int(confirmation_steps)
    # The gripper applies its own n (the node's confirmation_steps parameter): here the replayed detector's.
    sm = HandoverStateMachine(params if params is not None else HandoverParams(confirmation_steps=max(n, 1)))
    if not len(stamps_s):
        return None, sm
    t0 = float(stamps_s[0])
    # The ideal servo: connects closed on the first step, which puts the state machine in CARRYING.
    sm.on_servo_status(GripperStatus(connected=True, is_closed=True, stamp_s=t0), t0, t0)
    sm.on_servo_status(GripperStatus(connected=True, is_closed=True, stamp_s=t0), t0, t0)
    if sm.state != HandoverState.CARRYING:
        raise RuntimeError(f'handover replay: the state machine did not start CARRYING ({sm.state.label})')
    # Python floats once for the whole flight (a generator per step was a tenth of this function).
    velocities = None if velocities_mps is None else list(map(tuple, np.asarray(velocities_mps, np.float64).tolist()))
    for k, (t, det) in enumerate(zip(np.asarray(stamps_s, dtype=np.float64).tolist(), detections)):
        v = (0.0, 0.0, 0.0) if velocities is None else velocities[k]
        sm.on_odom(t, v, t)
        sm.tick(t, t)
        if det is None:
            continue
        actions = sm.on_detection(DetectionInput(t, int(det.interaction), bool(det.confirmed),
                                                 int(det.consecutive_steps), n), t, t)
        if ServoCommand.OPEN in actions.servo:
            return t, sm
    return None, sm


def handover_outcome(stamps_s: Sequence[float], detections: Sequence, velocities_mps: np.ndarray | None,
                     labels: np.ndarray | None, confirmation_steps: int, budget_s: float = 0.5,
                     tolerance_s: float = 0.5, params: HandoverParams | None = None) -> HandoverOutcome:
    """The outcome of one flight (see the module docstring); ``labels`` Interaction values per step or None."""
    t = np.asarray(stamps_s, dtype=np.float64)
    release_s, sm = run_state_machine(t, detections, velocities_mps, confirmation_steps, params)
    labelled = labels is not None
    pulls = pull_windows(t, labels) if labelled else []
    refusals = dict(sm.refusals)
    if release_s is None:
        return HandoverOutcome(KEPT, None, pulls, None, refusals, labelled)
    if not labelled:
        return HandoverOutcome(RELEASED, release_s, pulls, None, refusals, labelled)
    for onset, end in pulls:
        if onset <= release_s <= end + tolerance_s:
            latency = release_s - onset
            return HandoverOutcome(IN_TIME if latency <= budget_s else LATE, release_s, pulls, latency, refusals)
    return HandoverOutcome(PREMATURE, release_s, pulls, None, refusals)


def false_confirmed_pulls(stamps_s: Sequence[float], detections: Sequence, labels: np.ndarray | None,
                          tolerance_s: float = 0.5, skip_s: float = 0.0) -> list[float]:
    """Stamps of confirmed pulls (``newly_confirmed`` PULL) outside every labelled pull [onset, end + tol].

    The detector's own output, after whatever gate it applies. ``skip_s`` leaves out the first seconds
    of the flight (start-up), counted apart by the caller.
    """
    t = np.asarray(stamps_s, dtype=np.float64)
    pulls = pull_windows(t, labels) if labels is not None else []
    t_first = float(t[0]) if len(t) else 0.0
    out = []
    for tk, det in zip(t, detections):
        if det is None or not det.newly_confirmed or int(det.interaction) != int(Interaction.PULL):
            continue
        if tk - t_first < skip_s:
            continue
        if not any(on <= tk <= end + tolerance_s for on, end in pulls):
            out.append(float(tk))
    return out
