"""Handover state machine (the paper's section 4.4 payload delivery, 4.5.1 compliance), rclpy-free.

States are ``hdi_detector_msgs/GripperState``'s: CARRYING -> (confirmed PULL while hovering) HOLDING ->
RELEASING -> (servo read back open) RELEASED; EMPTY without a payload; FAULT latched until a reload.

Hold and release are commanded together, in the same call that sees the confirmed pull
(``release_delay_s`` = 0, the default). Why: the system must release within 500 ms of the pull's onset and
detection takes most of that, so waiting out the hold first would miss the budget; and the hold's purpose
(section 4.5.1: the receiver need not keep pulling) is served by holding position *through* the release and
for ``hold_time_s`` after it: the vehicle stops fighting the pull and does not jump when the payload mass
leaves. A positive ``release_delay_s`` keeps HOLDING that long before the open command, for a gripper that
must not open while the vehicle still rebounds.

Every refusal is counted once per detection episode (a run of detections of one class) with its reason.
Manual release (operator service) requires: no fault, a payload (CARRYING), no release in progress, not
already released (latched), and, unless ``manual_requires_hover`` is false, fresh odometry showing hover.
A fault never releases: FAULT issues no open command and leaves only through a reload.

Times: ``now_s`` is the node's clock (ROS time, the clock of detection and odometry stamps, of the hold);
``mono_s`` is wall-clock monotonic for the servo's own timeouts (defaults to ``now_s``).
"""
from __future__ import annotations

import math
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field

from hdi_detector.gripper.backend import GripperStatus, ServoCommand
from hdi_detector.interactions import Interaction, LabelledIntEnum


class HandoverState(LabelledIntEnum):
    """Values equal the ``hdi_detector_msgs/GripperState`` constants; ``label`` as ``GripperState.state_name``."""

    CARRYING = 0
    HOLDING = 1
    RELEASING = 2
    RELEASED = 3
    EMPTY = 4
    FAULT = 5


class Refusal:
    """Reasons a release was refused (the keys of ``HandoverStateMachine.refusals``)."""

    UNCONFIRMED = 'unconfirmed'     # a pull that never reached the detector's confirmation
    INVALID_CLASS = 'invalid_class'  # an interaction value that is no Interaction
    TWIST = 'twist'
    PUSH = 'push'
    WIND = 'wind'
    STALE = 'stale'                 # detection older than max_detection_age_s
    FUTURE = 'future_stamp'         # detection stamped more than max_future_stamp_s after the node clock
    WRONG_MODEL = 'wrong_model'     # model_id is not accepted_model_id
    UNTRUSTED = 'untrusted_publisher'  # a publisher other than the configured detector is on the topic
    NOT_HOVERING = 'not_hovering'
    NO_ODOM = 'no_odom'             # no odometry, or older than max_odom_age_s
    NO_PAYLOAD = 'no_payload'       # EMPTY (or still closing after a reload)
    LATCHED = 'already_released'
    BUSY = 'busy'                   # a release is already in progress
    FAULT = 'fault'
    NOT_READY = 'not_ready'         # the backend never connected yet
    OVERRIDE = 'controller_override'  # an identification run (MRFT relay) is driving the vehicle


_CLASS_REFUSAL = {Interaction.TWIST: Refusal.TWIST, Interaction.PUSH: Refusal.PUSH, Interaction.WIND: Refusal.WIND}


@dataclass(frozen=True)
class HandoverParams:
    """Tunables of the handover logic."""

    hold_time_s: float = 2.0            # hold position this long from the confirmed pull (compliance)
    release_delay_s: float = 0.0        # confirmed pull -> open command (0: together with the hold)
    max_detection_age_s: float = 0.25   # older detections never release
    open_timeout_s: float = 1.0         # open command -> read back open, else FAULT
    close_timeout_s: float = 3.0        # close command -> read back closed, else FAULT
    hover_speed_threshold_mps: float = 0.3  # |velocity| below this counts as hovering
    hover_grace_s: float = 1.5          # hovering within this long before now counts (the pull itself moves it)
    max_odom_age_s: float = 0.5
    manual_requires_hover: bool = True
    payload_at_start: bool = True       # close the gripper on the first connection and start CARRYING
    override_grace_s: float = 2.0       # no release this long after the last active control/override
    max_future_stamp_s: float = 0.1     # detections and odometry stamped further ahead of the node clock: refused
    hover_min_duration_s: float = 0.1   # hovering = slow in every sample for this long (no one sample suffices)
    confirmation_steps: int = 1         # the gripper's own n: consecutive pull steps it saw itself (not the msg's)
    accepted_model_id: str = ''         # detections of any other model are refused ('' = any: tests only)

    def __post_init__(self) -> None:
        if not (isinstance(self.confirmation_steps, int) and self.confirmation_steps >= 1):
            raise ValueError(f'confirmation_steps must be an integer >= 1, got {self.confirmation_steps!r}')
        for name in ('hold_time_s', 'release_delay_s', 'max_detection_age_s', 'open_timeout_s',
                     'close_timeout_s', 'hover_speed_threshold_mps', 'hover_grace_s', 'max_odom_age_s',
                     'override_grace_s', 'max_future_stamp_s', 'hover_min_duration_s'):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f'{name} must be finite and >= 0, got {value}')
        if self.open_timeout_s <= 0 or self.close_timeout_s <= 0 or self.max_detection_age_s <= 0:
            raise ValueError('open_timeout_s, close_timeout_s and max_detection_age_s must be > 0')


