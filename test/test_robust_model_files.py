"""
Test malformed model files at the node's start-up (issue 6).

Malformed model files at the node's start-up (issue 6): each is refused by the installed
``inverse_dynamics_node`` console script with exit code 2 and one line on stderr naming the
file, the key and the reason — never a traceback, never a running node.

The cases: test_model.MALFORMED (the loader's own list, reused) through the node, plus what
only a file can get wrong (empty, not a mapping, broken or unsafe YAML, non-finite YAML
literals, not UTF-8, a directory, a file that does not exist), and the parameter given by a
--params-file.  The processes run a few at a time (DDS domain 46, LOCALHOST).
"""
from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
import json
import os
from pathlib import Path
import signal
import subprocess

import pytest

os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
pytest.importorskip('rclpy')

import ros_helpers as rh  # noqa: E402
from rrrp_dynamics.model import default_model_dict  # noqa: E402
import test_model  # noqa: E402  (its MALFORMED list: the loader's cases, through the node)
import yaml  # noqa: E402

DOMAIN_ID = rh.module_domain(50)
REPO = Path(__file__).resolve().parents[1]
SHIPPED = (REPO / 'config' / 'paper_6rrrprr.yaml').read_text()
PREFIX = f'{rh.NODE_NAME}: error: parameter model_file: '


def _data_case(edit):
    def make(path):
        data = default_model_dict()
        edit(data)
        path.write_text(yaml.safe_dump(data))
        return path
    return make


def _text_case(text):
    def make(path):
        path.write_bytes(text if isinstance(text, bytes) else text.encode())
        return path
    return make


def _shipped_with(old, new):
    assert old in SHIPPED, old
    return _text_case(SHIPPED.replace(old, new, 1))


def _directory(path):
    path.mkdir()
    return path


def _missing(path):
    return path.parent / 'no_such_dir' / 'model.yaml'


# id -> (make(path) -> path given to the node, key named ('' for the document), words)
CASES = {f'loader: {name}': (_data_case(edit), key, words)
         for name, edit, key, words in test_model.MALFORMED}
CASES.update({
    'missing section joints': (_data_case(lambda d: d.pop('joints')), 'joints', 'missing'),
    'typo in a section name': (_data_case(lambda d: d.update(geometri=d.pop('geometry'))),
                               'geometri', 'unknown key'),
    'typo in a joints key': (_data_case(lambda d: d['joints'].update(strok=d['joints'].pop(
        'stroke'))), 'joints.strok', 'unknown key'),
    'geometry is a list': (_data_case(lambda d: d.update(geometry=[1, 2, 3])), 'geometry',
                           'mapping'),
    'a link is a string': (_data_case(lambda d: d['links'].update(L1='light')), 'links.L1',
                           'mapping'),
    'stroke is a string': (_data_case(lambda d: d['joints'].update(stroke='0.2-0.28')),
                           'joints.stroke', 'list of 2'),
    'gravity is a mapping': (_data_case(lambda d: d.update(gravity={'z': -9.8})), 'gravity',
                             'list of 3'),
    'negative principal moment Izz': (_data_case(
        lambda d: d['links']['MP'].update(inertia=[2.5e-2, 2.5e-2, -4.8e-2])),
        'links.MP.inertia', 'negative'),
    'empty stroke': (_data_case(lambda d: d['joints'].update(stroke=[0.24, 0.24])),
                     'joints.stroke', 'reversed'),
    'YAML .nan mass': (_shipped_with('mass: 0.155,', 'mass: .nan,'), 'links.L1.mass',
                       'finite'),
    'YAML .inf inertia': (_shipped_with('inertia: [3.2e-3, 2.1e-3, 3.2e-3]',
                                        'inertia: [.inf, 2.1e-3, 3.2e-3]'),
                          'links.L2.inertia[0]', 'finite'),
    'YAML -.inf gravity': (_shipped_with('gravity: [0.0, 0.0, -9.8]',
                                         'gravity: [0.0, 0.0, -.inf]'), 'gravity[2]', 'finite'),
    'max force is a string': (_shipped_with('max_force: 1000.0', 'max_force: lots'),
                              'actuator.max_force', 'number'),
    'a full tensor that is not positive semi-definite': (_shipped_with(
        'inertia: [2.5e-2, 2.5e-2, 4.8e-2]', 'inertia: [2.5e-2, 2.5e-2, 4.8e-2, 3.0e-2, 0, 0]'),
        'links.MP.inertia', 'not positive semi-definite'),
    'a tensor of 5 elements': (_shipped_with(
        'inertia: [1.4e-3, 1.4e-3, 3.2e-5]', 'inertia: [1.4e-3, 1.4e-3, 3.2e-5, 0, 0]'),
        'links.L4.inertia', 'list of 3 numbers'),
    'five leg frictions': (_shipped_with(
        'max_force: 1000.0', 'max_force: 1000.0\n  leg_coulomb_friction: [1, 1, 1, 1, 1]'),
        'actuator.leg_coulomb_friction', 'list of 6 (one per leg), got 5'),
    'a negative leg friction': (_shipped_with(
        'max_force: 1000.0', 'max_force: 1000.0\n  leg_viscous_friction: -2'),
        'actuator.leg_viscous_friction', 'must be ≥ 0, got -2.0'),
    'empty file': (_text_case(''), '', 'empty file'),
    'only a comment': (_text_case('# nothing here\n'), '', 'empty file'),
    'a list, not a mapping': (_text_case('- geometry\n- joints\n'), '', 'mapping'),
    'a scalar, not a mapping': (_text_case('3.14\n'), '', 'mapping'),
    'broken YAML': (_text_case('geometry: {base_radius: [0.16\n'), '', 'not valid YAML'),
    'tab indentation': (_text_case('geometry:\n\tbase_radius: 0.16\n'), '', 'not valid YAML'),
    'unsafe python tag': (_text_case('!!python/object/apply:os.system ["true"]\n'), '',
                          'not valid YAML'),
    'not UTF-8': (_text_case(b'geometry: \xff\xfe\x00\x81\n'), '', 'cannot read'),
    'a directory': (_directory, '', 'cannot read'),
    'file does not exist': (_missing, '', 'file not found'),
})


