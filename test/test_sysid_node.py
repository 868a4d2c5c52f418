"""sysid_node over real DDS (loopback): refusal, a full MRFT run against a linear plant peer, G set on a feature node.

The plant peer (eq 11 with the Table 2 qdrone parameters) runs in this process and publishes /clock,
mocap/pose, odom and setpoint, and echoes what it applies on control/override_applied; sysid_node runs
as its own process with use_sim_time. Two ways to close the relay:
- on the vehicle (the default, ControllerOverride MODE_MRFT): the peer runs the relay itself on each
  sample (VehicleRelay, as sim_node does) and free-runs;
- on the node (relay_on_vehicle false): the peer steps in lock-step with the relay (one 4 ms step per
  ControllerOverride it receives, or after 50 ms of wall time without one), so the loop does not
  depend on the machine's load.
The full simulator over DDS is exercised by the system tests.
"""
from __future__ import annotations

import time

import numpy as np
import rclpy
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from rosgraph_msgs.msg import Clock
from std_srvs.srv import Trigger

import pytest

from hdi_detector.sysid import MrftConfig, PlantParams, PlatformParams, normalising_factor_g
from hdi_detector.sim.vehicle_relay import VehicleRelay
from hdi_detector.sysid.plant_model import LinearPlantBank
from hdi_detector.system.processes import NodeSpec, ProcessGroup, wait_for
from hdi_detector_msgs.msg import ControllerOverride, MotorCommands, SystemIdentification

QDRONE = PlantParams(0.1415, 0.2776, 0.0224, 0.0656)
TRAINED = PlatformParams(0.1415, 40.0, 18.0, 0.2776)
DT = 0.004
ALT = 1.0


class PlantPeer:
    """Linear z plant at hover, publishing sensor topics; obeys control/override."""

    def __init__(self, node, rng: np.random.Generator) -> None:
        self.node = node
        self.rng = rng
        self.plant = LinearPlantBank(QDRONE.k_eq, QDRONE.t1_s, QDRONE.t_prop_s, QDRONE.tau_s, DT)
        self.t_s = 1.0
        self.k = 0
        self.command = 0.0
        self.active = False
        self.awaiting = False
        self.last_pub_wall = 0.0
        self.overrides: list[ControllerOverride] = []
        self.clock_pub = node.create_publisher(Clock, '/clock', 10)
        self.mocap_pub = node.create_publisher(PoseStamped, 'mocap/pose', qos_profile_sensor_data)
        self.odom_pub = node.create_publisher(Odometry, 'odom', qos_profile_sensor_data)
        self.sp_pub = node.create_publisher(PoseStamped, 'setpoint', qos_profile_sensor_data)
        self.motor_pub = node.create_publisher(MotorCommands, 'motor_commands', qos_profile_sensor_data)
        node.create_subscription(ControllerOverride, 'control/override', self.on_override,
                                 QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE))
        self.applied_pub = node.create_publisher(ControllerOverride, 'control/override_applied', 50)
        self.vrelay = VehicleRelay()
        self.y_meas = 0.0
        self.running = False
        node.create_timer(0.002, self.on_timer)

    def echo(self) -> None:
        m = ControllerOverride()
        m.header.stamp.sec, m.header.stamp.nanosec = divmod(int(round(self.t_s * 1e9)), 10**9)
        m.active, m.command = self.active, self.command
        if self.vrelay.config is not None:   # as sim_node: the reports say which relay produced them
            m.mode, m.mrft_beta = ControllerOverride.MODE_MRFT, self.vrelay.config.beta
        self.applied_pub.publish(m)

    def on_override(self, m: ControllerOverride) -> None:
        self.overrides.append(m)
        if m.mode == ControllerOverride.MODE_MRFT:
            cfg = MrftConfig(h=m.command, beta=m.mrft_beta, noise_band=m.mrft_noise_band,
                             min_switch_interval_s=m.mrft_min_switch_interval_s) if m.active else None
            if self.vrelay.request(self.t_s, m.active, cfg, m.mrft_max_error) == 'stopped':
                self.active, self.command = False, 0.0
                self.echo()
            return
        self.active = m.active
        self.command = m.command if m.active else 0.0
        self.echo()
        if self.awaiting:
            self.awaiting = False
            self.step()

    def on_timer(self) -> None:
        if not self.running:
            return
        # Free-run (4 ms per tick) unless a relay reply is awaited; give up waiting after 50 ms.
        if not self.awaiting or time.monotonic() - self.last_pub_wall > 0.05:
            self.awaiting = False
            self.step()

    def step(self) -> None:
        y = float(self.plant.step(self.command)[0])
        v = float(self.plant.x[0, 1])
        self.t_s += DT
        sec, nsec = divmod(int(round(self.t_s * 1e9)), 10**9)
        c = Clock()
        c.clock.sec, c.clock.nanosec = sec, nsec
        self.clock_pub.publish(c)
        self.k += 1
        sp = PoseStamped()
        sp.header.stamp = c.clock
        sp.header.frame_id = 'world'
        if self.k % 5 == 1:   # setpoint and odom at 50 Hz are plenty for the hover check (fewer messages per step)
            sp.pose.position.z = ALT
            sp.pose.orientation.w = 1.0
            self.sp_pub.publish(sp)
            o = Odometry()
            o.header = sp.header
            o.pose.pose.position.z = ALT + y
            o.pose.pose.orientation.w = 1.0
            o.twist.twist.linear.z = v
            self.odom_pub.publish(o)
            mc = MotorCommands()
            mc.header = sp.header
            mc.commands = [0.656 + 0.1 * self.command / 5.0] * 4   # hover command of qdrone_payload
            self.motor_pub.publish(mc)
        p = PoseStamped()
        p.header = sp.header
        p.pose.position.z = ALT + y + float(self.rng.normal(0.0, 3e-4))
        p.pose.orientation.w = 1.0
        self.mocap_pub.publish(p)
        if self.vrelay.running:
            out = self.vrelay.step(self.t_s, ALT - p.pose.position.z)
            if out.ended or out.command is not None:
                self.active, self.command = not out.ended, 0.0 if out.ended else out.command
                self.echo()
            return
        self.awaiting = self.active
        self.last_pub_wall = time.monotonic()


