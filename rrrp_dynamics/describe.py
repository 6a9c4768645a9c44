"""
The machine as a robot description: a URDF of the open tree and an MJCF for MuJoCo.

Both are built from a ``Model`` (spec §2–4) alone and pose with the same 36 numbers as the
core: a joint's value is the spec's D–H q_i (q4 in m, what the node's ``joint_states``
publishes as ``leg<j>_joint<i>``), link L_ij carries frame F_ij, the tip link of a leg
carries F_6j = P_j, the root link is B (``base``) and the platform link is P (``platform``).
A modified D–H step T_i = RotX(α_i)·TransX(a_i)·RotZ(θ_i)·TransZ(d_i) is a joint whose
origin is (a_i, 0, 0) with roll α_i in its parent's frame and whose axis is its own z.

- ``urdf(model)``: the tree; the platform is fixed to leg 1's tip at P_1 (URDF has no
  closed chains: the other legs' tips end free, and a robot_state_publisher fed all 36
  joints of ``joint_states`` draws them on the platform's P_j).
- ``mjcf(model)``: the same bodies; the platform a free body; each leg's tip welded to the
  platform at P_j (``<equality><weld>``), a force actuator on each joint 4, sensors of the
  six actuator positions and velocities and of the platform's pose and twist.  Each tip
  carries a share of the platform's inertia (``tip_share`` of its mass, centre of mass and
  inertia, expressed in the tip's frame) and the platform body the rest, so that the
  welded bodies together are exactly the model's platform (doc/twin.md: why).

Every body carries the model's full inertia matrix (URDF ``ixy``, ``ixz``, ``iyz``; MJCF
``fullinertia``, or ``diaginertia`` where the matrix is diagonal).  The legs' friction at
joint 4 (``actuator.leg_*``, model.leg_friction) is in the MJCF on each leg's joint 4: the
viscous F_v as ``damping`` (N·s/m), exact; the Coulomb F_c as ``frictionloss`` (N), which is
MuJoCo's dry friction (a constraint that holds the joint up to F_c, a sign law with
stiction), not the model's smooth F_c·tanh(q̇4/v_c): the two agree for |q̇4| ≫ v_c and
differ near rest (``joint4_friction``).  A URDF has no place for friction.

Tool (no ROS): imports ``model``, ``rotation`` and ``contract`` (the frame ids and the joint
names of ``joint_states``); numpy only, no MuJoCo needed to write them.
"""
from __future__ import annotations

import math
import xml.etree.ElementTree as ElementTree

import numpy as np

from .contract import BASE_FRAME, JOINT_STATE_NAMES, PLATFORM_FRAME
from .model import Model, N_LEGS
from .rotation import matrix_to_quaternion

FORMATS = ('urdf', 'mjcf')
#: The root and platform links: the node's default base_frame and platform_frame.
BASE_LINK = BASE_FRAME
PLATFORM_LINK = PLATFORM_FRAME
LEG_LINKS = ('L1', 'L2', 'L3', 'L4', 'L5')
ACTUATED_JOINT = 4
#: α_i of the D–H table (spec §3); a_i is ``dh_offset`` (a_2 = U_b, a_6 = −U_p, else 0).
DH_ALPHA = np.deg2rad([0.0, 90.0, 90.0, 0.0, 90.0, 90.0])
#: URDF needs a velocity limit on joint 4; the model has none (it bounds nothing here).
URDF_STROKE_VELOCITY = 1.0
#: Share of the platform's inertia that each leg's tip carries in the MJCF (doc/twin.md).
TIP_SHARE = 1.0 / 12.0
#: Constraint softness of the welds: (time constant s, damping ratio) and the impedance
#: (dmin, dmax, width, midpoint, power); 0.9999 is MuJoCo's largest impedance.
WELD_SOLREF = (0.001, 1.0)
WELD_SOLIMP = (0.9999, 0.9999, 0.001, 0.5, 2.0)
TIMESTEP = 0.0005
INTEGRATOR = 'implicitfast'     # doc/twin.md: RK4 costs three times as much


def joint_name(leg: int, joint: int) -> str:
    """Name of joint ``joint`` (1..6) of leg ``leg`` (1..6): the node's ``leg<j>_joint<i>``."""
    return JOINT_STATE_NAMES[6 * (leg - 1) + joint - 1]


