// The phone layout (teleop.css, narrower than 36em, the viewer's own mobile breakpoint): the 3-D
// view fills the screen, the e-stop, the mode picker and the joysticks float over it, and the
// rest of the panel opens over the view with the Controls button. This module only opens and
// closes that panel; the layout itself is CSS, so the desktop page is untouched.

import { app, onRender } from "./state.js";

const toggle = document.getElementById("btn-panel");
const panel = document.getElementById("controls-panel");
const topbar = document.querySelector(".topbar");
const GAP_PX = 4;  // between the status pills and the floating row below them
const modes = document.getElementById("modes");
let shownMode = null;

function setOpen(open) {
  panel.dataset.open = String(open);
  toggle.setAttribute("aria-expanded", String(open));
  toggle.textContent = open ? "Close" : "Controls";
}

// The floating row sits right below the status pills, however many lines they wrap to.
function placeBelowTopbar() {
  document.documentElement.style.setProperty("--phone-top", topbar.offsetHeight + GAP_PX + "px");
}

// The mode strip scrolls sideways on a phone: keep the mode the rover runs in view.
function showCurrentMode() {
  const mode = app.latest ? app.latest.mode : null;
  if (mode === shownMode) return;
  const button = modes.querySelector(`button[data-mode="${mode}"]`);
  if (!button) return;
  shownMode = mode;
  if (modes.scrollWidth > modes.clientWidth) {
    modes.scrollLeft = button.offsetLeft - (modes.clientWidth - button.offsetWidth) / 2;
  }
}

export function wirePhone() {
  setOpen(false);
  toggle.addEventListener("click", () => setOpen(panel.dataset.open !== "true"));
  new ResizeObserver(placeBelowTopbar).observe(topbar);
  placeBelowTopbar();
  onRender(showCurrentMode);
}
