"""sim_node's lock-step mode (see hdi_detector.nodes.lockstep for the protocol, nodes.sim_params for the parameters).

A mixin of :class:`hdi_detector.nodes.sim_node.SimNode`: the batch stepping, the barrier's inputs (acks,
resume, the counted inputs of sim_node), pauses, the loud failure when a batch is not consumed in time.
"""
from __future__ import annotations

import time

from std_msgs.msg import Float64, String

from hdi_detector.nodes import lockstep
from hdi_detector.nodes.sim_params import SimNodeParams
from hdi_detector.rosio.topics import BEST_EFFORT_TOPICS

EXIT_LOCKSTEP_TIMEOUT = 3
LOCKSTEP_GRAPH_CHECK_S = 0.1   # wall period of the "has a participant left?" check while a batch waits
LOCKSTEP_MAX_BATCHES_PER_CALL = 20


class LockstepStepping:
    """Lock-step stepping for sim_node (expects the SimNode attributes: sim, rtf, stop_at_end, _wait_for, ...)."""

    def _lockstep_from(self, p: SimNodeParams) -> None:
        """The lock-step parameters (declared by sim_node with the others)."""
        self.lockstep, self.lockstep_step_s = p.lockstep, p.lockstep_step_s
        self.lockstep_timeout_s = p.lockstep_timeout_s
        self._ls_expected = [n.strip() for n in p.lockstep_participants if n.strip()]
        self.lockstep_pause_timeout_s = p.lockstep_pause_timeout_s
        self._pause_at_s = sorted(t for t in p.pause_at_s if t >= 0.0)

    def _init_lockstep(self, inputs: list) -> None:
        """Barrier and lock-step state; ``inputs``: sim_node's subscriptions the participants publish to."""
        self._barrier = lockstep.Barrier(sub.topic_name for sub in inputs)
        self._resender = lockstep.Resender(pub.topic_name for pub in self.publishers
                                           if pub.topic_name.lstrip('/') in BEST_EFFORT_TOPICS)
        if self.lockstep:
            for sub in inputs:   # count what arrives (the participants say what they sent), then try to step on
                sub.callback = self._counted(sub.topic_name, sub.callback)
            self._ack_sub = self.create_subscription(lockstep.ack_type(), lockstep.ACK_TOPIC, self._on_ack,
                                                     lockstep.ack_qos(reader=True))
            self.create_subscription(Float64, lockstep.RESUME_TOPIC, self._on_resume, lockstep.resume_qos())
            self._pub_paused = self.create_publisher(Float64, lockstep.PAUSED_TOPIC, lockstep.resume_qos())
            # A harness that stopped a participant says so: DDS discovery once took over 20 s to show it gone.
            self.create_subscription(String, lockstep.LEFT_TOPIC, self._on_left, lockstep.resume_qos(depth=20))

        # Lock-step state: the batch waiting to be consumed (wall time it was published), pauses, statistics.
        self._ls_started = False
        self._ls_pending_since: float | None = None
        self._ls_resumed_to = -1.0
        self._ls_paused_since: float | None = None
        self._ls_graph_check = 0.0
        self._ls_t0_wall = 0.0
        self._ls_k0 = 0
        self._ls_joining = True        # links to check before the next batch (at the start, after a join or leave)
        self._ls_join_since: float | None = None
        self.lockstep_batches = 0
        self.lockstep_wait_s = 0.0
        self.lockstep_left: list[str] = []
        self._ls_stats_wait = 0.0
        self._batch_out: list | None = None   # (publisher, message, serialised) of the batch being stepped

    def _counted(self, topic: str, callback):
        def counted(msg, info) -> None:
            self._barrier.received(topic, info.get('publication_sequence_number') or 0)
            callback(msg)
            self._advance()
        return counted

    def _on_ack(self, msg) -> None:
        # Take every queued ack in this one callback (a participant's newest supersedes its older ones), so the
        # barrier is judged once per burst, not once per executor turn (an executor turn per ack cost sim_node
        # more CPU than its physics).
        sub = self._ack_sub
        while msg is not None:
            self._take_ack(msg)
            with sub.handle:
                got = sub.handle.take_message(sub.msg_type, sub.raw)
            msg = got[0] if got is not None else None
        self._advance()

    def _take_ack(self, msg) -> None:
        try:
            ack = lockstep.ack_from_msg(msg)
        except ValueError as exc:
            self._reject('lockstep_ack', str(exc))
            return
        known = ack.node in self._barrier.acks and self._barrier.acks[ack.node].incarnation == ack.incarnation
        if self._barrier.on_ack(ack):
            self._ls_joining = True
            if not known:
                self.get_logger().info(f'lock-step participant {ack.node} ({ack.incarnation}) at '
                                       f't={self.sim.t_s:.3f} s')

    def _on_left(self, msg: String) -> None:
        for name in self._barrier.forget([msg.data]):
            self._ls_joining = True
            self.lockstep_left.append(name)
            self.get_logger().info(f'lock-step participant {name} stopped at t={self.sim.t_s:.3f} s')
        self._advance()

    def _on_resume(self, msg: Float64) -> None:
        if msg.data > self._ls_resumed_to:
            self._ls_resumed_to = float(msg.data)
        self._advance()

    def _lockstep_fail(self, what: str) -> None:
        acks = {n: a.to_pairs() for n, a in self._barrier.acks.items()}
        self.get_logger().error(f'lock-step: {what} at t={self.sim.t_s:.3f} s after {self.lockstep_timeout_s:g} s of '
                                f'wall time; participants reported {acks}; sim_node published '
                                f'{self._barrier.sim_out_stamp_ns}, received up to {self._barrier.sim_in_seq}')
        raise SystemExit(EXIT_LOCKSTEP_TIMEOUT)

    def _forget_departed(self, now: float) -> None:
        """Participants no longer in the graph (stopped, crashed) are not waited for."""
        if now - self._ls_graph_check < LOCKSTEP_GRAPH_CHECK_S:
            return
        self._ls_graph_check = now
        present = {(ns.rstrip('/') + '/' + n) for n, ns in self.get_node_names_and_namespaces()}
        gone = self._barrier.forget([n for n in self._barrier.acks if n not in present])
        self._ls_joining = self._ls_joining or bool(gone)
        for name in gone:
            self.lockstep_left.append(name)
            self.get_logger().info(f'lock-step participant {name} left the graph at t={self.sim.t_s:.3f} s')

    def _tick_lockstep(self) -> None:
        now = time.monotonic()
        if not self._ls_started:
            if self._wait_for and self._waiting(now):
                return
            missing = [n for n in self._ls_expected if n not in self._barrier.acks]
            if missing:
                if now - self._wait_started > self.wait_timeout_s + self.lockstep_timeout_s:
                    self._lockstep_fail(f'participants {missing} never announced themselves')
                return
            # What this node published, per topic (node_main's participant counts and stamps every publication).
            self._barrier.sim_out_stamp_ns = lockstep.published_stamps_ns()
            self._ls_started = True
            self._ls_t0_wall = now
            self._stats_wall, self._stats_cpu, self._stats_sim = now, time.process_time(), self.sim.t_s
            self.get_logger().info(f'lock-step: starting sim time with participants {sorted(self._barrier.acks)}')
        self._advance()

    def _advance(self) -> None:
        """Lock-step: publish the next batch whenever the last one is consumed (and no pause holds)."""
        if not self._ls_started:
            return
        sim = self.sim
        now = time.monotonic()
        for _ in range(LOCKSTEP_MAX_BATCHES_PER_CALL):
            if self._ls_pending_since is not None:
                blockers = self._barrier.blockers()
                if blockers:
                    waited = now - self._ls_pending_since
                    if waited > LOCKSTEP_GRAPH_CHECK_S:
                        self._forget_departed(now)
                        blockers = self._barrier.blockers()
                    if blockers:
                        if waited > self.lockstep_timeout_s:
                            self._lockstep_fail(f'batch not consumed: {blockers}')
                        self._resend(now, blockers)
                        return
                self.lockstep_wait_s += now - self._ls_pending_since
                self._ls_pending_since = None
            if self._pause_at_s and sim.t_s >= self._pause_at_s[0] - 0.5 * sim.dt_s:
                if self._ls_resumed_to < self._pause_at_s[0] - 0.5 * sim.dt_s:
                    if self._ls_paused_since is None:
                        self._ls_paused_since = now
                        self._pub_paused.publish(Float64(data=float(sim.t_s)))   # the harness acts now
                        self.get_logger().info(f'lock-step: paused at t={sim.t_s:.3f} s for {lockstep.RESUME_TOPIC}')
                    elif now - self._ls_paused_since > self.lockstep_pause_timeout_s:
                        self._lockstep_fail(f'no {lockstep.RESUME_TOPIC} >= {self._pause_at_s[0]:g} s')
                    return
                self._pause_at_s.pop(0)
                self._ls_paused_since = None
                self._ls_t0_wall, self._ls_k0 = now, sim.k   # the pace restarts after a pause
            if self._ls_joining and not self._links_matched(now):
                return
            if self.stop_at_end and sim.t_s >= sim.scenario.duration_s - 0.5 * sim.dt_s:
                self._end(now)
                return
            # Pace: not faster than real_time_factor.
            if (sim.k - self._ls_k0) * sim.dt_s > (now - self._ls_t0_wall) * self.rtf:
                return
            self._publish_batch()
            now = time.monotonic()
            self._ls_pending_since = now
        self._stats(now)

    def _resend(self, now: float, blockers: list[str]) -> None:
        """A batch stalled on a best-effort sample a participant lacks: publish the samples again."""
        again = self._resender.due(self._barrier.lacking(), now)
        pubs = {pub.topic_name: pub for pub in self.publishers}
        for topic, data in again:
            lockstep.publish_again(pubs[topic], data)
        if again:
            self.get_logger().warning(f'lock-step: resent {len(again)} sample(s) at t={self.sim.t_s:.3f} s: '
                                      f'{blockers}')

    def _links_matched(self, now: float) -> bool:
        """After a participant joined or left: every link among the participants and sim_node matched both ways."""
        blockers = self._barrier.link_blockers(lockstep.graph_counts(self), lockstep.own_endpoints(self))
        if blockers:
            if self._ls_join_since is None:
                self._ls_join_since = now
            elif now - self._ls_join_since > self.lockstep_timeout_s:
                self._lockstep_fail(f'links not matched: {blockers}')
            self._forget_departed(now)
            return False
        if self._ls_join_since is not None and now - self._ls_join_since > 0.05:
            self.get_logger().info(f'lock-step: links matched after {now - self._ls_join_since:.2f} s at '
                                   f't={self.sim.t_s:.3f} s')
        self._ls_joining, self._ls_join_since = False, None
        return True

    def _publish_batch(self) -> None:
        sim = self.sim
        n = max(1, int(round(self.lockstep_step_s / sim.dt_s)))
        # The batch ends with the sensors stamped on a feature-step boundary (k = 0, n, 2n, ...): the IMU sample
        # that closes that step is in it, so its detection comes back before the next batch.
        self._resender.start_batch(time.monotonic())
        # The batch's publications wait until its physics is done (nothing the chain sends can enter it before),
        # then go out in one burst, in order, before /clock: the chain wakes once per batch, not once per sample.
        self._batch_out = []
        self._run_to(-(-sim.k // n) * n + 1)
        self.lockstep_batches += 1

    def _flush_batch(self) -> None:
        """Publish the batch's messages held by the publishers' wrappers (sim_node._record_publications)."""
        out, self._batch_out = self._batch_out, None
        for pub, msg, data in out or ():
            lockstep.publish_serialised(pub, msg, data)

    def summary(self) -> str:
        """The summary line logged on the way out."""
        text = f't={self.sim.t_s:.3f} s, {self.sim.k} physics steps, rejected {self.rejected}'
        if self.lockstep:
            text += (f'; lock-step: {self.lockstep_batches} batches, {self.lockstep_wait_s:.1f} s of wall time '
                     f'waiting for the participants, left {self.lockstep_left}, restarts {self._barrier.restarts}, '
                     f'resent {self._resender.resent}')
        else:
            text += f'; dropped steps {self.steps_dropped}'
        return text
