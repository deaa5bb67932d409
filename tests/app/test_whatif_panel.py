"""The what-if panel in a viser tab (a real viser server and a client mirroring what a browser
tab holds): its sliders, the edited regions drawn beside the real ones under /regions/whatif,
the minimum turning radii as numbers, and the apply button offered for the simulation only."""

from __future__ import annotations

import numpy as np
import pytest
import viser

from app.gui.whatif import WhatIfPanel
from app.scene import RoverScene
from app.scene.whatif import WHATIF_ROOT
from description.robot import urdf_path
from kinematics import RoverGeometry
from tests.app.test_scene import FakePort, SceneMirror, make_state


class StatePort(FakePort):
    def snapshot(self):
        return make_state()


@pytest.fixture
def server():
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    yield server
    server.stop()


def panel_with_tab(server, apply=None):
    geometry = RoverGeometry.archimede()
    port = StatePort()
    scene = RoverScene(server, geometry, urdf_path(), port)
    scene.update(make_state())
    panel = WhatIfPanel(server, port, geometry, apply=apply)
    mirror = SceneMirror(server.get_port())
    mirror.register(server)
    mirror.poll(lambda _m: bool(panel.tabs()), "the tab's what-if panel")
    return scene, panel, panel.tabs()[0], mirror


def labels(mirror) -> set[str]:
    return {c["props"].get("label") for c in mirror.gui.values()}


def markdown(mirror) -> str:
    return "\n".join(str(c["props"].get("_markdown", c["props"].get("markdown", ""))) for c in mirror.gui.values())


def test_editing_the_ranges_redraws_the_regions_beside_the_real_ones(server):
    scene, panel, tab, mirror = panel_with_tab(server)
    try:
        mirror.poll(lambda m: "FL low [deg]" in labels(m) and "ly, half-track [m]" in labels(m), "the sliders")
        assert "Apply to the simulation" not in labels(mirror)  # no apply callable: never offered
        lx, ly = 0.5, 0.3
        for low, high in tab.sliders:
            low.value, high.value = -45.0, 45.0
        tab.ly.value = ly
        # lx as a person sets it: the tab sends the slider's new value.
        uuid, _ = mirror.gui_by_label("lx, half-wheelbase [m]")
        mirror.send({"type": "GuiUpdateMessage", "uuid": uuid, "updates": {"value": lx}})
        mirror.poll(lambda _m: tab.lx.value == lx, "the lx slider moved")
        outline = f"{WHATIF_ROOT}/outline"

        def outline_points(m) -> np.ndarray:
            node = m.nodes.get(outline)
            return np.zeros((0, 3)) if node is None else np.frombuffer(node["props"]["points"], dtype=np.float32).reshape(-1, 3)

        # Symmetric Ackermann at +-45 deg: the set starts at |y| = ly + lx cot 45 deg on x = 0.
        mirror.poll(
            lambda m: outline_points(m).size and abs(float(np.min(np.abs(outline_points(m)[:, 1]))) - (lx + ly)) < 1e-5,
            "the edited symmetric set from |y| = ly + lx",
        )
        np.testing.assert_allclose(outline_points(mirror)[:, 0], 0.0, atol=1e-6)
        assert f"{WHATIF_ROOT}/s_plus" in mirror.nodes and mirror.nodes[WHATIF_ROOT]["visible"]
        # The real regions are still there, unchanged, next to it.
        assert "/regions/symmetric_ackermann" in mirror.nodes
        mirror.poll(lambda m: "| Symmetric Ackermann | 0.800 | 0.762 |" in markdown(m), "the radii table")
    finally:
        mirror.close()
        panel.close()
        scene.close()


def test_a_mode_change_redraws_and_a_bad_range_is_named(server):
    scene, panel, tab, mirror = panel_with_tab(server)
    try:
        tab.sliders[0][0].value = -60.0  # FL low: the overlay appears
        panel.update(make_state(mode="outer_ackermann"))
        mirror.poll(lambda m: f"{WHATIF_ROOT}/fill_0" in m.nodes, "the outer wedges filled")
        low, high = tab.sliders[1]
        low.value, high.value = -100.0, 90.0  # FR spans 190 deg
        mirror.poll(lambda m: "FR steering range" in markdown(m), "the problem named")
        mirror.poll(lambda m: not m.nodes[WHATIF_ROOT]["visible"], "the overlay hidden")
    finally:
        mirror.close()
        panel.close()
        scene.close()


def test_apply_is_offered_with_a_simulation_and_hands_over_the_edited_rover(server):
    applied = []
    scene, panel, tab, mirror = panel_with_tab(server, apply=lambda geometry, source: applied.append((geometry, source)))
    try:
        mirror.poll(lambda m: "Apply to the simulation" in labels(m), "the apply button")
        tab.lx.value = 0.5
        tab._apply(type("Event", (), {"client_id": 7, "client": None})())
        (geometry, source), = applied
        assert source == "viser:7" and geometry.half_wheelbase == pytest.approx(0.5)
        assert geometry.half_track == pytest.approx(0.2215)
    finally:
        mirror.close()
        panel.close()
        scene.close()
