"""``replay_eval``: evaluate recorded bags offline through the same code the nodes run.

For each bag (recorded by the demo, the flight generator, or a real vehicle with the same topics):
``imu/data_raw`` + ``mocap/pose`` -> :class:`hdi_detector.estimation.Estimator` -> ``setpoint`` +
``motor_commands`` -> :class:`hdi_detector.features.FeatureExtractor` (``hdi_detector.pipeline``) ->
:class:`hdi_detector.detection.StreamingDetector` (the detector node's class, LSTM state carried step
to step) -> metrics against ``ground_truth/interaction`` (per-step accuracy, event-level results
after the n-consecutive confirmation), plus a Markdown report with plots. The handover outcome of each
bag (kept / in_time / late / premature, with the release time) is decided by the gripper's own state
machine on the replayed detections and velocities (``hdi_detector.system.handover_replay``). Start-up
(the first ``--startup-s`` of a bag, while the LSTM warms up from its zero state) is reported apart from
steady flight.

    replay_eval bags/ --report out/replay
    replay_eval flight_bag --model my.pt --normalisation-g 1.7
"""
from __future__ import annotations

import argparse
import gc
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hdi_detector import cli
from hdi_detector.rosio.bag import BagError


@dataclass
class ReplayResult:
    """One bag's evaluation and how long each stage took [s] (wall clock; ``cpu_s``: this process's CPU time)."""

    evaluation: object  # hdi_detector.learning.evaluation.FlightEval
    flight_s: float
    features_s: float
    detector_s: float
    detections: list  # DetectionResult per feature step (None where rejected)
    cpu_s: float = 0.0
    handover: object = None  # hdi_detector.system.handover_replay.HandoverOutcome
    startup_s: float = 1.0
    startup_confirmations: list = None  # (stamp s, class name) confirmed in the first startup_s
    steady_accuracy: float = float('nan')  # per-step accuracy after startup_s
    steady_false_pulls: list = None  # stamps of confirmed pulls outside labelled pulls, after startup_s

    @property
    def bag(self) -> str:
        """The bag's name as the report shows it (its folder, with the parent for generated splits)."""
        p = Path(self.evaluation.source)
        return f'{p.parent.name}/{p.name}' if p.parent.name in ('train', 'val', 'test') else p.name

    @property
    def speedup(self) -> float:
        """Flight duration over processing time (x real time)."""
        return self.flight_s / max(self.features_s + self.detector_s, 1e-9)


def replay_bag(path: Path, artifact, confirmation_steps: int, max_gap_s: float = 0.1,
               normalisation_g: float = 1.0, tolerance_s: float = 0.5, startup_s: float = 1.0,
               release_budget_s: float = 0.5, release_rule: str = 'auto') -> ReplayResult:
    """Run one bag through estimator, features and the streaming detector; evaluate it, and decide its
    handover with the gripper's state machine (``release_budget_s``: in time or late).
    ``release_rule``: the detector's (``hdi_detector.detection.release_rule``; 'auto', as detector_node)."""
    from hdi_detector.detection import StreamingDetector
    from hdi_detector.learning.dataset import class_index
    from hdi_detector.learning.evaluation import FlightEval, to_interaction
    from hdi_detector.learning.metrics import event_metrics
    from hdi_detector.learning.train import accuracies
    from hdi_detector.pipeline import cyclic_gc_paused, features_from_bag
    from hdi_detector.system.handover_replay import false_confirmed_pulls, handover_outcome

    with cyclic_gc_paused():  # no full collection over the heap (torch's) in the middle of a bag
        c0, t0 = time.process_time(), time.perf_counter()
        velocities: list = []
        table = features_from_bag(path, artifact.feature_set, artifact.feature_rate_hz, normalisation_g,
                                  velocity_out=velocities)
        # Nothing to score against, or nothing to score: say so instead of printing metrics (issue 20).
        if not table.info.get('labelled', False):
            raise BagError(f'{path}: no ground_truth/interaction topic: there are no labels to score against')
        if len(table) < 2 or not table.duration_s > 0.0:
            raise BagError(f'{path}: {len(table)} feature step(s) over {table.duration_s:.1f} s: no flight to score '
                           '(all-zero or missing stamps?)')
        t1 = time.perf_counter()
        detector = StreamingDetector(artifact, confirmation_steps, max_gap_s, release_rule=release_rule)
        names = tuple(artifact.feature_names)  # the detector compares names as a tuple on every step
        values = table.select(names)
        results = [detector.step(t, names, v) for t, v in zip(table.t_s, values)]
        t2 = time.perf_counter()
        cn = tuple(artifact.class_names)
        n_cls = len(cn)
        probs = np.stack([r.probabilities if r is not None else np.full(n_cls, np.nan) for r in results]) \
            if results else np.zeros((0, n_cls))
        none_idx = cn.index('none')
        pred_idx = np.where(np.isnan(probs).any(axis=1), none_idx, np.nan_to_num(probs).argmax(axis=1)) \
            if len(probs) else np.zeros(0, dtype=np.int64)
        true_idx = class_index(table.labels, cn)
        acc, bacc = accuracies(true_idx, pred_idx, n_cls)
        true, pred = to_interaction(true_idx, cn), to_interaction(pred_idx, cn)
        ev = event_metrics(table.t_s, true, pred, confirmation_steps, cn, artifact.feature_rate_hz, tolerance_s)
        evaluation = FlightEval(table, cn, probs, true, pred, acc, bacc, ev)
        labels = table.labels if table.info.get('labelled') else None
        vel = np.asarray(velocities, dtype=np.float64).reshape(-1, 3) if velocities else None
        handover = handover_outcome(table.t_s, results, vel, labels, confirmation_steps, release_budget_s,
                                    tolerance_s)
        t_first = float(table.t_s[0]) if len(table.t_s) else 0.0
        startup = [(float(r.stamp_s), r.interaction_name) for r in results
                   if r is not None and r.newly_confirmed and r.stamp_s - t_first < startup_s]
        steady = table.t_s - t_first >= startup_s
        steady_acc = float(np.mean(true_idx[steady] == pred_idx[steady])) if steady.any() else float('nan')
        steady_false = false_confirmed_pulls(table.t_s, results, labels, tolerance_s, skip_s=startup_s)
        return ReplayResult(evaluation, table.duration_s, t1 - t0, t2 - t1, results, time.process_time() - c0,
                            handover, startup_s, startup, steady_acc, steady_false)


