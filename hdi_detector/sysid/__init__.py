"""System identification of the inner loops (the paper's section 3.7) and the normalisation G (section 4.5).

Public API: :class:`MrftRelay` / :class:`MrftConfig` (eq 15), :func:`measure_oscillation`,
:func:`harmonic_balance` (eqs 16-17), :func:`identify` (DNN-MRFT + harmonic refinement + time-domain
prediction-error fit of eq 11 with an input-disturbance model, ``pem_fit``; the output-error one, ``time_fit``,
on request), ``session`` (one run as sysid_node drives it),
:func:`tune_pd`, :class:`PlatformParams` and :func:`normalising_factor_g` (eq 23), :class:`PlantParams`,
:class:`DnnMrftModel` (the shipped classifier in ``sysid/models``), :func:`simulate_mrft` (linear eq 11).
The relay on the (simulated) vehicle, ControllerOverride MODE_MRFT, is ``hdi_detector.sim.vehicle_relay``, and
MRFT runs on the simulator are ``hdi_detector.sim.mrft_flight``: ``sim`` sits above ``sysid``.
"""
from hdi_detector.sysid.dnn_mrft import DEFAULT_MODEL, DnnMrftModel, ParameterSpace
from hdi_detector.sysid.identify import IdentificationResult, MrftRecord, identify
from hdi_detector.sysid.mrft import MrftConfig, MrftRelay, MrftRelayBank, simulate_mrft
from hdi_detector.sysid.oscillation import ConvergenceTest, Oscillation, harmonic_balance, measure_oscillation
from hdi_detector.sysid.plant_model import PlantParams, frequency_response
from hdi_detector.sysid.tuning import PdGains, PlatformParams, normalising_factor_g, tune_pd

__all__ = ['DEFAULT_MODEL', 'ConvergenceTest', 'DnnMrftModel', 'IdentificationResult', 'MrftConfig', 'MrftRecord',
           'MrftRelay', 'MrftRelayBank', 'Oscillation', 'ParameterSpace', 'PdGains', 'PlantParams', 'PlatformParams',
           'frequency_response', 'harmonic_balance', 'identify', 'measure_oscillation', 'normalising_factor_g',
           'simulate_mrft', 'tune_pd']
