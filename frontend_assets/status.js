// The status readouts, written from the app state only: the top bar's pills (server, control,
// rover link, phase), the lease and arming lines with the buttons they enable, the operator
// banner, the projection flag and the numbers of the latest state.

import { app, onRender } from "./state.js";
import { ui, setText, setTone, fmt, deg } from "./dom.js";
import { modeLabel } from "./facts.js";

const STALE_MS = 1000;           // no state for this long while connected: say so

const PHASES = {
  idle: ["idle (stopped)", "neutral"],
  drive: ["driving", "ok"],
  stopping: ["stopping to re-steer", "warn"],
  resteer: ["re-steering", "warn"],
  confirm: ["confirming steering", "warn"],
  estop: ["EMERGENCY STOP", "danger"],
  fault: ["FAULT: stopped", "danger"],
};

export function renderConnection(now) {
  let text, tone;
  if (app.connected) {
    const age = now - app.lastStateAt;
    if (age > STALE_MS) { text = "connected, no data for " + (age / 1000).toFixed(0) + " s"; tone = "warn"; }
    else { text = "connected"; tone = "ok"; }
  } else if (app.reconnectAt > now) {
    text = "disconnected, retrying in " + Math.ceil((app.reconnectAt - now) / 1000) + " s"; tone = "danger";
  } else {
    text = "connecting…"; tone = "warn";
  }
  setText(ui.connectionText, text);
  setTone(ui.connection, tone);
}

function renderLease(s) {
  let controlText, controlTone, detail;
  const holder = s.lease_holder;
  const mine = holder !== null && app.me !== null && holder === app.me;
  if (holder === null) {
    controlText = "free"; controlTone = "neutral";
    detail = app.wantControl ? "Taking control…" : "Nobody has control. Drive, or press Take control.";
  } else if (mine) {
    controlText = "you"; controlTone = "ok"; detail = "You have control (" + holder + ").";
  } else {
    controlText = "held by " + holder; controlTone = "warn";
    detail = "Watching: " + holder + " has control. You can still press E-STOP.";
  }
  if (!app.canDrive) {
    detail = "Watch only: this page has no valid token. E-STOP still works.";
    controlTone = "warn";
  }
  for (const button of [ui.take, ui.release, ui.estopRelease]) button.disabled = !app.canDrive;
  setText(ui.controlText, controlText); setTone(ui.controlPill, controlTone);
  setText(ui.controlDetail, detail); setTone(ui.controlDetail, controlTone);
  ui.take.setAttribute("aria-pressed", String(app.wantControl));
}

function renderLink(s) {
  const b = s.backend || {};
  const link = b.link || "unknown";
  let linkTone = "ok";
  if (link === "CONNECTING" || link === "STALE") linkTone = "warn";
  if (link === "LOST" || link === "DISCONNECTED" || b.healthy === false) linkTone = "danger";
  let linkText = (b.name || "backend") + ": " + link.toLowerCase();
  if (b.healthy === false) linkText += ", unhealthy";
  if (b.requires_arming) linkText += b.armed ? ", armed" : ", NOT armed";
  setText(ui.linkText, linkText); setTone(ui.linkPill, linkTone);
  ui.arm.disabled = !app.canDrive || !b.requires_arming;
  if (!b.requires_arming) {
    setText(ui.armText, "Arming: not needed for " + (b.name || "this backend") + ".");
    setTone(ui.armText, "neutral");
  } else if (b.armed) {
    setText(ui.armText, "Armed: the rover may move."); setTone(ui.armText, "ok");
  } else {
    setText(ui.armText, "Not armed: press Arm rover before driving."); setTone(ui.armText, "danger");
  }
}

function renderPhase(s) {
  const [phaseText, phaseTone] = PHASES[s.phase] || [s.phase, "neutral"];
  setText(ui.phaseText, phaseText); setTone(ui.phasePill, phaseTone);
  ui.estop.setAttribute("aria-pressed", String(!!s.estop));
  setText(ui.estop, s.estop ? "E-STOP LATCHED" : "EMERGENCY STOP");
  app.shownGeneration = s.estop_generation;
  setText(ui.estopRelease, "Release e-stop #" + s.estop_generation);
  const message = s.message || (s.estop ? "Emergency stop latched. Release it to drive again." : "");
  ui.banner.hidden = !message;
  setText(ui.banner, message);
}

// Says when the command was projected onto the mode's admissible set.
function renderProjection(s) {
  const c = s.command;
  const commanded = Math.abs(c.vx) + Math.abs(c.vy) + Math.abs(c.wz) > 1e-6;
  if (!commanded) {
    setText(ui.projected, "No command"); setTone(ui.projected, "neutral");
  } else if (s.admissible) {
    setText(ui.projected, "Command: as requested"); setTone(ui.projected, "ok");
  } else {
    setText(ui.projected, "Command PROJECTED: " + modeLabel(s.mode) + " cannot do it exactly; driving the nearest admissible motion");
    setTone(ui.projected, "warn");
  }
}

function renderNumbers(s) {
  const c = s.command, t = s.twist;
  setText(ui.command, "vx " + fmt(c.vx) + " m/s, vy " + fmt(c.vy) + " m/s, wz " + fmt(c.wz) + " rad/s");
  setText(ui.twist, "vx " + fmt(t.vx) + " m/s, vy " + fmt(t.vy) + " m/s, wz " + fmt(t.wz) + " rad/s");
  const tp = s.truth_pose, op = s.odometry_pose;
  setText(ui.truth, tp ? "x " + fmt(tp.x) + " m, y " + fmt(tp.y) + " m, yaw " + deg(tp.yaw) : "not available");
  setText(ui.odometry, "x " + fmt(op.x) + " m, y " + fmt(op.y) + " m, yaw " + deg(op.yaw));
  setText(ui.error, s.odometry_error === null || s.odometry_error === undefined ? "n/a (no ground truth)" :
    s.odometry_error.toFixed(3) + " m after " + s.distance_travelled.toFixed(2) + " m");
}

export function wireStatus() {
  onRender(() => {
    renderConnection(performance.now());
    const s = app.latest;
    if (!s) return;
    renderLease(s);
    renderLink(s);
    renderPhase(s);
    renderProjection(s);
    renderNumbers(s);
  });
}
