// Which body-twist axis each driving key asks for, in a given drive mode. The mode's inputs come
// from the server (GET /api/info lists each mode's inputs; facts.js): this module keeps no list
// of modes. A mode that uses vx and wz but not vy (car-like, symmetric Ackermann) would drop a
// sideways request, so there the sideways keys (A/D, left/right arrows) turn instead.
// Pure: no DOM, no state; tests import it in the browser.

// Key code -> [axis, sign]; codes are layout independent (KeyW is W on QWERTY, Z on AZERTY).
// Signs in the body frame: vx forward, vy left, wz counter-clockwise.
export const KEYMAP = {
  KeyW: ["vx", 1], ArrowUp: ["vx", 1], KeyS: ["vx", -1], ArrowDown: ["vx", -1],
  KeyA: ["vy", 1], ArrowLeft: ["vy", 1], KeyD: ["vy", -1], ArrowRight: ["vy", -1],
  KeyQ: ["wz", 1], KeyE: ["wz", -1],
};

// True when a mode with these inputs (["vx", "wz"], ...) turns with the sideways keys.
export function sidewaysKeysTurn(inputs) {
  return Array.isArray(inputs) && inputs.includes("vx") && inputs.includes("wz") && !inputs.includes("vy");
}

// [axis, sign] for a key code in a mode with these inputs; null for a key that does not drive.
// Unknown inputs (the facts not read yet) keep the plain map.
export function keyAxis(code, inputs) {
  const entry = KEYMAP[code];
  if (!entry) return null;
  const [axis, sign] = entry;
  // Left (+vy) becomes a left turn (+wz): the same side, counter-clockwise.
  if (axis === "vy" && sidewaysKeysTurn(inputs)) return ["wz", sign];
  return [axis, sign];
}

// The on-screen joystick and the gamepad in such a mode: their sideways axis turns too (left,
// +vy, becomes a left turn, +wz), added to what the turn axis asks. Returns new axes.
export function fitToMode(axes, inputs) {
  if (!sidewaysKeysTurn(inputs)) return { vx: axes.vx, vy: axes.vy, wz: axes.wz };
  return { vx: axes.vx, vy: 0, wz: axes.wz + axes.vy };
}

// The axes [-1, 1] each summed over the held key codes, for a mode with these inputs.
export function keyAxes(codes, inputs) {
  const axes = { vx: 0, vy: 0, wz: 0 };
  for (const code of codes) {
    const mapped = keyAxis(code, inputs);
    if (mapped) axes[mapped[0]] += mapped[1];
  }
  return axes;
}
