// The page's state, one object shared by its modules (and shown in the console as
// window.teleop.app), and how a change reaches the views that show it: each view registers a
// renderer; render() runs them all now, queueRender() once in the next frame (the state stream
// arrives faster than a person can read it).

export const app = {
  ws: null,
  connected: false,
  reconnectAttempt: 0,
  reconnectAt: 0,
  lastStateAt: 0,
  latest: null,
  // The estop_generation the Release button shows (set when it is rendered, not when a state
  // arrives): a release names it, so it never clears a press this page has not shown.
  shownGeneration: null,
  me: null,                  // this page's lease name ("ws:N", from the server's hello)
  canDrive: true,            // false: connected without a valid token, watch only
  wantControl: false,        // "Take control" pressed: keep the lease alive until released
  lastLeaseSend: 0,
  lastTakeAt: 0,
  // The server's facts (GET /api/info, checked by facts.js): drive modes, speed limits, API
  // maxima. null until it has answered, and then there are no mode buttons and no driving.
  facts: null,
  factsError: "",            // why the last read of the facts failed ("" if it did not)
  leaseTimeout: null,        // [s], from the socket's hello or the facts
  watchdog: null,            // the server's drive watchdog [s], from the socket's hello
  sendPeriodMs: null,        // the drive loop's period (drive.js sendPeriodMs of the watchdog)
  pendingMode: null,
  driving: false,
  driveSource: "",
  renderQueued: false,
  recorder: null,            // GET /api/recordings "status"
  recordings: [],
  recordingsKey: "",         // what the list was last built from (rebuilt only on a change)
  recordingsSent: 0,         // request counters: only the newest answer is shown
  recordingsShown: 0,
  analysisSent: 0,           // only the newest Analyse answer is shown
  replay: { active: false }, // GET /api/replay
  replaySent: 0,
  replayShown: 0,
  scrubbing: false,          // the scrub slider is being moved: polling leaves it alone
  seeking: false,            // a seek request is in flight
  seekAgain: false,
  seekFinal: false,
  lastSeekAt: 0,
};

const renderers = [];

export function onRender(renderer) { renderers.push(renderer); }

export function render() { for (const renderer of renderers) renderer(); }

export function queueRender() {
  if (app.renderQueued) return;
  app.renderQueued = true;
  requestAnimationFrame(() => { app.renderQueued = false; render(); });
}