@dataclass(frozen=True)
class DetectionInput:
    """The fields of ``hdi_detector_msgs/Detection`` the handover uses (stamp in the node clock's seconds)."""

    stamp_s: float
    interaction: int
    confirmed: bool
    consecutive_steps: int = 0
    confirmation_steps: int = 0         # the detector's n, informative only: the gripper applies its own
    model_id: str = ''


@dataclass
class Actions:
    """What the caller must do now: servo commands (in order) and a change of the hold request."""

    servo: list[ServoCommand] = field(default_factory=list)
    hold_position: bool | None = None   # None: unchanged
    state_changed: bool = False
    accepted: bool = True               # for requests (manual release, reload)
    message: str = ''

    def merge(self, other: 'Actions') -> 'Actions':
        """Append another step's actions (later hold changes win)."""
        self.servo.extend(other.servo)
        if other.hold_position is not None:
            self.hold_position = other.hold_position
        self.state_changed |= other.state_changed
        return self


class HoverMonitor:
    """Hover from odometry: fresh, and slow (below the threshold) for ``hover_min_duration_s`` at some time
    within the grace window.

    Stamps are judged against the node clock both ways (issue 20: one odometry message stamped +1000 s made
    every later check pass): a sample from the future beyond ``max_future_stamp_s``, older than
    ``max_odom_age_s``, or not after the last accepted one is rejected and counted; an accepted sample counts
    at ``min(stamp, now)``, so no message is fresher than its arrival. One slow sample never makes a hover:
    every sample over ``hover_min_duration_s`` must be slow. A node clock that went back (a restart) forgets
    everything.
    """

    def __init__(self, params: HandoverParams) -> None:
        self.params = params
        self.rejections: Counter[str] = Counter()
        self._forget()

    def _forget(self) -> None:
        self.last_odom_s: float | None = None
        self.last_hover_s: float | None = None
        self._last_stamp_s: float | None = None
        self._slow_since_s: float | None = None

    @property
    def rejected(self) -> int:
        """Odometry samples rejected so far (all reasons)."""
        return sum(self.rejections.values())

    def update(self, stamp_s: float, velocity_mps: tuple[float, float, float], now_s: float) -> bool:
        """Take one odometry sample (velocity in any frame: only its norm is used) received at node time
        ``now_s``; False (counted in ``rejections``) if rejected."""
        p = self.params
        speed = math.sqrt(sum(v * v for v in velocity_mps))
        if self._last_stamp_s is not None and now_s < self._last_stamp_s - p.max_future_stamp_s:
            self._forget()  # the node clock went back: what was seen belongs to another time line
        reason = ''
        if not (math.isfinite(speed) and math.isfinite(stamp_s)):
            reason = 'non_finite'
        elif stamp_s - now_s > p.max_future_stamp_s:
            reason = 'future_stamp'
        elif now_s - stamp_s > p.max_odom_age_s:
            reason = 'stale_stamp'
        elif self._last_stamp_s is not None and stamp_s <= self._last_stamp_s:
            reason = 'out_of_order'
        if reason:
            self.rejections[reason] += 1
            return False
        self._last_stamp_s = stamp_s
        t = min(stamp_s, now_s)
        self.last_odom_s = t
        if speed <= p.hover_speed_threshold_mps:
            if self._slow_since_s is None:
                self._slow_since_s = t
            if t - self._slow_since_s >= p.hover_min_duration_s:
                self.last_hover_s = t
        else:
            self._slow_since_s = None
        return True

    def check(self, now_s: float) -> str:
        """'' when hovering, else the refusal reason."""
        p = self.params
        if self.last_odom_s is None or not -p.max_future_stamp_s <= now_s - self.last_odom_s <= p.max_odom_age_s:
            return Refusal.NO_ODOM
        if self.last_hover_s is None or not -p.max_future_stamp_s <= now_s - self.last_hover_s <= p.hover_grace_s:
            return Refusal.NOT_HOVERING
        return ''


