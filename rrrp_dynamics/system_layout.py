"""
The one layout of the Newton–Euler system A·x = b and of the kernels' flat vectors.

Unknowns (the columns of A, paper Eq. 23): the joint forces f_kj (in B) of the joint blocks
k = 0…4 (joints 1, 2, 4, 5, 6: JOINT_FRAMES), legs j inner, then their moments (τ_kjx,
τ_kjy) in the same order, then, in the ``exact`` formulation alone, the screw's axial
moments τ_4jz: x = [F_1 F_2 F_4 F_5 F_6 τ_1 τ_2 τ_4 τ_5 τ_6 (τ_4z)], 150 (paper) or 156.

Equations (the rows, paper Eq. 21): the Newton equations of the leg bodies b = 0…3 (L1,
L_s = {L2, L3}, L4, L5; body b lies between joint blocks b and b + 1), legs inner (Eq. 18),
then the platform's (Eq. 20); the Euler equations about O_B of the same bodies and of the
platform; in ``exact`` the axial moment balance of L3 alone (spec §5).

Besides: the pattern's value vector (``sparsity_pattern``: A's entries are gathers from
it), the input vector of one setpoint (INPUT_FIELDS), the motion buffer (MOTION_LAYOUT), the
kernel's output buffer (motion, actuator forces, x) and a batch's result rows (ROW_LAYOUT).

For the kernels: module-level integer constants and small index functions, which Python
calls as they are and the kernels inline.  Nothing else writes an offset.

Core (no ROS): imports ``kernel_cache`` (numba's options), ``model`` (N_LEGS); numba.
"""
from numba import njit
from numba.extending import register_jitable
import numpy as np

from .kernel_cache import INNER_OPTIONS
from .model import N_LEGS

#: An index function: plain Python for Python, inlined where a kernel calls it (numba's IR
#: inlining: no compiled function of its own, and none for each literal argument).
_index = register_jitable(inline='always')


def _offsets(sizes):
    """Return the start of every field of consecutive sizes, and the total at the end."""
    starts = [0]
    for size in sizes:
        starts.append(starts[-1] + int(size))
    return tuple(starts)


# ----- joints and bodies -------------------------------------------------------------------
#: Frame index (0-based) of the joints that carry unknowns, the joint blocks 0…4.
JOINT_FRAMES = (0, 1, 3, 4, 5)
#: Their numbers in the paper: joints 1, 2, 4, 5, 6.
JOINT_NUMBERS = (1, 2, 4, 5, 6)
JOINT_BLOCKS = len(JOINT_FRAMES)
#: The joint block of the screw (joint 4, whose f_4jz·Z_4j is the actuator force) and of
#: the platform joint (joint 6).
ACTUATOR_BLOCK = 2
PLATFORM_BLOCK = 4
#: The leg bodies that have equations: L1, L_s = {L2, L3}, L4, L5.
LEG_BODIES = 4
#: The links of a leg, L1…L5; link AXIAL_LINK (L3) has the axial moment row of ``exact``.
LEG_LINKS = 5
AXIAL_LINK = 2
#: The leg bodies that the axial moment τ_4jz acts between: out of L_s, into L4.
AXIAL_FROM_BODY, AXIAL_INTO_BODY = 1, 2

# ----- unknowns (columns) ------------------------------------------------------------------
#: Columns of one joint block's forces (3 a leg) and moments (2 a leg).
BLOCK_FORCES = 3 * N_LEGS
BLOCK_MOMENTS = 2 * N_LEGS
FORCE_COLUMNS = 0
MOMENT_COLUMNS = FORCE_COLUMNS + JOINT_BLOCKS * BLOCK_FORCES
AXIAL_COLUMNS = MOMENT_COLUMNS + JOINT_BLOCKS * BLOCK_MOMENTS
#: The size of the system: ``paper`` without the axial moments, ``exact`` with them.
PAPER_SIZE = AXIAL_COLUMNS
EXACT_SIZE = AXIAL_COLUMNS + N_LEGS

