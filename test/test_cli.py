"""The command-line tools: help and a default on every option, and one-line errors (status 2, no traceback) for
bad paths, names and values, answered before torch is imported."""
from __future__ import annotations

import argparse
import importlib
import subprocess
import sys
from pathlib import Path

import pytest

from hdi_detector import cli

# console script -> module (python -m <module> runs the same main as the installed script)
TOOLS = {
    'train': 'hdi_detector.learning.train_cli',
    'evaluate': 'hdi_detector.learning.evaluate_cli',
    'replay_eval': 'hdi_detector.system.replay_eval',
    'generate_flights': 'hdi_detector.sim.generate',
    'demo': 'hdi_detector.system.demo',
    'bringup': 'hdi_detector.system.bringup',
    'ax12_sim': 'hdi_detector.gripper.ax12_sim',
    'label_flights': 'hdi_detector.labelling.cli',
    'plot_layout': 'hdi_detector.system.plot_layout',
    'param_doc': 'hdi_detector.system.param_doc',
}


@pytest.mark.parametrize('tool', sorted(TOOLS))
def test_every_option_has_help_and_the_help_shows_defaults(tool):
    parser = importlib.import_module(TOOLS[tool]).build_parser()
    assert isinstance(parser, cli.ArgumentParser) and parser.prog == tool
    assert cli.undocumented_options(parser) == []
    text = parser.format_help()
    assert '``' not in text and ':class:' not in text          # reST is rendered as plain text
    for action in parser._actions:
        if action.option_strings and action.default not in (None, argparse.SUPPRESS) \
                and not isinstance(action, argparse._HelpAction):
            # the formatter appends the default unless the help already states it
            assert '(default' in action.help or 'default:' in action.help \
                or '(default' in cli.HelpFormatter(tool)._get_help_string(action), (tool, action.dest)


def _run(args: list[str], ros_env: dict[str, str], tmp_path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, '-m', *args], capture_output=True, text=True, timeout=120,
                          env=ros_env, cwd=tmp_path)


BAD = [
    (['hdi_detector.system.demo', '--platform', 'nosuch'], "no parameter file for platform 'nosuch'"),
    (['hdi_detector.system.demo', '--scenario', 'nosuch'], "no such file or shipped scenario 'nosuch'"),
    (['hdi_detector.system.demo', '--real-time-factor', '0'], 'is not > 0'),
    (['hdi_detector.system.bringup', '--platform', 'nosuch'], "no parameter file for platform 'nosuch'"),
    (['hdi_detector.system.bringup', '--sim', '--scenario', 'nosuch'], "shipped scenario 'nosuch'"),
    (['hdi_detector.gripper.ax12_sim', '--position', '5000'], '5000 is outside 0..1023'),
    (['hdi_detector.gripper.ax12_sim', '--id', 'one'], "'one' is not an integer"),
    (['hdi_detector.system.replay_eval', 'no/such/bags'], 'no/such/bags: not a bag folder'),
    (['hdi_detector.system.replay_eval', '--jobs', '0', 'x'], '0 is outside 1..256'),
    (['hdi_detector.learning.evaluate_cli', 'no_such.csv'], 'no_such.csv: no such file or folder'),
    (['hdi_detector.learning.train_cli', 'no_such_dir'], 'no_such_dir: no such file or folder'),
    (['hdi_detector.learning.train_cli', '.', '--platform-params', '{'], '--platform-params is not JSON'),
    (['hdi_detector.sim.generate', '--out', 'o', '--duration-s', '5', '1'], '--duration-s needs 1 <= MIN'),
    (['hdi_detector.sim.generate', '--out', 'o', '--set', 'nokey'], '--set needs KEY=VALUE'),
    (['hdi_detector.labelling.cli', 'no/such/bag', '--out', 'x', '--range', '1:2:pull'], 'no/such/bag'),
    (['hdi_detector.labelling.cli', '.', '--out', 'x', '--range', '2:1:pull'], 'end 1 before start 2'),
    (['hdi_detector.labelling.cli', '.', '--out', 'x', '--range', '1:2:hug'], "unknown interaction class 'hug'"),
    (['hdi_detector.labelling.cli', '.', '--out', 'x'], 'no labels given'),
    (['hdi_detector.system.plot_layout', '--model', 'no_such.pt'], 'model no_such.pt: no such file'),
]


@pytest.mark.parametrize('args,message', BAD, ids=[' '.join(a[0].split('.')[-1:] + a[1:]) for a, _ in BAD])
def test_bad_input_is_one_line_with_status_2(args, message, ros_env, tmp_path):
    res = _run(args, ros_env, tmp_path)
    assert res.returncode == 2, res.stderr
    assert 'Traceback' not in res.stderr + res.stdout
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0] and lines[0].startswith(f'{lines[0].split(":")[0]}: error: ')


