"""
The defects a ROS user hit (issue #13), each pinned by a test.

1. ``input_timeout 0.0``: refused at run time with a reason (the node lives on), exit 2 with
   one line at start-up.  5. A second SIGINT during shutdown: no traceback, exit 0.
6. Docs and behaviour agree: the solver choices, input_timeout's description,
   ``motion_zeroed`` counts setpoints, start-up lines without a repeated parameter name.
3. The console scripts are found through the ament index (colcon's ``lib/rrrp_dynamics/``).
4. package.xml declares every import by its rosdep key; without rosbags (no rosdep key) its
   tests skip, saying why, instead of failing at collection.
2. The launch file passes ``model_file`` only when it is given (the real ``ros2 launch`` is
   test_ros_tools.py's).
"""
from __future__ import annotations

import ast
import os
from pathlib import Path
import re
import signal
import subprocess
import sys
import time
import xml.etree.ElementTree as ElementTree

import installed
import pytest

os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
rclpy = pytest.importorskip('rclpy')

from node_rig import NodeRig  # noqa: E402, I100 (after the skip)
from rclpy.parameter import Parameter  # noqa: E402
import ros_helpers as rh  # noqa: E402
from rrrp_dynamics.dynamics import FORMULATIONS, InverseDynamics, SOLVERS  # noqa: E402
from rrrp_dynamics.node import NODE_NAME, PARAMETERS  # noqa: E402
from rrrp_dynamics.setpoints import (Input, MISSING_MOTION_POLICIES, SetpointStream,  # noqa: E402
                                     SYNC_POLICIES)
import yaml  # noqa: E402

DOMAIN_ID = rh.module_domain(52)
REPO = Path(__file__).resolve().parents[1]
SEC = rh.SEC


@pytest.fixture(scope='module')
def context():
    with rh.ros_context(DOMAIN_ID) as ctx:
        yield ctx


@pytest.fixture
def rig(context):
    rigs = []

    def make(**params):
        params.setdefault('diagnostics_period', 0.1)
        rigs.append(NodeRig(context, [Parameter(k, value=v) for k, v in params.items()]))
        return rigs[-1]
    yield make
    for made in rigs:
        made.close()


def _home_ok(forces):
    return len(forces) == 6 and all(abs(f - 16.99994) <= 1e-5 for f in forces)


def _run_node(*ros_args):
    return subprocess.run([rh.node_script(), '--ros-args', '-r', '__ns:=/way_fail', *ros_args],
                          capture_output=True, text=True, env=rh.subprocess_env(DOMAIN_ID),
                          timeout=rh.TIMEOUT)


def _one_line(proc):
    assert 'Traceback' not in proc.stderr, proc.stderr
    assert proc.returncode == 2, (proc.returncode, proc.stderr)
    lines = [line for line in proc.stderr.splitlines() if line.strip()]
    assert len(lines) == 1, proc.stderr
    assert lines[0].startswith(f'{NODE_NAME}: error: parameter '), lines[0]
    return lines[0]


# ----- 1. input_timeout 0.0 ------------------------------------------------------------------
def test_input_timeout_zero_at_run_time_is_refused_and_the_node_lives_on(rig):
    r = rig()
    for value in (0.0, -0.0):
        result = r.set_parameter('input_timeout', value)
        assert not result.successful
        assert 'input_timeout' in result.reason and '> 0' in result.reason, result.reason
        assert r.alive()
    assert r.node.get_parameter('input_timeout').value == 0.1
    assert _home_ok(r.home_forces())
    assert r.set_parameter('input_timeout', 0.25).successful
    assert _home_ok(r.home_forces())


def test_input_timeout_zero_at_start_up_is_one_line_and_exit_2(tmp_path):
    line = _one_line(_run_node('-p', 'input_timeout:=0.0'))
    assert line.endswith('parameter input_timeout: must be > 0 s, got 0.0'), line
    params = tmp_path / 'params.yaml'
    params.write_text('/**/inverse_dynamics_node:\n  ros__parameters:\n    input_timeout: 0.0\n')
    assert 'input_timeout' in _one_line(_run_node('--params-file', str(params)))