# ----- equations (rows) --------------------------------------------------------------------
#: Rows of one leg body's Newton (or Euler) equations, 3 a leg.
BODY_ROWS = 3 * N_LEGS
NEWTON_ROWS = 0
PLATFORM_NEWTON_ROWS = NEWTON_ROWS + LEG_BODIES * BODY_ROWS
EULER_ROWS = PLATFORM_NEWTON_ROWS + 3
PLATFORM_EULER_ROWS = EULER_ROWS + LEG_BODIES * BODY_ROWS
AXIAL_ROWS = PLATFORM_EULER_ROWS + 3
#: Every block of rows and of columns: (name, first, size); the axial ones in ``exact`` alone.
ROW_BLOCKS = (('leg newton', NEWTON_ROWS, LEG_BODIES * BODY_ROWS),
              ('platform newton', PLATFORM_NEWTON_ROWS, 3),
              ('leg euler', EULER_ROWS, LEG_BODIES * BODY_ROWS),
              ('platform euler', PLATFORM_EULER_ROWS, 3),
              ('axial', AXIAL_ROWS, N_LEGS))
COLUMN_BLOCKS = (('forces', FORCE_COLUMNS, JOINT_BLOCKS * BLOCK_FORCES),
                 ('moments', MOMENT_COLUMNS, JOINT_BLOCKS * BLOCK_MOMENTS),
                 ('axial', AXIAL_COLUMNS, N_LEGS))


def system_size(exact: bool) -> int:
    """Return the number of unknowns (= equations) of a formulation."""
    return EXACT_SIZE if exact else PAPER_SIZE


@_index
def force_column(block, leg, component):
    """Column of f_kj, component 0…2 (block k 0…4 for joints 1, 2, 4, 5, 6; leg j 0…5)."""
    return FORCE_COLUMNS + BLOCK_FORCES * block + 3 * leg + component


@_index
def moment_column(block, leg, axis):
    """Column of τ_kjx (axis 0) or τ_kjy (axis 1)."""
    return MOMENT_COLUMNS + BLOCK_MOMENTS * block + 2 * leg + axis


@_index
def axial_column(leg):
    """Column of τ_4jz (``exact`` only)."""
    return AXIAL_COLUMNS + leg


@_index
def newton_row(body, leg, component):
    """Row of the Newton equation of leg body b (0…3: L1, L_s, L4, L5), component 0…2."""
    return NEWTON_ROWS + BODY_ROWS * body + 3 * leg + component


@_index
def euler_row(body, leg, component):
    """Row of the Euler equation (about O_B) of leg body b, component 0…2."""
    return EULER_ROWS + BODY_ROWS * body + 3 * leg + component


@_index
def axial_row(leg):
    """Row of L3's axial moment balance (``exact`` only)."""
    return AXIAL_ROWS + leg


@_index
def link_body(link):
    """Return the leg body (0…3) of link L1…L5 (0…4): L2 and L3 form L_s."""
    return link if link < 2 else link - 1


# ----- the pattern's value vector: [1, r_kj (6·5·3), R_kj (6·5·9)] ---------------------------
ONE_VALUE = 0
ORIGIN_VALUES = 1
AXIS_VALUES = ORIGIN_VALUES + N_LEGS * JOINT_BLOCKS * 3
VALUE_SIZE = AXIS_VALUES + N_LEGS * JOINT_BLOCKS * 9


@_index
def origin_value(leg, block, component):
    """Index of component c of the origin r of joint block k of leg j in the values."""
    return ORIGIN_VALUES + (leg * JOINT_BLOCKS + block) * 3 + component


@_index
def axis_value(leg, block, component, axis):
    """Index of component c of axis (0: X, 1: Y, 2: Z) of joint block k of leg j."""
    return AXIS_VALUES + ((leg * JOINT_BLOCKS + block) * 3 + component) * 3 + axis


#: skew(r) entries (row, column, component of r, sign): [r]× f = r × f.
_SKEW = ((0, 1, 2, -1), (0, 2, 1, 1), (1, 0, 2, 1), (1, 2, 0, -1), (2, 0, 1, -1), (2, 1, 0, 1))


