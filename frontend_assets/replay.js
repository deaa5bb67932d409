// The replay bar above the 3-D view (/api/replay): open a recording, play, pause, scrub, speed,
// back to live. While a replay is shown the 3-D view is the recording, not the live rover, so
// driving stops (the e-stop still goes to the live rover) and the bar and the top bar say so.

import { app, render } from "./state.js";
import { ui, setText, setTone } from "./dom.js";
import { log } from "./log.js";
import { api } from "./server.js";
import { stopDriving } from "./drive.js";

const REPLAY_POLL_MS = 250;      // replay play head, while a replay is shown
const REPLAY_IDLE_POLL_MS = 2000;
const SEEK_THROTTLE_MS = 150;    // while the scrub slider is dragged

// Replay statuses come from polls and from the answers to actions; an answer to an older
// request must not undo a newer one (a poll sent before "Replay" answering after it).
function replayRequest() { return ++app.replaySent; }

function setReplay(status, seq) {
  if (seq < app.replayShown) return;
  app.replayShown = seq;
  const was = app.replay.active;
  app.replay = status || { active: false };
  if (app.replay.active && !was) stopDriving("a replay is shown");
  renderReplay();
  render();
}

function renderReplay() {
  const r = app.replay;
  ui.replayBar.dataset.mode = r.active ? "replay" : "live";
  setText(ui.viewText, r.active ? "REPLAY (read-only)" : "live");
  setTone(ui.viewPill, r.active ? "warn" : "neutral");
  if (!r.active) return;
  setText(ui.replayName, r.recording + (r.truncated ? " (cut short)" : ""));
  setText(ui.replayPlay, r.playing ? "Pause" : "Play");
  ui.replayPlay.setAttribute("aria-pressed", String(!!r.playing));
  ui.replayScrub.min = String(r.start);
  ui.replayScrub.max = String(r.end);
  if (!app.scrubbing) ui.replayScrub.value = String(r.position);
  const shown = app.scrubbing ? Number(ui.replayScrub.value) : r.position;
  setText(ui.replayTime, (shown - r.start).toFixed(1) + " / " + r.duration.toFixed(1) + " s");
  if (document.activeElement !== ui.replaySpeed) {
    const option = [...ui.replaySpeed.options].find((o) => Number(o.value) === r.speed);
    if (option) ui.replaySpeed.value = option.value;
  }
  for (const el of [ui.replayPlay, ui.replayScrub, ui.replaySpeed, ui.replayLive]) el.disabled = !app.canDrive;
}

async function replayCall(method, path, body, what) {
  const seq = replayRequest();
  try {
    setReplay(await api(method, path, body), seq);
    return true;
  } catch (error) {
    log("Replay: could not " + what + ": " + error.message, "danger");
    return false;
  }
}

export async function openReplay(name) {
  if (await replayCall("POST", "/api/replay", { name }, "open " + name)) {
    log("Replaying " + name + " in the 3-D view (read-only). Driving is paused; E-STOP still stops the live rover.", "warn");
  }
}

async function pollReplay() {
  const seq = replayRequest();
  try {
    setReplay(await api("GET", "/api/replay"), seq);
  } catch (error) {
    // The server is away; the socket's state says so. Keep the last replay status.
  }
  setTimeout(pollReplay, app.replay.active ? REPLAY_POLL_MS : REPLAY_IDLE_POLL_MS);
}

// One seek in flight at a time, so the server sees the slider's values in order and the last
// one (the release) wins; while dragging, at most one every SEEK_THROTTLE_MS.
function seek(final) {
  if (final) app.seekFinal = true;
  if (app.seeking) { app.seekAgain = true; return; }
  if (!app.seekFinal && performance.now() - app.lastSeekAt < SEEK_THROTTLE_MS) return;
  const t = Number(ui.replayScrub.value);
  app.seeking = true;
  app.seekAgain = false;
  app.lastSeekAt = performance.now();
  replayCall("POST", "/api/replay/seek", { t }, "seek").finally(() => {
    app.seeking = false;
    if (app.seekAgain || Number(ui.replayScrub.value) !== t) { seek(app.seekFinal); return; }
    if (app.seekFinal) {
      app.seekFinal = false;
      app.scrubbing = false;
      renderReplay();
    }
  });
}

// The bar's controls, then the poll.
export function wireReplay() {
  ui.replayPlay.addEventListener("click", () => {
    if (app.replay.playing) replayCall("POST", "/api/replay/pause", undefined, "pause");
    else replayCall("POST", "/api/replay/play", undefined, "play");
  });
  ui.replayScrub.addEventListener("input", () => { app.scrubbing = true; renderReplay(); seek(false); });
  ui.replayScrub.addEventListener("change", () => seek(true));
  ui.replaySpeed.addEventListener("change", () => {
    replayCall("POST", "/api/replay/speed", { speed: Number(ui.replaySpeed.value) }, "set the speed");
  });
  ui.replayLive.addEventListener("click", async () => {
    if (await replayCall("DELETE", "/api/replay", undefined, "go back to live")) log("Back to the live rover.", "ok");
  });
  pollReplay();
}
