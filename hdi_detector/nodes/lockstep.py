"""Lock-step simulation (as PX4 SITL runs lock-step with its simulator): the protocol between sim_node and the
onboard nodes, so that sim time advances only when the onboard chain has consumed the previous step.

Every node started through :func:`hdi_detector.nodes.node_main.run_node` counts what it publishes per topic (the
summary line's ``published``) and gets a :class:`Participant`; with ``lockstep:=true`` (also the recorder's) it
records the newest header stamp taken per input and published per output, and after each burst of work publishes
them on ``/lockstep/ack`` (diagnostic_msgs/DiagnosticStatus: name = node, hardware_id = incarnation, values =
``i:`` / ``o:<topic>`` stamps [ns], ``n:`` output counts, ``m:`` / ``p:`` publishers heard / subscriptions reached).

sim_node (``lockstep:=true``) publishes the sensors of one feature step (10 physics steps at 1 kHz for 100 Hz
features) as a batch, then /clock, and steps on only when :class:`Barrier` says the batch is consumed:

* every participant has taken, on every input topic, a message at least as new as the newest one its producers
  (the simulator, or participants by their acks) have published since it joined: the estimator has the batch's
  IMU and mocap, the feature node the estimator's state, the detector the features, the gripper the detection.
  Stamps, not counts, so a step that produces nothing (an IMU outage: no state, no features) is no special
  case: a stream that publishes nothing asks nothing;
* after a participant joined or left, every link among the participants and sim_node is matched on both sides
  (:meth:`Barrier.link_blockers`), so a restarted node gets the first step after it joined, not a later one;
  its /clock subscription counts as such a link (a node that has not heard /clock yet would judge the step's
  stamps against time 0 and refuse them as from the future);
* a producer publishes a stalled batch's best-effort samples a participant lacks again (:class:`Resender`): the
  sensor streams are best effort, as on the vehicle, and DDS drops one now and then (after matching, under load);
* sim_node has received every message the participants say they published to it (gripper/state,
  control/hold_position: the count of messages the participant published, against the DDS sequence number of the
  newest one received, so messages sent before sim_node matched ask nothing; a topic is waited for from its first
  message received on), so a hold or a release enters the physics at the step after the detection that caused it.

A participant that leaves the graph is forgotten; a new incarnation is waited for on what is published after it
announced itself. :class:`Ack`, :class:`Barrier`, :class:`Resender` are pure logic (no rclpy).
"""
from __future__ import annotations

import os
import threading
import time
import uuid
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from typing import Any

from hdi_detector.nodes.parameters import declare_parameters, param
from hdi_detector.rosio.stamps import msg_stamp_ns

ACK_TOPIC = '/lockstep/ack'
RESUME_TOPIC = '/lockstep/resume'
PAUSED_TOPIC = '/lockstep/paused'   # sim_node: the instant it holds at, once the step before it is consumed
LEFT_TOPIC = '/lockstep/left'   # std_msgs/String: a harness stopped this participant (no wait for the graph to see it)
CLOCK_TOPIC = '/clock'
PARAM = 'lockstep'
REANNOUNCE_S = 1.0
STEP_S = 0.01        # default sim/bag time per batch: the feature step (100 Hz); sim_node's and bag_player's
TIMEOUT_S = 20.0     # default wall time a batch may wait for the participants (sim_node, bag_player)
RESEND_AFTER_S = 1.0  # wall time a batch waits before its producer sends the lacking best-effort samples again
# Not data-flow links of the lock-step: infrastructure topics every node has.
_IGNORED_TOPICS = frozenset({'/rosout', '/parameter_events', CLOCK_TOPIC, ACK_TOPIC, RESUME_TOPIC, PAUSED_TOPIC, LEFT_TOPIC})


