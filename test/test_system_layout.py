"""
The one layout of the Newton–Euler system and of the input vector (system_layout).

No literal system offset anywhere in the package but in system_layout (a scan of the code,
without comments and strings, that is shown to catch the offsets the kernels once wrote);
the layout is consistent (blocks contiguous, every index once, 156 = exact and 150 = paper
unknowns and equations); the matrix the kernel fills on the pattern built from the layout
is the matrix of the Newton–Euler equations written here with vectors (Eqs. 18, 20, 21).
"""
import io
from pathlib import Path
import re
import tokenize

import numpy as np
import pytest
from rrrp_dynamics import system_layout as layout
from rrrp_dynamics.dynamics import InverseDynamics
from rrrp_dynamics.trajectory import paper_state

PACKAGE = Path(layout.__file__).resolve().parent
N_LEGS = 6
#: Literal offsets of the system or of the flat vectors, written as the kernels once did.
LITERAL_OFFSETS = (
    re.compile(r'\b\d+\s*\+\s*\d+\s*\*\s*[A-Za-z_]'),          # 75 + 18 * body, 36 + 3 * j
    re.compile(r'\b\d+\s*\*\s*[a-z_]\w*\s*\+\s*\d+\s*\*'),      # 18 * body + 3 * j
    re.compile(r'\b\d+\s*\+\s*\d+\s*\+'),                       # 90 + 48 + 2 * j
    re.compile(r'(?<![\w.])(72|75|90|91|138|147|150|156)(?![\w.])'),  # rows, columns, sizes
    re.compile(r'\b(MOTION_SIZE|INPUT_SIZE|ROW_SIZE)\s*\+\s*\d'),  # MOTION_SIZE + 6
)
#: Slices of the input vector by number: inputs[12:18], inputs[:, 3:7], …
INPUT_SLICE = re.compile(r'\[\s*(?::\s*,\s*)?(\d+)\s*:\s*(\d+)\s*\]')
INPUT_BOUNDS = {(0, 3), (3, 7), (3, 12), (12, 18), (18, 24), (24, 30), (30, 33), (0, 7),
                (12, 30)}
#: Lines of the code before the layout module, each of which must be found.
OLD_LINES = ('b[75 + 18 * body + 3 * j + c] += moment[c]',
             'add(18 * body + 3 * j + c, force_column(body, j, c), one, 1.0)',
             'x[90 + 48 + 2 * j], x[91 + 48 + 2 * j] = t0, t1',
             'forces[j] = (x[36 + 3 * j] * rot[j, ACTUATED_JOINT, 0, 2])',
             'target[3 + c] = rhs[147 + c] - target[3 + c]',
             "self.size = 156 if formulation == 'exact' else 150",
             'return self.x[:90].reshape(5, N_LEGS, 3).transpose(1, 0, 2)',
             'inputs[12:18] = _vector(twist, 6, twist)',
             'inputs[:, 3:7] = orientations',
             'forces, x = out[MOTION_SIZE:MOTION_SIZE + 6], out[MOTION_SIZE + 6:]')


def code_of(text: str) -> str:
    """Return the code of a Python source without its comments and strings."""
    kept = []
    for token in tokenize.generate_tokens(io.StringIO(text).readline):
        if token.type == tokenize.COMMENT:
            kept.append((token.type, ''))
        elif token.type == tokenize.STRING or tokenize.tok_name[token.type].startswith('FSTRING'):
            kept.append((tokenize.STRING, '""'))
        else:
            kept.append((token.type, token.string))
    return tokenize.untokenize(kept)


def literal_offsets(text: str) -> list[str]:
    """Return the lines of a source whose code writes a system or input-vector offset."""
    found = []
    for line in code_of(text).splitlines():
        if (any(pattern.search(line) for pattern in LITERAL_OFFSETS)
                or any((int(a), int(b)) in INPUT_BOUNDS for a, b in INPUT_SLICE.findall(line))):
            found.append(line.strip())
    return found


def test_the_scan_finds_the_offsets_the_kernels_wrote():
    for line in OLD_LINES:
        assert literal_offsets(line + '\n'), line
    assert not literal_offsets('# 75 + 18 * body in a comment\nname = "x[90:150]"\n')
    assert not literal_offsets('alpha = np.deg2rad([0.0, 90.0, 90.0])\nq = value[3:]\n')


@pytest.mark.parametrize('path', sorted(p.name for p in PACKAGE.glob('*.py')
                                        if p.name != 'system_layout.py'))
def test_no_literal_system_offsets_outside_the_layout(path):
    found = literal_offsets((PACKAGE / path).read_text(encoding='utf-8'))
    assert not found, f'{path} writes offsets of its own (use system_layout): {found}'


def _contiguous(blocks, total):
    """Assert blocks (name, first, size) follow each other from 0 and end at total."""
    at = 0
    for name, first, size in blocks:
        assert first == at, name
        at += size
    assert at == total


def test_rows_and_columns_are_contiguous_and_sum_to_the_system_sizes():
    assert (layout.PAPER_SIZE, layout.EXACT_SIZE) == (150, 156)
    assert (layout.system_size(False), layout.system_size(True)) == (150, 156)
    _contiguous(layout.ROW_BLOCKS, 156)
    _contiguous(layout.COLUMN_BLOCKS, 156)
    _contiguous(layout.ROW_BLOCKS[:-1], 150)         # paper: without the axial ones
    _contiguous(layout.COLUMN_BLOCKS[:-1], 150)


