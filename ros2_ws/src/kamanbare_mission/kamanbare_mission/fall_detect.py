"""Fall detection from the robot's own sensors (IMU and claw sensors), without ROS.

A climbing robot that has fallen must stop, say so, and stop trusting its height estimate (gait
odometry counts steps, not drops). ``FallDetector`` decides from what the robot itself measures:
the IMU's specific force ``f`` (accelerometer, body frame, m/s^2), its angular velocity ``w``
(gyro, body frame, rad/s) and, when known, its orientation; and the four claw angles (claw
potentiometers, ``joint_states``), optionally with the claws' lower end switches. The sim's ground
truth is never used. Once it has detected a fall it stays latched (``verdict``) until ``reset``.

Criteria (any one is a fall; the thresholds are ``FallParams``; g = 9.81 m/s^2). Each has a
stricter limit while the claws show the robot *on bark* (below), where the feet are pinned and
nothing legitimate moves fast, than on its feet (ground, or no claw evidence), where a trotting
robot hops and rocks:

1. **Free fall**: the mean specific-force *vector* over the last ``free_fall_window_s`` (0.1 s)
   is shorter than ``free_fall_g_bark`` (0.4 g) on bark, ``free_fall_g_feet`` (0.25 g) on the
   feet. An accelerometer measures ``f = R^T (a + g)``: at rest or moving steadily it reads 1 g
   whatever the attitude (so a body pitched by 90 degrees on a trunk, or pitching up during a
   mount, reads the same), in free fall 0. Averaging the vector (not its magnitude) integrates it:
   the mean is ``R^T (dv / T + g)`` for a body that does not turn much within T, so a mean below
   0.4 g needs at least 0.6 g x 0.1 s = 0.59 m/s of downward speed gained within 0.1 s. Foot
   impacts and vibration, which make single readings swing between 0 and several g, cancel out in
   the vector mean (measured minimum of the 0.1 s mean in normal runs: 0.76 g on bark and walking
   up a 20 degree slope; 0.43 g trotting at 0.2 m/s on flat ground, whose hops have short flight
   phases, hence the lower limit on the feet).
2. **Tumbling**: the body's net rotation over the last ``turn_window_s`` (0.2 s), the magnitude of
   the integrated gyro vector, exceeds ``turn_limit_bark_rad`` (0.35 rad, 20 degrees) on bark,
   ``turn_limit_unsupported_rad`` (0.25 rad) once the support is lost, ``turn_limit_feet_rad``
   (0.6 rad, 34 degrees) on its feet. A robot that peels off the bark pivots about its last claws
   and spins up within a fraction of a second (measured: 0.25 rad within 0.1 s of the onset when
   two front claws let go on a wall, 9 rad/s before the ground). Deliberate motions are slow: a
   climber held by three claws turns by a few hundredths of a radian in 0.2 s (measured at most
   0.04 rad, turning on a trunk), and the ground-to-trunk transition, front claws on the bark and
   rear feet on the ground, pitches the body by 90 degrees over a second or more (0.35 rad in
   0.2 s is a pitch rate of 1.75 rad/s, 90 degrees in 0.9 s). On its feet a fast trot rocks the
   body by up to 0.37 rad in 0.2 s (measured at 0.2 m/s on flat ground) and rocking back and forth
   cancels in the net rotation. The absolute attitude is never a criterion.
3. **Dropping**: with the orientation known (``orientation`` given to ``update_imu``; the sim and
   any AHRS publish it), the vertical speed gained over the last ``drop_window_s`` (0.3 s),
   ``integral of (R f)_z - g``, is more than ``drop_speed_bark_mps`` (0.45 m/s) downward on bark,
   ``drop_speed_mps`` (0.8 m/s) on its feet. That covers falls that are neither free nor
   spinning: sliding down the bark with the feet rubbing, or hanging from a claw that gives way.
   Commanded motion changes the vertical speed by at most the mission speed (up to 0.2 m/s, and
   gently; measured at most 0.25 m/s on bark); a trot at 0.2 m/s on flat ground hops by about
   1.5 cm and lands at 0.45 m/s, hence the higher limit on the feet (0.8 m/s is a free drop of
   3.3 cm).

Claw evidence: each claw angle is *holding* (between ``shut_max_rad`` 0.05 rad and
``holding_max_rad`` 0.9 rad: the bark stopped the claw part-way), *shut* (at or below 0.05 rad,
or its lower end switch closed: closed on nothing) or *open*. The bark stops a closing claw
anywhere from about 0.1 rad to its open angle (0.8 rad: the sim's claw tip digs in as soon as it
touches), so an angle alone cannot tell a holding claw from an open one; only *shut* is certain
evidence, and an open claw counts as holding (on bark the gait opens one at a time). The robot counts as **on bark**
once ``bark_min_claws`` (2) claws have held together for ``bark_confirm_s`` (0.3 s; a claw
passing through the band while it opens or closes takes a few hundredths of a second), and stays
so until ``bark_memory_s`` (0.5 s) after the last such instant (on the ground the claws are shut
or open, never holding). On bark with fewer than ``support_min_claws`` (2) claws holding, or with
two or more claws open past the bark (the gait never has more than one claw off the bark, and
opens it no further than its open angle), the robot has lost its support: the criteria then use
``free_fall_g_unsupported`` (0.6 g), ``turn_limit_unsupported_rad`` (0.25 rad) and
``drop_speed_unsupported_mps`` (0.3 m/s). The claw state is part of every verdict's reason
("2 holding, 2 shut on nothing").

Limits: a slow slide (under 0.45 m/s gained in 0.3 s with claws still in the holding band) is not
a fall for this detector; the IMU's orientation is trusted for criterion 3 only; the net rotation
is the mean rate vector times the window (exact for a turn about one axis, a close bound for the
short windows used). Every reading stands for its own sampling period (the median of the
recent intervals; a longer interval holds lost readings): a window's figures are means over the
readings received. A window needs at least
``min_samples`` readings spanning 80 % of its length, and no more than 1 - ``completeness``
(10 %) of its expected readings lost: single readings of a vibrating body swing by several g, and
only a complete window averages them out, so a lossy IMU stream delays a verdict rather than
making a false one. A gap longer than ``max_gap_s`` or time going backwards restarts the windows;
``lost`` counts the readings missing from the stream.

Use (the offline loop or a node, one call per sensor frame; times in seconds on one clock)::

    det = FallDetector()
    det.update_claws(t, claw_angles)                         # the 4 claw angles [rad], LEG1..LEG4
    verdict = det.update_imu(t, accel_xyz, gyro_xyz, orientation_xyzw)   # None, or a FallVerdict
    # or both at once: det.update(t, accel_xyz, gyro_xyz, orientation_xyzw, claws=claw_angles)
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field
import math

GRAVITY = 9.81
FREE_FALL, TUMBLING, DROPPING = 'free fall', 'tumbling', 'dropping'
HOLDING, SHUT, OPEN = 'holding', 'shut', 'open'


@dataclass(frozen=True)
class FallParams:
    free_fall_g_feet: float = 0.25         # 1. mean specific force below this, on the feet [g]
    free_fall_g_bark: float = 0.4          #    ... on bark [g]
    free_fall_g_unsupported: float = 0.6   #    ... once no claw holds on bark [g]
    free_fall_window_s: float = 0.1
    turn_limit_feet_rad: float = 0.6       # 2. net rotation within the window above this, on the feet [rad]
    turn_limit_bark_rad: float = 0.35      #    ... on bark [rad]
    turn_limit_unsupported_rad: float = 0.25  # ... once fewer than support_min_claws hold on bark [rad]
    turn_window_s: float = 0.2
    drop_speed_feet_mps: float = 0.8       # 3. downward speed gained within the window, on the feet [m/s]
    drop_speed_bark_mps: float = 0.45      #    ... on bark
    drop_speed_unsupported_mps: float = 0.3  # ... once no claw holds on bark
    drop_window_s: float = 0.3
    shut_max_rad: float = 0.05             # claw at or below: shut (on nothing)
    holding_max_rad: float = 0.9           # claw above shut_max_rad and at or below this: holding bark
    bark_min_claws: int = 2
    support_min_claws: int = 2             # on bark with fewer claws holding: support lost
    bark_confirm_s: float = 0.3
    bark_memory_s: float = 0.5
    min_samples: int = 3
    completeness: float = 0.9             # a window with fewer of its expected readings makes no verdict
    max_gap_s: float = 0.1

    def validate(self):
        positive = ('free_fall_g_feet', 'free_fall_g_bark', 'free_fall_g_unsupported', 'free_fall_window_s',
                    'turn_limit_feet_rad', 'turn_limit_bark_rad', 'turn_limit_unsupported_rad', 'turn_window_s',
                    'drop_speed_feet_mps',
                    'drop_speed_bark_mps',
                    'drop_speed_unsupported_mps', 'drop_window_s', 'holding_max_rad', 'bark_confirm_s',
                    'bark_memory_s', 'max_gap_s')
        for name in positive:
            v = getattr(self, name)
            if isinstance(v, bool) or not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f'fall detector: {name} must be a finite number > 0, got {v!r}')
        if not self.free_fall_g_feet <= self.free_fall_g_bark <= self.free_fall_g_unsupported < 1.0:
            raise ValueError('fall detector: need free_fall_g_feet <= free_fall_g_bark <= free_fall_g_unsupported < 1')
        if not self.drop_speed_unsupported_mps <= self.drop_speed_bark_mps <= self.drop_speed_feet_mps:
            raise ValueError('fall detector: need drop_speed_unsupported_mps <= drop_speed_bark_mps '
                             '<= drop_speed_feet_mps')
        if not self.turn_limit_unsupported_rad <= self.turn_limit_bark_rad <= self.turn_limit_feet_rad:
            raise ValueError('fall detector: need turn_limit_unsupported_rad <= turn_limit_bark_rad '
                             '<= turn_limit_feet_rad')
        if not 0.0 <= self.shut_max_rad < self.holding_max_rad:
            raise ValueError('fall detector: need 0 <= shut_max_rad < holding_max_rad')
        if not 0.0 <= self.completeness <= 1.0:
            raise ValueError('fall detector: completeness in [0, 1]')
        if not 1 <= self.bark_min_claws <= 4 or not 1 <= self.support_min_claws <= 4 \
                or not 2 <= self.min_samples <= 1000:
            raise ValueError('fall detector: bark_min_claws and support_min_claws in 1..4, min_samples in 2..1000')


# name: (description, lowest, highest) for a ROS parameter per FallParams field
PARAM_DOC = {
    'free_fall_g_feet': ('free fall: mean specific force below this on the feet [g]', 0.01, 0.99),
    'free_fall_g_bark': ('free fall: ... on bark [g]', 0.01, 0.99),
    'free_fall_g_unsupported': ('free fall: ... on bark with the support lost [g]', 0.01, 0.99),
    'free_fall_window_s': ('free fall: averaging window [s]', 0.01, 2.0),
    'turn_limit_feet_rad': ('tumbling: net rotation within the window above this on the feet [rad]', 0.01, 6.3),
    'turn_limit_bark_rad': ('tumbling: ... on bark [rad]', 0.01, 6.3),
    'turn_limit_unsupported_rad': ('tumbling: ... on bark with the support lost [rad]', 0.01, 6.3),
    'turn_window_s': ('tumbling: window [s]', 0.01, 2.0),
    'drop_speed_feet_mps': ('dropping: downward speed gained within the window on the feet [m/s]', 0.01, 20.0),
    'drop_speed_bark_mps': ('dropping: ... on bark [m/s]', 0.01, 20.0),
    'drop_speed_unsupported_mps': ('dropping: ... on bark with the support lost [m/s]', 0.01, 20.0),
    'drop_window_s': ('dropping: window [s]', 0.01, 2.0),
    'shut_max_rad': ('a claw at or below this angle is shut on nothing [rad]', 0.0, 3.2),
    'holding_max_rad': ('a claw above shut_max_rad and at or below this holds bark [rad]', 0.001, 3.2),
    'bark_min_claws': ('on bark: at least this many claws holding together for bark_confirm_s', 1, 4),
    'support_min_claws': ('on bark with fewer claws holding than this: support lost', 1, 4),
    'bark_confirm_s': ('on bark: how long bark_min_claws claws must hold together [s]', 0.005, 60.0),
    'bark_memory_s': ('on bark until this long after the last such instant [s]', 0.005, 60.0),
    'min_samples': ('readings a window needs', 2, 1000),
    'completeness': ('a window with a smaller fraction of its expected readings (others lost) makes no verdict',
                     0.0, 1.0),
    'max_gap_s': ('a longer gap between IMU readings restarts the windows [s]', 0.001, 10.0),
}


@dataclass
class FallVerdict:
    t: float                 # time of the reading that decided [s]
    cause: str               # FREE_FALL, TUMBLING or DROPPING
    reason: str              # one line for an operator, e.g. 'fall detected: free fall ...'
    details: dict = field(default_factory=dict)

    def as_dict(self) -> dict:
        return {'t': round(self.t, 4), 'cause': self.cause, 'reason': self.reason, **self.details}


def tilt_deg(accel) -> float | None:
    """The body normal's angle from the vertical [deg] from an accelerometer's specific force in the body
    frame (at rest: gravity's reaction, +z when level), or None when it is too small to tell (free fall)."""
    ax, ay, az = (float(v) for v in accel)
    norm = math.sqrt(ax * ax + ay * ay + az * az)
    if not math.isfinite(norm) or norm < 1.0:
        return None
    return math.degrees(math.acos(max(-1.0, min(1.0, az / norm))))


def claw_state(angle: float, p: FallParams, lower_switch: bool = False) -> str:
    """HOLDING, SHUT or OPEN for one claw angle [rad] (0 = closed) and its lower end switch."""
    if lower_switch or angle <= p.shut_max_rad:
        return SHUT
    return HOLDING if angle <= p.holding_max_rad else OPEN


def _rotate(q, v):
    """Rotate vector v by the unit quaternion q = (x, y, z, w) (body to world)."""
    x, y, z, w = q
    vx, vy, vz = v
    # t = 2 q_vec x v; v' = v + w t + q_vec x t
    tx, ty, tz = 2 * (y * vz - z * vy), 2 * (z * vx - x * vz), 2 * (x * vy - y * vx)
    return (vx + w * tx + (y * tz - z * ty), vy + w * ty + (z * tx - x * tz), vz + w * tz + (x * ty - y * tx))


def _finite(values, n: int):
    try:
        out = tuple(float(v) for v in values)
    except (TypeError, ValueError):
        return None
    if len(out) != n or not all(math.isfinite(v) for v in out):
        return None
    return out


class FallDetector:
    def __init__(self, params: FallParams | None = None):
        self.p = params or FallParams()
        self.p.validate()
        self.reset()

    def reset(self):
        """Forget everything (the windows, the claw history and a latched verdict)."""
        self.verdict: FallVerdict | None = None
        self._imu = deque()        # (t, dt, fx, fy, fz, wx, wy, wz, vertical acc or None, lost before it)
        self._last_t: float | None = None
        self.claws: tuple | None = None          # last claw states
        self._claws_t: float | None = None
        self._bark_since: float | None = None
        self._bark_last: float | None = None
        self.readings = 0
        self.rejected = 0
        self.lost = 0              # readings missing from the stream (gaps of whole sampling periods)
        self._dts = deque(maxlen=64)   # recent intervals between readings: their median is the sampling period
        self.period = math.inf
        self.figures = {'mean_g': math.nan, 'turn_rad': math.nan, 'drop_mps': math.nan}

    @property
    def fallen(self) -> bool:
        return self.verdict is not None

    # ---- claws -----------------------------------------------------------------------------
    def update_claws(self, t: float, angles, lower_switches=None) -> None:
        """Feed the four claw angles [rad] (LEG1..LEG4) and optionally their lower switches (truthy = closed)."""
        a = _finite(angles, 4)
        try:
            t = float(t)
        except (TypeError, ValueError):
            t = math.nan
        if a is None or not math.isfinite(t):
            self.rejected += 1
            return
        sw = (False,) * 4 if lower_switches is None else tuple(bool(s) for s in lower_switches)[:4]
        sw = sw + (False,) * (4 - len(sw))
        self.claws = tuple(claw_state(x, self.p, s) for x, s in zip(a, sw))
        self._claws_t = t
        if sum(c == HOLDING for c in self.claws) >= self.p.bark_min_claws:
            if self._bark_since is None or (self._bark_last is not None and t - self._bark_last > self.p.max_gap_s):
                self._bark_since = t
            self._bark_last = t

    def on_bark(self, t: float) -> bool:
        """The claws have recently held the robot on bark (see the module text)."""
        p = self.p
        return (self._bark_since is not None and self._bark_last - self._bark_since >= p.bark_confirm_s
                and t - self._bark_last <= p.bark_memory_s)

    def unsupported(self, t: float) -> bool:
        """On bark a moment ago, and now fewer than ``support_min_claws`` claws hold, or two or more
        are open past the bark."""
        if self.claws is None:
            return False
        lost = (sum(c == HOLDING for c in self.claws) < self.p.support_min_claws
                or sum(c == OPEN for c in self.claws) >= 2)
        return lost and self.on_bark(t)

    def claw_summary(self) -> str:
        if self.claws is None:
            return 'claws unknown'
        n = {s: sum(c == s for c in self.claws) for s in (HOLDING, SHUT, OPEN)}
        parts = [f'{n[HOLDING]} holding']
        if n[SHUT]:
            parts.append(f'{n[SHUT]} shut on nothing')
        if n[OPEN]:
            parts.append(f'{n[OPEN]} open')
        return 'claws: ' + ', '.join(parts)

    # ---- IMU -------------------------------------------------------------------------------
    def update_imu(self, t: float, accel, gyro, orientation=None) -> FallVerdict | None:
        """Feed one IMU reading; returns the verdict once a fall is detected (and keeps returning it).

        accel: specific force (x, y, z) in the body frame [m/s^2] (1 g upwards at rest); gyro:
        angular velocity (x, y, z) in the body frame [rad/s]; orientation: body-to-world unit
        quaternion (x, y, z, w), or None when not measured (criterion 3 is then off).
        """
        f = _finite(accel, 3)
        w = _finite(gyro, 3)
        try:
            t = float(t)
        except (TypeError, ValueError):
            t = math.nan
        if f is None or w is None or not math.isfinite(t):
            self.rejected += 1
            return self.verdict
        q = _finite(orientation, 4) if orientation is not None else None
        if q is not None:
            norm = math.sqrt(sum(v * v for v in q))
            q = tuple(v / norm for v in q) if 0.5 < norm < 1.5 else None
        p = self.p
        if self._last_t is not None:
            if abs(t - self._last_t) < 1e-9:
                self.rejected += 1              # a repeated stamp: nothing new
                return self.verdict
            if t < self._last_t or t - self._last_t > p.max_gap_s:
                self._imu.clear()               # time jumped (backwards, or a gap): start the windows again
                self._last_t = None
        dt = 0.0 if self._last_t is None else t - self._last_t
        self._last_t = t
        lost = 0
        if dt > 0.0:
            self._dts.append(dt)
            ordered = sorted(self._dts)
            self.period = ordered[len(ordered) // 2]
            lost = max(0, round(dt / self.period) - 1)
            self.lost += lost
        vert = None if q is None else _rotate(q, f)[2] - GRAVITY
        self._imu.append((t, dt, *f, *w, vert, lost))
        horizon = max(p.free_fall_window_s, p.turn_window_s, p.drop_window_s)
        while self._imu and t - self._imu[0][0] > horizon + p.max_gap_s:
            self._imu.popleft()
        self.readings += 1
        if self.verdict is not None:
            return self.verdict
        self._decide(t)
        return self.verdict

    def update(self, t: float, accel, gyro, orientation=None, claws=None, lower_switches=None) -> FallVerdict | None:
        """One frame of every sensor: claws (if given) first, then the IMU."""
        if claws is not None:
            self.update_claws(t, claws, lower_switches)
        return self.update_imu(t, accel, gyro, orientation)

    def _window(self, t: float, length: float):
        """The readings of the last ``length`` s, if they span at least 80 % of it.

        Each reading stands for its own sampling period only: the window's figures are means over
        the readings received, never a reading stretched over a gap left by lost ones (a best-effort
        IMU stream drops readings under load, and one vibration spike weighted by a gap would look
        like a fall).
        """
        rows = []
        period = self.period
        for r in reversed(self._imu):          # newest first; stop at the window's start
            if r[0] <= t - length + 1e-9:
                break
            rows.append(r)
        if len(rows) < self.p.min_samples or not math.isfinite(period):
            return None
        span = t - rows[-1][0] + period
        lost = sum(r[9] for r in rows[:-1])    # the gaps between the window's readings
        if span < 0.8 * length or len(rows) < self.p.completeness * (len(rows) + lost):
            return None
        return rows

    @staticmethod
    def _mean(rows, i: int) -> float:
        return sum(r[i] for r in rows) / len(rows)

    def _decide(self, t: float):
        p = self.p
        bark = self.on_bark(t)
        unsupported = self.unsupported(t)
        # 1. free fall: the vector mean of the specific force
        rows = self._window(t, p.free_fall_window_s)
        if rows:
            mean_g = math.sqrt(sum(self._mean(rows, i) ** 2 for i in (2, 3, 4))) / GRAVITY
            self.figures['mean_g'] = mean_g
            limit = (p.free_fall_g_unsupported if unsupported else p.free_fall_g_bark if bark
                     else p.free_fall_g_feet)
            if mean_g < limit:
                return self._found(t, FREE_FALL, f'free fall: mean specific force {mean_g:.2f} g over '
                                   f'{p.free_fall_window_s:.2f} s (limit {limit:g} g)', mean_g=mean_g)
        # 2. tumbling: net rotation, the integrated gyro vector (mean rate vector x window)
        rows = self._window(t, p.turn_window_s)
        if rows:
            turn = math.sqrt(sum(self._mean(rows, i) ** 2 for i in (5, 6, 7))) * p.turn_window_s
            self.figures['turn_rad'] = turn
            limit = (p.turn_limit_unsupported_rad if unsupported else p.turn_limit_bark_rad if bark
                     else p.turn_limit_feet_rad)
            if turn > limit:
                return self._found(t, TUMBLING, f'tumbling: turned {math.degrees(turn):.0f} deg in '
                                   f'{p.turn_window_s:.2f} s (limit {math.degrees(limit):.0f} deg)', turn_rad=turn)
        # 3. dropping: vertical speed gained over the window (needs the orientation)
        rows = self._window(t, p.drop_window_s)
        if rows and all(r[8] is not None for r in rows):
            drop = -self._mean(rows, 8) * p.drop_window_s
            self.figures['drop_mps'] = drop
            limit = (p.drop_speed_unsupported_mps if unsupported else p.drop_speed_bark_mps if bark
                     else p.drop_speed_feet_mps)
            if drop > limit:
                return self._found(t, DROPPING, f'dropping: {drop:.2f} m/s downward gained in '
                                   f'{p.drop_window_s:.2f} s (limit {limit:g} m/s)', drop_mps=drop)
        return None

    def _found(self, t, cause, text, **details):
        unsupported = self.unsupported(t)
        claws = self.claw_summary() + (', support lost' if unsupported else ', on bark' if self.on_bark(t) else '')
        details = {k: round(v, 4) if isinstance(v, float) else v for k, v in details.items()}
        details.update(claws=list(self.claws) if self.claws else None, unsupported=unsupported)
        self.verdict = FallVerdict(t, cause, f'fall detected: {text}; {claws}', details)
        return self.verdict

    def snapshot(self) -> dict:
        return {'fallen': self.fallen, 'verdict': self.verdict.as_dict() if self.verdict else None,
                'claws': list(self.claws) if self.claws else None,
                'on_bark': bool(self._claws_t is not None and self.on_bark(self._claws_t)),
                'readings': self.readings, 'rejected': self.rejected, 'lost': self.lost,
                **{k: (round(v, 4) if math.isfinite(v) else None) for k, v in self.figures.items()}}
