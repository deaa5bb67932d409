// Archimede teleop page, its entry module: hold-to-drive input (keyboard, gamepad, on-screen
// joysticks) over one WebSocket (WS /api/teleop), and the rover's state stated plainly. Plain ES
// modules, no build step; this one only wires the others together.
//
// Safety rules the page keeps: drive messages go out only while a control is held (three per
// server watchdog or 20 Hz, whichever is faster), one zero drive follows every release; releasing, a window blur, a hidden tab or a lost socket all
// stop; the gamepad drives only while its dead-man button (RB, index 5) is held; nothing drives
// before the server's drive modes and limits (GET /api/info) are known. The server adds its own
// watchdog, so a page that dies simply stops sending and the rover stops.
// Units: m/s and rad/s on the wire; body frame x forward, y left, yaw counter-clockwise.
//
// Recording and replay use the REST API (/api/recordings, /api/replay). While a replay is shown
// the 3-D view is the recording, not the live rover, so this page stops sending drive input
// (the e-stop still goes to the live rover) and says so in the replay bar and the top bar.

import { app } from "./state.js";
import { ui } from "./dom.js";
import { connect, viserUrl } from "./server.js";
import { loadFacts } from "./facts.js";
import { input, wireInput } from "./input.js";
import { wireStatus } from "./status.js";
import { buildModeButtons, estop, renderLimits, startDriveLoop, stopDriving, wireDrive } from "./drive.js";
import { wireRecording } from "./recording.js";
import { wireReplay } from "./replay.js";
import { wireCalibrate } from "./calibrate.js";
import { wirePhone } from "./phone.js";

wireInput({ estop, stop: stopDriving });
wireStatus();
wireDrive();
loadFacts((facts) => {
  ui.frame.src = viserUrl(facts.viserPath);
  buildModeButtons();
  renderLimits();
});
connect();
wireRecording();
wireReplay();
wireCalibrate();
wirePhone();
startDriveLoop();
window.teleop = { app, input };  // for people debugging in the console, and for the browser tests
