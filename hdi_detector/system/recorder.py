"""Record live topics into a rosbag2 bag (``ros2 bag record`` is not installed here), losing nothing it was sent.

Messages are taken raw (CDR) and written unchanged, never deserialised; the bag timestamp is the node's clock at
reception, i.e. sim time (the newest /clock) when the node runs with ``use_sim_time``.

Lossless under a competing load: each topic is subscribed with the publisher's reliability (best effort for the
sensor-data streams, reliable for the rest) and a deep queue (``queue_depth`` messages, 20 s of the 1 kHz IMU by
default), so a recorder descheduled for seconds loses nothing: DDS keeps receiving into the queues in its own
threads, and the loop here takes every queued message of every topic per wake-up (a wait set over the recorded
topics, not one executor turn per message, which costs several times the CPU at kHz rates). On SIGINT/SIGTERM it
first takes what is still queued (until ``drain_s`` passes with nothing new), then closes the bag, and logs per
topic the messages received and those the writers sent before it was matched to them (``received {json}``, from
the DDS sequence numbers), to be checked against the publishers' ``published`` counts.
"""
from __future__ import annotations

import json
import signal
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data

from hdi_detector.rosio.bag import BagError, BagWriter
from hdi_detector.nodes.lockstep import Participant
from hdi_detector.rosio.stamps import header_stamp_ns, time_ns
from hdi_detector.nodes.parameters import param
from hdi_detector.system.playback import message_class
from hdi_detector.rosio.topics import ALL_TOPICS, BEST_EFFORT_TOPICS, LATCHED_TOPICS

DEFAULT_QUEUE_DEPTH = 20000
# Lock-step: recorded, but not waited for per step. The gripper's state follows the servo's read-backs (hardware in
# the loop, wall time; sent from before sim time starts, so a stamp the recorder was never sent could hold the
# first step), and sim_node already waits for it by sequence number; control/hold_position has no stamp.
LOCKSTEP_UNGATED = ('/gripper/state', '/control/hold_position')
WAIT_TIMEOUT_NS = 50_000_000


def _has_header(cls: type) -> bool:
    """True when the message type's first field is a std_msgs/Header (its raw form then starts with the stamp)."""
    fields = cls.get_fields_and_field_types()
    return bool(fields) and next(iter(fields.items())) == ('header', 'std_msgs/Header')


def record_qos(topic: str, depth: int = DEFAULT_QUEUE_DEPTH) -> QoSProfile:
    """The recorder's QoS for ``topic``: the publisher's reliability, a deep queue."""
    reliability = (qos_profile_sensor_data.reliability if topic in BEST_EFFORT_TOPICS else ReliabilityPolicy.RELIABLE)
    durability = DurabilityPolicy.TRANSIENT_LOCAL if topic in LATCHED_TOPICS else DurabilityPolicy.VOLATILE
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth, reliability=reliability, durability=durability)


