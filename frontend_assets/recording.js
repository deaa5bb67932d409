// The Recording panel: start and stop the recorder with a note, its status, and the list of
// recordings with their Download, Replay and Analyse actions (GET/POST /api/recordings), polled.

import { app } from "./state.js";
import { ui, setText, setTone } from "./dom.js";
import { log } from "./log.js";
import { api } from "./server.js";
import { openReplay } from "./replay.js";
import { showAnalysis } from "./analysis.js";

const RECORDINGS_POLL_MS = 2000; // recorder status and the list of recordings

function formatBytes(n) {
  if (n >= 1048576) return (n / 1048576).toFixed(1) + " MB";
  return Math.max(1, Math.round(n / 1024)) + " kB";
}

function recordingFacts(r) {
  const parts = [];
  if (r.started) parts.push(new Date(r.started).toLocaleString());
  if (r.active) parts.push("recording now");
  else if (r.duration_s !== null && r.duration_s !== undefined) parts.push(r.duration_s.toFixed(1) + " s");
  parts.push(formatBytes(r.size_bytes));
  if (!r.active && !r.complete) parts.push("incomplete (cut short; still readable)");
  if (r.dropped) parts.push(r.dropped + " ticks dropped");
  if (r.meta && r.meta.session) parts.push(r.meta.session);
  if (r.meta && r.meta.note) parts.push("“" + r.meta.note + "”");
  return parts.join(" · ");
}

function renderRecordingList() {
  const key = JSON.stringify(app.recordings.map((r) => [r.name, r.size_bytes, r.active, r.complete, r.duration_s, r.dropped]))
    + "|" + app.canDrive;
  if (key === app.recordingsKey) return;
  app.recordingsKey = key;
  ui.recordings.replaceChildren();
  for (const r of app.recordings) {
    const li = document.createElement("li");
    li.dataset.name = r.name;
    li.dataset.active = String(!!r.active);
    const name = document.createElement("span");
    name.className = "rec-name";
    name.textContent = r.name;
    const link = document.createElement("a");
    link.href = r.url;
    link.download = r.name;
    link.textContent = "Download";
    link.setAttribute("aria-label", "Download " + r.name);
    const replay = document.createElement("button");
    replay.type = "button";
    replay.className = "secondary";
    replay.textContent = "Replay";
    replay.setAttribute("aria-label", "Replay " + r.name);
    replay.disabled = !app.canDrive;
    replay.addEventListener("click", () => openReplay(r.name));
    const analyse = document.createElement("button");
    analyse.type = "button";
    analyse.className = "secondary";
    analyse.textContent = "Analyse";
    analyse.setAttribute("aria-label", "Analyse " + r.name);
    analyse.disabled = !!r.active;  // the file is still being written
    analyse.addEventListener("click", () => showAnalysis(r.name));
    const facts = document.createElement("span");
    facts.className = "rec-facts";
    facts.textContent = recordingFacts(r);
    li.append(name, link, replay, analyse, facts);
    ui.recordings.append(li);
  }
  ui.recordingsEmpty.hidden = app.recordings.length > 0;
}

function renderRecorder() {
  const st = app.recorder;
  const recording = !!(st && st.recording);
  ui.recordStart.disabled = !app.canDrive || recording;
  ui.recordStop.disabled = !app.canDrive || !recording;
  let text, tone;
  if (!st) {
    text = "Recorder: unknown"; tone = "neutral";
  } else if (recording) {
    text = "Recording " + st.name + ": " + st.written + " ticks written, " + st.dropped + " dropped";
    tone = st.dropped > 0 ? "warn" : "ok";
  } else {
    text = "Not recording.";
    tone = "neutral";
  }
  if (st && st.error) { text += " Error: " + st.error; tone = "danger"; }
  if (!app.canDrive) text += " (recording needs the token)";
  setText(ui.recordingStatus, text);
  setTone(ui.recordingStatus, tone);
  renderRecordingList();
}

async function loadRecordings() {
  const seq = ++app.recordingsSent;
  try {
    const data = await api("GET", "/api/recordings");
    if (seq < app.recordingsShown) return;  // a newer listing is already shown
    app.recordingsShown = seq;
    app.recorder = data.status;
    app.recordings = data.recordings;
  } catch (error) {
    if (seq < app.recordingsShown) return;
    app.recordingsShown = seq;
    app.recorder = null;
  }
  renderRecorder();
}

async function pollRecordings() {
  await loadRecordings();
  setTimeout(pollRecordings, RECORDINGS_POLL_MS);
}

// The buttons, then the first listing and the poll.
export function wireRecording() {
  ui.recordStart.addEventListener("click", async () => {
    const note = ui.note.value.trim();
    ui.recordStart.disabled = true;
    try {
      const info = await api("POST", "/api/recordings/start", note ? { note } : {});
      log("Recording to " + info.name + ".", "ok");
    } catch (error) {
      log("Recording not started: " + error.message, "danger");
    }
    await loadRecordings();
  });

  ui.recordStop.addEventListener("click", async () => {
    ui.recordStop.disabled = true;
    try {
      const info = await api("POST", "/api/recordings/stop");
      log("Recording stopped: " + info.name + (info.duration_s !== null ? " (" + info.duration_s.toFixed(1) + " s)" : "") + ".", "ok");
    } catch (error) {
      log("Recording not stopped: " + error.message, "danger");
    }
    await loadRecordings();
  });
  pollRecordings();
}