@dataclass
class Ack:
    """What one participant reported: newest stamps taken per input topic, published per output topic [ns]."""

    node: str
    incarnation: str
    in_stamp_ns: dict[str, int] = field(default_factory=dict)
    out_stamp_ns: dict[str, int] = field(default_factory=dict)
    out_count: dict[str, int] = field(default_factory=dict)
    matched: dict[str, int] = field(default_factory=dict)   # input topic -> publishers matched to its subscription
    reaches: dict[str, int] = field(default_factory=dict)   # output topic -> subscriptions matched to its publisher

    def to_pairs(self) -> list[tuple[str, str]]:
        """Key/value strings of the wire form."""
        return ([(f'i:{t}', str(s)) for t, s in self.in_stamp_ns.items()]
                + [(f'o:{t}', str(s)) for t, s in self.out_stamp_ns.items()]
                + [(f'n:{t}', str(c)) for t, c in self.out_count.items()]
                + [(f'm:{t}', str(c)) for t, c in self.matched.items()]
                + [(f'p:{t}', str(c)) for t, c in self.reaches.items()])

    @classmethod
    def from_pairs(cls, node: str, incarnation: str, pairs: Iterable[tuple[str, str]]) -> 'Ack':
        """Parse the wire form; ValueError on a malformed entry."""
        ack = cls(node, incarnation)
        tables = {'i': ack.in_stamp_ns, 'o': ack.out_stamp_ns, 'n': ack.out_count, 'm': ack.matched,
                  'p': ack.reaches}
        for key, value in pairs:
            kind, sep, topic = key.partition(':')
            if not sep or kind not in tables or not topic:
                raise ValueError(f'lock-step ack entry {key!r} is not i:/o:/n:/m:/p:<topic>')
            tables[kind][topic] = int(value)
        return ack


