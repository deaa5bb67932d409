// Hold-to-drive input: the keyboard, a gamepad behind its dead-man button (RB), the on-screen
// joysticks; and the events after which held input can no longer be seen (a window blur, a
// hidden tab, leaving the page), which must stop. Reads axes in [-1, 1] (body frame: vx
// forward, vy left, wz counter-clockwise); the drive panel scales them by the server's limits.

import { app } from "./state.js";
import { ui } from "./dom.js";
import { log } from "./log.js";
import { KEYMAP, fitToMode, keyAxes } from "./keys.js";

const DEADZONE = 0.12;           // gamepad stick dead zone (fraction of full travel)
const DEADMAN_BUTTON = 5;        // RB on the standard gamepad mapping
const STICK_DEADZONE = 0.05;     // on-screen joystick (fraction of its reach)
const STICK_MARGIN_PX = 20;      // the knob stays this far inside the pad

export const input = {
  keys: new Set(),
  move: { x: 0, y: 0, pointer: null },
  yaw: { x: 0, pointer: null },
  gamepadId: null,
  gamepadHeld: false,
};

// The inputs of the mode the rover runs, as the server lists them (null until both are known).
export function currentModeInputs() {
  const name = app.latest ? app.latest.mode : null;
  const mode = app.facts && name ? app.facts.modes.find((m) => m.name === name) : null;
  return mode && Array.isArray(mode.inputs) ? mode.inputs : null;
}

function keyboardAxes() {
  return keyAxes(input.keys, currentModeInputs());
}

function deadzone(v) {
  if (Math.abs(v) < DEADZONE) return 0;
  return Math.sign(v) * (Math.abs(v) - DEADZONE) / (1 - DEADZONE);
}

function gamepadAxes() {
  const pads = navigator.getGamepads ? navigator.getGamepads() : [];
  let pad = null;
  for (const candidate of pads) if (candidate && candidate.connected) { pad = candidate; break; }
  input.gamepadId = pad ? pad.id : null;
  input.gamepadHeld = !!(pad && pad.buttons[DEADMAN_BUTTON] && pad.buttons[DEADMAN_BUTTON].pressed);
  if (!pad || !input.gamepadHeld) return null;
  // Standard mapping: left stick (axes 0, 1) moves, right stick x (axis 2) turns; up is -1.
  return {
    vx: -deadzone(pad.axes[1] || 0),
    vy: -deadzone(pad.axes[0] || 0),
    wz: -deadzone(pad.axes[2] || 0),
  };
}

// Every held source summed: { held, source (their names), vx, vy, wz }, with |(vx, vy)| <= 1
// and |wz| <= 1. Polls the gamepad.
export function readAxes() {
  const parts = [];
  const axes = { vx: 0, vy: 0, wz: 0 };
  const add = (name, a) => { axes.vx += a.vx; axes.vy += a.vy; axes.wz += a.wz; parts.push(name); };
  if (input.keys.size) add("keyboard", keyboardAxes());
  if (input.move.pointer !== null || input.yaw.pointer !== null) {
    add("joystick", fitToMode({ vx: input.move.y, vy: -input.move.x, wz: -input.yaw.x }, currentModeInputs()));
  }
  const pad = gamepadAxes();
  if (pad) add("gamepad (RB held)", fitToMode(pad, currentModeInputs()));
  const clamp = (v) => Math.max(-1, Math.min(1, v));
  let ax = clamp(axes.vx), ay = clamp(axes.vy);
  const norm = Math.hypot(ax, ay);
  if (norm > 1) { ax /= norm; ay /= norm; }
  return { held: parts.length > 0, source: parts.join(" + "), vx: ax, vy: ay, wz: clamp(axes.wz) };
}

// Forget every held key and let go of both joysticks.
export function clearInput() {
  input.keys.clear();
  releaseStick(input.move, ui.stickMove, ui.knobMove);
  releaseStick(input.yaw, ui.stickYaw, ui.knobYaw);
}

