// The analysis of a recording (GET /api/recordings/{name}/analysis): its figures of merit, its
// plots and its tables, in the Recording panel's Analysis section. Only the newest request's
// answer is shown.

import { app } from "./state.js";
import { ui, setText, setTone } from "./dom.js";
import { api } from "./server.js";

// Figures of merit shown for a recording: [label, metrics key, unit, decimals].
const ANALYSIS_FIGURES = [
  ["End-point error", "end_error_pct", "% of path", 2],
  ["End-point error", "end_error_m", "m", 3],
  ["Path length", "path_length", "m", 2],
  ["Path deviation RMS", "deviation_rms", "m", 3],
  ["Path deviation max", "deviation_max", "m", 3],
  ["Median slip", "slip_median_pct", "%", 1],
  ["Duration", "duration", "s", 1],
];

function renderAnalysis(report) {
  const m = report.metrics || {};
  const figures = [];
  for (const [label, key, unit, decimals] of ANALYSIS_FIGURES) {
    const dt = document.createElement("dt");
    dt.textContent = label;
    const dd = document.createElement("dd");
    dd.dataset.key = key;
    const value = m[key];
    // null: the figure cannot be formed (no truth, no nominal path, too short for slip).
    dd.textContent = typeof value === "number" ? value.toFixed(decimals) + " " + unit : "n/a";
    figures.push(dt, dd);
  }
  ui.analysisFigures.replaceChildren(...figures);
  const plots = [];
  const tables = [];
  for (const f of report.files || []) {
    if (f.kind === "png") {
      const img = document.createElement("img");
      img.src = f.url;
      img.alt = "Plot " + f.name;
      const a = document.createElement("a");
      a.href = f.url;
      a.target = "_blank";
      a.rel = "noopener";
      a.append(img);
      plots.push(a);
    } else if (f.kind === "csv") {
      const li = document.createElement("li");
      const a = document.createElement("a");
      a.href = f.url;
      a.download = f.name;
      a.textContent = f.name;
      li.append(a);
      tables.push(li);
    }
  }
  ui.analysisPlots.replaceChildren(...plots);
  ui.analysisFiles.replaceChildren(...tables);
}

export async function showAnalysis(name) {
  const seq = ++app.analysisSent;
  ui.analysis.hidden = false;
  ui.analysis.open = true;
  ui.analysis.dataset.name = name;
  setText(ui.analysisHeading, "Analysis of " + name);
  setText(ui.analysisStatus, "Analysing (the first time takes a few seconds)…");
  setTone(ui.analysisStatus, "neutral");
  ui.analysisFigures.replaceChildren();
  ui.analysisPlots.replaceChildren();
  ui.analysisFiles.replaceChildren();
  try {
    const report = await api("GET", "/api/recordings/" + encodeURIComponent(name) + "/analysis");
    if (seq !== app.analysisSent) return;  // another recording was asked for meanwhile
    renderAnalysis(report);
    setText(ui.analysisStatus, "Figures of merit, plots and tables of " + name + ".");
    setTone(ui.analysisStatus, "ok");
  } catch (error) {
    if (seq !== app.analysisSent) return;
    setText(ui.analysisStatus, "Analysis failed: " + error.message);
    setTone(ui.analysisStatus, "danger");
  }
}
