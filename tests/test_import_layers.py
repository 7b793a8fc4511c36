"""The import-layer contract of pyproject.toml ([tool.importlinter]), and the CLI's parsers without torch.

The contract (import-linter, run as ``lint-imports`` does): every package of ``adr1`` imports
only from packages in lower layers, packages of one layer not from each other, and the modules
of one package without cycles. A failure prints import-linter's report, which names each
offending import (importer, imported module and line).
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import importlinter  # noqa: F401  (the test extra's import-linter: a missing one fails here, not in the subprocess)

import adr1

REPO = Path(__file__).resolve().parents[1]
SOURCE = Path(adr1.__file__).resolve().parents[1]


def _python(code: str, cwd: Path = REPO) -> subprocess.CompletedProcess[str]:
    """Run ``code`` in a fresh interpreter that imports this checkout's ``adr1``."""
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(SOURCE), os.environ.get("PYTHONPATH", "")]))
    return subprocess.run([sys.executable, "-c", code], cwd=cwd, env=env, capture_output=True, text=True, timeout=300, check=False)


def test_the_import_layer_contract_holds() -> None:
    run = _python(
        "import sys\nfrom importlinter.cli import lint_imports\n"
        f"sys.exit(lint_imports(config_filename={str(REPO / 'pyproject.toml')!r}, no_cache=True, no_logo=True))"
    )
    assert run.returncode == 0, f"import-linter contract broken (pyproject.toml [tool.importlinter]):\n{run.stdout}\n{run.stderr}"


def test_the_cli_builds_every_parser_without_torch() -> None:
    # `adr1 import-occ3d` runs in an environment without torch (docs/occ3d.md), and `adr1 --help` should be quick.
    run = _python(
        "import sys\nimport adr1.cli\nimport adr1.data\nadr1.cli.build_parser()\n"
        "print(sorted(m for m in ('torch', 'safetensors', 'vector_quantize_pytorch') if m in sys.modules))"
    )
    assert run.returncode == 0, run.stderr
    assert run.stdout.strip() == "[]", f"building adr1's parsers imported {run.stdout.strip()}"