def test_replay_eval_answers_a_wrong_path_before_importing_torch(ros_env, tmp_path):
    code = ('import sys\nfrom hdi_detector.system.replay_eval import main\n'
            'print(main(["no/such/bags"]), "torch" in sys.modules)\n')
    res = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True, timeout=120, env=ros_env,
                         cwd=tmp_path)
    assert res.stdout.split() == ['2', 'False'], res.stderr


@pytest.mark.parametrize('params,message', [
    (['-p', 'bag:=x', '-p', 'topics:=[nosuch]'], "unknown topics ['nosuch']"),
    (['-p', 'bag:=x', '-p', 'storage:=zip'], "storage must be 'mcap' or 'sqlite3'"),
])
def test_recorder_refuses_bad_parameters_in_one_line(params, message, ros_env, tmp_path):
    res = _run(['hdi_detector.system.recorder', '--ros-args', *params], ros_env, tmp_path)
    out = res.stderr + res.stdout
    assert res.returncode == 2 and 'Traceback' not in out
    errors = [line for line in out.splitlines() if 'ERROR' in line]
    assert len(errors) == 1 and message in errors[0]


def test_recorder_never_overwrites_a_bag_and_says_so(ros_env, tmp_path):
    (tmp_path / 'old').mkdir()
    res = _run(['hdi_detector.system.recorder', '--ros-args', '-p', 'bag:=old'], ros_env, tmp_path)
    out = res.stderr + res.stdout
    assert res.returncode == 2 and 'Traceback' not in out and 'already exists' in out


def test_bag_player_on_a_missing_bag(ros_env, tmp_path):
    res = _run(['hdi_detector.system.bag_player', '--ros-args', '-p', 'bag:=no_such_bag'], ros_env, tmp_path)
    out = res.stderr + res.stdout
    assert res.returncode == 2 and 'Traceback' not in out and 'no_such_bag' in out


def test_generate_flights_manifest_records_the_duration_and_warns_of_an_empty_split(ros_env, tmp_path):
    import json
    res = _run(['hdi_detector.sim.generate', '--out', 'flights', '-n', '2', '--duration-s', '3', '3.5',
                '--workers', '1', '--no-progress'], ros_env, tmp_path)
    assert res.returncode == 0, res.stderr
    assert 'warning: the val split gets no flight of 2' in res.stderr
    manifest = json.loads((tmp_path / 'flights' / 'manifest.json').read_text())
    assert manifest['duration_s'] == [3.0, 3.5] and manifest['ranges']['duration_s'] == [3.0, 3.5]
    assert 'val' in manifest['empty_splits']
    assert all(3.0 <= f['duration_s'] <= 3.5 + 1e-9 for f in manifest['flights_summary'])


def test_progress_line():
    assert cli.progress_line('x', 1, 4, 'bags', 10.0) == 'x: 1/4 bags (10 s, about 30 s left)'
    assert cli.progress_line('x', 4, 4, 'bags', 40.0) == 'x: 4/4 bags (40 s)'


def test_plain_text_renders_rest():
    assert cli.plain_text('``replay_eval``: :class:`a.B` ->\n\nExample::\n') == 'replay_eval: a.B ->\n\nExample:\n'


def test_generate_progress_reports_simulated_seconds_and_changes_no_bag(tmp_path):
    """The chunked run that reports progress writes the same bags as one run, and reports every flight-second."""
    from queue import SimpleQueue

    from hdi_detector.rosio import bag as bag_io
    from hdi_detector.sim.generate import RANGES, _batch_job, random_flight

    def job(out: Path, queue):
        return _batch_job((3, [0, 1], ['train', 'train'], str(out), 'mcap', (2.2, 2.6), RANGES, queue))

    queue = SimpleQueue()
    plain, chunked = job(tmp_path / 'a', None), job(tmp_path / 'b', queue)
    reported = []
    while not queue.empty():
        reported.append(queue.get())
    durations = [random_flight(3, i, RANGES, duration_s=(2.2, 2.6))[1].duration_s for i in (0, 1)]
    assert len(reported) == 3 and sum(reported) == pytest.approx(sum(durations))   # 1 s chunks of a 2.x s batch
    for a, b in zip(plain, chunked):
        bag_a, bag_b = bag_io.read_bag(tmp_path / 'a' / a['bag']), bag_io.read_bag(tmp_path / 'b' / b['bag'])
        assert set(bag_a) == set(bag_b)
        for topic in bag_a:
            assert bag_a[topic].raw == bag_b[topic].raw, topic
