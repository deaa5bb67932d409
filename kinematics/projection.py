"""Replace an inadmissible command by an admissible one (paper section 2.2.2).

Two policies:
- "paper" (default): move the ICR to the nearest point of the mode's set (Euclidean, body
  plane) and keep wz, so the linear velocity becomes (wz Y', -wz X'). A pure translation keeps
  the part of its velocity along the nearest admissible heading.
- "twist": the admissible twist nearest to the command in the norm ||(vx, vy, L wz)||, with L
  the wheel-centre radius. It keeps the speed closer to what was asked.

Cases handled on purpose (see each function): a finite ICR in a mode that only translates
(wz is dropped, the velocity is kept along the nearest heading); a translation in a mode with
no admissible heading (zero twist: nothing realises it without turning); the origin-only set.

The policies run in kernel.py (`_nearest_point`, `_nearest_velocity`, `_project_twist`), row by
row in the one compiled pipeline; this module keeps their names, constants and the policy check.

"paper": the nearest point of a closed set from outside lies on its boundary, the union of the
mode set's pieces, so the clamped foot of the perpendicular on each piece is a candidate.
"twist": the admissible twists form a cone of directions a(P) = (Y, -X, L) over the mode's ICRs
plus the admissible translations; the nearest point of a ray {s a} to c is (c.a/|a|^2) a, and
the best direction maximises (c.a)^2/|a|^2. Along a piece P = A + t d that ratio of quadratics
in t has one interior maximiser t* = (u q - v p)/(v q - u s); the candidates are t = 0,
t = length and t* on every piece, plus the nearest admissible translation.
"""

from __future__ import annotations

POLICIES = ("paper", "twist")
#: Mirror-image ICRs can be equally good (a translation asked in inner mode is as near to a
#: left as to a right rotation); this relative bonus picks counter-clockwise yaw, or a
#: translation, in such ties.
MIRROR_BIAS = 1e-9
#: Candidates this close to the nearest (relative to 1 + |P|^2) are ties: a pure yaw request is
#: equally far from the left and the right wedge, an ICR on the y axis from mirror-image points
#: of the central region. Ties go to forward motion (wz * Y' > 0), then to the ICR ahead (X' > 0),
#: then to the first piece.
TIE_TOLERANCE = 1e-9


def check_policy(name: object) -> str:
    """`name` itself when it is one of POLICIES; ValueError naming it and the valid ones
    otherwise. The one check of a policy name, for every caller that takes one."""
    if not isinstance(name, str) or name not in POLICIES:
        raise ValueError(f"unknown projection policy {name!r}; expected one of {', '.join(POLICIES)}")
    return name