# ----- 6. start-up lines -----------------------------------------------------------------
@pytest.mark.parametrize('argument', ['qos_depth:=0', 'qos_depth:=deep'])
def test_start_up_error_lines_do_not_repeat_the_parameter_name(argument):
    line = _one_line(_run_node('-p', argument))
    assert line.startswith(f'{NODE_NAME}: error: parameter qos_depth: '), line
    assert not line.endswith(': qos_depth'), line


# ----- 5. a second SIGINT ------------------------------------------------------------------
@pytest.mark.parametrize('second_after', [0.005, 'burst'])
def test_a_second_sigint_during_shutdown_exits_0_without_a_traceback(second_after):
    """
    Exit 0 without a traceback on a second SIGINT during the shutdown.

    Before the fix, a second SIGINT 3–8 ms after the first raised KeyboardInterrupt
    inside destroy_node() (exit -2, a traceback).
    """
    proc = subprocess.Popen([rh.node_script(), '--ros-args', '-r', '__ns:=/way_sigint'],
                            stderr=subprocess.PIPE, text=True, env=rh.subprocess_env(DOMAIN_ID))
    try:
        rh.wait_ready(proc, proc.stderr)
        proc.send_signal(signal.SIGINT)
        if second_after == 'burst':               # one every 2 ms until it has gone
            for _ in range(500):
                time.sleep(0.002)
                if proc.poll() is not None:
                    break
                proc.send_signal(signal.SIGINT)
        else:
            time.sleep(second_after)
            if proc.poll() is None:
                proc.send_signal(signal.SIGINT)
        err = proc.stderr.read()
        code = proc.wait(timeout=rh.TIMEOUT)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert 'Traceback' not in err and 'KeyboardInterrupt' not in err, err
    assert code == 0, err


# ----- 6. motion_zeroed counts setpoints ---------------------------------------------------------
def test_motion_zeroed_counts_computed_setpoints_once_each(rig):
    r = rig(missing_motion='zero')
    forces = []
    for _ in range(2):                              # no twist, no accel: both zeroed
        forces.append(r.home_forces_without_motion())
    assert all(_home_ok(f) for f in forces)
    r.send(twist=None, accel=None, wrench=(0.0,) * 6, wrench_frame='elsewhere')  # rejected
    level, message, values = r.probe.wait_diagnostics(
        lambda lv, msg, vals: vals.get('rejected.wrench_frame') == '1', 'the rejection')
    assert values['computed'] == '2'
    assert values['motion_zeroed'] == '2'


def test_the_stream_counts_motion_zeroed_once_a_computed_setpoint():
    stream = SetpointStream(InverseDynamics(), missing_motion='zero')
    pose = (0.0, 0.0, 0.295, 0.0, 0.0, 0.0, 1.0)
    stream.accel(Input(1 * SEC, 'base', (0.0,) * 6))          # a twist only is zeroed
    stream.pose(Input(1 * SEC, 'base', pose))                 # twist zeroed
    stream.pose(Input(5 * SEC, 'base', pose))                 # both (the accel is stale)
    stream.wrench(Input(6 * SEC, 'nowhere', (0.0,) * 6))
    (rejected,) = stream.pose(Input(6 * SEC, 'base', pose))   # zeroed, then wrench_frame
    assert rejected.reason == 'wrench_frame'
    assert stream.counters.computed == 2
    assert stream.counters.motion_zeroed == 2


# ----- 6. choices and descriptions documented -------------------------------------------------
CHOICES = {'solver': SOLVERS, 'formulation': FORMULATIONS, 'sync_policy': SYNC_POLICIES,
           'missing_motion': MISSING_MOTION_POLICIES}