def test_every_unknown_and_every_equation_has_one_index():
    fc, mc, ac = layout.force_column, layout.moment_column, layout.axial_column
    nr, er, xr = layout.newton_row, layout.euler_row, layout.axial_row
    columns = ([fc(k, j, c) for k in range(5) for j in range(N_LEGS) for c in range(3)]
               + [mc(k, j, a) for k in range(5) for j in range(N_LEGS) for a in range(2)]
               + [ac(j) for j in range(N_LEGS)])
    assert sorted(columns) == list(range(156))
    rows = ([nr(b, j, c) for b in range(4) for j in range(N_LEGS) for c in range(3)]
            + [layout.PLATFORM_NEWTON_ROWS + c for c in range(3)]
            + [er(b, j, c) for b in range(4) for j in range(N_LEGS) for c in range(3)]
            + [layout.PLATFORM_EULER_ROWS + c for c in range(3)]
            + [xr(j) for j in range(N_LEGS)])
    assert sorted(rows) == list(range(156))
    # paper Eq. 23: x = [F_1 F_2 F_4 F_5 F_6 τ_1 …]: f_4 of leg 1 after 2 blocks of 18
    assert fc(layout.ACTUATOR_BLOCK, 0, 0) == 36 and mc(4, 5, 1) == 149
    values = ([layout.ONE_VALUE]
              + [layout.origin_value(j, k, c)
                 for j in range(N_LEGS) for k in range(5) for c in range(3)]
              + [layout.axis_value(j, k, c, a) for j in range(N_LEGS)
                 for k in range(5) for c in range(3) for a in range(3)])
    assert sorted(values) == list(range(layout.VALUE_SIZE)) and layout.VALUE_SIZE == 361
    assert [layout.link_body(link) for link in range(5)] == [0, 1, 1, 2, 3]


def test_the_flat_vectors_are_contiguous():
    _contiguous([(name, start, stop - start) for name, start, stop in layout.INPUT_FIELDS],
                33)
    assert [name for name, _, _ in layout.INPUT_FIELDS] == [
        'position', 'orientation', 'twist', 'acceleration', 'wrench', 'gravity']
    assert layout.INPUT['quaternion'] == slice(3, 7) and layout.INPUT['twist'] == slice(12, 18)
    for offsets, fields in ((layout.MOTION_OFFSETS, layout.MOTION_LAYOUT),
                            (layout.ROW_OFFSETS, layout.ROW_LAYOUT)):
        sizes = [int(np.prod(shape)) for _, shape in fields]
        assert list(np.diff(offsets)) == sizes and offsets[0] == 0
    assert layout.MOTION_SIZE == 36 * 3 + 324 + 108 + 216 * 2 + 90 * 2 + 8
    assert layout.ROW_SIZE == 6 + 3 * 36 + 2
    assert layout.out_size(True) == layout.MOTION_SIZE + 6 + 156


def _skew(r):
    return np.array([[0.0, -r[2], r[1]], [r[2], 0.0, -r[0]], [-r[1], r[0], 0.0]])


def equations_matrix(rotation, origin, exact):
    """
    Return A of Eq. 21 written with vectors: the Newton–Euler equations of every body.

    Body b of a leg (between its joint blocks b and b + 1): f_b − f_(b+1) (Newton) and
    r_b × f_b + τ_b − r_(b+1) × f_(b+1) − τ_(b+1) (Euler about O_B), τ_k = X_k τ_kx +
    Y_k τ_ky (+ Z_4 τ_4z, exact); the platform: Σ f_6, Σ r_6 × f_6 + τ_6; L3 alone along
    Z_3: −τ_4z.
    """
    size = 156 if exact else 150
    a = np.zeros((size, size))
    frames = (0, 1, 3, 4, 5)

    def force(k, j):
        return slice(18 * k + 3 * j, 18 * k + 3 * j + 3)

    def moment(k, j):
        return [90 + 12 * k + 2 * j, 90 + 12 * k + 2 * j + 1]

    for j in range(N_LEGS):
        for b in range(4):
            newton, euler = slice(18 * b + 3 * j, 18 * b + 3 * j + 3), \
                slice(75 + 18 * b + 3 * j, 75 + 18 * b + 3 * j + 3)
            for k, sign in ((b, 1.0), (b + 1, -1.0)):
                axes, r = rotation[j, frames[k]], origin[j, frames[k]]
                a[newton, force(k, j)] += sign * np.eye(3)
                a[euler, force(k, j)] += sign * _skew(r)
                a[euler, moment(k, j)] += sign * axes[:, :2]
                if exact and k == 2:
                    a[euler, 150 + j] += sign * axes[:, 2]
        axes, r = rotation[j, 5], origin[j, 5]
        a[72:75, force(4, j)] += np.eye(3)
        a[147:150, force(4, j)] += _skew(r)
        a[147:150, moment(4, j)] += axes[:, :2]
        if exact:
            a[150 + j, 150 + j] = -1.0
    return a


@pytest.mark.parametrize('formulation', ('exact', 'paper'))
def test_the_kernel_fills_the_pattern_with_the_newton_euler_equations(formulation):
    dyn = InverseDynamics(formulation=formulation)
    state = paper_state(0.7)
    result = dyn.solve(state.position, state.rotation, state.twist, state.accel)
    matrix, rhs = dyn.linear_system()
    expected = equations_matrix(result.motion.rotation, result.motion.origin,
                                formulation == 'exact')
    np.testing.assert_array_equal(matrix.toarray(), expected)
    src, sign, indices, indptr = layout.sparsity_pattern(formulation == 'exact')
    assert np.array_equal(matrix.indices, indices) and np.array_equal(matrix.indptr, indptr)
    assert matrix.nnz == np.count_nonzero(expected)     # no structural zero at this pose
    assert np.linalg.norm(matrix @ result.x - rhs) <= 1e-9 * np.linalg.norm(rhs)
