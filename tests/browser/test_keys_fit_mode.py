"""The driving keys fit the mode, in a real headless Chromium against a real `archimede serve`
(simulation): the mapping module (frontend_assets/keys.js) against each mode's inputs from GET
/api/info, and W+A held in symmetric Ackermann turning (wz) instead of asking for a sideways
motion the mode drops, while in general Ackermann A still asks for vy.
"""

from __future__ import annotations

import math

import httpx
import pytest

pytestmark = pytest.mark.browser

#: Below this the command counts as zero [m/s, rad/s].
STILL = 1e-6

def test_the_key_mapping_follows_each_modes_inputs(page, teleop_server):
    info = httpx.get(teleop_server.url + "api/info", timeout=10.0).json()
    mapped = page.evaluate(
        """async (modes) => {
            const keys = await import("/keys.js");
            const codes = ["KeyW", "KeyS", "KeyA", "KeyD", "ArrowLeft", "ArrowRight", "KeyQ", "KeyE", "KeyX"];
            return modes.map((m) => [m.name, codes.map((c) => keys.keyAxis(c, m.inputs))]);
        }""",
        info["modes"],
    )
    turning = set()
    for (name, axes), mode in zip(mapped, info["modes"], strict=False):
        inputs = set(mode["inputs"])
        turns = {"vx", "wz"} <= inputs and "vy" not in inputs  # the oracle, from the server's facts
        w, s, a, d, left, right, q, e, x = axes
        assert (w, s, q, e, x) == (["vx", 1], ["vx", -1], ["wz", 1], ["wz", -1], None), name
        sideways = "wz" if turns else "vy"
        assert (a, d, left, right) == ([sideways, 1], [sideways, -1], [sideways, 1], [sideways, -1]), name
        if turns:
            turning.add(name)
    assert turning == {"car_like", "symmetric_ackermann"}
    # Before the facts are known the plain map holds.
    assert page.evaluate('async () => (await import("/keys.js")).keyAxis("KeyA", null)') == ["vy", 1]


def test_the_joystick_and_gamepad_sideways_axis_turns_where_the_keys_do(page, teleop_server):
    info = httpx.get(teleop_server.url + "api/info", timeout=10.0).json()
    fitted = page.evaluate(
        """async (modes) => {
            const keys = await import("/keys.js");
            return modes.map((m) => [m.name, keys.fitToMode({ vx: 0.5, vy: 0.25, wz: -0.5 }, m.inputs)]);
        }""",
        info["modes"],
    )
    for (name, axes), mode in zip(fitted, info["modes"], strict=False):
        inputs = set(mode["inputs"])
        if {"vx", "wz"} <= inputs and "vy" not in inputs:
            assert axes == {"vx": 0.5, "vy": 0, "wz": -0.25}, name  # left (+vy) adds a left turn
        else:
            assert axes == {"vx": 0.5, "vy": 0.25, "wz": -0.5}, name


def _ready(page, server, mode: str) -> None:
    server.wait_state(lambda s: s["lease_holder"] is None, "nobody holding control")
    if server.state()["estop"]:
        httpx.post(server.url + "api/estop/release", params={"generation": server.state()["estop_generation"]}, timeout=10.0)
    page.locator(f'#modes button[data-mode="{mode}"]').click()
    server.wait_state(lambda s: s["mode"] == mode and s["phase"] == "idle", f"mode {mode}, idle")
    page.locator("#log").click()  # keyboard focus on the page


def test_w_and_a_turn_in_symmetric_ackermann_and_crab_in_general(page, teleop_server):
    _ready(page, teleop_server, "symmetric_ackermann")
    page.locator("#keys-sideways", has_text="turn").wait_for()
    start_yaw = teleop_server.state()["truth_pose"]["yaw"]
    page.keyboard.down("w")
    page.keyboard.down("a")
    try:
        state = teleop_server.wait_state(
            lambda s: s["command"]["wz"] > 0.0 and abs(s["truth_pose"]["yaw"] - start_yaw) > 0.05,
            "the rover turning left while W+A are held",
        )
        assert abs(state["command"]["vy"]) < STILL and state["command"]["vx"] > 0.0
        assert math.sin(state["truth_pose"]["yaw"] - start_yaw) > 0.0  # counter-clockwise: left
    finally:
        page.keyboard.up("a")
        page.keyboard.up("w")
    teleop_server.wait_state(lambda s: s["phase"] == "idle" and s["lease_holder"] is None, "stopped, lease free")
    _ready(page, teleop_server, "general_ackermann")
    page.locator("#keys-sideways", has_text="left/right").wait_for()
    page.keyboard.down("a")
    try:
        state = teleop_server.wait_state(lambda s: s["command"]["vy"] > 0.0, "a sideways command while A is held")
        assert abs(state["command"]["wz"]) < STILL
    finally:
        page.keyboard.up("a")
    teleop_server.wait_state(lambda s: s["phase"] == "idle", "stopped")
