"""Bring-up specs: parameter files per platform and the SCHED_FIFO prefix of the detection chain (pure)."""
from __future__ import annotations

import os

import pytest

from hdi_detector.system.bringup import DETECTION_CHAIN, fifo_prefix, onboard_specs, platform_params_file


def test_onboard_specs_use_the_platform_file_and_no_prefix_by_default():
    specs = onboard_specs('qdrone_payload', use_sim_time=True)
    assert [s.name for s in specs] == ['estimator_node', 'feature_node', 'detector_node', 'gripper_node']
    for s in specs:
        assert s.params_files == [platform_params_file('qdrone_payload')] and s.params['use_sim_time'] is True
        assert s.prefix == [] and s.argv()[0].endswith(s.executable)


def test_fifo_priority_prefixes_only_the_detection_chain():
    if os.geteuid() != 0:
        pytest.skip('SCHED_FIFO needs root here')
    specs = onboard_specs('qdrone', use_sim_time=False, fifo_priority=50)
    for s in specs:
        want = ['chrt', '-f', '50'] if s.name in DETECTION_CHAIN else []
        assert s.prefix == want and s.argv()[:len(want)] == want


@pytest.mark.parametrize('priority', [-1, 100, 1000])
def test_fifo_priority_out_of_range_is_a_clear_error(priority):
    with pytest.raises(ValueError, match='SCHED_FIFO priority'):
        fifo_prefix(priority)


def test_unknown_platform_names_the_known_ones():
    with pytest.raises(FileNotFoundError, match='qdrone_payload'):
        platform_params_file('no_such_drone')
