"""Climbing: the foot-path leg mapping and the claw coordination (ROS-free).

Foot path (``leg_mapping: foot``)
---------------------------------
On bark every stance foot is pinned by its claw, so the body can only move if all stance feet move
alike in the body frame. The paper's mapping (hip = H, a smooth oscillation that differs from leg
to leg) makes gripped feet pull against each other: in the sim all four claws slip within half a
second of the first step. The foot mapping keeps the CPG as the rhythm and the phase source and
gives every leg the same stance motion: a straight line along the body axis at one speed.

Leg phase: psi_k = (tau - t_up_k) / T modulo 1, where t_up_k is the last upward zero crossing of H_k
in CPG time tau (tau stops while the CPG is held) and T the period; the swing is the
``1 - duty_factor`` part of the cycle centred on that crossing (the hip's fastest forward motion, as
in the paper mapping). With theta the phase from touchdown (0) through stance (to duty_factor)
and swing (to 1), the foot centre in the hip frame (x forward, y outward, z along the body
normal) is:

    stance:  x = S/2 - S * theta / duty,                      z = -depth
    swing:   x = -S/2 + S * (u - sin(2 pi u) / (2 pi)),       z = -depth + lift * sin(pi u)
             with u = (theta - duty) / (1 - duty)
    y = lateral (constant)

S = stride * gain_k (gain_k from cmd_vel: its sign walks backwards, its asymmetry turns) and the
joint angles come from ``kinematics.inverse``.

Claw coordination (``surface: bark``)
-------------------------------------
Each leg is in one of: STANCE (claw closed), SWING (claw open), TOUCHDOWN (claw closing, waiting
for the grip), RETRY (no support point: the claw closed fully and tripped its switch; the leg
reopens and reaches again), FAILED. The CPG is held (its time tau stops, every leg waits) while:

* a leg is due to lift off but fewer than ``min_grips`` other claws grip (a claw is never opened
  then);
* a leg has touched down and its claw has neither gripped nor tripped its switch yet;
* a leg is retrying: search pattern, try n = 1, 2, ...: reach ``search_step`` further along the
  stride direction on odd tries and ``search_step`` deeper into the surface on even tries, reopen,
  close again.

After ``max_tries`` failed tries the robot stops: every claw closed, the CPG held, a report
(``support point not found on LEGk after N tries``) for /diagnostics. A claw grips when it is
commanded closed, its angle stays above ``grip_detect`` rad, its speed is below
``grip_speed`` rad/s and its end switch is open; it found nothing when its lower switch closes.
"""

from __future__ import annotations

from dataclasses import dataclass
import enum
import math

import numpy as np

from .kinematics import LegGeometry, inverse


class LegState(enum.IntEnum):
    STANCE = 0
    SWING = 1
    TOUCHDOWN = 2
    RETRY = 3
    FAILED = 4


@dataclass
class FootPathParams:
    stride: float = 0.05       # m, stance sweep at gain 1
    lateral: float = 0.14      # m, foot centre outward from the hip (the URDF's zero pose)
    depth: float = 0.12        # m, stance foot centre below the hip (the URDF's zero pose)
    lift: float = 0.035        # m, swing lift at mid-swing
    duty_factor: float = 0.75


@dataclass
class ClawParams:
    min_grips: int = 3          # other claws that must grip before a claw opens
    claw_open: float = 0.8      # rad
    grip_detect: float = 0.1    # rad: a gripping claw stops on the bark above this angle
    grip_speed: float = 2.0     # rad/s: faster than this the claw is still closing
    grip_still: float = 0.03    # rad: how far a gripping claw may wander (noise) while settling
    settle_time: float = 0.15   # s the claw must look gripped before the grip counts
    close_timeout: float = 1.5  # s to wait for a closing claw to grip or trip
    reopen_time: float = 0.4    # s a retrying claw stays open
    search_step: float = 0.01   # m
    max_tries: int = 3


def foot_path(theta, stride, p: FootPathParams):
    """Foot centre (x, y, z) in the hip frame at phase theta (0 = touchdown), arrays allowed."""
    theta = np.mod(np.asarray(theta, float), 1.0)
    duty = p.duty_factor
    stance = theta < duty
    u = np.clip((theta - duty) / (1.0 - duty), 0.0, 1.0)
    x = np.where(stance, stride / 2.0 - stride * theta / duty,
                 -stride / 2.0 + stride * (u - np.sin(2.0 * np.pi * u) / (2.0 * np.pi)))
    z = np.where(stance, -p.depth, -p.depth + p.lift * np.sin(np.pi * u))
    return x, np.full_like(x, p.lateral), z