class Barrier:
    """sim_node's side: is the last published batch consumed? (pure logic, no rclpy)."""

    def __init__(self, sim_inputs: Iterable[str] = ()) -> None:
        """``sim_inputs``: the topics sim_node subscribes to (fully qualified names)."""
        self.sim_inputs = frozenset(sim_inputs)
        self.acks: dict[str, Ack] = {}
        self._joined_after: dict[tuple[str, str], int] = {}   # (node, topic) -> newest stamp published before it
        self.sim_out_stamp_ns: dict[str, int] = {}
        self.sim_in_seq: dict[str, int] = {}
        self.restarts = 0

    def on_ack(self, ack: Ack) -> bool:
        """Take a participant's report; True when it is new (or a new incarnation) or its inputs changed."""
        old = self.acks.get(ack.node)
        new = old is None or old.incarnation != ack.incarnation
        known = set() if new else set(old.in_stamp_ns)
        added = [t for t in ack.in_stamp_ns if t not in known]
        # What was published before this participant (or this subscription of it) joined was never sent to it.
        for topic in added:
            self._joined_after[(ack.node, topic)] = self._newest_published(topic, ack.node) or -1
        self.acks[ack.node] = ack
        if old is not None and new:
            self.restarts += 1
        return new or bool(added) or (old is not None and set(old.in_stamp_ns) != set(ack.in_stamp_ns))

    def published(self, topic: str, stamp_ns: int) -> None:
        """The simulator published a message stamped ``stamp_ns`` on ``topic``."""
        if stamp_ns > self.sim_out_stamp_ns.get(topic, -1):
            self.sim_out_stamp_ns[topic] = stamp_ns

    def received(self, topic: str, sequence_number: int) -> None:
        """The simulator received the writer's message ``sequence_number`` (MessageInfo's, 1, 2, ... per writer;
        lower than before: a new writer) on ``topic``."""
        self.sim_in_seq[topic] = int(sequence_number)

    def forget(self, nodes: Iterable[str]) -> list[str]:
        """Drop participants (they left the graph); returns those dropped."""
        gone = [n for n in nodes if n in self.acks]
        for n in gone:
            del self.acks[n]
        return gone

    def link_blockers(self, graph: Callable[[str], tuple[int, int]], own: dict[str, tuple[int, int]]) -> list[str]:
        """Links not matched on both sides yet (every participant's subscription to every publisher of its topic
        the graph knows, every output publisher to every subscription; ``graph(topic)`` = (publishers,
        subscriptions) as the caller sees the graph, ``own`` the caller's endpoints, see :func:`own_endpoints`).
        A stream matched on the reader side only drops what is sent: checked at the start and after a join/leave."""
        out: list[str] = []
        # The caller's view of the graph must have caught up with the participants' own endpoints first: else a
        # publisher reaching every subscription the caller knows of may still miss a just restarted node's.
        consumers: dict[str, int] = {}
        producers: dict[str, int] = {}
        for ack in self.acks.values():
            for topic in ack.matched:
                consumers[topic] = consumers.get(topic, 0) + 1
            for topic in ack.reaches:
                producers[topic] = producers.get(topic, 0) + 1
        for topic, n in sorted(consumers.items()):
            if graph(topic)[1] < n:
                out.append(f'the graph shows {graph(topic)[1]} of {n} participants subscribed to {topic}')
        for topic, n in sorted(producers.items()):
            if graph(topic)[0] < n:
                out.append(f'the graph shows {graph(topic)[0]} of {n} participants publishing {topic}')
        for name, ack in [('sim_node', None)] + sorted(self.acks.items()):
            reaches = ack.reaches if ack else {t: c[0] for t, c in own.items() if c[0] >= 0}
            matched = ack.matched if ack else {t: c[1] for t, c in own.items() if c[1] >= 0}
            for topic, n in reaches.items():
                want = graph(topic)[1]
                if n < want:
                    out.append(f'{name} publishes {topic} to {n} of {want} subscriptions')
            for topic, n in matched.items():
                want = graph(topic)[0]
                if n < want:
                    out.append(f'{name} hears {topic} from {n} of {want} publishers')
        return out

    def _newest_published(self, topic: str, consumer: str) -> int | None:
        best = self.sim_out_stamp_ns.get(topic)
        for name, ack in self.acks.items():
            s = ack.out_stamp_ns.get(topic)
            if name != consumer and s is not None and (best is None or s > best):
                best = s
        return best

    def _behind(self) -> Iterator[tuple[str, str, int, int]]:
        """``(participant, topic, newest stamp it took, newest stamp published to it)`` for every input behind."""
        for name, ack in self.acks.items():
            for topic, have in ack.in_stamp_ns.items():
                want = self._newest_published(topic, name)
                if want is not None and have < want and want > self._joined_after.get((name, topic), -1):
                    yield name, topic, have, want

    def lacking(self) -> dict[str, int]:
        """The producer's topics some participant lacks: topic -> the oldest newest-stamp taken among those that
        lack it [ns] (what a resend must cover: the samples stamped after it)."""
        out: dict[str, int] = {}
        for _name, topic, have, _want in self._behind():
            if topic in self.sim_out_stamp_ns:
                out[topic] = min(have, out.get(topic, have))
        return out

    def blockers(self) -> list[str]:
        """Why the batch is not consumed yet (empty: it is)."""
        out = [f'{name} has {topic} up to {have * 1e-9:.3f} s of {want * 1e-9:.3f} s'
               for name, topic, have, want in self._behind()]
        for topic in self.sim_inputs:
            got = self.sim_in_seq.get(topic)
            if got is None:
                continue   # nothing received from this writer yet (it published before sim_node matched it)
            sent = max((a.out_count.get(topic, 0) for a in self.acks.values()), default=0)
            if got < sent:
                out.append(f'sim_node received {topic} up to message {got} of {sent}')
        return out


class Resender:
    """A producer's side of a lost best-effort sample (sim_node, bag_player; pure logic): it keeps the batch's
    best-effort samples; once the batch has waited ``resend_after_s`` (wall) since it went out or the last resend,
    :meth:`due` gives back those a participant lacks (:meth:`Barrier.lacking`) to publish again."""

    def __init__(self, topics: Iterable[str], resend_after_s: float = RESEND_AFTER_S) -> None:
        """``topics``: the producer's best-effort topics (fully qualified)."""
        self.topics = frozenset(topics)
        self.resend_after_s = resend_after_s
        self.resent: dict[str, int] = {}
        self._batch: dict[str, list[tuple[int, Any]]] = {}
        self._since: float | None = None

    def start_batch(self, now_s: float) -> None:
        """A new batch goes out (forget the last one's samples)."""
        self._batch.clear()
        self._since = now_s

    def keep(self, topic: str, stamp_ns: int, sample: Any) -> None:
        """``sample`` (what the publisher takes: the serialised message) went out on ``topic`` in this batch."""
        if topic in self.topics:
            self._batch.setdefault(topic, []).append((stamp_ns, sample))

    def due(self, lacking: dict[str, int], now_s: float) -> list[tuple[str, Any]]:
        """What to publish again now: ``(topic, sample)`` in publication order ([] before ``resend_after_s``)."""
        if self._since is None or now_s - self._since < self.resend_after_s:
            return []
        self._since = now_s
        out = [(t, sample) for t in sorted(lacking) for stamp, sample in self._batch.get(t, ()) if stamp > lacking[t]]
        for t, _ in out:
            self.resent[t] = self.resent.get(t, 0) + 1
        return out


