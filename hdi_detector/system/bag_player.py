"""``bag_player``: publish a recorded bag into the live graph with ``/clock``.

    ros2 run hdi_detector bag_player --ros-args -p bag:=bags/pull -p rate:=1.0

Consumers run with ``use_sim_time:=true``; /clock carries the bag's record time. Messages are
published as recorded (raw CDR), so any type rclpy knows can be replayed.

With ``lockstep:=true`` the bag is played the way sim_node flies in lock-step (hdi_detector.nodes.lockstep):
one feature step (``lockstep_step_s``) of messages at a time, in the offline evaluation's merge order (header
stamp; ties setpoint, motor commands, mocap, IMU), then /clock at the step's end, and the next step only once the
nodes started with ``lockstep:=true`` have consumed it. The live nodes then process exactly what the offline
path processes, in the same order, whatever the load (every played topic needs a std_msgs/Header).
"""
from __future__ import annotations

import sys
import time
from dataclasses import dataclass

import rclpy
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock

from hdi_detector.rosio.bag import BagError, bag_topics, iter_messages
from hdi_detector.nodes import lockstep as ls
from hdi_detector.nodes.parameters import declare_parameters, param
from hdi_detector.rosio.stamps import header_stamp_ns, set_time_ns
from hdi_detector.system.playback import Pacer, lockstep_batches, message_class
from hdi_detector.rosio.topics import BEST_EFFORT_TOPICS

EXIT_LOCKSTEP_TIMEOUT = 3


class LockstepTimeout(RuntimeError):
    """A lock-step batch was not consumed in time."""


@dataclass(frozen=True)
class BagPlayerParams:
    """bag_player's parameters."""

    bag: str = param('', 'path of the rosbag2 bag folder')
    rate: float = param(1.0, 'playback speed relative to real time', (0.01, 1000.0))
    topics: tuple[str, ...] = param(('',), 'topics to play; empty = all')
    publish_clock: bool = param(True, 'publish /clock from bag time')
    start_delay_s: float = param(1.0, 'wait before the first message, so subscribers are discovered', (0.0, 60.0))
    wait_for_subscribers: tuple[str, ...] = param(('',), 'topics that must have a subscriber before playback starts '
                                                  '(empty: do not wait)')
    wait_timeout_s: float = param(30.0, 'give up waiting for subscribers after this long [s]', (0.0, 600.0))
    lockstep: bool = param(False, 'play one lockstep_step_s of messages at a time, in the offline merge order, each '
                           'once the nodes with lockstep:=true have consumed the last (see the module docstring)')
    lockstep_step_s: float = param(ls.STEP_S, 'bag time per lock-step batch [s] (the feature step)', (0.0005, 1.0))
    lockstep_timeout_s: float = param(ls.TIMEOUT_S, 'wall time a batch may wait for the participants before playback fails '
                                      '(exit status 3) [s]', (0.1, 3600.0))
    lockstep_participants: tuple[str, ...] = param(('',), "nodes (e.g. '/estimator_node') whose first ack playback "
                                                   'waits for')


