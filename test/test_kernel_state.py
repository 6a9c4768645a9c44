"""
The kernels' state by name (kernel_state): the model and the stream as named tuples.

Every state tuple is built with its fields named and read by name in the kernels, so two
arrays of one type cannot be swapped by their order: fields given in another order give
the same forces, the kernel takes each state's own fields and refuses another's, a field
of another type is named.  No kernel signature is a hand-written string.
"""
import ast
from pathlib import Path
import re

import numba
import numpy as np
import pytest
from rrrp_dynamics import kernel_state, newton_euler
from rrrp_dynamics.dynamics import InverseDynamics
from rrrp_dynamics.kernel_state import LegGeometry, ModelArrays, StreamState
from rrrp_dynamics.system_layout import INPUT_SIZE, ROW_SIZE, STATS_SIZE
from rrrp_dynamics.trajectory import paper_state

PACKAGE = Path(kernel_state.__file__).resolve().parent
STATES = {'LegGeometry', 'ModelArrays', 'StreamState'}
#: A numba type in a string: 'float64[:, ::1]', 'int64(…)', 'boolean' …
SIGNATURE_STRING = re.compile(r'(float64|int64|float32|int32|boolean)\s*[\[(]|\bboolean\b')


def _trees():
    return {path.name: ast.parse(path.read_text(encoding='utf-8'))
            for path in sorted(PACKAGE.glob('*.py'))}


def test_no_hand_written_signature_strings():
    """No string of a kernel module but its docstrings names numba types; no entry's."""
    from rrrp_dynamics.kernel_cache import ENTRIES, KERNEL_MODULES
    for name, tree in _trees().items():
        if name[:-3] not in KERNEL_MODULES:
            continue
        docstrings = {id(node.body[0].value) for node in ast.walk(tree)
                      if isinstance(node, (ast.Module, ast.FunctionDef, ast.ClassDef))
                      and node.body and isinstance(node.body[0], ast.Expr)}
        for node in ast.walk(tree):
            if (isinstance(node, ast.Constant) and isinstance(node.value, str)
                    and id(node) not in docstrings):
                assert not SIGNATURE_STRING.search(node.value), (name, node.value)
    assert SIGNATURE_STRING.search("'int64(float64[:, ::1], int64)'")
    import rrrp_dynamics.cli  # noqa: F401  (every module, so every entry kernel is defined)
    decorated = sum(len(re.findall(r'^@(?:kernel_cache\.)?entry\(', (PACKAGE / f'{name}.py')
                                   .read_text(encoding='utf-8'), re.M))
                    for name in KERNEL_MODULES)
    assert len(ENTRIES) == decorated >= 6
    for kernel in ENTRIES:
        assert isinstance(kernel.signature, numba.core.typing.templates.Signature), kernel


def test_state_tuples_are_built_with_named_fields_and_read_by_name():
    for name, tree in _trees().items():
        for node in ast.walk(tree):
            if (isinstance(node, ast.Call) and isinstance(node.func, ast.Name)
                    and node.func.id in STATES):
                rebuilt = (name == 'kernel_state.py' and bool(node.args)   # of its own fields
                           and isinstance(node.args[-1], ast.Starred))
                assert not node.args or rebuilt, f'{name}:{node.lineno}: by position'
            if isinstance(node, ast.Subscript) and isinstance(node.value, ast.Name):
                assert node.value.id not in ('model', 'stream', 'legs') or name not in (
                    'newton_euler.py', 'kinematics.py'), f'{name}:{node.lineno}: by index'
            if (isinstance(node, ast.Assign) and isinstance(node.targets[0], ast.Tuple)
                    and isinstance(node.value, ast.Name)):
                assert node.value.id not in ('model', 'stream', 'legs'), \
                    f'{name}:{node.lineno}: unpacked by position'


def _forces(dyn):
    state = paper_state(0.4)
    return dyn.solve(state.position, state.rotation, state.twist, state.accel).actuator_forces