# Publications of this process per topic (one node per process), counted from before the node is built (node_main),
# so a count equals the writer's DDS sequence number: sim_node knows it has all a participant sent even if late.
_OUT_COUNT: dict[str, int] = {}
_OUT_STAMP_NS: dict[str, int] = {}
_PUB_TOPIC: dict[int, str] = {}
_STATE: dict[str, Any] = {'version': 0, 'installed': False}
_LOCK = threading.Lock()   # publishers may be called from a node's I/O thread (gripper)


def _count(topic: str, stamp: int | None) -> None:
    if topic in _IGNORED_TOPICS:
        return
    with _LOCK:
        _OUT_COUNT[topic] = _OUT_COUNT.get(topic, 0) + 1
        if stamp is not None and stamp > _OUT_STAMP_NS.get(topic, -1):
            _OUT_STAMP_NS[topic] = stamp
        _STATE['version'] += 1


def install_publication_counter() -> None:
    """Count every publication of this process per topic, with the newest header stamp (idempotent)."""
    if _STATE['installed']:
        return
    from rclpy.publisher import Publisher

    publish = Publisher.publish

    _STATE['publish'] = publish

    def counted(self: Any, msg: Any) -> None:
        publish(self, msg)
        _count(_PUB_TOPIC.get(id(self)) or _PUB_TOPIC.setdefault(id(self), self.topic_name), msg_stamp_ns(msg))
    Publisher.publish = counted
    _STATE['installed'] = True


def publish_serialised(pub: Any, msg: Any, data: bytes) -> None:
    """Publish ``msg`` as its serialised form ``data`` (serialised once, also for a bag), counted as ``msg``."""
    publish_again(pub, data)
    if _STATE['installed']:
        # rclpy's topic_name property costs more than the count: looked up once per publisher
        _count(_PUB_TOPIC.get(id(pub)) or _PUB_TOPIC.setdefault(id(pub), pub.topic_name), msg_stamp_ns(msg))


def publish_again(pub: Any, sample: Any) -> None:
    """Publish ``sample`` (a message, or its serialised bytes) on ``pub`` once more without counting it: the
    counts are messages, a resend is a copy (a producer's own bag, wrapping ``pub.publish``, keeps one too)."""
    from rclpy.publisher import Publisher
    _STATE.get('publish', Publisher.publish)(pub, sample)


def reset_publication_counts() -> None:
    """Forget the counts (a new node in this process: the tests run several)."""
    with _LOCK:
        _OUT_COUNT.clear()
        _OUT_STAMP_NS.clear()
        _PUB_TOPIC.clear()


def published_counts() -> dict[str, int]:
    """Messages this process published per topic so far."""
    with _LOCK:
        return dict(_OUT_COUNT)


def published_stamps_ns() -> dict[str, int]:
    """The newest header stamp this process published per topic [ns] (the live table, not a copy)."""
    return _OUT_STAMP_NS


@dataclass(frozen=True)
class ParticipantParams:
    """The ``lockstep`` parameter node_main's :class:`Participant` declares on every node that has none."""

    lockstep: bool = param(False, 'Take part in lock-step simulation: report what this node consumed and published '
                           f'on {ACK_TOPIC}, so sim_node steps only when the chain has consumed the last step',
                           read_only=True)


