"""``evaluate``: a model artifact on feature tables or bags: per-step accuracy and event-level metrics.

Per-step accuracy is what Keras would report (argmax per step vs label). Event-level metrics follow the
paper's n-consecutive confirmation (``hdi_detector.detection.ConfirmationFilter``): events detected, false
events per minute, detection latency from onset (median, p95) and the event confusion matrix; see
``hdi_detector.learning.metrics``. ``--report DIR`` writes report.md with PNG plots (features with true and
predicted labels over time per flight; the per-step confusion matrix).

Example::

    evaluate /work/shared/real_flights --model twist.pt --report eval_real/
    evaluate sim_flights/test                      # the shipped default model on simulated bags
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from hdi_detector import cli
from hdi_detector.features.table import DatasetError


def build_parser() -> argparse.ArgumentParser:
    """Command-line options."""
    p = cli.ArgumentParser(prog='evaluate', description=__doc__)
    p.add_argument('data', nargs='+', help='feature-table CSVs, bags, or folders of them')
    p.add_argument('--model', default='', help="model artifact (.pt; default: the shipped default model)")
    p.add_argument('--confirmation-steps', type=int, default=0, help="n (0: the artifact's)")
    p.add_argument('--tolerance-s', type=float, default=0.5,
                   help='a confirmation up to this long after an event still detects it')
    p.add_argument('--max-gap-s', type=float, default=0.0,
                   help='restart the LSTM state after gaps longer than this, as the detector does (the node\'s '
                        'max_gap_s is 0.1 s); 0: run each flight straight through')
    p.add_argument('--normalisation-g', type=float, default=1.0, help='G applied to z_error_m of bags')
    p.add_argument('--report', type=Path, default=None, help='folder for report.md + PNGs (default: no report)')
    p.add_argument('--title', default='', help="report title (default: 'Evaluation of <model id>')")
    p.add_argument('--threads', type=cli.int_in(1, 256), default=1, help='torch threads (the machine is shared)')
    return p


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``evaluate`` console script."""
    parser = build_parser()
    args = parser.parse_args(argv)
    missing = cli.missing_path(args.data) or (args.model and cli.missing_path([args.model], 'model'))
    if missing:  # answered before importing torch (seconds)
        return cli.report(parser.prog, missing)
    import torch
    torch.set_num_threads(max(1, args.threads))
    from hdi_detector.artifact.meta import ArtifactError
    from hdi_detector.artifact.pt import load_artifact
    from hdi_detector.learning.evaluation import evaluate_flight, metrics_markdown, write_report
    from hdi_detector.learning.sources import load_tables

    try:
        art = load_artifact(args.model or None)
        tables = load_tables(args.data, art.feature_rate_hz, normalisation_g=args.normalisation_g)
    except (ArtifactError, DatasetError) as exc:
        return cli.report(parser.prog, exc)
    n = args.confirmation_steps or art.meta.confirmation_steps
    try:
        evals, t0 = [], time.perf_counter()
        for t in tables:
            evals.append(evaluate_flight(art.model, art.norm_mean, art.norm_std, art.feature_names, art.class_names, t,
                                         art.feature_rate_hz, n, args.tolerance_s, max_gap_s=args.max_gap_s))
            if len(tables) > 1:
                print(cli.progress_line('evaluate', len(evals), len(tables), 'flights', time.perf_counter() - t0),
                      file=sys.stderr, flush=True)
    except DatasetError as exc:
        return cli.report(parser.prog, exc)
    title = args.title or f'Evaluation of {art.model_id} ({Path(str(art.path)).name})'
    print(metrics_markdown(evals, title))
    if args.report:
        path = write_report(evals, args.report, title)
        print(f'report: {path}', file=sys.stderr)
    return 0


if __name__ == '__main__':
    sys.exit(main())