class FootTracker:
    """Foot positions moved incrementally, so that every stance foot moves with the same velocity.

    Stance: ``x -= S * dtheta / duty`` with y and z held where the foot touched down: gripped feet
    never pull against each other, whatever posture the robot started in or the stride changes to.
    Swing: from the lift-off point to the touchdown target (S/2 ahead, at the lateral offset and
    depth of the last stance, plus any search offsets) along the swing curve of ``foot_path``.
    """

    def __init__(self, p: FootPathParams, g: LegGeometry | None = None):
        self.p = p
        self.g = g or LegGeometry()
        self.feet = None          # (4, 3) hip-frame foot centres
        self.liftoff = np.zeros((4, 3))

    def capture(self, feet) -> None:
        self.feet = np.array(feet, dtype=float).reshape(4, 3)

    def update(self, swing_u, stride, swinging, dphase, extra_x=None, extra_depth=None) -> np.ndarray:
        """New foot positions from each leg's swing progress (0..1), per-leg strides, swing flags and
        the stance advance ``dphase`` (cycles, the same for every leg: CPG time elapsed / period)."""
        p = self.p
        swing_u = np.asarray(swing_u, float)
        stride = np.asarray(stride, float)
        if self.feet is None:
            self.capture(np.column_stack(foot_path(np.zeros(4), stride, p)))
        duty = p.duty_factor
        ex = np.zeros(4) if extra_x is None else np.asarray(extra_x, float)
        ed = np.zeros(4) if extra_depth is None else np.asarray(extra_depth, float)
        for k in range(4):
            if swinging[k]:
                if not self._was_swinging(k):
                    self.liftoff[k] = self.feet[k]
                u = float(np.clip(swing_u[k], 0.0, 1.0))
                # touch down stride/2 ahead, at the lateral offset and depth the foot had in its last
                # stance: along a wall or a trunk the surface is the same one stride further on
                target = np.array([stride[k] / 2.0 + ex[k], self.liftoff[k, 1], self.liftoff[k, 2] - ed[k]])
                w = u - math.sin(2.0 * math.pi * u) / (2.0 * math.pi)
                pos = self.liftoff[k] + (target - self.liftoff[k]) * w
                pos[2] += p.lift * math.sin(math.pi * u)
                self.feet[k] = pos
            else:
                self.feet[k, 0] -= stride[k] * dphase / duty
        self._swinging = np.array(swinging, dtype=bool)
        return self.feet.copy()

    def _was_swinging(self, k: int) -> bool:
        return bool(getattr(self, '_swinging', np.zeros(4, bool))[k])

    def joint_angles(self):
        return inverse(self.feet[:, 0], self.feet[:, 1], self.feet[:, 2], self.g)


