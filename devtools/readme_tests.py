"""Write the suite's collected test count into the README (`make readme-tests`): the number
between the README's tests:count markers, which tests/test_readme.py checks against the
collection of every whole run. Run from the checkout: python -m devtools.readme_tests."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

README = Path(__file__).resolve().parents[1] / "README.md"
MARKER = re.compile(r"(<!-- tests:count -->)\d+(<!-- /tests:count -->)")


def collected() -> int:
    """How many tests `pytest --collect-only` finds in the whole suite."""
    done = subprocess.run(
        [sys.executable, "-m", "pytest", "--collect-only", "-q", "-n", "0"],
        cwd=README.parent, capture_output=True, text=True, check=False,
    )
    found = re.search(r"(\d+) tests? collected", done.stdout)
    if found is None:
        raise SystemExit(f"pytest did not report a collection:\n{done.stdout[-2000:]}{done.stderr[-2000:]}")
    return int(found.group(1))


def main() -> int:
    text = README.read_text()
    if not MARKER.search(text):
        raise SystemExit(f"{README} has no <!-- tests:count -->N<!-- /tests:count --> marker")
    count = collected()
    README.write_text(MARKER.sub(rf"\g<1>{count}\g<2>", text))
    print(f"README: {count} tests")
    return 0


if __name__ == "__main__":
    sys.exit(main())