function moveStick(state, pad, knob, event, twoD) {
  const rect = pad.getBoundingClientRect();
  const cx = rect.left + rect.width / 2, cy = rect.top + rect.height / 2;
  const reach = (twoD ? Math.min(rect.width, rect.height) : rect.width) / 2 - STICK_MARGIN_PX;
  let x = (event.clientX - cx) / reach;
  let y = twoD ? -(event.clientY - cy) / reach : 0;
  const norm = Math.hypot(x, y);
  if (norm > 1) { x /= norm; y /= norm; }
  state.x = Math.abs(x) < STICK_DEADZONE ? 0 : x;
  if (twoD) state.y = Math.abs(y) < STICK_DEADZONE ? 0 : y;
  knob.style.transform = `translate(${x * reach}px, ${-y * reach}px)`;
}

function releaseStick(state, pad, knob) {
  state.pointer = null;
  state.x = 0;
  if ("y" in state) state.y = 0;
  pad.classList.remove("active");
  knob.style.transform = "";
}

function wireStick(pad, knob, state, twoD) {
  pad.addEventListener("pointerdown", (event) => {
    if (state.pointer !== null) return;
    event.preventDefault();
    state.pointer = event.pointerId;
    pad.setPointerCapture(event.pointerId);
    pad.classList.add("active");
    moveStick(state, pad, knob, event, twoD);
  });
  pad.addEventListener("pointermove", (event) => {
    if (event.pointerId === state.pointer) moveStick(state, pad, knob, event, twoD);
  });
  const end = (event) => { if (event.pointerId === state.pointer) releaseStick(state, pad, knob); };
  pad.addEventListener("pointerup", end);
  pad.addEventListener("pointercancel", end);
  pad.addEventListener("lostpointercapture", end);
}

function typingTarget(target) {
  return target instanceof HTMLInputElement && target.type !== "range" || target instanceof HTMLTextAreaElement;
}

// estop(why): Space or Esc was pressed. stop(reason): held input can no longer be seen; reason
// "" stops without a log line.
export function wireInput({ estop, stop }) {
  wireStick(ui.stickMove, ui.knobMove, input.move, true);
  wireStick(ui.stickYaw, ui.knobYaw, input.yaw, false);
  window.addEventListener("keydown", (event) => {
    if (typingTarget(event.target)) return;
    if (event.code === "Space" || event.code === "Escape") {
      event.preventDefault();
      if (!event.repeat) estop("key " + (event.code === "Space" ? "Space" : "Esc"));
      return;
    }
    if (!(event.code in KEYMAP) || event.ctrlKey || event.metaKey || event.altKey) return;
    if (ui.replayBar.contains(event.target)) return;  // arrows move the replay's scrub slider
    event.preventDefault();  // arrows must not scroll the page or move a focused slider
    input.keys.add(event.code);
  });
  window.addEventListener("keyup", (event) => {
    if (event.code === "Space") event.preventDefault();  // no click on a focused button
    if (input.keys.delete(event.code)) event.preventDefault();
  });
  window.addEventListener("blur", () => {
    // Focus moved to the 3-D view (an iframe) or another window: keys can no longer be seen.
    stop(input.keys.size ? "keyboard focus left the page" : "");
    setTimeout(() => { ui.focusHint.hidden = document.activeElement !== ui.frame; }, 0);
  });
  window.addEventListener("focus", () => { ui.focusHint.hidden = true; });
  document.addEventListener("visibilitychange", () => {
    if (document.visibilityState !== "visible") stop("tab hidden");
  });
  window.addEventListener("pagehide", () => stop(""));
  window.addEventListener("gamepadconnected", (event) => log("Gamepad connected: " + event.gamepad.id + ". Hold RB to drive.", "ok"));
  window.addEventListener("gamepaddisconnected", () => { log("Gamepad disconnected.", "warn"); });
}