@pytest.mark.parametrize('name', list(CHOICES))
def test_every_accepted_choice_is_documented(name):
    description = PARAMETERS[name][3]
    config = (REPO / 'config' / 'inverse_dynamics_node.yaml').read_text()
    comment = config.split(f'\n    {name}:')[0].rsplit('\n    # (read-only)', 1)[-1]
    (row,) = [line for line in (REPO / 'doc' / 'node.md').read_text().splitlines()
              if line.startswith(f'| `{name}` |')]
    for choice in CHOICES[name]:
        assert re.search(rf'\b{choice}\b', description), (name, choice, description)
        assert f'`{choice}`' in row, (name, choice, row)
    if name in ('solver', 'formulation'):
        assert ' | '.join(CHOICES[name]) in comment, (name, comment)


def test_input_timeout_is_described_with_everything_it_drives():
    description = PARAMETERS['input_timeout'][3]
    for needle in ('> 0', 'wrench', 'stale_motion', 'exact', 'missing_motion'):
        assert needle in description, (needle, description)


# ----- 3. the console scripts through the ament index ----------------------------------------
def test_console_scripts_are_found_through_the_ament_index(tmp_path, monkeypatch):
    prefix = tmp_path / 'install' / 'rrrp_dynamics'
    marker = prefix / 'share' / 'ament_index' / 'resource_index' / 'packages' / 'rrrp_dynamics'
    marker.parent.mkdir(parents=True)
    marker.write_text('')
    for name in ('rrrp-dynamics', 'inverse_dynamics_node'):
        script = prefix / 'lib' / 'rrrp_dynamics' / name
        script.parent.mkdir(parents=True, exist_ok=True)
        script.write_text('#!/bin/sh\n')
        monkeypatch.setenv('AMENT_PREFIX_PATH', str(prefix))
        assert installed.find_script(name) == str(script)
    monkeypatch.setenv('AMENT_PREFIX_PATH', str(tmp_path / 'nothing'))
    found = installed.find_script('inverse_dynamics_node')
    assert found is None or Path(found).parent != prefix / 'lib' / 'rrrp_dynamics'


# ----- 4. package.xml --------------------------------------------------------------------------
#: Top-level module -> its rosdep key (None: no key, the tests must skip without it).
ROSDEP_KEYS = {
    'numpy': 'python3-numpy', 'scipy': 'python3-scipy', 'yaml': 'python3-yaml',
    'numba': 'python3-numba', 'matplotlib': 'python3-matplotlib', 'pytest': 'python3-pytest',
    'hypothesis': 'python3-hypothesis', 'rclpy': 'rclpy', 'launch': 'launch',
    'launch_ros': 'launch_ros', 'ament_index_python': 'ament_index_python',
    'ament_flake8': 'ament_flake8', 'ament_pep257': 'ament_pep257',
    'builtin_interfaces': 'builtin_interfaces', 'rcl_interfaces': 'rcl_interfaces',
    'std_msgs': 'std_msgs', 'geometry_msgs': 'geometry_msgs', 'sensor_msgs': 'sensor_msgs',
    'diagnostic_msgs': 'diagnostic_msgs', 'trajectory_msgs': 'trajectory_msgs',
    'rosgraph_msgs': 'rosgraph_msgs',      # /clock of hexapod_sim_node and the player
    'setuptools': None, 'rosbags': None,
    'mujoco': None, 'yourdfpy': None,      # the twin's (pip, the sim extra; imported lazily)
}


