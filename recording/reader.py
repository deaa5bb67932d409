"""Reading a recording back: its project channels as time series (RecordingData), and each tick
as the RoverState the control loop published.

Floats round-trip through JSON exactly; `backend` comes back in its JSON form
(backend.jsonable.plain). A file cut short by a crash is read up to its last complete chunk.
Units: SI, radians; wheel order FL, FR, RL, RR; REP-103 frames.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import math
from pathlib import Path

import numpy as np

from backend.state import Phase, RoverState, WheelState

from .errors import RecordingError
from .schemas import STATE_TOPICS

log = logging.getLogger(__name__)


def _nan_if_none(value) -> float:
    return math.nan if value is None else float(value)


@dataclasses.dataclass
class RecordingData:
    """A recording as time series: one row per control tick, arrays in SI units.

    t (N,) control-loop time [s]; mode, policy, phase, message, lease_holder: lists of str (None
    allowed for lease_holder); estop, admissible (N,) bool; trace_epoch (N,) int;
    command, twist, twist_estimate (N, 3) [vx m/s, vy m/s, wz rad/s]; icr_commanded, icr (N, 2)
    [m] (NaN at infinity); odometry_pose, rover_odometry_pose (N, 3) (x, y, yaw) (NaN when
    absent); truth_pose, shadow_pose (N, 6) (x, y, z, roll, pitch, yaw) (NaN when absent);
    distance_travelled (N,) [m]; odometry_error (N,) [m] (NaN without truth); predicted_pose (N, 3)
    (x, y, yaw) and link_delay (N,) [s] (NaN when absent, as in recordings made before they were
    recorded);
    steer, steer_goal, steer_min, steer_max, wheel_angle [rad], wheel_speed, speed_goal [rad/s]
    (N, 4); residual (N, 4) [m/s]; wheel_names; backend: list of dicts.
    meta: the session metadata; truncated: the file ended early (crash) and was read up to its
    last complete chunk; dropped: ticks the recorder dropped (None when unknown).
    """

    path: Path
    meta: dict
    truncated: bool
    dropped: int | None
    t: np.ndarray
    mode: list[str]
    policy: list[str]
    phase: list[str]
    message: list[str]
    lease_holder: list[str | None]
    estop: np.ndarray
    admissible: np.ndarray
    trace_epoch: np.ndarray
    command: np.ndarray
    twist: np.ndarray
    twist_estimate: np.ndarray
    icr_commanded: np.ndarray
    icr: np.ndarray
    odometry_pose: np.ndarray
    rover_odometry_pose: np.ndarray
    truth_pose: np.ndarray
    shadow_pose: np.ndarray
    distance_travelled: np.ndarray
    odometry_error: np.ndarray
    steer: np.ndarray
    steer_goal: np.ndarray
    steer_min: np.ndarray
    steer_max: np.ndarray
    wheel_angle: np.ndarray
    wheel_speed: np.ndarray
    speed_goal: np.ndarray
    residual: np.ndarray
    wheel_names: list[tuple[str, ...]]
    backend: list[dict]
    predicted_pose: np.ndarray | None = None
    link_delay: np.ndarray | None = None
    _none_masks: dict = dataclasses.field(default_factory=dict, repr=False)

    def __len__(self) -> int:
        return int(self.t.shape[0])

    @property
    def duration(self) -> float:
        """Recorded span [s] (0 for fewer than two ticks)."""
        return float(self.t[-1] - self.t[0]) if len(self) > 1 else 0.0

    @property
    def has_truth(self) -> bool:
        return bool(np.any(np.isfinite(self.truth_pose[:, 0]))) if len(self) else False

    @property
    def wheel_radius(self) -> float | None:
        """The wheel radius [m] recorded in the session metadata, if any."""
        value = (self.meta.get("geometry") or {}).get("wheel_radius")
        return None if value is None else float(value)

    def index_at(self, t: float) -> int:
        """Index of the last tick at or before time t [s] (0 before the first)."""
        if len(self) == 0:
            raise ValueError("the recording has no ticks")
        return max(0, int(np.searchsorted(self.t, t, side="right")) - 1)

    def state(self, i: int) -> RoverState:
        """Tick i as the RoverState the control loop published."""
        n = len(self)
        if not (-n <= i < n):
            raise IndexError(f"tick {i} out of range for a recording of {n} ticks")
        i = i % n
        none = self._none_masks

        def optional(array: np.ndarray, key: str):
            return None if none[key][i] else tuple(float(v) for v in array[i])

        wheels = tuple(
            WheelState(
                name=self.wheel_names[i][k],
                steer=float(self.steer[i, k]),
                steer_goal=float(self.steer_goal[i, k]),
                speed=float(self.wheel_speed[i, k]),
                speed_goal=float(self.speed_goal[i, k]),
                angle=float(self.wheel_angle[i, k]),
                steer_min=float(self.steer_min[i, k]),
                steer_max=float(self.steer_max[i, k]),
            )
            for k in range(len(self.wheel_names[i]))
        )
        return RoverState(
            time=float(self.t[i]),
            mode=self.mode[i],
            policy=self.policy[i],
            phase=Phase(self.phase[i]),
            estop=bool(self.estop[i]),
            lease_holder=self.lease_holder[i],
            command=tuple(float(v) for v in self.command[i]),
            twist=tuple(float(v) for v in self.twist[i]),
            admissible=bool(self.admissible[i]),
            icr_commanded=optional(self.icr_commanded, "icr_commanded"),
            icr=optional(self.icr, "icr"),
            truth_pose=optional(self.truth_pose, "truth_pose"),
            odometry_pose=tuple(float(v) for v in self.odometry_pose[i]),
            rover_odometry_pose=optional(self.rover_odometry_pose, "rover_odometry_pose"),
            wheels=wheels,
            backend=self.backend[i],
            distance_travelled=float(self.distance_travelled[i]),
            odometry_error=None if none["odometry_error"][i] else float(self.odometry_error[i]),
            trace_epoch=int(self.trace_epoch[i]),
            message=self.message[i],
            predicted_pose=None if self.predicted_pose is None else optional(self.predicted_pose, "predicted_pose"),
            link_delay=None if self.link_delay is None or none["link_delay"][i] else float(self.link_delay[i]),
        )

    def states(self) -> list[RoverState]:
        return [self.state(i) for i in range(len(self))]


def _iter_messages(path: Path, topics: set[str]) -> tuple[dict[str, list[tuple[int, dict]]], dict, int | None, bool]:
    """Decode the JSON messages of `topics` record by record; a torn tail ends the scan."""
    from mcap.records import Channel, Footer, Header, Message, Metadata
    from mcap.stream_reader import StreamReader

    by_topic: dict[str, list[tuple[int, dict]]] = {topic: [] for topic in topics}
    channel_topics: dict[int, str] = {}
    meta: dict = {}
    dropped: int | None = None
    seen_header = complete = False
    with path.open("rb") as handle:
        try:
            for record in StreamReader(handle, validate_crcs=True).records:
                if isinstance(record, Message):
                    topic = channel_topics.get(record.channel_id)
                    if topic is not None:
                        by_topic[topic].append((record.log_time, json.loads(record.data)))
                elif isinstance(record, Channel):
                    if record.topic in topics:
                        channel_topics[record.id] = record.topic
                elif isinstance(record, Metadata):
                    if record.name == "archimede.session":
                        meta = json.loads(record.metadata.get("meta_json", "{}"))
                    elif record.name == "archimede.end":
                        dropped = int(record.metadata.get("dropped", "0"))
                elif isinstance(record, Header):
                    seen_header = True
                elif isinstance(record, Footer):
                    complete = True
        except Exception as error:  # a torn chunk or record after a crash: keep what was complete
            if not seen_header:
                raise RecordingError(f"{path} is not a readable MCAP recording: {error}") from None
            log.info("%s ends early (%s); read up to the last complete chunk", path, type(error).__name__)
    return by_topic, meta, dropped, not complete


def read_recording(path: Path | str) -> RecordingData:
    """Read a recording written by SessionRecorder, complete or cut short by a crash.

    Ticks are joined on their log time; a tick missing any project channel (the torn end of a
    crashed file) is left out. RecordingError when the file is not an MCAP recording.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no recording at {path}")
    by_topic, meta, dropped, truncated = _iter_messages(path, set(STATE_TOPICS))
    maps = {topic: dict(messages) for topic, messages in by_topic.items()}
    stamps = sorted(set.intersection(*(set(m) for m in maps.values()))) if maps else []
    rows = [{topic: maps[topic][stamp] for topic in STATE_TOPICS} for stamp in stamps]
    return _build(path, meta, truncated, dropped, rows)