def _replay_worker(job: tuple) -> ReplayResult:
    """One bag in a worker process (loads the artifact itself; results come back pickled)."""
    import torch
    torch.set_num_threads(1)
    from hdi_detector.artifact.pt import load_artifact
    bag, model, n, g, startup_s, budget_s, rule = job
    art = load_artifact(model or None)
    gc.freeze()  # torch and the model are here for good: later collections need not walk them
    result = replay_bag(bag, art, n, normalisation_g=g, startup_s=startup_s, release_budget_s=budget_s,
                        release_rule=rule)
    result.detections = []  # not needed by the CLI; keeps the pickle small
    return result


def handover_markdown(results: list[ReplayResult], budget_s: float) -> str:
    """Per bag: handover outcome (the gripper's decision), start-up confirmations, steady-flight figures."""
    startup_s = results[0].startup_s if results else 1.0
    lines = ['## Handover outcome per bag (the gripper state machine on the replayed detections)', '',
             f'Outcome: kept (no release), in_time (released during a pull within {1000 * budget_s:.0f} ms of its '
             'onset), late, premature (released while nobody pulled: the cup dropped). Start-up = the first '
             f'{startup_s:g} s of the bag (the LSTM starts from a zero state there); steady = the rest.', '',
             '| bag | duration s | pulls | outcome | release s | latency ms | start-up confirmations | '
             'steady per-step acc | steady false pulls | steady false pulls / min |',
             '|---|---|---|---|---|---|---|---|---|---|']
    for r in results:
        h = r.handover
        su = ', '.join(f'{c} {t:.2f} s' for t, c in (r.startup_confirmations or [])) or '-'
        minutes = max(r.flight_s - r.startup_s, 0.0) / 60.0
        nf = len(r.steady_false_pulls or [])
        lines.append(f'| {r.bag} | {r.flight_s:.1f} | {len(h.pulls)} | {h.outcome}'
                     f'{" (pull missed)" if h.pull_missed else ""} | '
                     f'{"-" if h.release_s is None else f"{h.release_s:.3f}"} | '
                     f'{"-" if h.latency_s is None else f"{1000 * h.latency_s:.0f}"} | {su} | '
                     f'{r.steady_accuracy:.4f} | {nf} | {nf / minutes if minutes > 0 else float("nan"):.2f} |')
    counts = {k: sum(r.handover.outcome == k for r in results) for k in ('kept', 'in_time', 'late', 'premature',
                                                                          'released')}
    lines += ['', 'Outcomes: ' + ', '.join(f'{k} {v}' for k, v in counts.items() if v or k != 'released')
              + f'; pulls missed {sum(r.handover.pull_missed for r in results)}.']
    return '\n'.join(lines) + '\n'


