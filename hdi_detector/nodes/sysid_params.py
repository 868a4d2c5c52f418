"""sysid_node's parameters (the node is hdi_detector.nodes.sysid_node; kept apart to keep it under 500 lines).

Declared with :func:`hdi_detector.nodes.parameters.declare_parameters`; the defaults are SessionLimits' and
MrftConfig's where those have the field.
"""
from __future__ import annotations

from dataclasses import dataclass

from hdi_detector.nodes.node_guard import ParameterLockParams
from hdi_detector.nodes.parameters import param
from hdi_detector.sysid.mrft import MrftConfig
from hdi_detector.sysid.session import SessionLimits

_LIMITS, _MRFT = SessionLimits, MrftConfig   # the defaults are theirs where they have the field
_P_T = 'P_T {} (> 0 overrides the artifact)'
_FLOWN = '{} this vehicle flies when the tuned gains are not handed over (0 = unknown)'


@dataclass(frozen=True)
class SysidNodeParams(ParameterLockParams):
    """sysid_node's parameters (read at start-up; h and noise_band_m are this node's, not MrftConfig's generic
    relay defaults)."""

    h: float = param(7.0, 'MRFT relay amplitude h [z command units, added to the hover feed-forward; 7: T1 scatter '
                     '~3 % against the calibrated input disturbances, ~6 % at 5]', (1e-3, 100.0))
    beta: float = param(_MRFT.beta, 'MRFT beta (phase of the oscillation: arg G = -pi + asin(beta)); the shipped '
                        'DNN-MRFT model is trained at -0.5', (-0.95, 0.95))
    noise_band_m: float = param(0.0015, 'noise band of the relay [m]: 3-5 sigma of the z noise', (0.0, 0.1))
    min_switch_interval_s: float = param(_MRFT.min_switch_interval_s, 'minimum time between relay switches [s]',
                                         (0.0, 1.0))
    beta2: float = param(-0.8, "beta of the second experiment (the run's second half: a higher frequency, where "
                         'T_prop and tau separate)', (-0.95, 0.95))
    h2_ratio: float = param(1.4, 'relay amplitude of the second experiment / h (an oscillation about 3/4 of the first '
                            "one; at 2 h the simulator's thrust nonlinearity biased the fit); 0 = one experiment over "
                            'the whole run', (0.0, 10.0))
    relay_on_vehicle: bool = param(True, 'run the MRFT relay on the vehicle (ControllerOverride MODE_MRFT, transport '
                                   'delay out of the loop); false: run it here and send each command (MODE_COMMAND)')
    max_duration_s: float = param(_LIMITS.max_duration_s, 'relay run duration [s]', (1.0, 60.0))
    max_excursion_m: float = param(_LIMITS.max_excursion_m, '|z error| that aborts the run [m]', (0.01, 2.0))
    measurement_timeout_s: float = param(_LIMITS.measurement_timeout_s, (
        'a gap in the z measurement longer than this aborts [s]; 0 = 1.5 s with the relay on the vehicle (whose own '
        'guards bound the run: max_excursion_m, 1 s without a request; a loaded onboard computer stalls for up to a '
        'second) and 0.25 s with the relay here'), (0.0, 5.0))
    hover_max_speed_mps: float = param(_LIMITS.hover_max_speed_mps, 'start condition: speed below this [m/s]',
                                       (0.001, 5.0))
    hover_max_z_error_m: float = param(_LIMITS.hover_max_z_error_m, 'start condition: |z setpoint - z| below this '
                                       '[m]', (0.001, 5.0))
    hover_max_age_s: float = param(_LIMITS.hover_max_age_s, (
        'start condition: the last odom is at most this old on the node clock [s] (a loaded onboard computer runs '
        'the estimator a few hundred ms behind)'), (0.001, 5.0))
    measurement: str = param('mocap', "z measurement for the relay: 'mocap' (mocap/pose) or 'odom'")
    dnn_model_path: str = param('', "DNN-MRFT model: .npz (numpy, no torch; '' = the shipped one); a .pt is read "
                                'from the .npz beside it')
    detector_model_path: str = param('', "detector artifact (.npz, .json side-car or a .pt with either beside it) "
                                     "whose platform_params give P_T; '' = the shipped default")
    trained_k_eq: float = param(0.0, _P_T.format('k_eq'), (0.0, 1e6))
    trained_kp: float = param(0.0, _P_T.format('kp'), (0.0, 1e6))
    trained_kd: float = param(0.0, _P_T.format('kd'), (0.0, 1e6))
    trained_t_s: float = param(0.0, _P_T.format('t_s'), (0.0, 1e6))
    trained_mass_kg: float = param(0.0, _P_T.format('mass_kg'), (0.0, 1e6))
    platform_kp: float = param(0.0, _FLOWN.format('kp'), (0.0, 1e6))
    platform_kd: float = param(0.0, _FLOWN.format('kd'), (0.0, 1e6))
    platform_mass_kg: float = param(0.0, "this vehicle's flying mass [kg] (the 'force' normalisation needs it; 0 = "
                                    'unknown)', (0.0, 1e3))
    vehicle_gains: str = param('none', "hand the MRFT-tuned altitude gains to the vehicle: 'none', 'sim' (sim_node's "
                               "kp_z / kd_z), 'px4' / 'ardupilot' (refused: the equivalent parameters are logged)")
    vehicle_node: str = param('/sim_node', "node whose kp_z / kd_z parameters are set with vehicle_gains 'sim'")
    normalisation: str = param('', "normalisation computed after identification: '' = the artifact's; z error "
                               "'none', 'eq23' (the paper's G) or 'force' (force-equivalent), optionally '+hover' "
                               '(motor_scale on the feature node)')
    set_feature_g: bool = param(True, 'set normalisation_g on the feature node after a successful run')
    feature_node: str = param('/feature_node', 'feature node whose normalisation_g is set')
    trained_hover_motor: float = param(0.0, "hover motor command of the trained platform (0 = the artifact's "
                                       "platform_params['hover_motor'])", (0.0, 1.0))
    # Issue 20: anyone on the domain could start an identification (the vehicle oscillates) or retune it.
    services_locked: bool = param(False, 'refuse sysid/start (true on the vehicle configs: an identification flight '
                                  'is a maintenance operation, started with it false)', read_only=True)