def _plant_graph(rclpy_context, others, seed: int):
    """The plant peer's node and ``others`` on one executor; (node, peer, results, start client, spin_until)."""
    node = rclpy.create_node('sysid_test_plant', context=rclpy_context)
    ex = SingleThreadedExecutor(context=rclpy_context)
    ex.add_node(node)
    for other in others:
        ex.add_node(other)
    peer = PlantPeer(node, np.random.default_rng(seed))
    results: list[SystemIdentification] = []
    node.create_subscription(SystemIdentification, 'sysid/result', results.append,
                             QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                                        durability=DurabilityPolicy.TRANSIENT_LOCAL))

    def spin_until(pred, timeout_s):
        return wait_for(lambda: (ex.spin_once(timeout_sec=0.01) or True) and pred(), timeout_s, poll_s=0.0)
    return node, peer, results, node.create_client(Trigger, 'sysid/start'), spin_until


@pytest.mark.parametrize('on_vehicle', [True, False], ids=['relay_on_vehicle', 'relay_on_node'])
def test_sysid_node_run_over_dds(rclpy_context, ros_env, tmp_path, on_vehicle):
    with ProcessGroup(tmp_path, int(ros_env['ROS_DOMAIN_ID'])) as group:
        proc = group.start(NodeSpec('sysid_node', 'sysid_node', params={
            'use_sim_time': True, 'relay_on_vehicle': on_vehicle, 'h': 5.0, 'beta': -0.5, 'max_duration_s': 8.0, 'max_excursion_m': 0.2,
            'measurement': 'mocap', 'trained_k_eq': TRAINED.k_eq, 'trained_kp': TRAINED.kp,
            'trained_kd': TRAINED.kd, 'trained_t_s': TRAINED.t_s, 'platform_kp': 40.0, 'platform_kd': 18.0,
            'trained_hover_motor': 0.5507}))
        feature = rclpy.create_node('feature_node', context=rclpy_context)
        feature.declare_parameter('normalisation_g', 1.0, ParameterDescriptor(description='G'))
        node, peer, results, cli, spin_until = _plant_graph(rclpy_context, [feature], 0)

        def call_start() -> Trigger.Response:
            fut = cli.call_async(Trigger.Request())
            assert spin_until(fut.done, 10.0), group.log_text('sysid_node')
            return fut.result()

        assert spin_until(cli.service_is_ready, 30.0), group.log_text('sysid_node')
        # Nothing received yet: refused, and no override was sent.
        r = call_start()
        assert not r.success and 'refused' in r.message
        assert not peer.overrides
        peer.running = True
        spin_until(lambda: False, 1.0)   # hover for a while (the node sees odom, setpoint, /clock)
        r = call_start()
        assert r.success, r.message
        again = call_start()
        assert not again.success and 'in progress' in again.message
        assert spin_until(lambda: bool(results), 120.0), group.log_text('sysid_node')
        spin_until(lambda: False, 0.3)
        res = results[-1]
        assert res.success, res.message
        assert res.channel == SystemIdentification.CHANNEL_Z
        assert abs(res.k_eq / QDRONE.k_eq - 1) < 0.1, res
        assert abs(res.t1_s / QDRONE.t1_s - 1) < 0.1, res
        assert res.periods_used >= 3 and res.kp > 0 and res.kd > 0, res.message
        assert 'hover motor command 0.6560' in res.message and 'motor-feature scale 0.8395' in res.message
        expected_g = normalising_factor_g(TRAINED, PlatformParams(res.k_eq, 40.0, 18.0, res.t1_s))
        assert abs(res.normalisation_g - expected_g) < 1e-9
        # The relay ran, then z was handed back; G reached the feature node's parameter.
        assert any(m.active for m in peer.overrides)
        assert not peer.overrides[-1].active
        assert all(m.channel == ControllerOverride.CHANNEL_Z for m in peer.overrides)
        mode = ControllerOverride.MODE_MRFT if on_vehicle else ControllerOverride.MODE_COMMAND
        assert all(m.mode == mode for m in peer.overrides)
        assert f'relay on the {"vehicle" if on_vehicle else "node"}' in res.message
        if on_vehicle:   # the peer ran the relay and the run was identified from its reports
            # Two experiments: beta -0.5 with h, then beta2 -0.8 with 1.4 h (the vehicle's relay restarted once).
            assert peer.vrelay.runs_started == 2 and not peer.vrelay.running
            assert {(m.mrft_beta, round(m.command, 9)) for m in peer.overrides if m.active} == {(-0.5, 5.0), (-0.8, 7.0)}
        else:
            assert 'loop delay' in res.message
        assert spin_until(lambda: abs(feature.get_parameter('normalisation_g').value - res.normalisation_g) < 1e-12,
                          5.0), group.log_text('sysid_node')
        assert proc.poll() is None, group.log_text('sysid_node')


