"""Pure-Python QDrone stand-in: platform profiles, scenarios, the simulator and its flight logs.

Public API (the project contract): :func:`load_platform`, :class:`Platform`, :func:`load_scenario`,
:class:`Scenario`, :class:`Simulator` (and :class:`BatchSimulator`, the same step for many flights at once),
:func:`run_scenario` -> :class:`FlightLog`, and
:func:`write_flight_bag` (in :mod:`hdi_detector.sim.bag`, imported lazily because it needs rosbags).
``vehicle_relay`` (the MRFT relay on the vehicle, as sim_node runs it) and ``mrft_flight`` (MRFT runs on the
simulator, in process) build on ``hdi_detector.sysid``; this ``__init__`` does not import them.
"""
from hdi_detector.sim.config import ConfigError
from hdi_detector.sim.flight_log import (FlightLog, ImuLog, LabelLog, MocapLog, MotorLog, SetpointLog, TruthLog,
                                         interaction_at)
from hdi_detector.sim.platform import (GRAVITY_MPS2, Platform, ZChannelModel, available_profiles, load_platform,
                                       z_channel_linearisation)
from hdi_detector.sim.scenario import Event, Scenario, Waypoint, Wind, available_scenarios, load_scenario
from hdi_detector.sim.simulator import (CHANNEL_PITCH, CHANNEL_ROLL, CHANNEL_Z, BatchSimulator, Simulator,
                                        run_scenario)


def write_flight_bag(log: FlightLog, path, storage: str = 'mcap', compress: bool = True) -> None:
    """Write ``log`` as a rosbag2 bag (live topics + ground truth); see :mod:`hdi_detector.sim.bag`."""
    from hdi_detector.sim.bag import write_flight_bag as _write
    _write(log, path, storage=storage, compress=compress)


__all__ = ['BatchSimulator', 'CHANNEL_PITCH', 'CHANNEL_ROLL', 'CHANNEL_Z', 'ConfigError', 'Event', 'FlightLog',
           'GRAVITY_MPS2', 'ImuLog', 'LabelLog', 'MocapLog', 'MotorLog', 'Platform', 'Scenario', 'SetpointLog',
           'Simulator', 'TruthLog', 'Waypoint', 'Wind', 'ZChannelModel', 'available_profiles', 'available_scenarios',
           'interaction_at', 'load_platform', 'load_scenario', 'run_scenario', 'write_flight_bag',
           'z_channel_linearisation']
