// The drive panel, the mode buttons and the safety buttons. The send loop runs every
// sendPeriodMs(watchdog), the watchdog being the one the server's hello names: drive frames go
// out only while a control is held, one zero frame follows every release, and holding asks for
// the lease first. The speed slider is a share of the server's limits; with no
// facts from the server (facts.js) there are no mode buttons and nothing is sent.

import { app, render, onRender } from "./state.js";
import { ui, setText, setTone, fmt } from "./dom.js";
import { log } from "./log.js";
import { send } from "./server.js";
import { input, readAxes, clearInput } from "./input.js";
import { renderConnection } from "./status.js";
import { sidewaysKeysTurn } from "./keys.js";

// Frames per watchdog period: two can be lost before the server's watchdog stops the rover.
const FRAMES_PER_WATCHDOG = 3;
// The send period's range [ms]: no faster than 50 Hz (a flood buys nothing), no slower than
// 20 Hz (the hold must feel immediate whatever the watchdog). With the default 0.3 s watchdog
// the page sends at 20 Hz; a watchdog under 0.15 s makes it send faster.
const MIN_SEND_PERIOD_MS = 20;
const MAX_SEND_PERIOD_MS = 50;
// Until the hello names the server's watchdog, the send period of its default (0.3 s).
const DEFAULT_WATCHDOG_S = 0.3;
const TAKE_RETRY_MS = 500;       // while held without the lease, ask for it this often
const LEASE_RENEW_MAX_S = 0.3;   // "Take control" renews the lease at least this often [s]
const NO_COMMAND = { held: false, source: "", vx: 0, vy: 0, wz: 0 };

function share() { return Number(ui.speed.value) / 100; }

// The held input in m/s and rad/s, within the operator limits and the API's maxima.
function driveCommand() {
  const axes = readAxes();
  const facts = app.facts;
  if (!facts) return { ...NO_COMMAND, held: axes.held, source: axes.source };
  const linear = Math.min(facts.limits.linear * share(), facts.apiMax.linear);
  const angular = Math.min(facts.limits.angular * share(), facts.apiMax.yaw);
  const round = (v) => Math.round(v * 10000) / 10000;
  return {
    held: axes.held,
    source: axes.source,
    vx: round(axes.vx * linear), vy: round(axes.vy * linear), wz: round(axes.wz * angular),
  };
}

function factsMissing() {
  return app.factsError ? "the drive modes and speed limits are unknown (GET /api/info failed; retrying)" :
    "waiting for the server's drive modes and speed limits (GET /api/info)";
}

function driveBlockedReason() {
  if (!app.canDrive) return "watch only (no valid token)";
  if (!app.facts) return factsMissing();
  if (app.replay.active) return "a replay is shown (press Back to live to drive)";
  if (document.visibilityState !== "visible") return "tab hidden";
  if (!document.hasFocus()) return "window not focused";
  if (!app.connected) return "not connected";
  return "";
}

export function stopDriving(reason) {
  clearInput();
  if (app.driving) {
    send({ type: "drive", vx: 0, vy: 0, wz: 0 });
    app.driving = false;
    if (reason) log("Stopped: " + reason + ".", "warn");
  }
  render();
}

export function estop(why) {
  stopDriving("");
  if (send({ type: "estop" })) log("E-stop sent (" + why + ").", "danger");
  else log("E-STOP NOT SENT: not connected. The server watchdog stops the rover when input stops.", "danger");
}

// Sends while held, one zero on release; renews the lease when asked to.
function tick() {
  const now = performance.now();
  const cmd = driveCommand();
  const blocked = driveBlockedReason();
  if (cmd.held && !blocked) {
    // Holding a control asks for the lease first (the server refuses drive frames otherwise);
    // while driving, the drive frames keep it. If someone else held it, ask again now and then
    // so the hold takes over once they let go.
    const holder = app.latest ? app.latest.lease_holder : null;
    if (!app.driving || (holder !== app.me && now - app.lastTakeAt > TAKE_RETRY_MS)) {
      send({ type: "take_control" });
      app.lastTakeAt = now;
    }
    send({ type: "drive", vx: cmd.vx, vy: cmd.vy, wz: cmd.wz });
    app.driving = true;
    app.driveSource = cmd.source;
  } else if (app.driving) {
    send({ type: "drive", vx: 0, vy: 0, wz: 0 });
    app.driving = false;
  }
  if (app.wantControl && !app.driving && app.leaseTimeout !== null &&
      now - app.lastLeaseSend > 1000 * Math.min(LEASE_RENEW_MAX_S, app.leaseTimeout / 3)) {
    if (send({ type: "take_control" })) app.lastLeaseSend = now;
  }
  renderDriveState(cmd, blocked);
  renderConnection(now);
}