class Participant:
    """A node's side: with ``lockstep:=true`` records what it takes and publishes acks."""

    def __init__(self, node: Any, publish_acks: bool | None = None, ungated: Iterable[str] = ()) -> None:
        """Attach to ``node`` (after it created its endpoints). ``publish_acks`` None: the ``lockstep``
        parameter decides (declared here when the node has not declared it itself). ``ungated``: input topics
        the lock-step does not wait on for this node."""
        self.node = node
        self._ungated = frozenset(ungated)
        self.in_stamp_ns: dict[str, int] = {}
        self._in_version = 0
        self._acked_version = -1
        self._flushed_at = 0.0
        if getattr(node, 'is_lockstep_clock', False):
            publish_acks = False   # sim_node: the clock waits for the acks, it sends none
        if not node.has_parameter(PARAM):   # sim_node and bag_player declare their own
            declare_parameters(node, ParticipantParams)
        if publish_acks is None:
            publish_acks = bool(node.get_parameter(PARAM).value)
        self.enabled = bool(publish_acks)
        if self.enabled:
            install_publication_counter()
            self.incarnation = f'{os.getpid()}-{uuid.uuid4().hex[:8]}'
            self._ack_pub = node.create_publisher(ack_type(), ACK_TOPIC, ack_qos())
            self.name = node.get_fully_qualified_name()
            self.flush(force=True)   # the hello: sim_node waits for the expected participants before t = 0

    @property
    def version(self) -> int:
        """Changes whenever the node takes or publishes a message."""
        return self._in_version + _STATE['version']

    def _inputs(self) -> list[tuple[str, Any]]:
        """The node's data subscriptions now (a node may create and destroy some while it runs: sysid_node), each
        recording what it takes."""
        subs = [(sub.topic_name, sub) for sub in self.node.subscriptions]
        subs = [(t, sub) for t, sub in subs if t not in _IGNORED_TOPICS and t not in self._ungated]
        for topic, sub in subs:
            if not getattr(sub.callback, '_lockstep_noted', False):
                self._wrap_subscription(topic, sub)
        return subs

    def _wrap_subscription(self, topic: str, sub: Any) -> None:
        callback = sub.callback
        note = self.note_in

        def noted(msg: Any) -> None:
            note(topic, msg)
            callback(msg)
        noted.__wrapped__ = callback   # type: ignore[attr-defined]   (sensor_loop.drain calls the original)
        noted._lockstep_noted = True   # type: ignore[attr-defined]
        sub.callback = noted
        _TAKE_HOOKS[id(sub)] = lambda msg, t=topic: note(t, msg)

    def note_in(self, topic: str, msg: Any) -> None:
        """A message on ``topic`` is being handled."""
        self.note_stamp(topic, msg_stamp_ns(msg))

    def note_stamp(self, topic: str, s: int | None) -> None:
        """A message stamped ``s`` (None: no header) on ``topic`` is being handled (a raw reader's form)."""
        with _LOCK:
            if s is not None and s > self.in_stamp_ns.get(topic, -1):
                self.in_stamp_ns[topic] = s
            self._in_version += 1

    @property
    def dirty(self) -> bool:
        """Something was taken or published since the last ack."""
        return self.enabled and self.version != self._acked_version

    def ack(self) -> Ack:
        """The current report."""
        inputs = self._inputs()
        matched = {t: sub.get_publisher_count() for t, sub in inputs}
        # The node clock is a link too (unmatched, a restarted node refuses the first steps as future-stamped).
        matched.update((sub.topic_name, sub.get_publisher_count()) for sub in self.node.subscriptions
                       if sub.topic_name == CLOCK_TOPIC)
        reaches = {pub.topic_name: pub.get_subscription_count() for pub in self.node.publishers
                   if pub.topic_name not in _IGNORED_TOPICS}
        with _LOCK:
            # Every current input (-1: nothing taken yet, so sim_node waits for it from its first step on).
            taken = {t: self.in_stamp_ns.get(t, -1) for t, _ in inputs}
            # The counters are per process: only this node's topics (a test's process may hold other nodes).
            own = {pub.topic_name for pub in self.node.publishers}
            return Ack(self.name, self.incarnation, taken,
                       {t: s for t, s in _OUT_STAMP_NS.items() if t in own},
                       {t: n for t, n in _OUT_COUNT.items() if n and t in own}, matched, reaches)

    def flush(self, force: bool = False) -> None:
        """Publish an ack when something changed, or ``force``, or ``REANNOUNCE_S`` after the last one (found by a
        late sim_node even where DDS did not replay the transient-local ack)."""
        if not self.enabled:
            return
        now = time.monotonic()
        if not (force or self.dirty or now - self._flushed_at >= REANNOUNCE_S):
            return
        self._flushed_at = now
        from diagnostic_msgs.msg import KeyValue
        version = self.version
        ack = self.ack()
        msg = ack_type()(name=ack.node, hardware_id=ack.incarnation,
                         values=[KeyValue(key=k, value=v) for k, v in ack.to_pairs()])
        self._ack_pub.publish(msg)
        self._acked_version = version


