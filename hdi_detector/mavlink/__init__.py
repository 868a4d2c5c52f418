"""MAVLink (PX4 / ArduPilot) bridge: NED/FRD -> ENU/FLU conversions, autopilot time mapping, MavlinkBridge core.

Modules: ``frames`` (MAVROS ftf conversions), ``time_sync`` (autopilot time -> ROS time),
``motors`` (actuator outputs -> MotorCommands numbering), ``connection`` (connection strings),
``bridge`` (MavlinkBridge). The pymavlink autopilot stand-in for tests and benchmarks is
``hdi_detector.testing.autopilot_peer``.
"""
from hdi_detector.mavlink.bridge import MavlinkBridge
from hdi_detector.mavlink.samples import (AttitudeSample, BridgeConfig, BridgeStatus, ImuSample, LinkEvent, LinkState,
                                          MotorSample, PoseSample, SetpointSample)
from hdi_detector.mavlink.motors import POSITION_PRESERVING_MAP, PX4_QUAD_X_SPIN_MAP, MotorMapping

__all__ = ['AttitudeSample', 'BridgeConfig', 'BridgeStatus', 'ImuSample', 'LinkEvent', 'LinkState', 'MavlinkBridge',
           'MotorMapping', 'MotorSample', 'POSITION_PRESERVING_MAP', 'PX4_QUAD_X_SPIN_MAP', 'PoseSample',
           'SetpointSample']