class BagRecorder:
    """Subscribes ``topics`` on ``node`` and writes every message to a new bag at ``path``.

    Served either by an executor (each message a callback) or, faster, by :meth:`take_all` in a loop of the
    caller's that waits on :attr:`subscriptions`."""

    def __init__(self, node: Node, path: Path, topics: dict[str, str] | None = None,
                 storage: str = 'mcap', queue_depth: int = DEFAULT_QUEUE_DEPTH) -> None:
        self.node = node
        self.topics = dict(ALL_TOPICS if topics is None else topics)
        self.writer = BagWriter(path, storage=storage)
        self.writer.open()
        self.counts = {t: 0 for t in self.topics}
        # Per topic: the DDS sequence number of the newest message received, and how many messages the writers sent
        # before the first one received (before this recorder was matched to them: never sent to it, so not lost).
        self.last_seq: dict[str, int] = {}
        self.before_match = {t: 0 for t in self.topics}
        self._subs: dict[str, object] = {}
        self.clock_ns: int | None = None   # the newest /clock, when the caller tracks it (see take_all)
        # Lock-step (a participant): what was taken, per topic, by header stamp (None: a type without a header).
        self.on_take: Callable[[str, int | None], None] | None = None
        self._stamped = {t for t, ty in self.topics.items() if _has_header(message_class(ty))}
        for topic, msgtype in self.topics.items():
            self.writer.add_topic('/' + topic, msgtype)
            self._subs[topic] = node.create_subscription(
                message_class(msgtype), topic, self._callback(topic, msgtype), record_qos(topic, queue_depth), raw=True)

    def _now_ns(self) -> int:
        return self.clock_ns if self.clock_ns is not None else self.node.get_clock().now().nanoseconds

    def _callback(self, topic: str, msgtype: str):
        name = '/' + topic

        def write(data: bytes) -> None:
            self.writer.write(name, msgtype, data, self._now_ns())
            self.counts[topic] += 1
            if self.on_take is not None:   # an executor turn took it (see take_all)
                self.on_take(name, header_stamp_ns(data) if topic in self._stamped else None)
        return write

    @property
    def subscriptions(self) -> list:
        """The recorded topics' subscriptions."""
        return list(self._subs.values())

    def take_all(self, limit_per_topic: int = 5000) -> int:
        """Take and write every queued message of every topic (up to ``limit_per_topic`` each); how many."""
        n = 0
        for topic, sub in self._subs.items():
            name, msgtype, write = '/' + topic, self.topics[topic], self.writer.write
            handle = sub.handle
            k = 0
            with handle:
                while k < limit_per_topic:
                    got = handle.take_message(sub.msg_type, True)
                    if got is None:
                        break
                    write(name, msgtype, got[0], self._now_ns())
                    self._sequence(topic, got[1].get('publication_sequence_number'))
                    if self.on_take is not None:
                        self.on_take(name, header_stamp_ns(got[0]) if topic in self._stamped else None)
                    k += 1
            self.counts[topic] += k
            n += k
        return n

    def _sequence(self, topic: str, seq: int | None) -> None:
        if not seq:
            return
        last = self.last_seq.get(topic)
        if last is None or seq <= last:   # the first message of a writer (a restarted node's is numbered from 1)
            self.before_match[topic] += seq - 1
        self.last_seq[topic] = seq

    def report(self) -> dict[str, dict[str, int]]:
        """Per topic: messages received, and sent before this recorder was matched to their writer."""
        return {t: {'received': n, 'before_match': self.before_match[t]} for t, n in self.counts.items()}

    def unmatched(self, topics: list[str]) -> list[str]:
        """Those of ``topics`` (recorded ones) that no publisher is matched to yet: until a publisher has matched
        the recorder's subscription (DDS endpoint discovery, after the node names are known), its messages are
        not recorded."""
        return [t for t in topics if t not in self._subs or self._subs[t].get_publisher_count() == 0]

    def close(self) -> None:
        """Stop recording and finish the bag."""
        for sub in self._subs.values():
            self.node.destroy_subscription(sub)
        self._subs.clear()
        self.writer.close()


def record_until_stopped(node: Node, recorder: BagRecorder, stop: dict, use_sim_time: bool,
                         ready: tuple[list[str], str] | None = None, drain_s: float = 0.5,
                         participant: Participant | None = None) -> None:
    """Record until ``stop['flag']`` is set, then drain: take what is queued until ``drain_s`` passes with
    nothing new. ``ready = (topics, file)``: write ``file`` once those topics have matched publishers.
    ``participant`` (lock-step): acks what was taken after each pass, so sim time steps on, and a harness acts
    at a pause (stops a node), only once the record has the outputs of the step before."""
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
    from rosgraph_msgs.msg import Clock

    context = node.context
    executor = SingleThreadedExecutor(context=context)   # parameter services, one turn per loop
    executor.add_node(node)
    clock_sub = None
    if use_sim_time:
        # Bag time = the newest /clock, taken before each pass (the node's TimeSource would need executor turns).
        clock_sub = node.create_subscription(Clock, '/clock', lambda _msg: None, 10)
        recorder.clock_ns = 0
    subs = recorder.subscriptions + ([clock_sub] if clock_sub is not None else [])
    wait_set = _rclpy.WaitSet(len(subs), 0, 0, 0, 0, 0, context.handle)

    def take_clock() -> None:
        if clock_sub is None:
            return
        with clock_sub.handle:
            while (got := clock_sub.handle.take_message(Clock, False)) is not None:
                c = got[0].clock
                recorder.clock_ns = time_ns(c)

    quiet_since: float | None = None
    try:
        while True:
            if not stop['flag']:
                wait_set.clear_entities()
                for sub in subs:
                    wait_set.add_subscription(sub.handle)
                wait_set.wait(WAIT_TIMEOUT_NS)
            take_clock()
            got = recorder.take_all()
            if participant is not None:
                participant.flush()
            if ready is not None and not recorder.unmatched(ready[0]):
                Path(ready[1]).write_text('ready\n')
                node.get_logger().info(f'recording; publishers matched on {ready[0]}')
                ready = None
            executor.spin_once(timeout_sec=0.0)
            if stop['flag']:
                now = time.monotonic()
                if got:
                    quiet_since = now
                elif quiet_since is None:
                    quiet_since = now
                elif now - quiet_since >= drain_s:
                    return
                else:
                    time.sleep(0.02)
    finally:
        executor.remove_node(node)
        executor.shutdown()


