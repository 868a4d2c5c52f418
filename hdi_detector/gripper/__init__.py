"""Payload gripper and handover (paper section 4.4): AX-12A driver and simulator, MAVLink backend, state machine."""
from hdi_detector.gripper.backend import GripperBackend, GripperStatus, NullGripper, ServoCommand
from hdi_detector.gripper.handover import (Actions, DetectionInput, HandoverParams, HandoverState,
                                           HandoverStateMachine, HoverMonitor, Refusal)

__all__ = ['Actions', 'DetectionInput', 'GripperBackend', 'GripperStatus', 'HandoverParams', 'HandoverState',
           'HandoverStateMachine', 'HoverMonitor', 'NullGripper', 'Refusal', 'ServoCommand',
           'DynamixelGripper', 'DynamixelConfig', 'MavlinkGripper', 'MavlinkGripperConfig', 'Ax12PtyServer',
           'Ax12Model']


def __getattr__(name: str):
    """Lazy imports: the drivers pull in pyserial/dynamixel_sdk/pymavlink only when used."""
    if name in ('DynamixelConfig', 'MavlinkGripperConfig'):
        from hdi_detector.gripper import config
        return getattr(config, name)
    if name == 'DynamixelGripper':
        from hdi_detector.gripper import dynamixel_gripper
        return getattr(dynamixel_gripper, name)
    if name == 'MavlinkGripper':
        from hdi_detector.gripper import mavlink_gripper
        return getattr(mavlink_gripper, name)
    if name in ('Ax12PtyServer', 'Ax12Model'):
        from hdi_detector.gripper import ax12_sim
        return getattr(ax12_sim, name)
    raise AttributeError(name)
