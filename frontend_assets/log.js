// The page's message log: the newest line first, a few lines kept.

import { ui } from "./dom.js";

const LOG_LINES = 6;

export function log(text, tone = "neutral") {
  // A refusal repeats at the send rate while a key is held: count it instead of scrolling.
  const first = ui.log.firstElementChild;
  if (first && first.dataset.text === text) {
    first.dataset.count = String(Number(first.dataset.count) + 1);
    first.textContent = new Date().toLocaleTimeString() + "  " + text + "  (×" + first.dataset.count + ")";
    return;
  }
  const li = document.createElement("li");
  li.dataset.text = text;
  li.dataset.count = "1";
  li.dataset.tone = tone;
  li.textContent = new Date().toLocaleTimeString() + "  " + text;
  ui.log.prepend(li);
  while (ui.log.children.length > LOG_LINES) ui.log.lastChild.remove();
}