function renderDriveState(cmd, blocked) {
  let text, tone;
  if (app.driving) {
    text = "Driving with " + app.driveSource + ": vx " + fmt(cmd.vx) + " m/s, vy " + fmt(cmd.vy) + " m/s, wz " + fmt(cmd.wz) + " rad/s";
    tone = "ok";
  } else if (cmd.held && blocked) {
    text = "Not sending: " + blocked; tone = "warn";
  } else if (!app.facts) {
    text = "No driving: " + factsMissing(); tone = app.factsError ? "danger" : "neutral";
  } else {
    text = "Not driving: hold a key, a joystick, or RB on a gamepad"; tone = "neutral";
  }
  setText(ui.driveState, text);
  setTone(ui.driveState, tone);
  let pad = "Gamepad: none (press a button on it to connect)";
  if (input.gamepadId) pad = "Gamepad: " + input.gamepadId + (input.gamepadHeld ? " — RB held, driving" : " — hold RB to drive");
  setText(ui.gamepadText, pad);
}

// One button per drive mode the server lists; none before it has answered.
export function buildModeButtons() {
  ui.modes.replaceChildren();
  for (const mode of app.facts ? app.facts.modes : []) {
    const button = document.createElement("button");
    button.type = "button";
    button.dataset.mode = mode.name;
    button.setAttribute("aria-pressed", "false");
    button.textContent = mode.label;
    button.title = (mode.description || mode.label) + (mode.inputs ? " — inputs: " + mode.inputs.join(", ") : "");
    button.addEventListener("click", () => {
      if (send({ type: "mode", mode: mode.name })) {
        app.pendingMode = mode.name;
        log("Asked for mode: " + mode.label);
      } else {
        log("Not connected: mode not sent.", "danger");
      }
      render();
    });
    ui.modes.append(button);
  }
}

function renderModes() {
  if (!app.facts) {
    setText(ui.modeHelp, app.factsError ? "Drive modes unavailable: GET /api/info failed (" + app.factsError + "); retrying." :
      "Waiting for the server's drive modes…");
    return;
  }
  const s = app.latest;
  if (!s) return;
  for (const button of ui.modes.children) {
    button.setAttribute("aria-pressed", String(button.dataset.mode === s.mode));
    button.dataset.pending = String(button.dataset.mode === app.pendingMode);
  }
  const current = app.facts.modes.find((m) => m.name === s.mode);
  setText(ui.keysSideways, current && sidewaysKeysTurn(current.inputs) ? "turn left/right (this mode has no sideways motion)" : "left/right");
  setText(ui.modeHelp, current ? current.label + (current.inputs ? ": uses " + current.inputs.join(", ") : "") +
    (current.description ? ". " + current.description : "") : "");
}

export function renderLimits() {
  setText(ui.speedOut, ui.speed.value + " %");
  const limits = app.facts ? app.facts.limits : null;
  setText(ui.limitsText, limits ? (limits.linear * share()).toFixed(2) + " m/s, " +
    (limits.angular * share()).toFixed(2) + " rad/s at this setting" : "not known until the server answers");
}

export function wireDrive() {
  ui.estop.addEventListener("click", () => estop("button"));
  ui.estopRelease.addEventListener("click", () => {
    // The release names the e-stop the button shows ("Release e-stop #3"), so it cannot clear
    // a press the operator has not seen yet (the server keeps the latch and says so); the
    // server refuses a release that names none.
    const seen = app.shownGeneration;
    if (!Number.isInteger(seen)) { log("No e-stop state shown yet: wait for the server's state, then release.", "warn"); return; }
    if (send({ type: "estop_release", generation: seen })) log("E-stop #" + seen + " release sent.");
  });
  ui.arm.addEventListener("click", () => { if (send({ type: "arm" })) log("Arm sent."); });
  ui.take.addEventListener("click", () => {
    app.wantControl = true;
    if (send({ type: "take_control" })) { app.lastLeaseSend = performance.now(); log("Asked for control."); }
    render();
  });
  ui.release.addEventListener("click", () => {
    app.wantControl = false;
    stopDriving("");
    if (send({ type: "release_control" })) log("Released control.");
    render();
  });
  ui.speed.addEventListener("input", renderLimits);
  onRender(renderModes);
  onRender(startDriveLoop);  // a hello may have named another watchdog
  buildModeButtons();
  renderLimits();
}

// The send loop's period [ms] for a watchdog of watchdogS [s].
export function sendPeriodMs(watchdogS) {
  const period = (1000 * watchdogS) / FRAMES_PER_WATCHDOG;
  return Math.min(MAX_SEND_PERIOD_MS, Math.max(MIN_SEND_PERIOD_MS, period));
}

let loop = null;

// (Re)start the send loop at the period for the watchdog the server named (app.watchdog, from
// its hello; the default until then). Runs again after each hello: a reconnect may reach a
// server with another watchdog.
export function startDriveLoop() {
  const period = sendPeriodMs(app.watchdog ?? DEFAULT_WATCHDOG_S);
  if (loop !== null && period === app.sendPeriodMs) return;
  if (loop !== null) clearInterval(loop);
  app.sendPeriodMs = period;
  loop = setInterval(tick, period);
}
