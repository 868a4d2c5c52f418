"""The package's layers point down (doc/architecture.md): the import contract in setup.cfg holds, and no two
top-level packages of hdi_detector import each other, directly or round a longer loop.

Both read the checkout's own code (a child process with the repository first on the path), every import
statement counted, those inside functions too: a lazy import is still a dependency.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parents[1]

pytest.importorskip('importlinter', reason='import-linter is not installed (pinned in .ci/requirements.txt)')


def _run(code: str) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(REPO_ROOT), os.environ.get('PYTHONPATH', '')]))
    return subprocess.run([sys.executable, '-c', code], cwd=REPO_ROOT, env=env, capture_output=True, text=True,
                          timeout=120)


def test_import_contract_holds():
    """``lint-imports`` on setup.cfg's contract (no cache: nothing written into the checkout)."""
    res = _run('import sys\n'
               'from importlinter.cli import lint_imports\n'
               "sys.exit(lint_imports(config_filename='setup.cfg', no_cache=True))\n")
    assert res.returncode == 0, f'import contract broken (setup.cfg [importlinter]):\n{res.stdout}\n{res.stderr}'


_PACKAGE_GRAPH = r'''
import json
import grimp

import hdi_detector
graph = grimp.build_graph('hdi_detector')
edges = set()
for module in graph.modules:
    here = module.split('.')[1] if module.count('.') else None
    for imported in graph.find_modules_directly_imported_by(module):
        there = imported.split('.')[1] if imported.count('.') else None
        if here and there and here != there:
            edges.add((here, there))
print(json.dumps({'file': hdi_detector.__file__, 'edges': sorted(edges)}))
'''


def _cycle(edges: set[tuple[str, str]]) -> list[str] | None:
    """One loop in the directed graph ``edges`` (its nodes in order, the first repeated), else None."""
    out: dict[str, list[str]] = {}
    for a, b in edges:
        out.setdefault(a, []).append(b)
    state: dict[str, int] = {}  # 1 on the current path, 2 done
    path: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = 1
        path.append(node)
        for nxt in sorted(out.get(node, ())):
            if state.get(nxt) == 1:
                return path[path.index(nxt):] + [nxt]
            if nxt not in state:
                found = visit(nxt)
                if found:
                    return found
        path.pop()
        state[node] = 2
        return None

    for start in sorted(out):
        if start not in state:
            found = visit(start)
            if found:
                return found
    return None


def test_cycle_finder_finds_a_loop():
    """The check below is not vacuous: a three-package loop is found, a chain is not."""
    assert _cycle({('a', 'b'), ('b', 'c'), ('c', 'a')}) == ['a', 'b', 'c', 'a']
    assert _cycle({('a', 'b'), ('b', 'c'), ('a', 'c')}) is None


def test_no_package_level_import_loop():
    res = _run(_PACKAGE_GRAPH)
    assert res.returncode == 0, res.stderr
    report = json.loads(res.stdout)
    assert Path(report['file']).resolve().parent == REPO_ROOT / 'hdi_detector', report['file']
    edges = {tuple(e) for e in report['edges']}
    assert len(edges) > 20  # the graph was read (the package has ~70 such edges)
    loop = _cycle(edges)
    assert loop is None, f'package-level import loop: {" -> ".join(loop)}'


def test_torch_free_packages_import_without_torch():
    """``artifact`` (the vehicle reads models through it) and ``testing`` (the doubles) import neither torch nor
    rclpy; their torch modules (``artifact.pt``, ``artifact.network``, ``testing.random_model``) are opt-in."""
    res = _run('import sys\n'
               'import hdi_detector.artifact, hdi_detector.testing, hdi_detector.detection\n'
               "print(sorted(m for m in ('torch', 'rclpy') if m in sys.modules))\n")
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip() == '[]', res.stdout
