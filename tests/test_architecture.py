"""The shape of the code base: import contracts and the size rule for product modules.

The import contracts themselves live in pyproject.toml ([tool.importlinter]); this suite (so
`make test`) runs `lint-imports` on them, with import-linter's report as the message when one
breaks.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
#: The packages the wheel ships (pyproject's [tool.setuptools.packages.find] include).
PRODUCT = ("kinematics", "backend", "description", "sim", "rover_link", "control", "recording", "experiments", "app", "bench")
#: Lines a product module may have before it must say why it is longer.
SIZE_LIMIT = 500
REASON = "Longer than 500 lines because"


def _product_modules() -> list[Path]:
    return sorted(p for package in PRODUCT for p in (REPO / package).rglob("*.py"))


def _page_modules() -> list[Path]:
    return sorted((REPO / "frontend_assets").rglob("*.js"))


def test_the_import_contracts_hold():
    lint = Path(sys.executable).with_name("lint-imports")
    done = subprocess.run([str(lint), "--config", str(REPO / "pyproject.toml")], cwd=REPO, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stdout[-4000:] + done.stderr[-2000:]
    assert "0 broken" in done.stdout, done.stdout


def test_the_product_packages_are_the_ones_checked():
    """A new top-level package must join the contracts (and this list) to be shipped."""
    shipped = {p.name for p in REPO.iterdir() if (p / "__init__.py").is_file()} - {"tests", "devtools", "frontend_assets"}
    assert shipped == set(PRODUCT)


def long_modules_without_a_reason(paths: list[Path]) -> list[str]:
    """'path: N lines' for each module over SIZE_LIMIT lines whose top does not say why."""
    offenders = []
    for path in paths:
        text = path.read_text()
        lines = text.count("\n")
        if lines <= SIZE_LIMIT:
            continue
        head = (ast.get_docstring(ast.parse(text)) or "").split("\n\n")[0] if path.suffix == ".py" else text[:1500]
        if REASON not in head:
            offenders.append(f"{path.relative_to(REPO) if path.is_relative_to(REPO) else path}: {lines} lines")
    return offenders


def test_every_long_module_states_why():
    offenders = long_modules_without_a_reason(_product_modules() + _page_modules())
    assert not offenders, f"over {SIZE_LIMIT} lines and no '{REASON} ...' at the top: {offenders}"


def test_the_size_rule_finds_a_long_module_and_accepts_its_reason(tmp_path):
    body = "x = 1\n" * (SIZE_LIMIT + 1)
    silent, explained, short = tmp_path / "silent.py", tmp_path / "explained.py", tmp_path / "short.js"
    silent.write_text('"""A module."""\n' + body)
    explained.write_text(f'"""A module. {REASON} it must."""\n' + body)
    short.write_text("const x = 1;\n" * SIZE_LIMIT)
    assert long_modules_without_a_reason([silent, explained, short]) == [f"{silent}: {SIZE_LIMIT + 2} lines"]
