"""
The imports of the package run one way, down (doc/layout.md).

cli on top (nothing imports it); the tools below it; the I/O (csv_io, rosbag_io) below
them; the ROS-free core at the bottom; node (with node_main, node_parameters) beside the
tools, on the core and its executor only.  rclpy is imported at module level by these and
executor only (live_replay imports it when a replay starts); executor imports nothing of the
package.  A
module this test does not know (a new core module) counts as core.
"""
from __future__ import annotations

import ast
from pathlib import Path
import subprocess
import sys

PACKAGE = Path(__file__).resolve().parent.parent / 'rrrp_dynamics'
#: layer of each module above the core (core = 0); a module imports only lower layers,
#: or the modules of its own layer named in SAME_LAYER (core modules import each other).
LAYERS = {'csv_io': 1, 'rosbag_io': 1, 'leg_signals': 1.5,
          'solve': 2, 'input_bags': 2, 'replay': 2, 'live_replay': 2, 'readiness': 2,
          'compare': 2,
          'plot': 2, 'demo': 2, 'node': 2, 'executor': 2,
          'node_parameters': 2, 'node_main': 2, 'stop_signals': 2,
          'describe': 2, 'plant': 2, 'simulate': 2,
          'identify_input': 2, 'identification': 2,
          'cli': 3, 'cli_twin': 3, 'cli_regressor': 3, 'cli_motion': 3, 'cli_identify': 3,
          'excite': 2}
SAME_LAYER = {'live_replay': {'replay', 'readiness'},
              'demo': {'input_bags', 'replay', 'live_replay', 'readiness', 'plot'},
              'node': {'executor', 'node_parameters', 'node_main'},
              'node_main': {'node', 'node_parameters', 'executor', 'stop_signals'},
              'rosbag_io': set(), 'csv_io': set(),
              'plant': {'describe'}, 'simulate': {'plant'},
              'cli': {'cli_twin', 'cli_regressor', 'cli_motion', 'cli_identify'},
              'identify_input': {'replay'}, 'identification': {'plot'}}
#: Imports inside a function that re-export a name of a module importing this one (made on
#: first use, so no circle at load): the circle check leaves these edges out, and
#: test_lazy_reexports_load_in_either_order checks they work.
LAZY_REEXPORTS = {'setpoints': {'counters', 'outcomes', 'stream', 'stream_trajectory'},
                  'node': {'node_main'}}
ROS_PACKAGES = {'rclpy', 'rcl_interfaces', 'std_msgs', 'geometry_msgs', 'sensor_msgs',
                'diagnostic_msgs', 'builtin_interfaces', 'trajectory_msgs'}
#: The closed loop over ROS (issue 21): the sim's nodes beside the node, its run a tool.
LAYERS.update({'sim_ros': 2, 'sim_node': 2, 'sim_controller': 2, 'sim_player': 2,
               'sim_run': 2})
SAME_LAYER.update({'sim_ros': {'node_parameters', 'stop_signals'},
                   'sim_node': {'sim_ros', 'node_parameters', 'plant', 'simulate', 'describe'},
                   'sim_controller': {'sim_ros', 'node_parameters'},
                   'sim_player': {'sim_ros', 'node_parameters', 'simulate'},
                   'sim_run': {'simulate', 'readiness'}})
SIM_ROS_MODULES = ('sim_ros', 'sim_node', 'sim_controller', 'sim_player')


def imports(path: Path) -> tuple[set, set]:
    """
    Return the package modules a file imports and the ROS packages it imports at the top.

    Package modules: imported anywhere in the file; ROS packages: at module level.
    """
    tree = ast.parse(path.read_text(encoding='utf-8'))
    package, ros = set(), set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.level == 1:
            package.update([node.module.split('.')[0]] if node.module
                           else [alias.name for alias in node.names])
        elif isinstance(node, ast.ImportFrom) and (node.module or '').startswith('rrrp_dynamics'):
            package.add(node.module.split('.')[1] if '.' in node.module else '__init__')
    for node in tree.body:
        names = ([alias.name for alias in node.names] if isinstance(node, ast.Import) else
                 [node.module] if isinstance(node, ast.ImportFrom) and node.module else [])
        ros.update(n.split('.')[0] for n in names if n.split('.')[0] in ROS_PACKAGES)
    return package, ros


def test_imports_run_down():
    modules = {p.stem: imports(p) for p in PACKAGE.glob('*.py')}
    assert set(LAYERS) <= set(modules), set(LAYERS) - set(modules)
    for module, (imported, _) in sorted(modules.items()):
        layer = LAYERS.get(module, 0)
        for other in imported:
            assert other != 'cli', f'{module} imports cli'
            if other == '__init__' or other not in modules:
                continue
            below = LAYERS.get(other, 0) < layer or layer == LAYERS.get(other, 0) == 0
            beside = other in SAME_LAYER.get(module, set())
            assert below or beside, f'{module} (layer {layer}) imports {other} ' \
                                    f'(layer {LAYERS.get(other, 0)})'
    assert not ({'cli', 'rosbag_io', 'replay', 'live_replay'} & modules['node'][0])
    assert modules['executor'][0] <= {'__init__'}


def test_no_import_circle():
    graph = {p.stem: imports(p)[0] - LAZY_REEXPORTS.get(p.stem, set())
             for p in PACKAGE.glob('*.py')}
    done, path = set(), []

    def visit(module):
        assert module not in path, 'import circle: ' + ' -> '.join(path + [module])
        if module in done or module not in graph:
            return
        path.append(module)
        for other in sorted(graph[module] - {'__init__'}):
            visit(other)
        path.pop()
        done.add(module)

    for module in sorted(graph):
        visit(module)


def test_only_the_node_modules_and_the_executor_import_ros_at_module_level():
    for path in PACKAGE.glob('*.py'):
        _, ros = imports(path)
        assert path.stem in ('node', 'node_main', 'node_parameters', 'executor',
                             *SIM_ROS_MODULES) or not ros, \
            f'{path.name} imports {sorted(ros)}'


def test_the_package_and_the_offline_tools_load_no_ros():
    code = ('import sys; import rrrp_dynamics.cli; '
            'print(sorted(m for m in sys.modules if m.split(".")[0] in %r))' % ROS_PACKAGES)
    done = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                          timeout=120, check=True)
    assert done.stdout.strip() == '[]', done.stdout


def test_lazy_reexports_load_in_either_order():
    """A re-exported name is the module's own, whichever of the two is imported first."""
    for first, then, name in (('stream', 'setpoints', 'SetpointStream'),
                              ('setpoints', 'stream', 'SetpointStream'),
                              ('outcomes', 'setpoints', 'Computed'),
                              ('setpoints', 'counters', 'StreamCounters')):
        code = (f'import rrrp_dynamics.{first} as a, rrrp_dynamics.{then} as b; '
                f'print(getattr(a, {name!r}) is getattr(b, {name!r}))')
        done = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                              timeout=120, check=True)
        assert done.stdout.strip() == 'True', (first, then, done.stderr)


def test_the_layout_and_the_kernel_state_sit_at_the_bottom_of_the_core():
    """system_layout and kernel_state, which every kernel uses, import only the bottom."""
    assert imports(PACKAGE / 'kernel_state.py')[0] <= {'kernel_cache'}
    assert imports(PACKAGE / 'system_layout.py')[0] <= {'kernel_cache', 'model'}
    assert imports(PACKAGE / 'results.py')[0] <= {'drive', 'kinematics', 'model',
                                                  'system_layout'}
    assert imports(PACKAGE / 'input_checks.py')[0] <= {'errors', 'system_layout'}
