"""Issue 20 item 6, the small cases without a test of their own elsewhere: a bag whose stamps are all zero is
refused by replay_eval with one line (it used to report "0.0 s of flight" and exit 0), and a torch artifact
claiming units=200000 (a 640 GB recurrent matrix) is refused before anything is allocated, by the loader and by
``evaluate`` (the .npz side is test_artifact_npz.py's)."""
from __future__ import annotations

import pytest

from test_bad_inputs import flight_bag  # noqa: F401  (the fixture: a 1.5 s simulated hover bag)


def test_replay_eval_refuses_a_bag_whose_stamps_are_all_zero(flight_bag, tmp_path, capsys):  # noqa: F811
    from hdi_detector.rosio.bag import BagWriter
    from hdi_detector.rosio.bag import iter_messages as iter_bag
    from hdi_detector.system.replay_eval import main

    zero = tmp_path / 'zero'
    with BagWriter(zero) as writer:
        for m in iter_bag(flight_bag):
            # Every message of the flight bag starts with a Header (or, /clock, a Time): sec and nanosec zeroed.
            data = bytes(m.data[:4]) + bytes(8) + bytes(m.data[12:])
            writer.write(m.topic.lstrip('/'), m.msgtype, data, 0)
    assert main([str(zero)]) == 2
    err = capsys.readouterr().err
    assert 'no flight to score' in err and 'Traceback' not in err and len(err.strip().splitlines()) == 1


def test_a_torch_artifact_claiming_a_huge_network_is_refused_before_allocating(tmp_path, capsys):
    torch = pytest.importorskip('torch')
    from hdi_detector.artifact.meta import DEFAULT_ARTIFACT_PATH, MAX_UNITS, ArtifactError
    from hdi_detector.artifact.pt import load_artifact
    from hdi_detector.learning.evaluate_cli import main

    blob = torch.load(DEFAULT_ARTIFACT_PATH, weights_only=True)
    blob['architecture']['units'] = 200000
    huge = tmp_path / 'huge.pt'
    torch.save(blob, huge)
    with pytest.raises(ArtifactError, match=f'huge.pt: architecture units=200000 is outside \\[1, {MAX_UNITS}\\]'):
        load_artifact(huge)
    csv = tmp_path / 'flight.csv'
    csv.write_text('t_s,accel_norm_xy,label_twist\n0.0,0.1,0\n0.01,0.1,0\n')
    assert main(['--model', str(huge), str(csv)]) == 2
    err = capsys.readouterr().err
    assert 'units=200000 is outside' in err and 'Traceback' not in err and len(err.strip().splitlines()) == 1