def _imported_modules(path):
    """Top-level names of the modules a file imports (at any level)."""
    names = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names.update(alias.name.split('.')[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.add(node.module.split('.')[0])
    return names


def test_package_xml_declares_every_import_with_its_rosdep_key():
    root = ElementTree.parse(REPO / 'package.xml').getroot()
    declared = {dep.tag: set() for dep in root}
    for dep in root:
        declared[dep.tag].add((dep.text or '').strip())
    run = declared.get('depend', set()) | declared.get('exec_depend', set())
    test = run | declared.get('test_depend', set())
    local = {p.stem for p in (REPO / 'test').glob('*.py')} | {'rrrp_dynamics'}
    sources = [*(REPO / 'rrrp_dynamics').glob('*.py'), *(REPO / 'launch').glob('*.py')]
    for path in sources + sorted((REPO / 'test').glob('*.py')):
        keys = run if path.parent.name != 'test' else test
        for module in sorted(_imported_modules(path) - local - set(sys.stdlib_module_names)):
            assert module in ROSDEP_KEYS, f'{path.name} imports {module}: which rosdep key?'
            key = ROSDEP_KEYS[module]
            assert key is None or key in keys, f'{path.name} imports {module}: {key} undeclared'
    # run-time modules of the package that have no key are imported lazily, with a message
    for path in (REPO / 'rrrp_dynamics').glob('*.py'):
        top = {n.names[0].name.split('.')[0] if isinstance(n, ast.Import) else n.module
               for n in ast.parse(path.read_text()).body
               if isinstance(n, (ast.Import, ast.ImportFrom)) and getattr(n, 'level', 0) == 0}
        assert not any(str(m).startswith(('rosbags', 'mujoco')) for m in top), path.name


ROSBAGS_BLOCKER = """
import importlib.abc, sys
class _NoRosbags(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name == 'rosbags' or name.startswith('rosbags.'):
            raise ModuleNotFoundError(f"No module named {name!r}", name=name)
sys.meta_path.insert(0, _NoRosbags())
"""


def test_without_rosbags_its_tests_skip_with_the_reason_instead_of_failing(tmp_path):
    (tmp_path / 'sitecustomize.py').write_text(ROSBAGS_BLOCKER)
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        [str(tmp_path), *filter(None, [os.environ.get('PYTHONPATH')])]))
    users = sorted(p.name for p in (REPO / 'test').glob('test_*.py')
                   if 'rosbags' in _imported_modules(p))
    assert {'test_bag.py', 'test_demo.py'} <= set(users)
    done = subprocess.run([sys.executable, '-m', 'pytest', '-q', '-rs', '--co',
                           '-p', 'no:cacheprovider', *users], cwd=REPO / 'test', env=env,
                          capture_output=True, text=True, timeout=rh.TIMEOUT)
    assert 'error' not in done.stdout.lower().replace('errors', ''), done.stdout
    assert done.returncode == 5, done.stdout + done.stderr       # nothing collected, no error
    assert done.stdout.count('rosbags is not installed (no rosdep key)') >= len(users), \
        done.stdout


# ----- 2. the launch file ---------------------------------------------------------------------
def _launched_parameters(**arguments):
    pytest.importorskip('launch_ros', reason='launch_ros (the ros2 tools) is not installed')
    import importlib.util
    from launch import LaunchContext
    spec = importlib.util.spec_from_file_location(
        'idn_launch', REPO / 'launch' / 'inverse_dynamics.launch.py')
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    context = LaunchContext()
    values = {'namespace': '', 'params_file': 'params.yaml', 'model_file': '',
              'log_level': 'info', **arguments}
    context.launch_configurations.update(values)
    (node,) = module._node(context)
    from launch_ros.utilities import evaluate_parameters
    return evaluate_parameters(context, node._Node__parameters)   # launch_ros keeps them private


def test_launch_passes_model_file_only_when_given():
    (params_file,) = _launched_parameters()                   # the params file alone
    assert str(params_file) == 'params.yaml'
    for name in ('my_robot.yaml', '123', 'true'):             # a string, whatever it looks like
        params_file, model = _launched_parameters(model_file=name)
        assert model == {'model_file': name}
    loaded = yaml.safe_load((REPO / 'config' / 'inverse_dynamics_node.yaml').read_text())
    assert 'model_file' in next(iter(loaded.values()))['ros__parameters']
