// The page's elements, looked up once (modules run after the document is parsed), and the few
// ways the page writes to them. Writes that change nothing are skipped: the readouts are
// rewritten many times a second and most of them stay the same.

const $ = (id) => document.getElementById(id);

export const ui = {
  connection: $("pill-connection"), connectionText: $("connection-text"),
  controlPill: $("pill-control"), controlText: $("control-text"),
  linkPill: $("pill-link"), linkText: $("link-text"),
  phasePill: $("pill-phase"), phaseText: $("phase-text"),
  banner: $("message-banner"),
  estop: $("btn-estop"), estopRelease: $("btn-estop-release"), arm: $("btn-arm"), armText: $("arm-text"),
  take: $("btn-take"), release: $("btn-release"), controlDetail: $("control-detail"),
  driveState: $("drive-state"), projected: $("projected-flag"),
  speed: $("speed"), speedOut: $("speed-out"), limitsText: $("limits-text"),
  stickMove: $("stick-move"), knobMove: $("knob-move"), stickYaw: $("stick-yaw"), knobYaw: $("knob-yaw"),
  gamepadText: $("gamepad-text"), modes: $("modes"), modeHelp: $("mode-help"),
  keysSideways: $("keys-sideways"),
  command: $("ro-command"), twist: $("ro-twist"), truth: $("ro-truth"), odometry: $("ro-odometry"), error: $("ro-error"),
  log: $("log"), frame: $("viser-frame"), focusHint: $("focus-hint"),
  viewPill: $("pill-view"), viewText: $("view-text"),
  note: $("recording-note"), recordStart: $("btn-record-start"), recordStop: $("btn-record-stop"),
  recordingStatus: $("recording-status"), recordings: $("recordings"), recordingsEmpty: $("recordings-empty"),
  replayBar: $("view-bar"), replayName: $("replay-name"), replayPlay: $("btn-replay-play"),
  replayScrub: $("replay-scrub"), replayTime: $("replay-time"), replaySpeed: $("replay-speed"),
  replayLive: $("btn-replay-live"),
  analysis: $("analysis"), analysisHeading: $("analysis-heading"), analysisStatus: $("analysis-status"),
  analysisFigures: $("analysis-figures"), analysisPlots: $("analysis-plots"), analysisFiles: $("analysis-files"),
};

export function setText(el, text) { if (el.textContent !== text) el.textContent = text; }
export function setTone(el, tone) { if (el.dataset.tone !== tone) el.dataset.tone = tone; }
export function fmt(v, digits = 2) { return (v >= 0 ? "+" : "") + v.toFixed(digits); }
export function deg(rad) { return fmt((rad * 180) / Math.PI, 1) + "°"; }
