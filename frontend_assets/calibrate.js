// The Recording panel's "Calibrate the soil" section: pick recordings, the start soil and the
// parameters to fit, press Calibrate (POST /api/calibrations), watch the fit's progress (GET
// /api/calibrations/{id}, polled while it runs), read its report (each parameter with its
// uncertainty, the slip gap per run before and after, the plot, the fitted soil file), and
// restart the simulation on the fitted soil (PUT /api/sim/soil with the report's fitted values).
// The fit runs in a worker process of the server; this page only asks and shows. Units: slopes
// in degrees, slip in percent.

import { app } from "./state.js";
import { setText, setTone } from "./dom.js";
import { log } from "./log.js";
import { api } from "./server.js";

const POLL_MS = 500;        // while a calibration runs
const LIST_POLL_MS = 2000;  // the recordings to pick from follow the Recording panel's list
// The soils a fit may start from (the API's CalibrationStartIn.start) and the parameters it may
// fit (its fit), with the units the report gives them in.
const START_SOILS = [["tephra", "tephra gravel"], ["eac1a", "EAC-1A regolith"], ["A", "setup A"], ["B", "setup B"]];
const PARAMETERS = [
  ["friction_angle", "friction angle φ", "rad"], ["shear_modulus", "shear modulus K", "m"],
  ["cohesion", "cohesion c", "Pa"], ["sinkage", "sinkage z", "m"],
  ["rolling_resistance", "rolling resistance", "–"], ["contact_friction", "contact friction", "–"],
];
const DEFAULT_FIT = new Set(["friction_angle", "shear_modulus"]);

const $ = (id) => document.getElementById(id);
const cal = { job: null, picked: new Set(), key: "", polling: false, fileUrl: null };

function element(tag, props = {}, ...children) {
  const el = document.createElement(tag);
  Object.assign(el, props);
  el.append(...children);
  return el;
}

function checkbox(id, value, label, checked) {
  const input = element("input", { type: "checkbox", id, value, checked });
  return [input, element("label", { htmlFor: id, textContent: label })];
}

function build(body) {
  const recordings = element("div", { id: "cal-recordings", className: "cal-choices" });
  recordings.setAttribute("role", "group");
  recordings.setAttribute("aria-label", "Recordings to calibrate against");
  const start = element("select", { id: "cal-start" });
  for (const [value, label] of START_SOILS) start.append(element("option", { value, textContent: label }));
  const fit = element("div", { id: "cal-fit", className: "cal-choices" });
  fit.setAttribute("role", "group");
  fit.setAttribute("aria-label", "Soil parameters to fit");
  for (const [name, label] of PARAMETERS) {
    fit.append(element("span", {}, ...checkbox("cal-fit-" + name, name, label, DEFAULT_FIT.has(name))));
  }
  const slope = element("input", { type: "number", id: "cal-slope", min: "0", max: "30", step: "0.5", placeholder: "from the recordings" });
  const button = element("button", { type: "button", id: "btn-calibrate", className: "primary", textContent: "Calibrate" });
  const progress = element("progress", { id: "cal-progress", max: 1, value: 0, hidden: true });
  progress.setAttribute("aria-label", "Calibration progress");
  const status = element("p", { id: "cal-status", className: "status-line" });
  status.dataset.tone = "neutral";
  status.setAttribute("aria-live", "polite");
  const apply = element("button", { type: "button", id: "btn-cal-apply", className: "secondary", hidden: true,
    textContent: "Restart the simulation on the fitted soil" });
  body.append(
    element("p", { className: "help", textContent: "Fits the simulated soil so that it slips as these drives did "
      + "(replayed in the simulation on their slope). Needs recordings with a truth pose, on flat ground or an incline." }),
    recordings,
    element("label", { className: "field", htmlFor: "cal-start", textContent: "Start soil" }), start,
    element("span", { className: "field", textContent: "Fit" }), fit,
    element("label", { className: "field", htmlFor: "cal-slope", textContent: "Slope [deg] of recordings that do not say it" }), slope,
    element("div", { className: "row" }, button), progress, status,
    element("div", { id: "cal-report" }), apply,
  );
  button.addEventListener("click", startCalibration);
  apply.addEventListener("click", applyCalibration);
}

function renderRecordings() {
  const names = app.recordings.filter((r) => !r.active).map((r) => r.name);
  const key = names.join("|");
  if (key === cal.key) return;
  cal.key = key;
  const list = $("cal-recordings");
  list.replaceChildren();
  names.forEach((name, i) => {
    const [input, label] = checkbox("cal-rec-" + i, name, name, cal.picked.has(name));
    input.addEventListener("change", () => { input.checked ? cal.picked.add(name) : cal.picked.delete(name); renderControls(); });
    list.append(element("span", {}, input, label));
  });
  for (const name of [...cal.picked]) if (!names.includes(name)) cal.picked.delete(name);
  if (!names.length) list.append(element("span", { className: "help", textContent: "No finished recordings yet." }));
  renderControls();
}

function running() { return !!(cal.job && cal.job.state === "running"); }