def _run(args, cwd):
    """
    Start the node; return (returncode, stderr) once it has exited.

    Start the node; return (returncode, stderr) once it has exited.  If it logs that it
    is ready instead, it is stopped (SIGINT) and reported as started: no waiting on a
    node that runs.
    """
    proc = subprocess.Popen([rh.node_script(), '--ros-args', *args], stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True, env=rh.subprocess_env(DOMAIN_ID),
                            cwd=cwd)
    lines = []
    try:
        for line in proc.stderr:           # until EOF (exit) or the ready line
            lines.append(line)
            if ': ready: model ' in line:
                proc.send_signal(signal.SIGINT)
                proc.communicate(timeout=60)
                return 'started', ''.join(lines)
        return proc.wait(timeout=60), ''.join(lines)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


@pytest.fixture(scope='module')
def refusals(tmp_path_factory):
    """Start the node once per case, three at a time: id -> (path, (code, stderr))."""
    root = tmp_path_factory.mktemp('models')
    jobs = {}
    for k, (case_id, (make, _, _)) in enumerate(CASES.items()):
        folder = root / f'case{k}'
        folder.mkdir()
        path = make(folder / 'model.yaml')
        namespace = f'/model{os.getpid()}_{k}'
        if k % 4 == 0:          # every fourth through a parameters file
            params = folder / 'params.yaml'
            params.write_text(yaml.safe_dump(
                {'/**/inverse_dynamics_node': {'ros__parameters': {'model_file': str(path)}}}))
            args = ['-r', f'__ns:={namespace}', '--params-file', str(params)]
        else:
            args = ['-r', f'__ns:={namespace}', '-p', f'model_file:={path}']
        jobs[case_id] = (path, args, folder)
    with ThreadPoolExecutor(max_workers=3) as pool:
        futures = {case_id: pool.submit(_run, args, folder)
                   for case_id, (path, args, folder) in jobs.items()}
        results = {case_id: (jobs[case_id][0], future.result())
                   for case_id, future in futures.items()}
    summary = {'model_files': len(results),
               'refused_with_exit_2': sum(code == 2 for _, (code, _) in results.values())}
    Path('/tmp/rrrp_robustness').mkdir(exist_ok=True)
    Path('/tmp/rrrp_robustness/model_files.json').write_text(json.dumps(summary, indent=1))
    print(f'\n[model files] {json.dumps(summary)}')
    return results


def test_at_least_twenty_malformed_model_files():
    assert len(CASES) >= 20


@pytest.mark.parametrize('case_id', list(CASES))
def test_malformed_model_file_stops_the_node_naming_file_key_and_reason(refusals, case_id):
    _, key, words = CASES[case_id]
    path, (code, stderr) = refusals[case_id]
    assert code == 2, (code, stderr)
    assert 'Traceback' not in stderr, stderr
    lines = [line for line in stderr.splitlines() if line.strip()]
    assert len(lines) == 1, stderr
    line = lines[0]
    assert line.startswith(PREFIX), line
    where = f'{path}: {key}: ' if key else f'{path}: '
    assert line[len(PREFIX):].startswith(where), (where, line)
    assert words in line, (words, line)


@pytest.mark.parametrize('where, old, new, key', [
    ('a link given twice', 'links:\n',
     'links:\n  L1: {mass: 9.0, com: [0.005, 0.0, 0.0], inertia: [2.5e-5, 2.6e-5, 2.6e-5]}\n',
     'L1'),
    ('a value given twice', '  home_height: 0.295 ', '  home_height: 0.296\n  home_height: 0.295 ',
     'home_height'),
])
def test_duplicate_key_is_refused(tmp_path, where, old, new, key):
    """
    BUG (core, model.py): a key given twice in a model file passes silently.

    BUG (core, model.py): yaml.safe_load keeps the last of two equal keys silently, so a
    model file with a link or a value given twice (a copy-paste slip: here L1 with 9 kg,
    overridden by the real L1 further down) is accepted — against the file's own rule that
    no typo may pass silently.  It should be refused like any other malformed file.
    """
    assert old in SHIPPED
    path = tmp_path / 'model.yaml'
    path.write_text(SHIPPED.replace(old, new, 1))
    code, stderr = _run(['-r', f'__ns:=/model{os.getpid()}_duplicate', '-p',
                         f'model_file:={path}'], tmp_path)
    assert code == 2, f'{where}: the node {code} with this file'
    line = stderr.strip()
    assert line.startswith(PREFIX + f'{path}: ') and key in line and 'duplicate' in line, line