def _build(path: Path, meta: dict, truncated: bool, dropped: int | None, rows: list[dict]) -> RecordingData:
    n = len(rows)
    drive = [r["/archimede/drive"] for r in rows]
    icr = [r["/archimede/icr"] for r in rows]
    wheels = [r["/archimede/wheels"]["wheels"] for r in rows]
    resid = [r["/archimede/odometry_residuals"] for r in rows]
    poses = [r["/archimede/poses"] for r in rows]

    def twist(values: list[dict]) -> np.ndarray:
        return np.array([[_nan_if_none(v["vx"]), _nan_if_none(v["vy"]), _nan_if_none(v["wz"])] for v in values]).reshape(n, 3)

    def points(values: list[dict | None], keys: tuple[str, ...]) -> tuple[np.ndarray, np.ndarray]:
        none = np.array([v is None for v in values], dtype=bool)
        array = np.array(
            [[math.nan] * len(keys) if v is None else [_nan_if_none(v[k]) for k in keys] for v in values]
        ).reshape(n, len(keys))
        return array, none

    def wheel_field(key: str) -> np.ndarray:
        width = max((len(w) for w in wheels), default=4)
        out = np.full((n, width), math.nan)
        for i, ws in enumerate(wheels):
            out[i, : len(ws)] = [_nan_if_none(w[key]) for w in ws]
        return out

    icr_commanded, icr_commanded_none = points([v["commanded"] for v in icr], ("x", "y"))
    icr_projected, icr_none = points([v["projected"] for v in icr], ("x", "y"))
    odometry_pose, _ = points([p["odometry"] for p in poses], ("x", "y", "yaw"))
    rover_odometry, rover_none = points([p["rover_odometry"] for p in poses], ("x", "y", "yaw"))
    pose_keys = ("x", "y", "z", "roll", "pitch", "yaw")
    truth, truth_none = points([p["truth"] for p in poses], pose_keys)
    shadow, _ = points([p["shadow"] for p in poses], pose_keys)
    predicted, predicted_none = points([p.get("predicted") for p in poses], ("x", "y", "yaw"))
    delays = [d.get("link_delay") for d in drive]
    odometry_error = np.array([_nan_if_none(r["odometry_error"]) for r in resid], dtype=float).reshape(n)
    residual = np.array([[_nan_if_none(v) for v in r["residual"]] for r in resid], dtype=float).reshape(n, -1) if n else np.zeros((0, 4))
    return RecordingData(
        path=path,
        meta=meta,
        truncated=truncated,
        dropped=dropped,
        t=np.array([d["time"] for d in drive], dtype=float).reshape(n),
        mode=[d["mode"] for d in drive],
        policy=[d["policy"] for d in drive],
        phase=[d["phase"] for d in drive],
        message=[d["message"] for d in drive],
        lease_holder=[d["lease_holder"] for d in drive],
        estop=np.array([d["estop"] for d in drive], dtype=bool).reshape(n),
        admissible=np.array([d["admissible"] for d in drive], dtype=bool).reshape(n),
        trace_epoch=np.array([d["trace_epoch"] for d in drive], dtype=int).reshape(n),
        command=twist([d["command"] for d in drive]),
        twist=twist([d["twist"] for d in drive]),
        twist_estimate=twist([r["twist_estimate"] for r in resid]),
        icr_commanded=icr_commanded,
        icr=icr_projected,
        odometry_pose=odometry_pose,
        rover_odometry_pose=rover_odometry,
        truth_pose=truth,
        shadow_pose=shadow,
        distance_travelled=np.array([_nan_if_none(p["distance_travelled"]) for p in poses], dtype=float).reshape(n),
        odometry_error=odometry_error,
        steer=wheel_field("steer"),
        steer_goal=wheel_field("steer_goal"),
        steer_min=wheel_field("steer_min"),
        steer_max=wheel_field("steer_max"),
        wheel_angle=wheel_field("angle"),
        wheel_speed=wheel_field("speed"),
        speed_goal=wheel_field("speed_goal"),
        residual=residual,
        wheel_names=[tuple(w["name"] for w in ws) for ws in wheels],
        backend=[r["/archimede/link"] for r in rows],
        predicted_pose=predicted,
        link_delay=np.array([_nan_if_none(v) for v in delays], dtype=float).reshape(n),
        _none_masks={
            "predicted_pose": predicted_none,
            "link_delay": np.array([v is None for v in delays], dtype=bool).reshape(n),
            "icr_commanded": icr_commanded_none,
            "icr": icr_none,
            "truth_pose": truth_none,
            "rover_odometry_pose": rover_none,
            "odometry_error": np.array([r["odometry_error"] is None for r in resid], dtype=bool).reshape(n),
        },
    )
