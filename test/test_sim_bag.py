"""Flight bags, the batched simulator and the flight generator (no rclpy)."""
from __future__ import annotations

import json

import numpy as np
import pytest

from hdi_detector.rosio import bag as bag_io
from hdi_detector.interactions import Interaction
from hdi_detector.sim import Simulator, run_scenario
from hdi_detector.rosio.topics import SIMULATOR_TOPICS
from hdi_detector.sim import bag as simbag
from hdi_detector.sim.generate import RANGES, generate, main, random_flight, scenario_with_overrides
from hdi_detector.sim.simulator import BatchSimulator

SCENARIO = {'duration_s': 3.0, 'platform': 'qdrone_payload', 'wind': {'mean_mps': [1.5, 0.5, 0.0]},
            'events': [{'type': 'pull', 't_s': 0.5, 'duration_s': 0.8, 'magnitude_n': 4.0},
                       {'type': 'twist', 't_s': 1.5, 'duration_s': 0.6, 'torque_nm': 0.05},
                       {'type': 'release_payload', 't_s': 2.5}],
            'setpoints': [{'t_s': 0.0, 'position_m': [0.1, -0.2, 1.2], 'yaw_rad': 0.7}]}


@pytest.fixture(scope='module')
def flight():
    return run_scenario(SCENARIO, seed=11)


def test_flight_bag_round_trip(flight, tmp_path):
    path = tmp_path / 'bag'
    simbag.write_flight_bag(flight, path)
    bag = bag_io.read_bag(path)
    assert set(bag) == set(SIMULATOR_TOPICS)
    imu = bag['imu/data_raw']
    assert np.allclose(imu.stamp_s, flight.imu.stamp_s, rtol=0, atol=1e-9)   # ns resolution
    assert np.array_equal(imu['linear_acceleration.z'], flight.imu.accel_mps2[:, 2])
    assert np.array_equal(imu['angular_velocity.x'], flight.imu.gyro_rps[:, 0])
    assert np.all(imu['orientation_covariance'][:, 0] == -1.0)
    assert imu.messages[0].header.frame_id == 'base_link'
    mocap = bag['mocap/pose']
    assert np.allclose(mocap.stamp_s, flight.mocap.stamp_s) and np.allclose(mocap.recv_s, flight.mocap.arrival_s)
    # numpy [w, x, y, z] -> ROS fields
    assert np.array_equal(mocap['pose.orientation.w'], flight.mocap.q_wxyz[:, 0])
    assert np.array_equal(mocap['pose.orientation.z'], flight.mocap.q_wxyz[:, 3])
    assert np.allclose(bag['motor_commands']['commands'], flight.motors.commands, atol=1e-7)
    odom = bag['ground_truth/odom']
    q = flight.truth.q_wxyz
    v_body = np.einsum('nji,nj->ni', _rotation(q), flight.truth.velocity_mps)   # R(q)^T v
    assert np.allclose(odom['twist.twist.linear.x'], v_body[:, 0]) and odom.messages[0].child_frame_id == 'base_link'
    assert np.allclose(np.linalg.norm(v_body, axis=1), np.linalg.norm(flight.truth.velocity_mps, axis=1))
    lab = bag['ground_truth/interaction']
    assert np.array_equal(lab['interaction'].astype(int), flight.label.interaction)
    assert set(lab['interaction'].astype(int)) == {int(Interaction.NONE), int(Interaction.PULL),
                                                  int(Interaction.TWIST), int(Interaction.WIND)}  # NONE: t=0
    assert lab['payload_attached'][0] and not lab['payload_attached'][-1]
    names = {m.interaction_name for m in lab.messages}
    assert names == {'none', 'pull', 'twist', 'wind'}
    sp = bag['setpoint']
    assert np.allclose(2 * np.arctan2(sp['pose.orientation.z'], sp['pose.orientation.w']), 0.7)


def test_bag_messages_equal_rosbags_serialisation(flight, tmp_path):
    """Template-encoded messages are byte for byte what rosbags serialises; zstd chunks change nothing but size."""
    simbag.write_flight_bag(flight, tmp_path / 'plain', compress=False)
    simbag.write_flight_bag(flight, tmp_path / 'zstd')
    plain = bag_io.read_bag(tmp_path / 'plain')
    store = bag_io.typestore()
    for topic, arrays in plain.items():
        for raw in list(arrays.raw)[::97]:
            assert store.serialize_cdr(store.deserialize_cdr(raw, arrays.msgtype), arrays.msgtype) == raw, topic
    got = bag_io.read_bag(tmp_path / 'zstd')
    for topic, arrays in plain.items():
        assert got[topic].raw == arrays.raw, topic
        assert np.array_equal(got[topic].recv_s, arrays.recv_s)
    # rosbags' own reader (CRC and summary checks) gives the same messages in the same order
    from rosbags.rosbag2 import Reader
    with Reader(tmp_path / 'zstd') as reader:
        n = sum(1 for _ in reader.messages())
    assert n == sum(len(a) for a in plain.values())
    size = {n: sum(f.stat().st_size for f in (tmp_path / n).iterdir()) for n in ('plain', 'zstd')}
    assert size['zstd'] < size['plain'] / 2


def _rotation(q_wxyz: np.ndarray) -> np.ndarray:
    """Rotation matrices (n, 3, 3) of unit quaternions [w, x, y, z]."""
    w, x, y, z = q_wxyz.T
    return np.stack([np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
                     np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
                     np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1)], -2)


