"""The viewer and the server stand on the description floor, not on the simulator: serving the
real rover must not load PyBullet. Each check runs in a fresh interpreter, where nothing else
has imported it yet."""

import subprocess
import sys

import pytest


@pytest.mark.parametrize("module", ["app.scene", "app.gui", "app.server"])
def test_importing_the_viewer_or_the_server_loads_no_pybullet(module):
    code = f"import sys, {module}; assert 'pybullet' not in sys.modules, 'importing {module} loaded pybullet'"
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stderr