@dataclass(frozen=True)
class RecorderParams:
    """recorder's parameters."""

    bag: str = param('', 'new bag folder to write')
    storage: str = param('mcap', "'mcap' or 'sqlite3'")
    topics: tuple[str, ...] = param(('',), 'topics to record (empty: all of the project topics)')
    wait_for_publishers: tuple[str, ...] = param(('',), 'recorded topics whose publishers must be matched before '
                                                 'ready_file is written')
    ready_file: str = param('', 'file written once every wait_for_publishers topic has a matched publisher (empty: '
                            'none)')
    queue_depth: int = param(DEFAULT_QUEUE_DEPTH, 'queue depth per recorded topic [messages]: how long the recorder '
                             'may be descheduled', (10, 1_000_000))


def main(args: list[str] | None = None) -> int:
    """``recorder``: record the project's topics into a new bag until Ctrl-C / SIGTERM.

        ros2 run hdi_detector recorder --ros-args -p bag:=out/flight -p use_sim_time:=true
    """
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    from hdi_detector.nodes.parameters import declare_parameters

    # Our own signal handlers: rclpy's would shut the context down at once, and with it the queues still to drain.
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    stop = {'flag': False}
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.update(flag=True))
    node = rclpy.create_node('recorder')
    p = declare_parameters(node, RecorderParams)
    bag, storage, ready_file, depth = p.bag, p.storage, p.ready_file, p.queue_depth
    topics = [t for t in p.topics if t]
    wait_for = [t.lstrip('/') for t in p.wait_for_publishers if t]
    if not bag:
        node.get_logger().error('parameter "bag" is empty')
        node.destroy_node()
        rclpy.try_shutdown()
        return 2
    unknown = [t for t in topics if t.lstrip('/') not in ALL_TOPICS]
    if unknown or storage not in ('mcap', 'sqlite3'):
        node.get_logger().error(f'unknown topics {unknown}; known: {sorted(ALL_TOPICS)}' if unknown else
                                f"storage must be 'mcap' or 'sqlite3', got {storage!r}")
        rclpy.try_shutdown()
        return 2
    selected = {t.lstrip('/'): ALL_TOPICS[t.lstrip('/')] for t in topics} if topics else None
    try:
        recorder = BagRecorder(node, Path(bag), selected, storage=storage, queue_depth=depth)
    except BagError as exc:   # the bag exists already (never overwritten), or cannot be created
        node.get_logger().error(str(exc))
        rclpy.try_shutdown()
        return 2
    use_sim_time = bool(node.get_parameter('use_sim_time').value)
    # Declares 'lockstep'; with lockstep:=true the recorder takes part, on the chain's outputs of each step.
    participant = Participant(node, ungated=LOCKSTEP_UNGATED)
    if participant.enabled:
        recorder.on_take = participant.note_stamp
    try:
        record_until_stopped(node, recorder, stop, use_sim_time, (wait_for, ready_file) if ready_file else None,
                             participant=participant if participant.enabled else None)
    finally:
        recorder.close()
        node.get_logger().info(f'recorded {sum(recorder.counts.values())} messages to {bag}: received '
                               f'{json.dumps(recorder.report(), sort_keys=True)}')
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
