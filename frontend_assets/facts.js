// The server's facts the page drives by, from GET /api/info: the drive modes (names, labels,
// inputs), the operator speed limits, the API's hard maxima, the lease timeout and where the
// 3-D viewer is. The page keeps no copy of any of them: until they have been read and checked
// there are no mode buttons and no driving. A failed read is said in the log and in the drive
// panel, and retried.

import { app, render } from "./state.js";
import { api } from "./server.js";
import { log } from "./log.js";

const RETRY_MS = [1000, 2000, 5000, 10000];

function positive(value, name) {
  if (typeof value !== "number" || !Number.isFinite(value) || value <= 0) {
    throw new Error(name + " is missing or not a positive number");
  }
  return value;
}

// The answer of GET /api/info as the page uses it; an Error naming what is missing.
function checked(info) {
  if (!info || !Array.isArray(info.modes) || !info.modes.length) throw new Error("the answer lists no drive modes");
  for (const mode of info.modes) {
    if (!mode || typeof mode.name !== "string" || typeof mode.label !== "string") {
      throw new Error("a drive mode has no name or label");
    }
  }
  if (typeof info.viser_path !== "string" || !info.viser_path) throw new Error("viser_path is missing");
  const limits = info.speed_limits || {};
  return {
    modes: info.modes,
    limits: {
      linear: positive(limits.max_linear, "speed_limits.max_linear"),
      angular: positive(limits.max_angular, "speed_limits.max_angular"),
    },
    apiMax: {
      linear: positive(info.api_max_linear_speed, "api_max_linear_speed"),
      yaw: positive(info.api_max_yaw_rate, "api_max_yaw_rate"),
    },
    leaseTimeout: positive(info.lease_timeout_s, "lease_timeout_s"),
    viserPath: info.viser_path,
  };
}

// Reads the facts until they are had, then calls onLoaded(facts) once.
export async function loadFacts(onLoaded, attempt = 0) {
  let facts;
  try {
    facts = checked(await api("GET", "/api/info"));
  } catch (error) {
    app.factsError = error.message;
    // One wording for every retry, so the log counts them instead of scrolling.
    log("Could not read the drive modes and speed limits (GET /api/info: " + error.message +
      "). Driving is off until the server answers; retrying.", "danger");
    setTimeout(() => loadFacts(onLoaded, attempt + 1), RETRY_MS[Math.min(attempt, RETRY_MS.length - 1)]);
    render();
    return;
  }
  app.facts = facts;
  app.factsError = "";
  app.leaseTimeout = facts.leaseTimeout;
  if (attempt > 0) log("Read the drive modes and speed limits: driving is on.", "ok");
  onLoaded(facts);
  render();
}

// The label of a drive mode by its name; the name itself when the facts do not list it.
export function modeLabel(name) {
  const mode = app.facts ? app.facts.modes.find((m) => m.name === name) : null;
  return mode ? mode.label : name;
}