@pytest.mark.parametrize('vehicle_accepts', [True, False], ids=['accepted', 'refused'])
def test_sysid_node_hands_tuned_gains_to_vehicle(rclpy_context, ros_env, tmp_path, vehicle_accepts):
    """vehicle_gains 'sim': the MRFT-tuned kp/kd are set on the vehicle node's kp_z/kd_z, and the
    normalisation (here force+hover) uses them once accepted; refused, it uses the given gains. The factor and
    the motor scale (trained / measured hover command) reach the feature node."""
    from rcl_interfaces.msg import SetParametersResult

    from hdi_detector.sysid.tuning import force_equivalent_g
    trained = PlatformParams(QDRONE.k_eq, 48.0, 19.0, QDRONE.t1_s, mass_kg=1.12)
    with ProcessGroup(tmp_path, int(ros_env['ROS_DOMAIN_ID'])) as group:
        group.start(NodeSpec('sysid_node', 'sysid_node', params={
            'use_sim_time': True, 'h': 5.0, 'beta': -0.5, 'max_duration_s': 8.0, 'max_excursion_m': 0.2,
            'measurement': 'mocap', 'trained_k_eq': trained.k_eq, 'trained_kp': trained.kp,
            'trained_kd': trained.kd, 'trained_t_s': trained.t_s, 'trained_mass_kg': trained.mass_kg,
            'normalisation': 'force+hover', 'trained_hover_motor': 0.5507, 'platform_mass_kg': 1.3, 'platform_kp': 40.0, 'platform_kd': 18.0,
            'vehicle_gains': 'sim', 'vehicle_node': '/fake_vehicle'}))
        vehicle = rclpy.create_node('fake_vehicle', context=rclpy_context)
        vehicle.declare_parameter('kp_z', 40.0)
        vehicle.declare_parameter('kd_z', 18.0)
        vehicle.add_on_set_parameters_callback(
            lambda ps: SetParametersResult(successful=vehicle_accepts, reason='' if vehicle_accepts else 'locked'))
        feature = rclpy.create_node('feature_node', context=rclpy_context)
        for name in ('normalisation_g', 'motor_scale'):
            feature.declare_parameter(name, 1.0)
        node, peer, results, cli, spin_until = _plant_graph(rclpy_context, [vehicle, feature], 1)

        assert spin_until(cli.service_is_ready, 30.0), group.log_text('sysid_node')
        peer.running = True
        spin_until(lambda: False, 1.0)
        fut = cli.call_async(Trigger.Request())
        assert spin_until(fut.done, 10.0) and fut.result().success, group.log_text('sysid_node')
        assert spin_until(lambda: bool(results), 120.0), group.log_text('sysid_node')
        res = results[-1]
        assert res.success, res.message
        flown = (res.kp, res.kd) if vehicle_accepts else (40.0, 18.0)
        kp_now, kd_now = (vehicle.get_parameter(n).value for n in ('kp_z', 'kd_z'))
        assert (kp_now, kd_now) == ((res.kp, res.kd) if vehicle_accepts else (40.0, 18.0))
        expected = force_equivalent_g(trained, PlatformParams(res.k_eq, flown[0], flown[1], res.t1_s, mass_kg=1.3))
        assert abs(res.normalisation_g - expected) < 1e-6 * expected, res.message
        assert ('handed to the vehicle and flown' in res.message) == vehicle_accepts, res.message
        assert ('refused the tuned gains (locked)' in res.message) != vehicle_accepts, res.message
        assert 'force+hover normalisation G' in res.message
        assert spin_until(lambda: abs(feature.get_parameter('normalisation_g').value - res.normalisation_g) < 1e-12
                          and abs(feature.get_parameter('motor_scale').value - 0.5507 / 0.656) < 1e-3, 5.0), \
            group.log_text('sysid_node')
