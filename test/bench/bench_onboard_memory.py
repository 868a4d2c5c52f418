"""Benchmark: each onboard node's resident memory and time from process start to its first published message,
with the numpy step (this tree) and with the torch path (the code before the torch-free artifact), in one run.

    .venv/bin/python test/bench/bench_onboard_memory.py [--before REV] [--torch-step] [--demo] [--json OUT]

Per variant, test/onboard_probe.py starts sim_node (hover) and the simulated AX-12A, then the onboard nodes one
at a time (estimator, feature, detector, gripper, sysid, mavlink bridge), each once the previous one
publishes; sysid_node is asked for an identification (so the DNN-MRFT classifier is loaded and run: before the
change that is when it imported torch). Printed per node: start to first message [s] (wall) and the CPU time
the process used until then (user + system: about the wall time on an idle machine), VmRSS 1 s after it [MB],
VmHWM (peak resident) and PSS when the run stops [MB], and whether torch's library is mapped. ``--before REV``
(default: the parent of the commit that added hdi_detector/artifact/) runs that revision's hdi_detector
(``git archive`` into a temporary folder, first on PYTHONPATH); ``--torch-step`` adds this tree with
``detector_node backend:=torch``. ``--demo`` also flies the demo (``demo_handover`` with sysid_node) per variant
and samples the five onboard nodes' VmRSS during the flight.

Targets (issue 21): estimator + feature + detector + gripper + sysid at most 400 MB resident together, no onboard
node over 100 MB, first message within 1.5 s of start on an idle 2-core machine. The load average is printed:
on a shared machine the start-up times are longer than on an idle one.
"""
from __future__ import annotations

import argparse
import io
import json
import os
import subprocess
import sys
import tarfile
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO / 'test'))

FIVE = ('estimator_node', 'feature_node', 'detector_node', 'gripper_node', 'sysid_node')
RSS_LIMIT_MB, TOTAL_LIMIT_MB, FIRST_LIMIT_S = 100.0, 400.0, 1.5


def default_before() -> str:
    """The revision before the torch-free artifact: the parent of the commit that added hdi_detector/artifact."""
    out = subprocess.run(['git', 'log', '--format=%H', '--diff-filter=A', '--', 'hdi_detector/artifact/meta.py'],
                         cwd=REPO, capture_output=True, text=True, check=True).stdout.split()
    return f'{out[-1]}^' if out else 'HEAD'


def archive(rev: str, into: Path) -> Path:
    """``git archive REV hdi_detector`` extracted into ``into``; returns the folder to put on PYTHONPATH."""
    data = subprocess.run(['git', 'archive', rev, 'hdi_detector'], cwd=REPO, capture_output=True, check=True).stdout
    with tarfile.open(fileobj=io.BytesIO(data)) as tar:
        tar.extractall(into, filter='data')
    return into


def probe_variant(label: str, log_dir: Path, domain_id: int, env: dict, params: dict) -> dict:
    """Start the onboard nodes of one variant; their figures as dicts."""
    from onboard_probe import ONBOARD, OnboardRun

    run = OnboardRun(log_dir, domain_id, params=params, env=env)
    try:
        run.start_feed()
        for name in ONBOARD:
            fig = run.start(name, 60.0)
            print(f'  {label}: {name} first message {_fmt(fig.first_message_s, "s")}, RSS {_fmt(fig.rss_mb, "MB")}',
                  flush=True)
        got = run.wait_sysid_result(120.0)
        print(f'  {label}: sysid result {"received" if got else "NOT received"}', flush=True)
    finally:
        figures = run.stop()
    return {n: vars(f) for n, f in figures.items()}


def phase_variant(log_dir: Path, domain_id: int) -> dict[str, dict]:
    """This tree's onboard nodes started through test/bench/startup_phases.py: per node, seconds from the process
    start to each phase mark (and its CPU time then), and to the probe's first message."""
    import re

    from onboard_probe import ONBOARD, OnboardRun

    from hdi_detector.system import processes

    wrapper = str(Path(__file__).with_name('startup_phases.py'))
    started: dict[str, float] = {}
    argv, start = processes.NodeSpec.argv, processes.ProcessGroup.start

    def phased_argv(spec):
        a = argv(spec)
        return [sys.executable, wrapper, spec.name, *a[1:]] if spec.name in FIVE else a

    def timed_start(group, spec):
        started[spec.name] = time.monotonic()
        return start(group, spec)
    processes.NodeSpec.argv, processes.ProcessGroup.start = phased_argv, timed_start
    run = OnboardRun(log_dir, domain_id)
    out: dict[str, dict] = {}
    try:
        run.start_feed()
        for name in ONBOARD:
            fig = run.start(name, 60.0)
            out[name] = {'probe saw first message': (fig.first_message_s, fig.cpu_to_first_s)}
    finally:
        run.stop()
        processes.NodeSpec.argv, processes.ProcessGroup.start = argv, start
    for name in FIVE:
        for m in re.finditer(r'PHASE (.+?) (\d+\.\d+) cpu (\S+)', run.log_text(name)):
            out[name].setdefault(m.group(1), (float(m.group(2)) - started[name], float(m.group(3))))
    return out