def test_batch_simulator_matches_single_flights():
    drawn = [random_flight(4, i, duration_s=(2.0, 3.0)) for i in range(12)]
    drawn = [d for d in drawn if d[0].name == 'qdrone'][:3]
    rngs = [np.random.default_rng([4, i]) for i in range(len(drawn))]
    batch = BatchSimulator([p for p, _ in drawn], [s for _, s in drawn], rngs)
    batch.run()
    logs = batch.flight_logs()
    for i, (platform, scenario) in enumerate(drawn):
        sim = Simulator(platform, scenario, np.random.default_rng([4, i]))
        sim.run()
        one = sim.flight_log()
        for part in ('imu', 'mocap', 'motors', 'setpoint', 'truth', 'label'):
            for field, va in vars(getattr(one, part)).items():
                vb = getattr(getattr(logs[i], part), field)
                assert va.shape == vb.shape, (i, part, field)
                assert np.allclose(va.astype(float), vb.astype(float), rtol=0, atol=1e-9), (i, part, field)


def test_batch_refuses_mixed_profiles():
    a = random_flight(0, 0)
    other = 'qdrone_payload' if a[0].name == 'qdrone' else 'qdrone'
    b = next(random_flight(0, i) for i in range(1, 50) if random_flight(0, i)[0].name == other)
    with pytest.raises(ValueError, match='share platform'):
        BatchSimulator([a[0], b[0]], [a[1], b[1]], [np.random.default_rng(0), np.random.default_rng(1)])


def test_random_flights_respect_the_ranges():
    kinds = set()
    for i in range(60):
        platform, sc = random_flight(9, i)
        assert RANGES['duration_s'][0] <= sc.duration_s <= RANGES['duration_s'][1]
        for ev in sc.events:
            kinds.add(ev.type)
            if ev.type == 'pull':
                assert RANGES['pull_n'][0] <= ev.magnitude_n <= RANGES['pull_n'][1]
            if ev.type == 'twist':
                assert RANGES['twist_nm'][0] <= abs(ev.torque_nm) <= RANGES['twist_nm'][1]
            if ev.type == 'release_payload':
                assert platform.payload_mass_kg > 0
        if sc.wind is not None:
            assert np.linalg.norm(sc.wind.mean_mps) <= RANGES['wind_speed_mps'][1] + 1e-9
    assert kinds == {'pull', 'twist', 'push', 'tap', 'release_payload'}
    assert random_flight(9, 3) == random_flight(9, 3)


def test_generate_writes_split_bags_deterministically(tmp_path):
    a = generate(tmp_path / 'a', flights=3, seed=5, workers=1, duration_s=(2.0, 2.5), progress=False)
    generate(tmp_path / 'b', flights=3, seed=5, workers=1, duration_s=(2.0, 2.5), progress=False)
    man = json.loads((tmp_path / 'a' / 'manifest.json').read_text())
    assert sorted(sum(man['splits'].values(), [])) == sorted(f['bag'] for f in man['flights_summary'])
    assert man['real_time_factor'] == a['real_time_factor']
    for f in man['flights_summary']:
        bag_a = bag_io.read_bag(tmp_path / 'a' / f['bag'])
        bag_b = bag_io.read_bag(tmp_path / 'b' / f['bag'])
        for topic in bag_a:
            assert bag_a[topic].raw == bag_b[topic].raw, topic
        assert len(bag_a['imu/data_raw']) == int(round(f['duration_s'] * 1000))
        platform, scenario = scenario_with_overrides(tmp_path / 'a' / f'{f["bag"]}.yaml')
        assert scenario.duration_s == f['duration_s'] and platform.name == f['platform']
    with pytest.raises(FileExistsError):
        generate(tmp_path / 'a', flights=1, seed=5, workers=1, progress=False)


def test_generate_cli_errors(tmp_path, capsys):
    assert main(['--show-ranges']) == 0
    assert 'pull_n' in capsys.readouterr().out
    with pytest.raises(SystemExit):
        main(['--out', str(tmp_path / 'x'), '--split', '0.5', '0.5', '0.5'])
    (tmp_path / 'full').mkdir()
    (tmp_path / 'full' / 'f').write_text('x')
    assert main(['--out', str(tmp_path / 'full'), '-n', '1', '--no-progress']) == 2


def test_every_drawn_flight_loads_back():
    """Drawn events keep 2 ramp <= duration, so a flight's YAML always loads back (it did not for some)."""
    from hdi_detector.sim import load_scenario
    from hdi_detector.sim.config import to_dict
    for i in range(200):
        _, sc = random_flight(0, i)
        for ev in sc.events:
            assert 2 * ev.ramp_s <= ev.duration_s + 1e-12, (i, ev)
        assert load_scenario(to_dict(sc)) == sc


def test_range_overrides(tmp_path, capsys):
    from hdi_detector.sim.generate import ranges_with
    windy = ranges_with({'wind_probability': 1.0, 'wind_speed_mps': [2.0, 3.0]})
    assert RANGES['wind_probability'] == 0.4 and windy['wind_speed_mps'] == (2.0, 3.0)
    flights = [random_flight(1, i, windy)[1] for i in range(20)]
    assert all(f.wind is not None and 2.0 - 1e-9 <= np.linalg.norm(f.wind.mean_mps) <= 3.0 + 1e-9 for f in flights)
    assert ranges_with({'event_types': {'pull': 1.0}})['event_types'] == {'pull': 1.0, 'twist': 0.0, 'push': 0.0,
                                                                          'tap': 0.0}
    for bad in ({'no_such': 1}, {'wind_probability': 2.0}, {'pull_n': [3, 1]}, {'pull_n': 4},
                {'event_types': {'jump': 1.0}}, {'wind_probability': 'lots'}):
        with pytest.raises(ValueError):
            ranges_with(bad)
    assert main(['--set', 'wind_probability=0.9', '--show-ranges']) == 0
    assert '"wind_probability": 0.9' in capsys.readouterr().out
    with pytest.raises(SystemExit):
        main(['--set', 'wind_probability', '--show-ranges'])