function renderControls() {
  const fit = [...document.querySelectorAll("#cal-fit input:checked")];
  $("btn-calibrate").disabled = !app.canDrive || running() || cal.picked.size === 0 || fit.length === 0;
  const apply = $("btn-cal-apply");
  apply.hidden = !(cal.job && cal.job.state === "done");
  apply.disabled = !(cal.job && cal.job.can_apply) || !app.canDrive;
  apply.title = cal.job && cal.job.state === "done" && !cal.job.can_apply ? "only the simulation's soil can be changed" : "";
}

function number(v, digits = 4) { return typeof v === "number" ? v.toPrecision(digits) : "n/a"; }

function table(caption, head, rows) {
  const t = element("table", { className: "cal-table" }, element("caption", { textContent: caption }));
  t.append(element("tr", {}, ...head.map((h) => element("th", { scope: "col", textContent: h }))));
  for (const row of rows) t.append(element("tr", {}, ...row.map((cell) => element("td", { textContent: cell }))));
  return t;
}

function renderReport(job) {
  const area = $("cal-report");
  if (job.state !== "done" || !job.report) { area.replaceChildren(); return; }
  const report = job.report;
  const parameters = table("Fitted parameters", ["parameter", "start", "fitted ± uncertainty", "unit"],
    report.parameters.map((p) => {
      const deg = p.name === "friction_angle";
      const value = deg ? p.fitted_deg : p.fitted;
      const sigma = deg ? p.uncertainty_deg : p.uncertainty;
      return [p.name, number(deg ? p.start_deg : p.start), number(value) + " ± " + number(sigma, 2), deg ? "deg" : p.unit];
    }));
  parameters.dataset.role = "parameters";
  const runs = table("Mean slip per run [%]", ["recording", "slope [deg]", "recorded", "before", "after"],
    report.runs.map((r) => [r.recording, r.slope_deg.toFixed(1), r.recorded.slip_pct.toFixed(1),
      r.before.slip_pct.toFixed(1), r.after.slip_pct.toFixed(1)]));
  runs.dataset.role = "runs";
  const children = [parameters, runs];
  if (job.plot_png) {
    children.push(element("img", { src: job.plot_png, alt: "Slip against slope: recorded, before and after the fit" }));
  }
  if (job.fitted_soil_toml) {
    if (cal.fileUrl) URL.revokeObjectURL(cal.fileUrl);
    const file = cal.fileUrl = URL.createObjectURL(new Blob([job.fitted_soil_toml], { type: "application/toml" }));
    children.push(element("ul", { className: "analysis-files" }, element("li", {},
      element("a", { href: file, download: "fitted_soil.toml", textContent: "fitted_soil.toml" }))));
  }
  area.replaceChildren(...children);
}

function show(job) {
  const previous = cal.job;
  cal.job = job;
  const progress = $("cal-progress");
  progress.hidden = false;
  progress.value = job.progress;
  const tone = { running: "neutral", done: "ok", failed: "danger" }[job.state];
  setText($("cal-status"), (job.state === "running" ? "Calibrating: " : job.state === "done" ? "Done: " : "Failed: ") + job.message);
  setTone($("cal-status"), tone);
  $("calibrate").dataset.state = job.state;
  if (!previous || previous.id !== job.id || previous.state !== job.state) renderReport(job);
  renderControls();
}

async function poll() {
  if (cal.polling) return;
  cal.polling = true;
  try {
    while (running()) {
      await new Promise((resolve) => setTimeout(resolve, POLL_MS));
      try {
        show(await api("GET", "/api/calibrations/" + cal.job.id));
      } catch (error) {
        setText($("cal-status"), "Calibration status unavailable: " + error.message);
        setTone($("cal-status"), "warn");
      }
    }
    if (cal.job && cal.job.state === "done") log("Calibration " + cal.job.id + " done: " + cal.job.message, "ok");
    if (cal.job && cal.job.state === "failed") log("Calibration failed: " + cal.job.message, "danger");
  } finally {
    cal.polling = false;
  }
}

async function startCalibration() {
  const fit = [...document.querySelectorAll("#cal-fit input:checked")].map((input) => input.value);
  const body = { recordings: [...cal.picked], start: $("cal-start").value, fit };
  const slope = $("cal-slope").value.trim();
  if (slope !== "") body.slope_deg = Number(slope);
  $("btn-calibrate").disabled = true;
  try {
    show(await api("POST", "/api/calibrations", body));
    poll();
  } catch (error) {
    setText($("cal-status"), "Calibration not started: " + error.message);
    setTone($("cal-status"), "danger");
    renderControls();
  }
}

async function applyCalibration() {
  if (!cal.job) return;
  $("btn-cal-apply").disabled = true;
  try {
    const answer = await api("PUT", "/api/sim/soil", cal.job.report.fitted);
    log("The simulation restarts on the fitted soil " + answer.soil + ".", "ok");
    setText($("cal-status"), "The simulation restarted on " + answer.soil + ".");
    setTone($("cal-status"), "ok");
  } catch (error) {
    log("Not restarted on the fitted soil: " + error.message, "danger");
  }
  renderControls();
}

function pollList() {
  renderRecordings();
  renderControls();  // the token may have turned out to be missing (watch only)
  setTimeout(pollList, LIST_POLL_MS);
}

export function wireCalibrate() {
  const body = $("calibrate-body");
  if (!body) return;
  build(body);
  document.querySelector("#cal-fit").addEventListener("change", renderControls);
  pollList();
}