def print_phases(phases: dict[str, dict]) -> None:
    """Per node: the phase marks in time order, seconds after the process start (CPU seconds)."""
    print('\nstart-up phases, s after the process start (CPU s of the process then):')
    for name in FIVE:
        marks = sorted(phases.get(name, {}).items(), key=lambda kv: kv[1][0] if kv[1][0] is not None else 1e9)
        print(f'  {name}: ' + '; '.join(f'{k} {_fmt(t, "s")} ({_fmt(c, "s")})' for k, (t, c) in marks))


def demo_variant(label: str, out_dir: Path, domain_id: int, env: dict, params: dict) -> dict:
    """Fly the demo with this variant's code (and node parameters) in a child process; the onboard nodes'
    VmRSS samples."""
    code = ('import json,sys; sys.path.insert(0, %r); from bench_onboard_memory import _demo_child; '
            'print("DEMO_JSON " + json.dumps(_demo_child(%r, %d, json.loads(%r))))') % (
                str(Path(__file__).parent), str(out_dir), domain_id, json.dumps(params))
    proc = subprocess.run([sys.executable, '-c', code], env={**os.environ, **env}, capture_output=True, text=True,
                          timeout=900)
    for line in proc.stdout.splitlines():
        if line.startswith('DEMO_JSON '):
            return json.loads(line[len('DEMO_JSON '):])
    print(f'  {label}: demo failed (exit {proc.returncode}): {proc.stderr[-1500:]}', flush=True)
    return {}


def _demo_child(out_dir: str, domain_id: int, overrides: dict) -> dict:
    """In the child: run_flight of the demo, sampling /proc/<pid>/status of the onboard nodes every 2 s of sim time."""
    from hdi_detector.system.demo import DEFAULT_SCENARIO, run_flight, scenario_duration_s

    samples: dict[str, list[float]] = {n: [] for n in FIVE}
    peaks: dict[str, float] = {}

    def sample(group, _node):
        for name in FIVE:
            proc = group.procs.get(name)
            if proc is None:
                continue
            for key, store in (('VmRSS', samples[name]), ('VmHWM', None)):
                try:
                    line = next(x for x in Path(f'/proc/{proc.pid}/status').read_text().splitlines()
                                if x.startswith(key + ':'))
                except (OSError, StopIteration):
                    continue
                mb = int(line.split()[1]) / 1024.0
                if store is None:
                    peaks[name] = mb
                else:
                    store.append(mb)
        return None

    duration = scenario_duration_s(DEFAULT_SCENARIO)
    times = [t for t in range(2, int(duration), 2)] + [duration - 0.5]
    summary = run_flight(Path(out_dir), 'qdrone_payload', DEFAULT_SCENARIO, 1.0, domain_id=domain_id, progress=False,
                         extra_nodes=('sysid_node',), actions=[(float(t), sample) for t in times],
                         overrides=overrides)
    return {'ok': summary.get('ok'), 'verdict': summary.get('verdict'), 'samples': samples, 'peaks': peaks}


def _fmt(v, unit: str) -> str:
    return '  n/a' if v is None else (f'{v:.2f} {unit}' if unit == 's' else f'{v:.0f} {unit}')


def _loadavg() -> str:
    return ' '.join(Path('/proc/loadavg').read_text().split()[:3])


