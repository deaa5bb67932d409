"""The viewer and the server stand on the description floor, not on the simulator: serving the
real rover must not load PyBullet. The check runs in a fresh interpreter, where nothing else has
imported it yet; it imports the viewer, the GUI and then the whole server, and looks after each
(a module once loaded stays loaded, so one interpreter tells which import pulled it in)."""

import subprocess
import sys

MODULES = ("app.scene", "app.gui", "app.server")
CHECK = """
import importlib, sys
for name in {modules!r}:
    importlib.import_module(name)
    assert 'pybullet' not in sys.modules, f'importing {{name}} loaded pybullet'
print('checked', len({modules!r}))
"""


def test_importing_the_viewer_or_the_server_loads_no_pybullet():
    result = subprocess.run([sys.executable, "-c", CHECK.format(modules=MODULES)], capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == f"checked {len(MODULES)}"
