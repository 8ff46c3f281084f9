"""General Control's node parameters -> the controller's settings (ROS-free, one place).

The node (``general_control_node``) and the in-process loop (``kamanbare_evaluation.offline``) both
build the controller's settings with these functions from a ``value(name)`` callable that returns
the parameter's value, so a parameter means the same in a graph run and an offline run.
"""

from __future__ import annotations

from .climbing import ClawParams, FootPathParams
from .controller import ControllerParams

# node parameter -> FootPathParams field (float)
FOOT_KEYS = {'stride': 'stride', 'max_stride': 'max_stride', 'foot_lift': 'lift', 'foot_duty_factor': 'duty_factor',
             'surface_radius': 'surface_radius', 'min_period': 'min_period', 'max_period': 'max_period',
             'press': 'press', 'hug': 'hug', 'strain_relief': 'strain_relief', 'standoff_rate': 'standoff_rate',
             'attitude_rate': 'attitude_rate', 'joint_margin': 'joint_margin', 'max_foot_tilt': 'max_foot_tilt'}
# node parameter -> ClawParams field (float unless in CLAW_INT)
CLAW_KEYS = {'min_grips': 'min_grips', 'max_tries': 'max_tries', 'search_step': 'search_step',
             'search_depth': 'search_depth', 'claw_open': 'claw_open', 'settle_time': 'settle_time',
             'slip_angle': 'slip_angle', 'stall_time': 'stall_time', 'reach_speed': 'reach_speed',
             'reach_depth': 'reach_depth', 'probe_speed': 'probe_speed'}
CLAW_INT = ('min_grips', 'max_tries')
# node parameter -> ControllerParams field (float)
CONTROLLER_FLOATS = ('integration_step', 'max_catchup', 'cmd_vel_timeout', 'stand_transition', 'stretch_gain',
                     'touch_press', 'probe_height', 'probe_depth', 'arrive_tolerance', 'claw_close_rate',
                     'fit_filter')
CONTROLLER_BOOLS = ('feedback', 'speed_compensation', 'upper_hold', 'start_on_ground')
CONTROLLER_STRS = ('leg_mapping', 'surface', 'surface_from')


def controller_params(value) -> ControllerParams:
    p = ControllerParams(**{k: float(value(k)) for k in CONTROLLER_FLOATS},
                         **{k: bool(value(k)) for k in CONTROLLER_BOOLS},
                         **{k: str(value(k)) for k in CONTROLLER_STRS})
    p.validate()
    return p


def foot_params(value) -> FootPathParams:
    p = FootPathParams(**{field: float(value(name)) for name, field in FOOT_KEYS.items()})
    p.validate()
    return p


def claw_params(value) -> ClawParams:
    p = ClawParams(**{field: (int(value(name)) if name in CLAW_INT else float(value(name)))
                      for name, field in CLAW_KEYS.items()})
    p.validate()
    return p