class BagPlayer(Node):
    """Node that owns one publisher per replayed topic, plus /clock."""

    parameter_types = (BagPlayerParams,)

    def __init__(self, **kwargs) -> None:
        """Declare the parameters (extra kwargs go to rclpy Node)."""
        super().__init__('bag_player', **kwargs)
        self.params = p = declare_parameters(self, BagPlayerParams)
        self.bag, self.rate, self.topics = p.bag, p.rate, [t for t in p.topics if t]
        self.publish_clock, self.start_delay_s = p.publish_clock, p.start_delay_s
        self._pubs: dict[str, object] = {}
        self._clock_pub = self.create_publisher(Clock, '/clock', 10) if self.publish_clock else None
        self.published = 0
        self.resender: ls.Resender | None = None   # lock-step: samples sent again after a stall (best-effort loss)

    def publisher_for(self, topic: str, msgtype: str):
        """Create (once) the publisher of a replayed topic, deep queue for bursts; best effort where the live
        publisher is (sensor data): a reliable writer's burst to a best-effort reader loses samples that arrive
        out of order (seen: 92 % of the IMU in lock-step bursts), the sensor-data writer's does not."""
        if topic not in self._pubs:
            best_effort = topic.lstrip('/') in BEST_EFFORT_TOPICS
            qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.BEST_EFFORT if best_effort
                             else ReliabilityPolicy.RELIABLE)
            self._pubs[topic] = self.create_publisher(message_class(msgtype), topic, qos)
        return self._pubs[topic]

    def _wait_for_subscribers(self) -> None:
        """Block (before playback, not in a callback) until the named topics are subscribed, or time out."""
        wanted = ['/' + t.lstrip('/') for t in self.params.wait_for_subscribers if t]
        deadline = time.monotonic() + self.params.wait_timeout_s
        while wanted and time.monotonic() < deadline:
            missing = [t for t in wanted if t not in self._pubs or self._pubs[t].get_subscription_count() == 0]
            if not missing:
                return
            time.sleep(0.05)
        if wanted:
            self.get_logger().warning(f'playing although nobody subscribed to {missing} yet')

    def play(self) -> int:
        """Publish the whole bag, paced in wall time; returns the number of messages published."""
        if not self.bag:
            raise BagError('parameter "bag" is empty: give the bag folder, e.g. -p bag:=bags/pull')
        for topic, msgtype in bag_topics(self.bag).items():
            if not self.topics or topic in {t.lstrip('/') for t in self.topics}:
                self.publisher_for('/' + topic, msgtype)
        self._wait_for_subscribers()
        messages = iter_messages(self.bag, self.topics)
        if self.params.lockstep:
            return self._play_lockstep(messages)
        pacer = None
        for rec in messages:
            pub = self.publisher_for(rec.topic, rec.msgtype)
            if pacer is None:
                time.sleep(self.start_delay_s)
                pacer = Pacer(rec.stamp_ns, time.monotonic(), self.rate)
            delay = pacer.due_wall_s(rec.stamp_ns) - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            if self._clock_pub is not None:
                clock = Clock()
                set_time_ns(clock.clock, rec.stamp_ns)
                self._clock_pub.publish(clock)
            pub.publish(rec.data)
            self.published += 1
        return self.published

    def _play_lockstep(self, messages) -> int:
        from rclpy.executors import SingleThreadedExecutor

        barrier = ls.Barrier()
        timeout_s = self.params.lockstep_timeout_s
        expected = [n for n in self.params.lockstep_participants if n]
        self.create_subscription(ls.ack_type(), ls.ACK_TOPIC, lambda m: barrier.on_ack(ls.ack_from_msg(m)),
                                 ls.ack_qos(reader=True))
        executor = SingleThreadedExecutor(context=self.context)
        executor.add_node(self)

        def wait(done, what) -> None:
            deadline = time.monotonic() + timeout_s
            while not done():
                if time.monotonic() > deadline:
                    raise LockstepTimeout(f'{what()} after {timeout_s:g} s; participants reported '
                                          f'{ {n: a.to_pairs() for n, a in barrier.acks.items()} }')
                executor.spin_once(timeout_sec=0.01)

        try:
            wait(lambda: all(n in barrier.acks for n in expected),
                 lambda: f'participants {[n for n in expected if n not in barrier.acks]} never announced themselves')
            graph = ls.graph_counts(self)
            wait(lambda: not barrier.link_blockers(graph, ls.own_endpoints(self)),
                 lambda: f'links not matched: {barrier.link_blockers(graph, ls.own_endpoints(self))}')
            time.sleep(self.start_delay_s)
            step_ns = int(round(self.params.lockstep_step_s * 1e9))
            clock = Clock()
            self.resender = resender = ls.Resender('/' + t for t in BEST_EFFORT_TOPICS)
            for boundary_ns, batch in lockstep_batches(messages, step_ns):
                resender.start_batch(time.monotonic())
                for rec in batch:
                    topic, stamp = '/' + rec.topic.lstrip('/'), header_stamp_ns(rec.data)
                    self.publisher_for(rec.topic, rec.msgtype).publish(rec.data)
                    barrier.published(topic, stamp)
                    resender.keep(topic, stamp, rec.data)
                    self.published += 1
                if self._clock_pub is not None:
                    set_time_ns(clock.clock, boundary_ns)
                    self._clock_pub.publish(clock)
                wait(lambda: self._consumed_or_resent(barrier, resender),
                     lambda: f'batch at {boundary_ns * 1e-9:.3f} s not consumed: {barrier.blockers()}')
        finally:
            executor.remove_node(self)
            executor.shutdown()
        return self.published

    def _consumed_or_resent(self, barrier: ls.Barrier, resender: ls.Resender) -> bool:
        """True once the batch is consumed; else publish again what :class:`lockstep.Resender` says is due."""
        blockers = barrier.blockers()
        if not blockers:
            return True
        again = resender.due(barrier.lacking(), time.monotonic())
        pubs = {'/' + t.lstrip('/'): pub for t, pub in self._pubs.items()}
        for topic, data in again:
            pubs[topic].publish(data)
        if again:
            self.get_logger().warning(f'lock-step: resent {len(again)} sample(s) of a stalled batch: {blockers}')
        return False


def main(args: list[str] | None = None) -> int:
    """Entry point of ``ros2 run hdi_detector bag_player``."""
    rclpy.init(args=args)
    node = None
    code = 0
    try:
        node = BagPlayer()
        count = node.play()
        node.get_logger().info(f'played {count} messages from {node.bag} at rate {node.rate}'
                               + (f'; resent {node.resender.resent} after lock-step stalls' if node.resender else ''))
        time.sleep(0.2)  # let the last messages leave before the publishers go away
    except BagError as err:
        (node.get_logger().error(str(err)) if node else print(err, file=sys.stderr))
        code = 2
    except LockstepTimeout as err:
        node.get_logger().error(f'lock-step: {err}')
        code = EXIT_LOCKSTEP_TIMEOUT
    except KeyboardInterrupt:
        pass
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return code


if __name__ == '__main__':
    sys.exit(main())