def sparsity_pattern(exact: bool):
    """
    Return A's fixed sparsity pattern in CSC order: (src, sign, indices, indptr).

    Entry e of A is sign[e]·values[src[e]] of the value vector above (``assemble`` fills
    it), in row indices[e]; the entries of column c are indptr[c]:indptr[c + 1].
    """
    fc, mc, ac = force_column, moment_column, axial_column
    nr, er, xr = newton_row, euler_row, axial_row
    rv, av = origin_value, axis_value
    rows, cols, src, sign = [], [], [], []

    def add(row, col, source, s):
        rows.append(row), cols.append(col), src.append(source), sign.append(s)

    for j in range(N_LEGS):
        for body in range(LEG_BODIES):                   # between joints body, body + 1
            for c in range(3):                           # Eq. 18, Newton: f_in − f_out
                add(nr(body, j, c), fc(body, j, c), ONE_VALUE, 1.0)
                add(nr(body, j, c), fc(body + 1, j, c), ONE_VALUE, -1.0)
            for k, s in ((body, 1.0), (body + 1, -1.0)):  # Eq. 18, Euler about O_B
                for a, b, comp, sg in _SKEW:             # r̃_B,k·f_k
                    add(er(body, j, a), fc(k, j, b), rv(j, k, comp), s * sg)
                for c in range(3):                       # τ_k = τ_kx X_k + τ_ky Y_k
                    add(er(body, j, c), mc(k, j, 0), av(j, k, c, 0), s)
                    add(er(body, j, c), mc(k, j, 1), av(j, k, c, 1), s)
            if exact and body in (AXIAL_FROM_BODY, AXIAL_INTO_BODY):  # τ_4jz Z_4j
                for c in range(3):
                    add(er(body, j, c), ac(j), av(j, ACTUATOR_BLOCK, c, 2),
                        -1.0 if body == AXIAL_FROM_BODY else 1.0)
        for c in range(3):                               # Eq. 20, Newton: Σ f_6j
            add(PLATFORM_NEWTON_ROWS + c, fc(PLATFORM_BLOCK, j, c), ONE_VALUE, 1.0)
        for a, b, comp, sg in _SKEW:                     # Eq. 20, Euler: Σ r̃_B,6j f_6j + τ_6j
            add(PLATFORM_EULER_ROWS + a, fc(PLATFORM_BLOCK, j, b), rv(j, PLATFORM_BLOCK, comp),
                sg)
        for c in range(3):
            for axis in range(2):
                add(PLATFORM_EULER_ROWS + c, mc(PLATFORM_BLOCK, j, axis),
                    av(j, PLATFORM_BLOCK, c, axis), 1.0)
        if exact:                                        # L3 axial: Z_3·(−τ_4j) = −τ_4jz
            add(xr(j), ac(j), ONE_VALUE, -1.0)
    rows, cols = np.array(rows), np.array(cols)
    order = np.lexsort((rows, cols))                     # CSC order: by column, then row
    if np.any((np.diff(cols[order]) == 0) & (np.diff(rows[order]) == 0)):
        raise AssertionError('duplicate entries in the sparsity pattern')
    indptr = np.searchsorted(cols[order], np.arange(system_size(exact) + 1))
    return (np.array(src, dtype=np.int64)[order], np.array(sign)[order],
            rows[order].astype(np.int64), indptr.astype(np.int64))


# ----- the input vector of one setpoint ----------------------------------------------------
#: position, orientation (a quaternion (x, y, z, w) in its first 4 or a row-major matrix),
#: twist, acceleration, wrench on the platform, gravity.
_INPUT_LAYOUT = (('position', 3), ('orientation', 9), ('twist', 6), ('acceleration', 6),
                 ('wrench', 6), ('gravity', 3))
INPUT_OFFSETS = _offsets(size for _, size in _INPUT_LAYOUT)
INPUT_FIELDS = tuple((name, INPUT_OFFSETS[k], INPUT_OFFSETS[k + 1])
                     for k, (name, _) in enumerate(_INPUT_LAYOUT))
INPUT_SIZE = INPUT_OFFSETS[-1]
(POSITION, ORIENTATION, TWIST, ACCELERATION, WRENCH, GRAVITY) = INPUT_OFFSETS[:-1]
(POSITION_STOP, ORIENTATION_STOP, TWIST_STOP, ACCELERATION_STOP, WRENCH_STOP,
 GRAVITY_STOP) = INPUT_OFFSETS[1:]