class HandoverStateMachine:
    """Decides when to hold and release. Not thread-safe: the caller serialises calls (one lock)."""

    def __init__(self, params: HandoverParams | None = None) -> None:
        self.params = params if params is not None else HandoverParams()
        self.hover = HoverMonitor(self.params)
        self.state = HandoverState.FAULT
        self.fault = 'backend not connected yet'
        self.ready = False                  # the backend connected at least once
        self.payload_attached = False
        self.release_count = 0
        self.refusals: Counter[str] = Counter()
        self.last_event = 'start-up: waiting for the gripper backend'
        self.servo: GripperStatus = GripperStatus(connected=False)
        self.hold_active = False
        self._override_until_s: float | None = None  # no release before this (controller overridden)
        self.release_latencies_s: list[float] = []  # confirmed pull (mono) -> read back open
        self._hold_until_s: float | None = None
        self._open_at_s: float | None = None        # HOLDING: when to command the open (node clock)
        self._open_deadline: float | None = None    # RELEASING: mono
        self._closing_deadline: float | None = None  # closing after start-up / reload: mono
        self._trigger_mono: float | None = None
        self._status_epoch = -math.inf
        self._episode_class: int = Interaction.NONE
        self._episode_steps = 0                     # detections of this class in a row, counted here
        self._episode_last_stamp_s = -math.inf
        self.untrusted_reason = ''                  # set by the node while the detection topic is not trusted
        self.trust_check: Callable[[], str] | None = None  # asked again right before a release ('' = trusted)
        self._episode_confirmed = False
        self._episode_released = False
        self._episode_refusals: set[str] = set()

    # -- bookkeeping --
    @property
    def refused_count(self) -> int:
        """Total refusals counted."""
        return sum(self.refusals.values())

    def _goto(self, state: HandoverState, event: str) -> Actions:
        changed = state != self.state
        self.state = state
        self.last_event = event
        return Actions(state_changed=changed)

    def _refuse(self, reason: str, event: str, once_per_episode: bool = True) -> Actions:
        if once_per_episode:
            if reason in self._episode_refusals:
                return Actions(accepted=False, message=event)
            self._episode_refusals.add(reason)
        self.refusals[reason] += 1
        self.last_event = f'refused ({reason}): {event}'
        return Actions(accepted=False, message=event)

    def _enter_fault(self, fault: str) -> Actions:
        self.fault = fault
        self._open_at_s = self._open_deadline = self._closing_deadline = None
        return self._goto(HandoverState.FAULT, f'fault: {fault}')

    def on_controller_override(self, active: bool, now_s: float) -> None:
        """A control/override message: while a relay (MRFT) drives the vehicle, its oscillation looks like
        touches to the detector, so nothing is released until ``override_grace_s`` after the last active one."""
        if active:
            self._override_until_s = now_s + self.params.override_grace_s

    def _blocker(self, now_s: float, need_hover: bool = True) -> str:
        """Why no release may start now ('' if it may)."""
        if not self.ready:
            return Refusal.NOT_READY
        if self._override_until_s is not None and now_s < self._override_until_s:
            return Refusal.OVERRIDE
        if self.state == HandoverState.FAULT:
            return Refusal.FAULT
        if self.state == HandoverState.RELEASED:
            return Refusal.LATCHED
        if self.state in (HandoverState.HOLDING, HandoverState.RELEASING):
            return Refusal.BUSY
        if self.state == HandoverState.EMPTY or not self.payload_attached or self._closing_deadline is not None:
            return Refusal.NO_PAYLOAD
        return self.hover.check(now_s) if need_hover else ''

    def _start_release(self, now_s: float, mono_s: float, source: str) -> Actions:
        self._trigger_mono = mono_s
        self._hold_until_s = now_s + self.params.hold_time_s
        actions = self._goto(HandoverState.HOLDING, f'{source}: holding position')
        if self.params.hold_time_s > 0:
            self.hold_active = True
            actions.hold_position = True
        if self.params.release_delay_s <= 0:
            actions.merge(self._command_open(mono_s, source))
        else:
            self._open_at_s = now_s + self.params.release_delay_s
        actions.message = self.last_event
        return actions

    def _command_open(self, mono_s: float, source: str) -> Actions:
        self._open_at_s = None
        self._open_deadline = mono_s + self.params.open_timeout_s
        actions = self._goto(HandoverState.RELEASING, f'{source}: hold + open commanded')
        actions.servo.append(ServoCommand.OPEN)
        return actions

    def _end_episode(self) -> None:
        if (self._episode_class == Interaction.PULL and not self._episode_confirmed
                and not self._episode_released and not self._episode_refusals):
            self._refuse(Refusal.UNCONFIRMED, 'a pull ended unconfirmed')
        self._episode_class = Interaction.NONE
        self._episode_steps = 0
        self._episode_last_stamp_s = -math.inf
        self._episode_confirmed = self._episode_released = False
        self._episode_refusals = set()

    # -- inputs --
    def on_odom(self, stamp_s: float, velocity_mps: tuple[float, float, float], now_s: float) -> bool:
        """Feed odometry received at node time ``now_s`` (for the hover check); False when the sample was
        rejected (non-finite, stamped in the future or too old, out of order; see HoverMonitor)."""
        return self.hover.update(stamp_s, velocity_mps, now_s)

    def on_detection(self, det: DetectionInput, now_s: float, mono_s: float | None = None) -> Actions:
        """Feed one detector step; release on a fresh, confirmed PULL while hovering with a payload."""
        mono_s = now_s if mono_s is None else mono_s
        try:
            interaction = Interaction(det.interaction)
        except ValueError:
            return self._refuse(Refusal.INVALID_CLASS, f'unknown interaction value {det.interaction}')
        if interaction == Interaction.NONE:
            self._end_episode()
            return Actions(accepted=False)
        if interaction != self._episode_class:
            self._end_episode()
            self._episode_class = interaction
        age_s = now_s - det.stamp_s
        if math.isfinite(age_s) and age_s < -self.params.max_future_stamp_s:
            return self._refuse(Refusal.FUTURE, f'{interaction.label} detection stamped {-age_s:.3f} s after the '
                                f'node clock (max {self.params.max_future_stamp_s:g} s)')
        if self.params.accepted_model_id and det.model_id != self.params.accepted_model_id:
            return self._refuse(Refusal.WRONG_MODEL, f'detection from model {det.model_id!r}, accepted is '
                                f'{self.params.accepted_model_id!r}')
        if self.untrusted_reason:
            return self._refuse(Refusal.UNTRUSTED, self.untrusted_reason)
        if det.stamp_s > self._episode_last_stamp_s:  # a repeated or older step adds nothing to the count
            # Counted even when late (stale below): a genuine step of the trusted detector that arrived late
            # is still a pull step; only the step that decides must be fresh.
            self._episode_last_stamp_s = det.stamp_s
            self._episode_steps += 1
        if not math.isfinite(age_s) or age_s > self.params.max_detection_age_s:
            return self._refuse(Refusal.STALE, f'{interaction.label} detection {age_s:.3f} s old '
                                f'(max {self.params.max_detection_age_s:g} s)')
        # n is the gripper's own: the detector's flag and its count, and the steps seen here, must all reach it.
        n = self.params.confirmation_steps
        confirmed = det.confirmed and det.consecutive_steps >= n and self._episode_steps >= n
        if not confirmed:
            return Actions(accepted=False)
        self._episode_confirmed = True
        if self._episode_released:
            return Actions(accepted=False)  # the same pull, already acted upon
        if interaction != Interaction.PULL:
            return self._refuse(_CLASS_REFUSAL[interaction], f'confirmed {interaction.label} is not a pull')
        reason = self._blocker(now_s)
        if reason:
            return self._refuse(reason, f'confirmed pull refused: {reason}'
                                + (f' ({self.fault})' if reason == Refusal.FAULT else ''))
        why = self.trust_check() if self.trust_check is not None else ''
        if why:
            return self._refuse(Refusal.UNTRUSTED, f'confirmed pull refused: {why}')
        self._episode_released = True
        return self._start_release(now_s, mono_s, 'confirmed pull')

    def request_manual_release(self, now_s: float, mono_s: float | None = None) -> Actions:
        """Operator release (service). Refused unless safe; see the module docstring for what is required."""
        mono_s = now_s if mono_s is None else mono_s
        reason = self._blocker(now_s, need_hover=self.params.manual_requires_hover)
        if reason:
            return self._refuse(reason, f'manual release refused: {reason}', once_per_episode=False)
        return self._start_release(now_s, mono_s, 'manual release')

    def request_reload(self, now_s: float, mono_s: float | None = None) -> Actions:
        """Operator reload: a new payload is in; (reconnect after a fault and) close; CARRYING once closed."""
        mono_s = now_s if mono_s is None else mono_s
        if self.state in (HandoverState.HOLDING, HandoverState.RELEASING):
            return Actions(accepted=False, message=f'reload refused: {self.state.label} in progress')
        actions = Actions()
        if self.state == HandoverState.FAULT or not self.servo.connected:
            actions.servo.append(ServoCommand.RECONNECT)
            self.fault = ''
        self.ready = True
        self._status_epoch = mono_s
        actions.servo.append(ServoCommand.CLOSE)
        self.payload_attached = False
        self._closing_deadline = mono_s + self.params.close_timeout_s
        actions.merge(self._goto(HandoverState.EMPTY, 'reload: closing the gripper'))
        actions.message = self.last_event
        return actions

    def on_servo_status(self, status: GripperStatus, now_s: float, mono_s: float | None = None) -> Actions:
        """Feed a backend read-back: faults, first connection, open/closed verification."""
        del now_s
        mono_s = status.stamp_s if mono_s is None else mono_s
        self.servo = status
        if status.stamp_s < self._status_epoch:
            return Actions()  # read before the last reload: says nothing about the servo now
        if status.comm_error and not status.fault:
            return Actions()  # a transient miss: ServoWorker escalates repeated ones to a fault
        if status.fault:
            if not self.ready and not status.connected:
                self.fault = status.fault
                self.last_event = f'waiting for the gripper: {status.fault}'
                return Actions()
            if self.state == HandoverState.FAULT:
                return Actions()  # keep the first cause
            return self._enter_fault(status.fault)
        if not status.connected:
            return Actions()
        actions = Actions()
        if not self.ready:
            self.ready = True
            self.fault = ''
            if self.params.payload_at_start:
                self._closing_deadline = mono_s + self.params.close_timeout_s
                actions.servo.append(ServoCommand.CLOSE)
                actions.merge(self._goto(HandoverState.EMPTY, 'connected: closing on the payload'))
            else:
                actions.servo.append(ServoCommand.OPEN)
                actions.merge(self._goto(HandoverState.EMPTY, 'connected: no payload, gripper open'))
            return actions
        if self.state == HandoverState.FAULT:
            return actions  # latched until a reload
        if self.state in (HandoverState.CARRYING, HandoverState.HOLDING) and status.is_open:
            # Commanded (and once read back) closed, now read back open: the servo is not doing what we said.
            return self._enter_fault(f'servo read back open (position {status.present_position}) while '
                                     f'commanded closed')
        if self.state == HandoverState.RELEASED and status.is_closed:
            return self._enter_fault(f'servo read back closed (position {status.present_position}) while '
                                     f'commanded open')
        if self.state == HandoverState.RELEASING and status.is_open:
            self._open_deadline = None
            self.payload_attached = False
            self.release_count += 1
            latency = '' if self._trigger_mono is None else f' {1e3 * (mono_s - self._trigger_mono):.0f} ms after the trigger'
            if self._trigger_mono is not None:
                self.release_latencies_s.append(mono_s - self._trigger_mono)
            return self._goto(HandoverState.RELEASED, f'released: open read back{latency}')
        if self._closing_deadline is not None and status.is_closed:
            self._closing_deadline = None
            self.payload_attached = True
            return self._goto(HandoverState.CARRYING, 'gripper closed: carrying')
        return actions

    def tick(self, now_s: float, mono_s: float | None = None) -> Actions:
        """Time-driven transitions: delayed open, open/close timeouts, end of the hold."""
        mono_s = now_s if mono_s is None else mono_s
        actions = Actions()
        if self.state == HandoverState.HOLDING and self._open_at_s is not None and now_s >= self._open_at_s:
            actions.merge(self._command_open(mono_s, 'hold delay over'))
        if self.state == HandoverState.RELEASING and self._open_deadline is not None and mono_s > self._open_deadline:
            actions.merge(self._enter_fault(f'servo did not read back open within {self.params.open_timeout_s:g} s '
                                            f'(position {self.servo.present_position})'))
        if self._closing_deadline is not None and mono_s > self._closing_deadline and self.state != HandoverState.FAULT:
            actions.merge(self._enter_fault(f'gripper did not close within {self.params.close_timeout_s:g} s '
                                            f'(position {self.servo.present_position})'))
        if self.hold_active and self._hold_until_s is not None and now_s >= self._hold_until_s:
            self.hold_active = False
            self._hold_until_s = None
            actions.hold_position = False
        return actions

    @property
    def is_open(self) -> bool:
        """The servo read back open (and is healthy)."""
        return self.servo.is_open and not self.servo.fault