def find_bags(paths: list[str]) -> list[Path]:
    """Bag folders among ``paths`` (a bag folder holds metadata.yaml; folders are searched recursively)."""
    bags: list[Path] = []
    for p in map(Path, paths):
        if (p / 'metadata.yaml').exists():
            bags.append(p)
        elif p.is_dir():
            bags.extend(sorted(m.parent for m in p.rglob('metadata.yaml')))
        else:
            raise BagError(f'{p}: not a bag folder (no metadata.yaml) and not a folder of bags')
    if not bags:
        raise BagError(f'no bags found in {paths}')
    return bags


def build_parser() -> argparse.ArgumentParser:
    """Command-line options of ``replay_eval``."""
    parser = cli.ArgumentParser(prog='replay_eval', description=__doc__)
    parser.add_argument('bags', nargs='+', help='bag folders, or folders holding bags')
    parser.add_argument('--model', default='', help='model artifact (.pt; default: the shipped default model)')
    parser.add_argument('--confirmation-steps', type=cli.int_in(0, 10_000), default=0, help="n (0: the artifact's)")
    parser.add_argument('--normalisation-g', type=cli.positive_float, default=1.0, help='G applied to z_error_m')
    parser.add_argument('--report', type=Path, default=None, help='folder for report.md + PNGs (default: no report)')
    parser.add_argument('--jobs', type=cli.int_in(1, 256), default=1, help='bags evaluated in parallel worker processes')
    parser.add_argument('--startup-s', type=cli.positive_float, default=1.0,
                        help='first seconds of each bag reported apart as start-up (the LSTM warms up)')
    parser.add_argument('--release-budget-s', type=cli.positive_float, default=0.5,
                        help='a release within this long after the pull onset is in time, later is late')
    parser.add_argument('--release-rule', default='auto', choices=('auto', 'none', 'warmup', 'pull_gate', 'z_gate'),
                        help="the detector's release rule (as detector_node's parameter)")
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``replay_eval``."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:  # a wrong path is answered now, not after importing torch (seconds)
        find_bags(args.bags)
    except BagError as err:
        return cli.report(parser.prog, err)
    if args.model and (missing := cli.missing_path([args.model], 'model')):
        return cli.report(parser.prog, missing)
    import torch
    torch.set_num_threads(1)
    from hdi_detector.artifact.meta import ArtifactError
    from hdi_detector.artifact.pt import load_artifact
    from hdi_detector.learning.evaluation import metrics_markdown, write_report

    try:
        art = load_artifact(args.model or None)
        gc.freeze()  # torch and the model are here for good: later collections need not walk them
        bags = find_bags(args.bags)
        n = args.confirmation_steps or art.meta.confirmation_steps
        wall0 = time.perf_counter()
        if args.jobs > 1 and len(bags) > 1:
            from concurrent.futures import ProcessPoolExecutor
            with ProcessPoolExecutor(min(args.jobs, len(bags))) as pool:
                results = list(pool.map(_replay_worker, [(b, args.model, n, args.normalisation_g, args.startup_s,
                                                          args.release_budget_s, args.release_rule) for b in bags]))
        else:
            results = []
            for b in bags:
                results.append(replay_bag(b, art, n, normalisation_g=args.normalisation_g, startup_s=args.startup_s,
                                          release_budget_s=args.release_budget_s, release_rule=args.release_rule))
                if len(bags) > 1:
                    print(cli.progress_line('replay_eval', len(results), len(bags), f'bags ({b.name})',
                                            time.perf_counter() - wall0), file=sys.stderr, flush=True)
        wall_s = time.perf_counter() - wall0
    except (ArtifactError, BagError, ValueError) as err:
        return cli.report(parser.prog, err)
    evals = [r.evaluation for r in results]
    title = f'Replay of {len(bags)} bag(s) with {art.model_id} (release rule {args.release_rule})'
    handover_md = handover_markdown(results, args.release_budget_s)
    print(metrics_markdown(evals, title))
    print(handover_md)
    flight = sum(r.flight_s for r in results)
    feats = sum(r.features_s for r in results)
    det = sum(r.detector_s for r in results)
    cpu_s = sum(r.cpu_s for r in results)
    print(f'processed {flight:.1f} s of flight in {feats + det:.2f} s of work ({flight / max(feats + det, 1e-9):.0f}x real '
          f'time: bag + estimator + features {feats:.2f} s, detector {det:.2f} s; {cpu_s:.2f} s CPU = '
          f'{flight / max(cpu_s, 1e-9):.0f}x); {wall_s:.2f} s wall with '
          f'{max(1, min(args.jobs, len(bags)))} process(es) = {flight / max(wall_s, 1e-9):.0f}x real time')
    if args.report:
        print(f'report: {write_report(evals, args.report, title, appendix=handover_md)}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
