"""The one model-conversion command: a torch ``.pt`` to the numpy ``.npz`` the vehicle loads, for the
detector's LSTM artifact (``hdi_detector.artifact.pt``) and the DNN-MRFT classifier (``sysid.dnn_mrft``).

    python -m hdi_detector.learning.artifact export-npz hdi_detector/models/default.pt
    python -m hdi_detector.learning.artifact export-npz hdi_detector/sysid/models/dnn_mrft_z.pt
    python -m hdi_detector.learning.artifact check hdi_detector/models/default.pt   # exit 1 if stale

It lives here, above ``artifact`` and ``sysid``, because it reads both formats (torch needed); the artifact
error messages name this command. Training and the DNN-MRFT tool write the ``.npz`` themselves, so this is for
a ``.pt`` written before they did.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import torch

from hdi_detector.artifact.meta import ArtifactError
from hdi_detector.artifact.pt import check_npz, export_npz


def is_dnn_mrft(pt_path: Path) -> bool:
    """True for a DNN-MRFT classifier's ``.pt`` (state dict + its parameter space, no artifact ``format``)."""
    try:
        blob = torch.load(pt_path, map_location='cpu', weights_only=True)
    except Exception:  # noqa: BLE001 - unreadable: let the artifact loader name the problem
        return False
    return isinstance(blob, dict) and 'format' not in blob and 'space' in blob


def _export(pt: Path) -> Path:
    """Write the ``.npz`` of one ``.pt``, whichever of the two formats it holds."""
    if is_dnn_mrft(pt):
        from hdi_detector.sysid.dnn_mrft import DnnMrftModel

        try:
            DnnMrftModel.load_torch(pt).save(pt, write_torch=False)
        except ValueError as exc:  # its load error, reported as the artifact's are
            raise ArtifactError(str(exc)) from None
        return pt.with_suffix('.npz')
    return export_npz(pt)


def main(argv: list[str] | None = None) -> int:
    """``python -m hdi_detector.learning.artifact {export-npz,check} MODEL.pt ...``."""
    parser = argparse.ArgumentParser(prog='python -m hdi_detector.learning.artifact',
                                     description='Convert detector artifacts for a torch-free vehicle install.')
    sub = parser.add_subparsers(dest='command', required=True)
    exp = sub.add_parser('export-npz', help='write MODEL.npz (numpy weights) and MODEL.json beside MODEL.pt '
                                            '(a detector artifact or a DNN-MRFT classifier)')
    exp.add_argument('models', nargs='+', type=Path, help='.pt artifacts')
    chk = sub.add_parser('check', help='exit 1 unless MODEL.npz holds the weights and metadata of MODEL.pt')
    chk.add_argument('models', nargs='+', type=Path, help='.pt artifacts')
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    code = 0
    for pt in args.models:
        try:
            if args.command == 'export-npz':
                print(f'wrote {_export(pt)}')
            else:
                problem = check_npz(pt)
                print(f'{pt}: ' + (problem or 'the .npz matches'))
                code = code or (1 if problem else 0)
        except ArtifactError as exc:
            print(f'error: {exc}', file=sys.stderr)
            code = 2
    return code


if __name__ == '__main__':
    sys.exit(main())