# take() of sensor_loop calls the hook of a lock-step subscription (the estimator takes messages itself).
_TAKE_HOOKS: dict[int, Callable[[Any], None]] = {}


def take_hook(sub: Any) -> Callable[[Any], None] | None:
    """The recording hook of ``sub`` (None when it takes no part in a lock-step)."""
    return _TAKE_HOOKS.get(id(sub)) if _TAKE_HOOKS else None


def ack_type() -> type:
    """The ack's message type (diagnostic_msgs/DiagnosticStatus)."""
    from diagnostic_msgs.msg import DiagnosticStatus
    return DiagnosticStatus


def ack_qos(reader: bool = False) -> Any:
    """Reliable, transient local (a late sim_node still gets each ack). A writer keeps its newest ack only; a
    reader's queue is shared by every writer of the unkeyed topic, so it is deep (depth 1 loses simultaneous acks)."""
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    return QoSProfile(depth=100 if reader else 1, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL)


def resume_qos(depth: int = 1) -> Any:
    """Reliable, transient local: the last resume reaches a sim_node that matched after it was sent."""
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    return QoSProfile(depth=depth, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)


def own_endpoints(node: Any) -> dict[str, tuple[int, int]]:
    """``node``'s data endpoints for :meth:`Barrier.link_blockers`: topic -> (subscriptions its publisher reaches
    or -1, publishers its subscription hears or -1)."""
    own: dict[str, tuple[int, int]] = {}
    for pub in node.publishers:
        if pub.topic_name not in _IGNORED_TOPICS or pub.topic_name == CLOCK_TOPIC:
            own[pub.topic_name] = (pub.get_subscription_count(), -1)
    for sub in node.subscriptions:
        if sub.topic_name not in _IGNORED_TOPICS:
            own[sub.topic_name] = (own.get(sub.topic_name, (-1, -1))[0], sub.get_publisher_count())
    return own


def graph_counts(node: Any) -> Callable[[str], tuple[int, int]]:
    """``topic -> (publishers, subscriptions)`` in the graph as ``node`` sees it."""
    return lambda topic: (node.count_publishers(topic), node.count_subscribers(topic))


def ack_from_msg(msg: Any) -> Ack:
    """Parse a DiagnosticStatus ack (ValueError when malformed)."""
    return Ack.from_pairs(msg.name, msg.hardware_id, ((kv.key, kv.value) for kv in msg.values))


def spin_acking(node: Any, participant: Participant, max_burst: int = 100) -> None:
    """rclpy.spin for a lock-step participant served by the executor: after each burst of callbacks (until one
    changes nothing the participant records), publish one ack."""
    from rclpy.executors import SingleThreadedExecutor

    executor = SingleThreadedExecutor(context=node.context)
    executor.add_node(node)
    try:
        while node.context.ok():
            executor.spin_once(timeout_sec=0.05)   # bounded: a shutdown requested by a signal handler is seen
            if participant.dirty:
                for _ in range(max_burst):
                    before = participant.version
                    executor.spin_once(timeout_sec=0.0)
                    if participant.version == before:
                        break
            participant.flush()
    finally:
        executor.remove_node(node)
        executor.shutdown()
