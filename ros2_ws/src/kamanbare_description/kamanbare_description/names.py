"""The one naming of legs, joints, claws, links, frames and gaits used by every package, the URDF and
every JointState.

Legs (paper Fig. 8): LEG1 front left, LEG2 front right, LEG3 rear left, LEG4 rear right.
Joint Jkn of the paper (leg k, joint n) is the ROS/URDF joint ``jkn``; the claw of leg k is
``clawk``:

=====  ===========  =========================================================  ==============
paper  ROS joint    what it does                                               positive means
=====  ===========  =========================================================  ==============
Jk1    ``jk1``      hip protraction/retraction, about the body normal (z)      foot forward (+x)
Jk2    ``jk2``      hip elevation (coxa2)                                      foot lifted off the surface
Jk3    ``jk3``      knee (canela)                                              knee flexed, foot towards the body
claw   ``clawk``    claw opening                                               open (0 = closed)
=====  ===========  =========================================================  ==============

The URDF orients each joint axis so that these signs hold for all four legs (mirrored left/right),
so a controller can use the same law for every leg.

Links (the URDF's, one chain per leg k): ``base_link`` -jk1-> ``coxa1_k`` -jk2-> ``coxa2_k``
-jk3-> ``canela_k`` -clawk-> ``claw_k`` (its origin is the foot centre); ``imu_link`` is fixed on
``base_link``. Frames of the TF tree (REP 105): ``odom`` -> ``base_link`` from the robot's own
estimate; in the sim only, ``odom`` -> ``ground_truth/base_link`` (the sim's true pose, never used
by a controller).
"""

LEGS = ('LEG1', 'LEG2', 'LEG3', 'LEG4')
LEG_LABELS = {'LEG1': 'FL', 'LEG2': 'FR', 'LEG3': 'RL', 'LEG4': 'RR'}


def joint_name(leg: int, joint: int) -> str:
    """ROS name of the paper's joint J<leg><joint> (leg 1..4, joint 1..3)."""
    if leg not in (1, 2, 3, 4) or joint not in (1, 2, 3):
        raise ValueError(f'no joint J{leg}{joint}: legs are 1..4, joints 1..3')
    return f'j{leg}{joint}'


def claw_name(leg: int) -> str:
    if leg not in (1, 2, 3, 4):
        raise ValueError(f'no claw on leg {leg}: legs are 1..4')
    return f'claw{leg}'


# The 16 motor channels in board order: leg 1 (j11, j12, j13, claw1), leg 2, leg 3, leg 4.
CHANNELS = tuple(name for leg in (1, 2, 3, 4)
                 for name in (joint_name(leg, 1), joint_name(leg, 2), joint_name(leg, 3), claw_name(leg)))
JOINTS = tuple(n for n in CHANNELS if not n.startswith('claw'))
CLAWS = tuple(claw_name(leg) for leg in (1, 2, 3, 4))
HIPS = tuple(joint_name(leg, 1) for leg in (1, 2, 3, 4))

# Links of the URDF: the body, the IMU board and each leg's chain from the hip outwards.
BASE_LINK = 'base_link'
IMU_LINK = 'imu_link'
LEG_LINK_PREFIXES = ('coxa1_', 'coxa2_', 'canela_', 'claw_')


def leg_links(leg: int) -> tuple:
    """The links of leg ``leg`` (1..4) from the hip outwards: coxa1_k, coxa2_k, canela_k, claw_k."""
    if leg not in (1, 2, 3, 4):
        raise ValueError(f'no leg {leg}: legs are 1..4')
    return tuple(f'{p}{leg}' for p in LEG_LINK_PREFIXES)


LINKS = (BASE_LINK, IMU_LINK) + tuple(name for leg in (1, 2, 3, 4) for name in leg_links(leg))
FOOT_LINKS = tuple(leg_links(leg)[3] for leg in (1, 2, 3, 4))   # origin = the foot centre

# TF frames besides the links (REP 105)
ODOM_FRAME = 'odom'
GROUND_TRUTH_FRAME = 'ground_truth/base_link'   # the sim's true body pose, in the sim only

# Gaits of the CPG (general_control's ``gait`` parameter; kamanbare_general_control.network.GAITS
# holds their phase lags): the names every package accepts.
GAIT_NAMES = ('walk', 'trot', 'pace', 'bound')