def test_fields_bind_by_name_not_by_order():
    dyn = InverseDynamics()
    expected = _forces(dyn)
    legs = dyn.kinematics.geometry
    backwards = dict(reversed(list(legs._asdict().items())))
    assert list(backwards)[:2] == ['lengths', 'twist_scale']
    other = InverseDynamics()
    other._model_arrays = other._model_arrays._replace(legs=LegGeometry(**backwards))
    np.testing.assert_array_equal(_forces(other), expected)
    # the two same-typed scales the positional arguments could swap: named, they differ
    assert legs.jacobian_scale.shape == legs.inverse_scale.shape
    assert not np.allclose(legs.jacobian_scale, legs.inverse_scale)
    swapped = InverseDynamics()
    swapped._model_arrays = swapped._model_arrays._replace(legs=legs._replace(
        jacobian_scale=legs.inverse_scale, inverse_scale=legs.jacobian_scale))
    state = paper_state(0.4)
    result = swapped.solve(state.position, state.rotation, state.twist, state.accel)
    assert not np.array_equal(result.motion.leg_condition,
                              dyn.solve(state.position, state.rotation, state.twist,
                                        state.accel).motion.leg_condition)


def test_the_kernel_gets_the_fields_of_the_right_state_only():
    """The entry takes each state's fields (its class's own order) and no other state's."""
    dyn = InverseDynamics()
    assert dyn._model_fields[0] == tuple(dyn.kinematics.geometry)
    assert all(a is b for a, b in zip(dyn._stream_fields, dyn._stream))
    kernel = newton_euler.solve_rows.compiled()
    inputs = np.zeros((1, INPUT_SIZE))
    out = np.empty(dyn._out_size)
    arguments = (np.zeros(STATS_SIZE), np.zeros(9), np.empty((0, ROW_SIZE)))
    with pytest.raises(TypeError):
        kernel(inputs, 0, dyn._stream_fields, dyn._model_fields, 0, 0, out, *arguments)
    with pytest.raises(TypeError):
        kernel(inputs, 0, dyn._model_arrays, dyn._stream, 0, 0, out, *arguments)
    assert kernel(inputs, 0, dyn._model_fields, dyn._stream_fields, 0, 0, out,
                  *arguments) == 0


def test_a_field_of_another_type_is_named():
    dyn = InverseDynamics()
    legs = dyn.kinematics.geometry
    with pytest.raises(TypeError, match=r'LegGeometry\.q_home'):
        kernel_state.checked(legs._replace(q_home=legs.q_home.astype(np.int64)))
    with pytest.raises(TypeError, match=r'StreamState\.counters'):
        kernel_state.checked(dyn._stream._replace(counters=np.zeros(8)))
    with pytest.raises(TypeError, match=r'LegGeometry\.twist_scale'):
        kernel_state.checked(dyn._model_arrays._replace(
            legs=legs._replace(twist_scale=np.zeros((6, 1)))))
    assert kernel_state.checked(dyn._model_arrays) is dyn._model_arrays


def test_the_signature_is_numbas_type_of_the_prototypes():
    for cls in (LegGeometry, ModelArrays, StreamState):
        kind = kernel_state.kernel_type(cls)
        assert isinstance(kind, (numba.types.NamedTuple, numba.types.NamedUniTuple))
        assert kind.instance_class is cls and len(kind.types) == len(cls._fields)
    dyn = InverseDynamics()
    assert numba.typeof(dyn._model_arrays) == kernel_state.kernel_type(ModelArrays)
    assert numba.typeof(dyn._stream) == kernel_state.kernel_type(StreamState)
    arguments = newton_euler.solve_rows.signature.args
    assert arguments[2] == numba.typeof(kernel_state.fields(dyn._model_arrays))
    assert arguments[3] == numba.typeof(kernel_state.fields(dyn._stream))
