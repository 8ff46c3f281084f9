"""Which live parameter changes of General Control are unsafe in the robot's current state (ROS-free).

The node's descriptors already bound every value to a range; these rules look at the state:

* **The surface and its geometry while gripped.** ``surface``, ``leg_mapping`` and
  ``surface_radius`` decide how the feet move and whether the claws are coordinated from their
  sensors. Changed while any claw grips bark, the new mapping starts from feet it did not place and
  (``surface: ground``) opens claws by the phase alone: the robot lets go of the wall. Refused while
  the controller is on bark and a claw grips; change them standing on the ground (no claw gripping).
* **min_grips on a climbing surface.** On bark a claw may open only while the three others grip
  (the fewest points a climbing robot hangs from safely: with two, the body pivots about the line
  between them). ``min_grips`` below 3 is refused while the surface is, or becomes, bark. General
  Control does not know the inclination, so every bark surface counts as a climbing one.
* **feed**: the CPG's external input per neuron is on the scale of the tonic drive ``u0`` (0..10);
  an entry beyond ``FEED_LIMIT`` in magnitude is no physical input (1e308 overflows the integration).

``unsafe_change`` returns the reason (one line) or None.
"""

from __future__ import annotations

import math

FEED_LIMIT = 10.0
SURFACE_KEYS = ('surface', 'leg_mapping', 'surface_radius')
MIN_GRIPS_ON_BARK = 3


def check_feed(feed) -> str | None:
    values = list(feed)
    if len(values) != 8:
        return f'feed must be 8 numbers (one per neuron), got {len(values)}'
    for i, v in enumerate(values):
        try:
            x = float(v)
        except (TypeError, ValueError, OverflowError):
            return f'feed[{i}] is not a number: {v!r}'
        if not math.isfinite(x) or abs(x) > FEED_LIMIT:
            return f'feed[{i}] = {x:g} outside [-{FEED_LIMIT:g}, {FEED_LIMIT:g}] (the scale of the tonic drive u0)'
    return None


def unsafe_change(changes: dict, current: dict, gripping: int) -> str | None:
    """Why applying ``changes`` (name -> new value) now is unsafe, or None.

    ``current``: the parameters' present values (at least surface, leg_mapping, surface_radius,
    min_grips); ``gripping``: how many claws the controller counts as gripping bark now."""
    surface_now = current.get('surface')
    surface_new = changes.get('surface', surface_now)
    changed = [k for k in SURFACE_KEYS if k in changes and changes[k] != current.get(k)]
    if changed and surface_now == 'bark' and gripping > 0:
        return (f'{", ".join(changed)} cannot change while {gripping} claw(s) grip the bark: the new mapping would '
                'let go of the surface; stop with the robot on the ground first')
    min_grips = int(changes.get('min_grips', current.get('min_grips', MIN_GRIPS_ON_BARK)))
    if surface_new == 'bark' and min_grips < MIN_GRIPS_ON_BARK:
        return (f'min_grips {min_grips} on bark: a claw may open only while {MIN_GRIPS_ON_BARK} others grip '
                '(a climbing robot hanging from two claws pivots off the surface)')
    if 'feed' in changes:
        return check_feed(changes['feed'])
    return None