QUATERNION_STOP = ORIENTATION + 4
#: The fields as slices, for Python (``quaternion``: the first 4 of the orientation).
INPUT = {**{name: slice(start, stop) for name, start, stop in INPUT_FIELDS},
         'quaternion': slice(ORIENTATION, QUATERNION_STOP)}
#: The vector fields (all but the orientation) checked for non-finite numbers, in order.
FINITE_FIELDS = tuple((start, stop) for name, start, stop in INPUT_FIELDS
                      if name != 'orientation')
FINITE_FIELD_NAMES = tuple(name for name, _, _ in INPUT_FIELDS if name != 'orientation')

# ----- the motion of one setpoint: the kernels' flat motion buffer --------------------------
#: LegMotion's fields (conditions: the 6 legs', the platform's, the IK iterations).
MOTION_LAYOUT = (('q', (6, 6)), ('qd', (6, 6)), ('qdd', (6, 6)), ('rotation', (6, 6, 3, 3)),
                 ('origin', (6, 6, 3)), ('twist', (6, 6, 6)), ('twist_rate', (6, 6, 6)),
                 ('com', (6, 5, 3)), ('com_acceleration', (6, 5, 3)), ('conditions', (8,)))
MOTION_OFFSETS = _offsets(np.prod(shape) for _, shape in MOTION_LAYOUT)
MOTION_SIZE = MOTION_OFFSETS[-1]
MOTION_Q, MOTION_Q_STOP = MOTION_OFFSETS[0], MOTION_OFFSETS[1]
#: The entries of ``conditions`` after the legs' condition numbers.
PLATFORM_CONDITION = N_LEGS
IK_ITERATIONS = N_LEGS + 1
_AT = MOTION_OFFSETS


@njit(**INNER_OPTIONS)
def motion_views(out):
    """Return the arrays of MOTION_LAYOUT as views of the flat buffer out."""
    return (out[_AT[0]:_AT[1]].reshape((6, 6)), out[_AT[1]:_AT[2]].reshape((6, 6)),
            out[_AT[2]:_AT[3]].reshape((6, 6)), out[_AT[3]:_AT[4]].reshape((6, 6, 3, 3)),
            out[_AT[4]:_AT[5]].reshape((6, 6, 3)), out[_AT[5]:_AT[6]].reshape((6, 6, 6)),
            out[_AT[6]:_AT[7]].reshape((6, 6, 6)), out[_AT[7]:_AT[8]].reshape((6, 5, 3)),
            out[_AT[8]:_AT[9]].reshape((6, 5, 3)), out[_AT[9]:_AT[10]])


# ----- a setpoint's output buffer: motion, actuator forces, x -------------------------------
OUT_FORCES = MOTION_SIZE
OUT_X = OUT_FORCES + N_LEGS


def out_size(exact: bool) -> int:
    """Return the size of a setpoint's output buffer."""
    return OUT_X + system_size(exact)


# ----- a batch's result rows ---------------------------------------------------------------
#: One row of a batch's results (``solve_rows``' rows): the actuator forces, q, q̇, q̈ of
#: every joint, the solver's iterations and the residual.
ROW_LAYOUT = (('forces', (N_LEGS,)), ('q', (N_LEGS, 6)), ('qd', (N_LEGS, 6)),
              ('qdd', (N_LEGS, 6)), ('iterations', ()), ('residual', ()))
ROW_OFFSETS = _offsets(np.prod(shape, dtype=int) for _, shape in ROW_LAYOUT)
ROW_SIZE = ROW_OFFSETS[-1]
(ROW_FORCES, ROW_Q, ROW_QD, ROW_QDD, ROW_ITERATIONS, ROW_RESIDUAL) = ROW_OFFSETS[:-1]
#: stats of ``solve_rows``: the last row's iterations and residual, the rows done.
STAT_ITERATIONS, STAT_RESIDUAL, STAT_ROWS = 0, 1, 2
STATS_SIZE = 3
