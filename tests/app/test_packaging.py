"""The project as a wheel: built offline from a copy of this checkout with the venv's own build
backend (`pip wheel --no-deps --no-build-isolation`), it holds the teleop page and every file the
page loads, and once installed non-editably (`pip install --target`) it serves the page from
the installed package, with no checkout and no editable finder in sight."""

from __future__ import annotations

import importlib.metadata
import json
import os
import shutil
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import pytest

from app.page import MEDIA_TYPES
from tests.app.page_files import page_files

REPO = Path(__file__).resolve().parents[2]
#: Left out of the copy that is built: version control, caches, earlier builds, run outputs.
NOT_COPIED = (".git", ".venv", "build", "dist", "*.egg-info", "__pycache__", ".pytest_cache", ".hypothesis",
              "recordings", "reports")
#: Bound on one pip run [s]; a build takes a few seconds.
PIP_TIMEOUT = 300
#: The port the probe's app believes it is bound to (nothing listens: it is served in-process).
PROBE_PORT = 8000

#: Run with `python -I -S`: no PYTHONPATH, no user site, and no site-packages .pth files, so the
#: editable install's finder is never installed. sys.path is the installed wheel, then the
#: venv's third-party packages (named by the caller: without site, sys.prefix is not the venv).
#: Serves the page in-process (no lifespan: no backend is started); prints what it found as JSON.
PROBE = """
import json, sys
target, port, files, site_packages = sys.argv[1], int(sys.argv[2]), json.loads(sys.argv[3]), json.loads(sys.argv[4])
sys.path.insert(0, target)
sys.path.extend(site_packages)
import app.server
from app.page import frontend_dir
from app.settings import Settings
from starlette.testclient import TestClient

client = TestClient(app.server.create_app(Settings(), port=port), headers={"Host": f"127.0.0.1:{port}"})
served = {}
for name in files:
    response = client.get("/" if name == "index.html" else "/" + name)
    served[name] = [response.status_code, response.headers.get("content-type", ""), len(response.content)]
print(json.dumps({
    "app": app.server.__file__,
    "page": str(frontend_dir()),
    "editable_finders": [repr(f) for f in sys.meta_path if "editable" in repr(f).lower()],
    "served": served,
}))
"""


def _pip(*args: str, cwd: Path) -> None:
    result = subprocess.run(
        [sys.executable, "-m", "pip", *args], cwd=cwd, capture_output=True, text=True, timeout=PIP_TIMEOUT
    )
    assert result.returncode == 0, f"pip {' '.join(args)} failed:\n{result.stdout[-4000:]}\n{result.stderr[-4000:]}"


def _backend_builds_wheels() -> bool:
    """True when the venv's setuptools can make a wheel offline (its own bdist_wheel, or the
    wheel package's): what `make install` puts in the venv through the test extra."""
    return bool(importlib.metadata.entry_points(group="distutils.commands", name="bdist_wheel"))


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    if not _backend_builds_wheels():
        message = "the venv's setuptools cannot build wheels offline (no bdist_wheel); `make install` adds it"
        if os.environ.get("CI"):
            pytest.fail(message)
        pytest.skip(message)
    # A copy, so the build leaves this checkout as it was (setuptools writes build/ and
    # *.egg-info into the tree it builds) and sees no earlier build's leftovers.
    source = tmp_path_factory.mktemp("source") / "archimede"
    shutil.copytree(REPO, source, ignore=shutil.ignore_patterns(*NOT_COPIED))
    out = tmp_path_factory.mktemp("wheel")
    _pip("wheel", "--no-deps", "--no-build-isolation", "--no-index", "-w", str(out), str(source), cwd=out)
    (built,) = out.glob("archimede_teleop-*.whl")
    return built


def test_every_file_the_page_loads_is_in_the_checkout():
    files = page_files()  # raises, naming the file, when one is missing
    assert {"index.html", "main.js", "teleop.css"} <= set(files)


def test_the_wheel_holds_the_page_and_every_file_it_loads(wheel):
    with zipfile.ZipFile(wheel) as archive:
        names = set(archive.namelist())
    missing = sorted(f"frontend_assets/{name} (loaded by {by})" for name, by in page_files().items()
                     if f"frontend_assets/{name}" not in names)
    assert not missing, f"{wheel.name} lacks: {', '.join(missing)}"
    assert "frontend_assets/__init__.py" in names


def test_the_wheel_ships_no_development_tools(wheel):
    """The rosbridge emulator is test tooling (devtools/, run from a checkout): not in the wheel,
    nor anything else of devtools or the tests."""
    with zipfile.ZipFile(wheel) as archive:
        names = archive.namelist()
    assert any(name.startswith("rover_link/") for name in names)  # the product's link is there
    shipped_tools = [n for n in names if n.startswith(("devtools/", "tests/")) or "emulator" in n.rsplit("/", 1)[-1]]
    assert not shipped_tools, shipped_tools


def test_the_installed_wheel_serves_the_page_from_its_own_files(wheel, tmp_path):
    target = tmp_path / "site"
    _pip("install", "--no-deps", "--no-index", "--target", str(target), str(wheel), cwd=tmp_path)
    files = sorted(page_files())
    site_packages = list(dict.fromkeys([sysconfig.get_path("purelib"), sysconfig.get_path("platlib")]))
    env = {k: v for k, v in os.environ.items() if not k.startswith("ARCHIMEDE_")}
    args = [str(target), str(PROBE_PORT), json.dumps(files), json.dumps(site_packages)]
    result = subprocess.run(
        [sys.executable, "-I", "-S", "-c", PROBE, *args],
        cwd=tmp_path, env=env, capture_output=True, text=True, timeout=PIP_TIMEOUT,
    )
    assert result.returncode == 0, result.stderr[-4000:]
    found = json.loads(result.stdout.strip().splitlines()[-1])
    assert found["editable_finders"] == []
    assert Path(found["app"]).is_relative_to(target), f"app imported from {found['app']}, not the wheel"
    page = Path(found["page"])
    assert page.is_relative_to(target) and (page / "index.html").is_file(), f"the page found at {page}"
    for name in files:
        status, media_type, size = found["served"][name]
        assert status == 200 and size == (page / name).stat().st_size, f"{name}: {found['served'][name]}"
        assert media_type.split(";")[0] == MEDIA_TYPES[Path(name).suffix], f"{name} served as {media_type}"