def report(results: dict[str, dict]) -> None:
    """The per-node table and the target lines."""
    labels = list(results)
    nodes = list(next(iter(results.values())))
    head = ' | '.join(f'{lab}: first msg s (CPU s) / RSS MB / peak MB / PSS MB / torch' for lab in labels)
    print(f'\n| node | {head} |\n|---|' + '---|' * len(labels))
    for n in nodes:
        cells = []
        for lab in labels:
            f = results[lab].get(n, {})
            cells.append(f"{_fmt(f.get('first_message_s'), 's')} ({_fmt(f.get('cpu_to_first_s'), 's')}) / "
                         f"{_fmt(f.get('rss_mb'), 'MB')} / "
                         f"{_fmt(f.get('peak_rss_mb'), 'MB')} / {_fmt(f.get('pss_mb'), 'MB')} / "
                         f"{'yes' if f.get('torch_mapped') else 'no'}")
        print(f'| {n} | ' + ' | '.join(cells) + ' |')
    for lab in labels:
        figs = results[lab]
        rss = [figs[n].get('rss_mb') or 0.0 for n in FIVE]
        peak = [figs[n].get('peak_rss_mb') or 0.0 for n in FIVE]
        pss = [figs[n].get('pss_mb') or 0.0 for n in FIVE]
        over = [n for n, f in figs.items() if (f.get('peak_rss_mb') or 0.0) > RSS_LIMIT_MB]
        slow = [n for n, f in figs.items() if f.get('first_message_s') is None or f['first_message_s'] > FIRST_LIMIT_S]
        slow_cpu = [n for n, f in figs.items() if f.get('cpu_to_first_s') is None or f['cpu_to_first_s'] > FIRST_LIMIT_S]
        print(f'\n{lab}: five nodes (estimator, feature, detector, gripper, sysid) RSS after start {sum(rss):.0f} MB, '
              f'peak {sum(peak):.0f} MB (target <= {TOTAL_LIMIT_MB:.0f}: {"met" if sum(peak) <= TOTAL_LIMIT_MB else "MISSED"})'
              f', PSS together {sum(pss):.0f} MB'
              f'; nodes over {RSS_LIMIT_MB:.0f} MB at peak: {over or "none"}; first message later than '
              f'{FIRST_LIMIT_S} s: {slow or "none"} (wall, this machine\'s load); CPU time to first message over '
              f'{FIRST_LIMIT_S} s (the idle-machine estimate): {slow_cpu or "none"}')


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--before', default='', help='git revision of the "before" numbers (default: see above)')
    parser.add_argument('--no-before', action='store_true', help='measure this tree only')
    parser.add_argument('--torch-step', action='store_true', help="also this tree with detector backend:=torch")
    parser.add_argument('--demo', action='store_true', help='also fly the demo per variant and sample RSS')
    parser.add_argument('--json', type=Path, default=None, help='write all figures here')
    parser.add_argument('--phases', action='store_true', help='also start this tree\'s nodes through '
                        'startup_phases.py and print when each import, participant, first input and first output '
                        'happened (own cost, input waits and discovery told apart)')
    args = parser.parse_args(argv)
    from onboard_probe import bench_domain
    domain = bench_domain()
    print(f'load average at start: {_loadavg()} ({os.cpu_count()} cores)')
    with tempfile.TemporaryDirectory(prefix='bench_onboard_') as tmp:
        tmp = Path(tmp)
        variants = [('after (numpy)', {}, {})]
        if args.torch_step:
            variants.append(('after, torch step', {}, {'detector_node': {'backend': 'torch'}}))
        if not args.no_before:
            rev = args.before or default_before()
            tree = archive(rev, tmp / 'before')
            sha = subprocess.run(['git', 'rev-parse', '--short', rev], cwd=REPO, capture_output=True, text=True).stdout
            variants.append((f'before ({sha.strip()}, torch)', {'PYTHONPATH': str(tree)}, {}))
        results, demos = {}, {}
        for k, (label, env, params) in enumerate(variants):
            t0 = time.monotonic()
            results[label] = probe_variant(label, tmp / f'logs{k}', domain, env, params)
            print(f'  {label}: {time.monotonic() - t0:.0f} s, load average {_loadavg()}', flush=True)
            if args.demo:
                demos[label] = demo_variant(label, tmp / f'demo{k}', domain, env, params)
        phases = phase_variant(tmp / 'phases', domain) if args.phases else None
    report(results)
    if phases:
        print_phases(phases)
    for label, d in demos.items():
        if not d:
            continue
        mx = {n: max(v) if v else 0.0 for n, v in d['samples'].items()}
        print(f'\ndemo, {label} (handover {"ok" if d.get("ok") else "FAILED"}: {d.get("verdict")}): max sampled VmRSS ' +
              ', '.join(f'{n} {v:.0f}' for n, v in mx.items()) + f' MB; together {sum(mx.values()):.0f} MB; '
              f'peak (VmHWM) together {sum(d["peaks"].values()):.0f} MB')
    print(f'\nload average at end: {_loadavg()}')
    if args.json:
        args.json.write_text(json.dumps({'nodes': results, 'demo': demos, 'phases': phases}, indent=1, default=str))
    return 0


if __name__ == '__main__':
    sys.exit(main())
