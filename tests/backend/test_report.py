"""backend.report: a status's typed facts in the published details under their old keys, and the
one parser that reads them back (live snapshots and recordings alike)."""

from __future__ import annotations

import math

from backend.interface import (
    BackendHealth,
    BackendStatus,
    LinkState,
    Pose3D,
    ShadowReport,
)
from backend.report import NOT_STARTED, published_details, published_status, status_facts
from description.terrain import (
    HeightfieldTerrain,
    InclineTerrain,
    heightfield_from_info,
    terrain_info,
)

HEALTH = BackendHealth("rover+shadow", LinkState.CONNECTED, healthy=True, armed=False, requires_arming=True, message="ok")


def test_terrain_info_is_the_terrains_own_description_as_plain_data():
    incline = InclineTerrain(math.radians(10), math.radians(90))
    info = terrain_info(incline)
    assert info.kind == "incline" and info.get("slope_deg") == incline.describe()["slope_deg"]
    assert info.as_description() == incline.describe() and list(info.as_description()) == list(incline.describe())
    field = HeightfieldTerrain(seed=3, size=32)
    assert heightfield_from_info(terrain_info(field)) == field


def test_a_shadowed_links_details_are_its_diagnostics_then_the_shadow():
    status = BackendStatus.from_health(
        HEALTH, shadow=ShadowReport(True, "", Pose3D(1.0, 2.0, 0.3, 0.0, 0.1, float("nan")), soil="eac1a"),
        diagnostics={"url": "ws://x", "zeros_sent": 3},
    )
    details = published_details(status)
    # As the shadowed backend always published them: no soil in the shadow, null for NaN.
    assert details == {"url": "ws://x", "zeros_sent": 3,
                       "shadow": {"healthy": True, "message": "", "pose": [1.0, 2.0, 0.3, 0.0, 0.1, None]}}
    assert list(details) == ["url", "zeros_sent", "shadow"]
    facts = status_facts(published_status(HEALTH, status, None))
    assert facts.shadow == ShadowReport(True, "", None) and facts.terrain is None and facts.soil is None


def test_the_published_status_reads_back_as_the_same_facts():
    status = BackendStatus.from_health(
        HEALTH, terrain=terrain_info(InclineTerrain(math.radians(5))), soil="tephra",
        shadow=ShadowReport(False, "diverged", Pose3D(1.0, 2.0, 0.3, 0.0, 0.1, 0.2)), diagnostics={"step": 4},
    )
    published = published_status(HEALTH, status, telemetry_age=0.25)
    assert published["name"] == "rover+shadow" and published["telemetry_age"] == 0.25 and published["link"] == "CONNECTED"
    assert list(published["details"]) == ["terrain", "soil", "step", "shadow"]
    facts = status_facts(published)
    assert (facts.terrain, facts.soil, facts.shadow) == (status.terrain, "tephra", status.shadow)


def test_malformed_or_missing_facts_read_as_none():
    assert status_facts(None).terrain is None and status_facts({}).shadow is None
    assert status_facts({"details": "nope"}).soil is None
    facts = status_facts({"details": {"terrain": {"slope_deg": 3}, "shadow": {"pose": [1, 2, True, 0, 0, 0]}}})
    assert facts.terrain is None and facts.shadow == ShadowReport(True, "", None)
    assert published_status(None, None, 1.0) == NOT_STARTED