def link_name(leg: int, joint: int) -> str:
    """Name of the link that joint ``joint`` (1..6) of leg ``leg`` moves (L_ij, or the tip)."""
    return f'leg{leg}_{LEG_LINKS[joint - 1]}' if joint <= 5 else f'leg{leg}_tip'


def dh_offset(model: Model, joint: int) -> float:
    """a_i of the D–H table (spec §3) for joint 1..6."""
    return {2: model.base_offset, 6: -model.platform_offset}.get(joint, 0.0)


def rotation_x(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def matrix_to_rpy(rotation) -> np.ndarray:
    """(roll, pitch, yaw) with R = Rz(yaw)·Ry(pitch)·Rx(roll) (URDF's rpy)."""
    m = np.asarray(rotation, float)
    pitch = math.atan2(-m[2, 0], math.hypot(m[0, 0], m[1, 0]))
    if math.hypot(m[0, 0], m[1, 0]) < 1e-12:             # gimbal lock: put it all in roll
        return np.array([math.atan2(-m[1, 2], m[1, 1]), pitch, 0.0])
    return np.array([math.atan2(m[2, 1], m[2, 2]), pitch, math.atan2(m[1, 0], m[0, 0])])


def platform_in_tip(model: Model, leg: int) -> tuple[np.ndarray, np.ndarray]:
    """Pose (position, rotation) of P in the frame P_j of leg ``leg`` (1..6): P_j⁻¹."""
    rotation = model.platform_frames[leg - 1]
    return -rotation.T @ model.platform_points[leg - 1], rotation.T.copy()


def tip_inertia(model: Model, leg: int, share: float):
    """Return the share of the platform's inertia a tip carries, in its frame P_j: m, c, I."""
    platform = model.link('MP')
    rotation = model.platform_frames[leg - 1]
    com = rotation.T @ (platform.com - model.platform_points[leg - 1])
    return share * platform.mass, com, share * (rotation.T @ platform.inertia @ rotation)


def _number(value) -> str:
    return repr(float(value))


def _text(values) -> str:
    return ' '.join(_number(v) for v in np.ravel(values))


def _string(root) -> str:
    ElementTree.indent(root)
    return ElementTree.tostring(root, encoding='unicode') + '\n'


# ----- visual geometry: simple shapes that read as the machine (not used by the physics) --
#: (kind, size, position, rpy) per leg link in its own frame; leg axis: −y of F_2, z of F_3.
_VISUALS = {
    'L1': ('box', (0.02, 0.012, 0.012), (0.005, 0.0, 0.0), (0.0, 0.0, 0.0)),
    'L2': ('cylinder', (0.022, 0.134), (0.0, -0.067, 0.0), (math.pi / 2, 0.0, 0.0)),
    'L3': ('cylinder', (0.012, 0.2), (0.0, 0.0, 0.1), (0.0, 0.0, 0.0)),
    'L4': ('cylinder', (0.007, 0.13), (0.0, 0.0, -0.065), (0.0, 0.0, 0.0)),
    'L5': ('box', (0.02, 0.012, 0.012), (-0.005, 0.0, 0.0), (0.0, 0.0, 0.0)),
}


def _plate(radius: float, height: float, depth: float):
    """Return a disc of the given radius from z = −depth to z = height − depth."""
    return ('cylinder', (radius, max(height, 0.004)), (0.0, 0.0, height / 2 - depth),
            (0.0, 0.0, 0.0))


# ----- URDF --------------------------------------------------------------------------------
def urdf(model: Model, name: str = 'rrrp_hexapod') -> str:
    """Return the URDF of the open tree of ``model`` (module docstring)."""
    robot = ElementTree.Element('robot', name=name)
    _urdf_link(robot, BASE_LINK, None,
               _plate(model.base_radius * 1.15, 0.01, 0.01 - model.base_joint_height))
    for leg in range(1, N_LEGS + 1):
        parent = BASE_LINK
        for joint in range(1, 7):
            child = link_name(leg, joint)
            link = model.link(LEG_LINKS[joint - 1]) if joint <= 5 else None
            _urdf_link(robot, child, link, _VISUALS.get(LEG_LINKS[joint - 1])
                       if joint <= 5 else None)
            if joint == 1:
                xyz, rpy = model.base_points[leg - 1], matrix_to_rpy(model.base_frames[leg - 1])
            else:
                xyz, rpy = (dh_offset(model, joint), 0.0, 0.0), (DH_ALPHA[joint - 1], 0.0, 0.0)
            element = ElementTree.SubElement(
                robot, 'joint', name=joint_name(leg, joint),
                type='prismatic' if joint == ACTUATED_JOINT else 'continuous')
            ElementTree.SubElement(element, 'parent', link=parent)
            ElementTree.SubElement(element, 'child', link=child)
            ElementTree.SubElement(element, 'origin', xyz=_text(xyz), rpy=_text(rpy))
            ElementTree.SubElement(element, 'axis', xyz='0 0 1')
            if joint == ACTUATED_JOINT:
                ElementTree.SubElement(
                    element, 'limit', lower=_number(model.stroke[0]),
                    upper=_number(model.stroke[1]), effort=_number(model.max_actuator_force),
                    velocity=_number(URDF_STROKE_VELOCITY))
            parent = child
    _urdf_link(robot, PLATFORM_LINK, model.link('MP'),
               _plate(model.platform_radius * 1.15, 0.012, model.platform_joint_depth))
    xyz, rotation = platform_in_tip(model, 1)
    element = ElementTree.SubElement(robot, 'joint', name='leg1_tip_to_platform', type='fixed')
    ElementTree.SubElement(element, 'parent', link=link_name(1, 6))
    ElementTree.SubElement(element, 'child', link=PLATFORM_LINK)
    ElementTree.SubElement(element, 'origin', xyz=_text(xyz), rpy=_text(matrix_to_rpy(rotation)))
    return _string(robot)


def _urdf_link(robot, name, inertia, visual):
    link = ElementTree.SubElement(robot, 'link', name=name)
    if inertia is not None:
        inertial = ElementTree.SubElement(link, 'inertial')
        ElementTree.SubElement(inertial, 'origin', xyz=_text(inertia.com), rpy='0 0 0')
        ElementTree.SubElement(inertial, 'mass', value=_number(inertia.mass))
        matrix = inertia.inertia               # URDF's ixy… are the matrix's elements
        ElementTree.SubElement(inertial, 'inertia', ixx=_number(matrix[0, 0]),
                               ixy=_number(matrix[0, 1]), ixz=_number(matrix[0, 2]),
                               iyy=_number(matrix[1, 1]), iyz=_number(matrix[1, 2]),
                               izz=_number(matrix[2, 2]))
    if visual is not None:
        kind, size, xyz, rpy = visual
        element = ElementTree.SubElement(link, 'visual')
        ElementTree.SubElement(element, 'origin', xyz=_text(xyz), rpy=_text(rpy))
        geometry = ElementTree.SubElement(element, 'geometry')
        if kind == 'box':
            ElementTree.SubElement(geometry, 'box', size=_text(size))
        else:
            ElementTree.SubElement(geometry, 'cylinder', radius=_number(size[0]),
                                   length=_number(size[1]))
    return link


# ----- MJCF --------------------------------------------------------------------------------
def joint4_friction(model: Model, leg: int, drive: bool = False) -> dict:
    """
    Return the MJCF attributes of leg ``leg``'s (1..6) joint 4: its friction, and the drive.

    The leg friction's F_v as ``damping`` (exact) and F_c as ``frictionloss`` (MuJoCo's dry
    friction, not F_c·tanh(q̇4/v_c): module docstring), each only where it is not 0; with
    ``drive`` added to the drive's terms (``drive_terms``: armature, damping, frictionloss).
    """
    values = _drive_values(model) if drive else {}
    for key, value in (('damping', model.leg_viscous_friction[leg - 1]),
                       ('frictionloss', model.leg_coulomb_friction[leg - 1])):
        if value:
            values[key] = values.get(key, 0.0) + float(value)
    return {key: _number(value) for key, value in values.items()}


def drive_terms(model: Model) -> dict:
    """
    Return the MJCF attributes of joint 4 that hold the model's drive, in leg units.

    With k = 2π·gear_ratio/screw_lead: the rotor inertia reflected as ``armature`` J_m·k²
    (kg) and the viscous friction as ``damping`` b_m·k² (N·s/m), both exact; the Coulomb
    friction as ``frictionloss`` k·τ_c (N), MuJoCo's dry friction, which is not the law's
    smooth τ_c·tanh(ω_m/ω_c); the efficiency η has no counterpart (the twin's screw is
    lossless).  The actuator stays a force on the leg: k·τ_m is what to apply.
    """
    return {key: _number(value) for key, value in _drive_values(model).items()}


def _drive_values(model: Model) -> dict:
    drive = model.drive
    if drive is None:
        raise ValueError(f'the model {model.source} has no actuator.drive section')
    k = drive.ratio
    return {'armature': drive.rotor_inertia * k * k, 'damping': drive.viscous_friction * k * k,
            'frictionloss': drive.coulomb_friction * k}


def mjcf(model: Model, *, tip_share: float = TIP_SHARE, weld_solref=WELD_SOLREF,
         weld_solimp=WELD_SOLIMP, timestep: float = TIMESTEP, integrator: str = INTEGRATOR,
         gravity=None, drive: bool = False,
         name: str = 'rrrp_hexapod') -> str:
    """
    Return the MJCF of ``model`` for MuJoCo (module docstring).

    tip_share: share of the platform's inertia each leg's tip carries (0 ≤ share < 1/6);
    weld_solref, weld_solimp: the welds' softness; gravity: default the model's; drive:
    the model's drive on joint 4 (``drive_terms``; the legs' friction is there always,
    ``joint4_friction``).
    """
    if not 0.0 <= tip_share < 1.0 / N_LEGS:
        raise ValueError(f'tip_share must be in [0, 1/6), got {tip_share!r}')
    root = ElementTree.Element('mujoco', model=name)
    ElementTree.SubElement(root, 'compiler', angle='radian', autolimits='true')
    option = ElementTree.SubElement(
        root, 'option', timestep=_number(timestep), integrator=integrator, tolerance='1e-12',
        iterations='200', jacobian='dense',
        gravity=_text(model.gravity if gravity is None else gravity))
    ElementTree.SubElement(option, 'flag', contact='disable')
    visual = ElementTree.SubElement(root, 'visual')
    ElementTree.SubElement(visual, 'global', offwidth='960', offheight='720')
    default = ElementTree.SubElement(root, 'default')
    ElementTree.SubElement(default, 'geom', contype='0', conaffinity='0', density='0',
                           rgba='0.6 0.65 0.7 1')
    world = ElementTree.SubElement(root, 'worldbody')
    ElementTree.SubElement(world, 'light', pos='0 -0.6 1.2', dir='0 0.5 -1', directional='true')
    ElementTree.SubElement(world, 'camera', name='overview', pos='0.42 -0.42 0.42',
                           xyaxes='0.7071 0.7071 0 -0.293 0.293 0.911')
    base = ElementTree.SubElement(world, 'body', name=BASE_LINK)
    _mjcf_geom(base, _plate(model.base_radius * 1.15, 0.01, 0.01 - model.base_joint_height),
               '0.35 0.35 0.4 1')
    for leg in range(1, N_LEGS + 1):
        parent = base
        for joint in range(1, 7):
            if joint == 1:
                pos, quat = model.base_points[leg - 1], mjcf_quaternion(model.base_frames[leg - 1])
            else:
                pos = (dh_offset(model, joint), 0.0, 0.0)
                quat = mjcf_quaternion(rotation_x(DH_ALPHA[joint - 1]))
            body = ElementTree.SubElement(parent, 'body', name=link_name(leg, joint),
                                          pos=_text(pos), quat=_text(quat))
            if joint <= 5:
                _mjcf_inertial(body, model.link(LEG_LINKS[joint - 1]))
                _mjcf_geom(body, _VISUALS[LEG_LINKS[joint - 1]],
                           '0.85 0.55 0.2 1' if joint == 4 else None)
            else:
                mass, com, inertia = tip_inertia(model, leg, tip_share)
                _mjcf_full_inertial(body, mass, com, inertia)
            if joint == ACTUATED_JOINT:
                ElementTree.SubElement(body, 'joint', name=joint_name(leg, joint), type='slide',
                                       axis='0 0 1', range=_text(model.stroke),
                                       **joint4_friction(model, leg, drive))
            else:
                ElementTree.SubElement(body, 'joint', name=joint_name(leg, joint), type='hinge',
                                       axis='0 0 1')
            parent = body
    platform = ElementTree.SubElement(world, 'body', name=PLATFORM_LINK,
                                      pos=_text(model.home_position))
    ElementTree.SubElement(platform, 'freejoint', name=PLATFORM_LINK)
    link = model.link('MP')
    rest = 1.0 - N_LEGS * tip_share
    _mjcf_full_inertial(platform, rest * link.mass, link.com, rest * link.inertia)
    _mjcf_geom(platform, _plate(model.platform_radius * 1.15, 0.012,
                                model.platform_joint_depth), '0.3 0.5 0.8 1')
    ElementTree.SubElement(platform, 'site', name='platform_origin', size='0.005')
    equality = ElementTree.SubElement(root, 'equality')
    for leg in range(1, N_LEGS + 1):
        # MuJoCo keeps relpose's position as the point of body1 (here P_j's origin) that
        # meets the anchor of body2 (O_Pj in P); its quaternion is P's rotation in P_j.
        _, rotation = platform_in_tip(model, leg)
        ElementTree.SubElement(
            equality, 'weld', name=f'leg{leg}_weld', body1=link_name(leg, 6),
            body2=PLATFORM_LINK, anchor=_text(model.platform_points[leg - 1]),
            relpose=_text(np.concatenate([np.zeros(3), mjcf_quaternion(rotation)])),
            solref=_text(weld_solref), solimp=_text(weld_solimp))
    # qpos in the order of the tree: every leg's q1..q6, then the platform's pose.
    home = np.concatenate([model.q_home.ravel(), model.home_position, [1.0, 0.0, 0.0, 0.0]])
    keyframe = ElementTree.SubElement(root, 'keyframe')
    ElementTree.SubElement(keyframe, 'key', name='home', qpos=_text(home))
    actuator = ElementTree.SubElement(root, 'actuator')
    for leg in range(1, N_LEGS + 1):
        ElementTree.SubElement(actuator, 'motor', name=f'leg{leg}_force',
                               joint=joint_name(leg, ACTUATED_JOINT), gear='1')
    sensor = ElementTree.SubElement(root, 'sensor')
    for leg in range(1, N_LEGS + 1):
        ElementTree.SubElement(sensor, 'jointpos', name=f'leg{leg}_q4',
                               joint=joint_name(leg, ACTUATED_JOINT))
    for leg in range(1, N_LEGS + 1):
        ElementTree.SubElement(sensor, 'jointvel', name=f'leg{leg}_q4_rate',
                               joint=joint_name(leg, ACTUATED_JOINT))
    for kind in ('framepos', 'framequat', 'framelinvel', 'frameangvel'):
        ElementTree.SubElement(sensor, kind, name=f'platform_{kind[5:]}', objtype='xbody',
                               objname=PLATFORM_LINK)
    return _string(root)


def mjcf_quaternion(rotation) -> np.ndarray:
    """Return the quaternion (w, x, y, z) of a rotation matrix, in the order of MuJoCo."""
    x, y, z, w = matrix_to_quaternion(rotation)
    return np.array([w, x, y, z])


def _mjcf_inertial(body, inertia):
    """Write a link's inertial: diaginertia when its matrix is diagonal, else fullinertia."""
    matrix = inertia.inertia
    if np.count_nonzero(matrix - np.diag(np.diagonal(matrix))):
        _mjcf_full_inertial(body, inertia.mass, inertia.com, matrix)
        return
    ElementTree.SubElement(body, 'inertial', pos=_text(inertia.com),
                           mass=_number(inertia.mass), diaginertia=_text(np.diagonal(matrix)))


def _mjcf_full_inertial(body, mass, com, inertia):
    ElementTree.SubElement(body, 'inertial', pos=_text(com), mass=_number(mass),
                           fullinertia=_text([inertia[0, 0], inertia[1, 1], inertia[2, 2],
                                              inertia[0, 1], inertia[0, 2], inertia[1, 2]]))


def _mjcf_geom(body, visual, rgba=None):
    kind, size, pos, rpy = visual
    sizes = np.asarray(size, float) / (2.0 if kind == 'box' else 1.0)
    if kind == 'cylinder':                                  # MuJoCo: radius, half-length
        sizes = np.array([size[0], size[1] / 2])
    attributes = {'type': kind, 'size': _text(sizes), 'pos': _text(pos),
                  'euler': _text(rpy) if kind != 'box' else '0 0 0'}
    if rgba:
        attributes['rgba'] = rgba
    ElementTree.SubElement(body, 'geom', **attributes)


def describe(model: Model, fmt: str, drive: bool = False) -> str:
    """Return the description of ``model`` in the format ``fmt`` (``urdf`` or ``mjcf``)."""
    if fmt not in FORMATS:
        raise ValueError(f'format must be one of {", ".join(FORMATS)}, got {fmt!r}')
    if drive and fmt == 'urdf':
        raise ValueError('--drive: a URDF has no place for a drive (only the MJCF)')
    return urdf(model) if fmt == 'urdf' else mjcf(model, drive=drive)
