"""Simulated flights (``generate_flights`` output) -> feature-table CSVs for training, split kept.

    python -m hdi_detector.learning.sim_data SIM_DIR OUT_DIR [--rate-hz 100]

Each bag goes through ``hdi_detector.pipeline.features_from_bag`` (estimator + extractor, the nodes' code)
with z_error_m normalised by the flight's own G (eq 23), computed from the analytic z-channel
linearisation of the flight's platform (with the generator's drawn overrides) against the nominal
``qdrone``: what a perfect identification would give (same PD gains, so G = K_eqP T_T / (K_eqT T_P)).
The payload platform's flights are then what the handover sees after sysid_node sets G, and the model
learns one pull signature for both platforms. Already converted flights are skipped (resumable).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import yaml

from hdi_detector.features.extractor import DEFAULT_RATE_HZ
from hdi_detector.features.table import save_feature_csv

TRAINED_PLATFORM = 'qdrone'


def platform_params(name: str = TRAINED_PLATFORM) -> dict[str, float]:
    """P (keys k_eq, kp, kd, t_s) of a simulated platform profile, for the artifact (sysid's G of eq 23)."""
    from hdi_detector.sim import load_platform, z_channel_linearisation
    plat = load_platform(name)
    z = z_channel_linearisation(plat)
    return {'k_eq': z.k_eq, 'kp': float(plat.controller.kp_z), 'kd': float(plat.controller.kd_z), 't_s': z.t1_s}


def oracle_g(flight_yaml: Path) -> tuple[str, float]:
    """(platform name, G of eq 23) of one generated flight from its scenario YAML."""
    from hdi_detector.sim import load_platform, z_channel_linearisation
    from hdi_detector.sim.draw import platform_with_overrides
    data = yaml.safe_load(Path(flight_yaml).read_text())
    plat = platform_with_overrides(load_platform(data['platform']), data.get('platform_overrides', {}))
    ref = z_channel_linearisation(load_platform(TRAINED_PLATFORM))
    z = z_channel_linearisation(plat)
    return data['platform'], (z.k_eq * ref.t1_s) / (ref.k_eq * z.t1_s)


def convert(src: Path, dst: Path, rate_hz: float = DEFAULT_RATE_HZ, log=print, feature_set: str = 'six_ez') -> int:
    """Convert every ``{train,val,test}/flight_*`` bag under ``src`` (or every bag of a ``windy_sets``
    folder, as ``train``); returns how many were written. ``feature_set`` 'all' keeps every feature."""
    from hdi_detector.pipeline import features_from_bag
    written = 0
    jobs = [(split, bag, bag.with_suffix('.yaml')) for split in ('train', 'val', 'test')
            for bag in sorted((src / split).glob('flight_*'))]
    manifest = src / 'manifest.json'
    if not jobs and manifest.exists():  # a windy_sets folder: its flights carry the payload profile's G
        import json
        jobs = [('train', src / r['name'], None) for r in json.loads(manifest.read_text())['flights']]
    for split, bag, scenario in jobs:
        if not (bag.is_dir() and (bag / 'metadata.yaml').exists()):
            continue
        out = dst / split / f'{bag.name}.csv'
        if not out.exists():
            if scenario is not None:
                platform, g = oracle_g(scenario)
            else:
                platform, g = 'qdrone_payload', _payload_g()
            table = features_from_bag(bag, feature_set, rate_hz, normalisation_g=g)
            save_feature_csv(table, out)
            written += 1
            log(f'{out}: {len(table)} steps, {platform}, G {g:.3f}, skipped {dict(table.info["extractor_rejections"])}')
    return written


def _payload_g() -> float:
    """G of eq 23 of the nominal payload profile against the trained platform."""
    from hdi_detector.sim import load_platform, z_channel_linearisation
    ref = z_channel_linearisation(load_platform(TRAINED_PLATFORM))
    z = z_channel_linearisation(load_platform('qdrone_payload'))
    return (z.k_eq * ref.t1_s) / (ref.k_eq * z.t1_s)


def main(argv: list[str] | None = None) -> int:
    """Command line."""
    ap = argparse.ArgumentParser(prog='python -m hdi_detector.learning.sim_data', description=__doc__.split('\n')[0])
    ap.add_argument('src', type=Path)
    ap.add_argument('dst', type=Path)
    ap.add_argument('--rate-hz', type=float, default=DEFAULT_RATE_HZ)
    ap.add_argument('--feature-set', default='six_ez', help="features written ('all': every one)")
    args = ap.parse_args(argv)
    n = convert(args.src, args.dst, args.rate_hz, feature_set=args.feature_set)
    print(f'{n} flights converted', file=sys.stderr)
    return 0


if __name__ == '__main__':
    sys.exit(main())
