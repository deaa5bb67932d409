// The connection to the server: the token from the page's URL, REST calls, and the one
// WebSocket (WS /api/teleop) with its reconnects. What the socket says goes into the app state;
// the views follow it.

import { app, render, queueRender } from "./state.js";
import { log } from "./log.js";

const RECONNECT_MS = [500, 1000, 2000, 4000];

const params = new URLSearchParams(window.location.search);
const token = params.get("token");

function authHeaders() { return token ? { Authorization: "Bearer " + token } : {}; }

// The 3-D view goes in a cross-site iframe when the page is on loopback (127.0.0.1 <-> localhost,
// the same server): the browser then renders it in its own process, so heavy WebGL (software
// rendering can take seconds per frame) cannot stall this page's input handling and its send
// loop. With a token it stays same-origin: the viewer's token cookie is SameSite=strict.
// ?viser=same-origin forces same-origin.
export function viserUrl(path) {
  if (token) return path + "?token=" + encodeURIComponent(token);
  const alternate = { "127.0.0.1": "localhost", localhost: "127.0.0.1" }[window.location.hostname];
  if (!alternate || params.get("viser") === "same-origin") return path;
  const port = window.location.port ? ":" + window.location.port : "";
  return window.location.protocol + "//" + alternate + port + path;
}

// The answer's JSON; an Error naming the server's detail (or the status) when it refused.
export async function api(method, path, body) {
  const headers = authHeaders();
  const init = { method, headers, cache: "no-store" };
  if (body !== undefined) {
    headers["Content-Type"] = "application/json";
    init.body = JSON.stringify(body);
  }
  const response = await fetch(path, init);
  let data = null;
  try { data = await response.json(); } catch { data = null; }
  if (!response.ok) {
    let detail = "HTTP " + response.status;
    if (data && typeof data.detail === "string") detail = data.detail;
    else if (data && Array.isArray(data.detail) && data.detail.length) detail = data.detail.map((d) => d.msg).join("; ");
    throw new Error(detail);
  }
  return data;
}

// False when there is no open socket: nothing was sent.
export function send(message) {
  if (!app.ws || app.ws.readyState !== WebSocket.OPEN) return false;
  app.ws.send(JSON.stringify(message));
  return true;
}

export function connect() {
  const scheme = window.location.protocol === "https:" ? "wss:" : "ws:";
  const url = scheme + "//" + window.location.host + "/api/teleop" + (token ? "?token=" + encodeURIComponent(token) : "");
  const ws = new WebSocket(url);
  app.ws = ws;
  ws.addEventListener("open", () => {
    app.connected = true;
    app.reconnectAttempt = 0;
    app.lastStateAt = performance.now();
    log("Connected to the server.", "ok");
    render();
  });
  ws.addEventListener("message", (event) => onMessage(event.data));
  ws.addEventListener("close", (event) => {
    if (app.ws !== ws) return;
    const wasConnected = app.connected;
    app.connected = false;
    app.driving = false;
    const delay = RECONNECT_MS[Math.min(app.reconnectAttempt, RECONNECT_MS.length - 1)];
    app.reconnectAttempt += 1;
    app.reconnectAt = performance.now() + delay;
    if (wasConnected) log("Connection lost" + (event.reason ? ": " + event.reason : "") + ". Retrying.", "danger");
    setTimeout(connect, delay);
    render();
  });
}

function onMessage(text) {
  let message;
  try { message = JSON.parse(text); } catch { return; }
  if (message.type === "state") {
    app.latest = message;
    app.lastStateAt = performance.now();
    if (app.pendingMode && message.mode === app.pendingMode) app.pendingMode = null;
    queueRender();
  } else if (message.type === "error") {
    log("Server: " + message.message, "danger");
  } else if (message.type === "hello") {
    app.me = message.client_id || null;
    app.canDrive = message.can_drive !== false;
    if (message.lease_timeout_s) app.leaseTimeout = message.lease_timeout_s;
    if (message.watchdog_s > 0) app.watchdog = message.watchdog_s;  // the send loop follows it
    if (!app.canDrive) log("Watch only: this page has no valid token (open it with ?token=…). E-STOP still works.", "warn");
    queueRender();
  }
}