class ClawCoordinator:
    """Per-leg claw states and the decision whether the CPG may advance."""

    def __init__(self, p: ClawParams | None = None):
        self.p = p or ClawParams()
        self.state = [LegState.STANCE] * 4
        self.since = [0.0] * 4          # time the current state began
        self.grip_since = [None] * 4
        self.tries = [0] * 4
        self.failed_leg = None
        self.report = ''
        self.search_x = np.zeros(4)
        self.search_depth = np.zeros(4)
        self.claw_cmd = np.zeros(4)     # rad per leg
        self.gripping = [False] * 4
        self._grip_angle = [0.0] * 4
        self._held_once = [False] * 4
        self._lost = [False] * 4
        self.slips = 0
        self.due = np.zeros(4, bool)
        self._in_window = np.zeros(4, bool)
        self.swing_u = np.zeros(4)
        self.waits = 0
        self.no_support_events = 0

    def observe(self, t: float, claw_angle, claw_speed, claw_switch):
        """Update grip estimates from the claw potentiometers, speeds and lower switches.

        A claw counts as gripping once, commanded closed with its switch open, it has stayed above
        ``grip_detect`` and within ``grip_still`` rad of where it stopped for ``settle_time``
        (the speed estimate of a noisy potentiometer is too rough to judge "stopped" alone)."""
        p = self.p
        for k in range(4):
            closed_cmd = self.claw_cmd[k] < 1e-6
            a = float(claw_angle[k])
            looks = (closed_cmd and a > p.grip_detect and abs(claw_speed[k]) < p.grip_speed
                     and claw_switch[k] > -0.5)
            if looks and self.grip_since[k] is not None and abs(a - self._grip_angle[k]) > p.grip_still:
                looks_still = False
            else:
                looks_still = looks
            if looks_still:
                if self.grip_since[k] is None:
                    self.grip_since[k] = t
                    self._grip_angle[k] = a
                self.gripping[k] = t - self.grip_since[k] >= p.settle_time
                if self.gripping[k]:
                    self._held_once[k] = True
            else:
                if (self._held_once[k] and self.state[k] == LegState.STANCE
                        and (claw_switch[k] < -0.5 or a <= p.grip_detect)):
                    # it was gripping and has now closed further than bark allows: it let go.
                    # Noise or a jolt (a speed spike, a small wander) is not evidence of that: a
                    # claw reopened on a false alarm would let go for real.
                    self._lost[k] = True
                self._held_once[k] = False
                self.grip_since[k] = None
                self.gripping[k] = False
                if looks:
                    self.grip_since[k] = t
                    self._grip_angle[k] = a

    def step(self, t: float, dt: float, in_swing_window, swing_time: float, claw_switch, gated: bool = True):
        """Advance the leg states by one control period ``dt``.

        ``in_swing_window[k]``: leg k's CPG phase is in its swing part; entering it makes a lift-off
        due (latched until done). A swing, once started, runs for ``swing_time`` seconds on its own
        clock (``self.swing_u`` goes 0 -> 1), so a held CPG never freezes a foot in the air; then
        the leg touches down. ``gated``: bark with sensors; otherwise lift-off and touchdown follow
        the phase with no waiting. Returns True when the CPG may advance (stance feet move)."""
        p = self.p
        hold = False
        entering = np.asarray(in_swing_window, bool) & ~self._in_window
        self._in_window = np.asarray(in_swing_window, bool).copy()
        self.due |= entering
        for k in range(4):
            s = self.state[k]
            if s == LegState.FAILED:
                hold = True
            elif s == LegState.STANCE:
                if gated and self._lost[k]:
                    # a gripping claw let go (slipped): reopen and grip again, the gait waits
                    self._lost[k] = False
                    self.slips += 1
                    self._enter(k, LegState.RETRY, t)
                    hold = True
                elif self.due[k]:
                    others = sum(self.gripping[j] for j in range(4) if j != k)
                    if not gated or others >= p.min_grips:
                        self.due[k] = False
                        self.swing_u[k] = 0.0
                        self._enter(k, LegState.SWING, t)
                    else:
                        hold = True  # never open a claw with too few others gripping: the gait waits
                        self.waits += 1
            elif s == LegState.SWING:
                self.swing_u[k] = min(1.0, self.swing_u[k] + dt / max(swing_time, 1e-3))
                if self.swing_u[k] >= 1.0:
                    if gated:
                        self._enter(k, LegState.TOUCHDOWN, t)
                        hold = True
                    else:
                        self._enter(k, LegState.STANCE, t)
            elif s == LegState.TOUCHDOWN:
                if self.gripping[k]:
                    self.tries[k] = 0
                    self.search_x[k] = self.search_depth[k] = 0.0
                    self._enter(k, LegState.STANCE, t)
                else:
                    hold = True
                    if claw_switch[k] < -0.5 or t - self.since[k] > p.close_timeout:
                        self.no_support_events += 1
                        self.tries[k] += 1
                        if self.tries[k] > p.max_tries:
                            self._fail(k, t)
                        else:
                            self._search(k)
                            self._enter(k, LegState.RETRY, t)
            elif s == LegState.RETRY:
                hold = True
                if t - self.since[k] > p.reopen_time:
                    self._enter(k, LegState.TOUCHDOWN, t)
        for k in range(4):
            self.claw_cmd[k] = p.claw_open if self.state[k] in (LegState.SWING, LegState.RETRY) else 0.0
        return not hold

    @property
    def swinging(self) -> np.ndarray:
        """Legs whose foot is off its stance path: in swing, closing at touchdown, or retrying."""
        return np.array([s in (LegState.SWING, LegState.TOUCHDOWN, LegState.RETRY) for s in self.state])

    def _search(self, k: int):
        n = self.tries[k]
        if n % 2 == 1:
            self.search_x[k] += self.p.search_step
        else:
            self.search_depth[k] += self.p.search_step

    def _fail(self, k: int, t: float):
        self.failed_leg = k
        self.report = f'support point not found on LEG{k + 1} after {self.p.max_tries} tries: stopped, claws closed'
        for j in range(4):
            self._enter(j, LegState.FAILED, t)

    def _enter(self, k: int, state: LegState, t: float):
        self.state[k] = state
        self.since[k] = t

    def reset(self):
        self.__init__(self.p)


def leg_phases(tau: float, t_up, period: float, duty: float) -> np.ndarray:
    """theta per leg (0 = touchdown) from CPG time tau and each leg's last upward H crossing."""
    psi = np.mod((tau - np.asarray(t_up, float)) / period, 1.0)
    return np.mod(psi - (1.0 - duty) / 2.0, 1.0)


