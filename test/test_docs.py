"""
The README's and doc/'s code blocks work as written.

- Every ``rrrp-dynamics COMMAND --option`` the docs mention names a command the parser has
  and options that command takes; every ``--option`` of doc/cli.md is an option of some
  command; every ``make TARGET`` is a Makefile target; every ``-p NAME:=`` a node parameter.
- The shell blocks' ``rrrp-dynamics`` commands that run offline are run in order, in a temp
  directory per file, and must exit 0 (an optional ``[--x y]`` is run without and with it).
  Prepared there first: ``traj.csv``, a setpoint file of the paper's condition 3, and a copy
  of ``config/`` (the model files).  A
  ``replay --live`` needs a running node: it is stood in for by the offline replay of the
  same bag (the two agree to ~1e-12 N, test_bag.py checks that), so that the commands after
  it run.  Commands that need a live node or the ros2 CLI are not run (issue #13 runs the
  ros2 tools in CI; ``make demo`` is test_demo.py's) but checked for what can be checked
  here: scripts, options, launch files, Makefile targets, known setup programs.
- The Python blocks run as written.
"""
from __future__ import annotations

import csv
import importlib.util
from pathlib import Path
import re
import shlex
import shutil

import numpy as np
import pytest
from rrrp_dynamics import cli
from rrrp_dynamics.csv_io import INPUT_COLUMNS
from rrrp_dynamics.rotation import matrix_to_quaternion
from rrrp_dynamics.trajectory import paper_condition, PAPER_TIMES

ROOT = Path(__file__).resolve().parent.parent
DOCS = [ROOT / 'README.md', *sorted((ROOT / 'doc').glob('*.md'))]
FENCE = re.compile(r'^```(\w*)\n(.*?)^```', re.MULTILINE | re.DOTALL)
#: Tokens that are placeholders or synopsis, not something to run.
SYNOPSIS = re.compile(r'[{}|]|\.\.\.|…|\b[A-Z][A-Z_]+\b')
#: Commands of the docs that cannot run here, with the reason.
NOT_HERE = (
    ('ros2 ', 'needs the ros2 CLI (issue #13 runs the ros2 tools in CI)'),
    ('.venv/bin/inverse_dynamics_node', 'starts a live node that runs until stopped'),
    ('make demo', 'runs the live node: test_demo.py runs the demo'),
    ('make test', 'the test suite itself'),
)


def blocks(path: Path, language: str) -> list[str]:
    """Return the fenced code blocks of ``language`` in a markdown file."""
    return [body for lang, body in FENCE.findall(path.read_text(encoding='utf-8'))
            if lang == language]


def shell_commands(block: str) -> list[str]:
    """Return the commands of a shell block: continuation lines joined, comments dropped."""
    commands = []
    for line in block.replace('\\\n', ' ').splitlines():
        line = re.sub(r'(^|\s)#.*$', '', line).strip()
        if line:
            commands.append(' '.join(line.split()))
    return commands


def doc_commands(path: Path) -> list[str]:
    return [command for block in blocks(path, 'sh') for command in shell_commands(block)]


def variants(command: str) -> list[str]:
    """Return the command without and with each of its optional ``[...]`` parts."""
    optional = re.findall(r'\[([^\]]*)\]', command)
    bare = ' '.join(re.sub(r'\[[^\]]*\]', ' ', command).split())
    return [bare] + ([' '.join(re.sub(r'\[([^\]]*)\]', r'\1', command).split())]
                     if optional else [])


def subparsers() -> dict:
    """Return {command: its ArgumentParser} of the rrrp-dynamics parser."""
    parser = cli.build_parser()
    (action,) = [a for a in parser._actions if a.dest == 'command']
    return action.choices


def mentioned_cli_calls() -> list[tuple[str, str]]:
    """Return (file, 'rrrp-dynamics …' up to the end of its line or code span) of the docs."""
    calls = []
    for path in DOCS:
        for match in re.finditer(r'rrrp-dynamics [^`\n]*', path.read_text(encoding='utf-8')):
            calls.append((path.name, match.group(0)))
    return calls


def test_every_mentioned_command_and_option_exists():
    commands = subparsers()
    calls = mentioned_cli_calls()
    assert len(calls) >= 10, calls             # the docs do mention the command line
    for name, call in calls:
        words = call.split()
        if len(words) < 2 or not re.fullmatch(r'[a-z][a-z-]*', words[1]):
            continue                           # prose: "rrrp-dynamics (the command) …"
        assert words[1] in commands, f'{name}: unknown command in {call!r}'
        known = commands[words[1]]._option_string_actions
        for option in re.findall(r'(?<![\w-])--[a-z][a-z-]*', call):
            assert option in known, f'{name}: {words[1]} has no option {option}: {call!r}'


def test_every_option_of_the_cli_doc_exists():
    known = set().union(*(p._option_string_actions for p in subparsers().values()))
    text = (ROOT / 'doc' / 'cli.md').read_text(encoding='utf-8')
    options = set(re.findall(r'(?<![\w-])--[a-z][a-z-]*', text))
    assert len(options) >= 20, options
    assert options <= known, f'unknown options in doc/cli.md: {sorted(options - known)}'


def test_every_make_target_and_node_parameter_exists():
    makefile = (ROOT / 'Makefile').read_text(encoding='utf-8')
    targets = set(re.findall(r'^([a-z][\w-]*):', makefile, re.MULTILINE))
    text = '\n'.join(path.read_text(encoding='utf-8') for path in DOCS)
    make = set(re.findall(r'`make ([a-z][\w-]*)', text))
    assert {'demo', 'test'} <= make
    assert make <= targets, f'unknown make targets: {sorted(make - targets)}'
    parameters = set(re.findall(r'-p ([a-z_]+):=', text))
    assert parameters, 'the docs set no node parameter'
    from rrrp_dynamics.node import PARAMETERS  # imports rclpy
    assert parameters <= PARAMETERS.keys(), sorted(parameters - PARAMETERS.keys())
    setup = (ROOT / 'setup.py').read_text(encoding='utf-8')
    for script in set(re.findall(r'ros2 run rrrp_dynamics (\S+)', text)):
        assert re.search(rf"'{script} = rrrp_dynamics\.", setup), script
    for launch in set(re.findall(r'ros2 launch rrrp_dynamics (\S+)', text)):
        assert (ROOT / 'launch' / launch).is_file(), launch


def write_paper_setpoints(path: Path, condition: int = 3):
    """Write a setpoint CSV (the solve format) of the paper's trajectory, 31 rows."""
    with open(path, 'w', newline='', encoding='utf-8') as stream:
        writer = csv.writer(stream, lineterminator='\n')
        writer.writerow(INPUT_COLUMNS)
        for t, state, _, wrench in paper_condition(condition, PAPER_TIMES, 0.295):
            writer.writerow([repr(float(v)) for v in (
                t, *state.position, *matrix_to_quaternion(state.rotation), *state.twist,
                *state.accel, *wrench)])


def runnable(command: str):
    """Return the reason a documented command is not run here (None: it is run)."""
    for prefix, reason in NOT_HERE:
        if command.startswith(prefix):
            return reason
    if not command.startswith('rrrp-dynamics '):
        return 'not an rrrp-dynamics command'
    if SYNOPSIS.search(command):
        return 'a synopsis (placeholders): checked against the parser only'
    return None


ALL_COMMANDS = [(path.relative_to(ROOT).as_posix(), command)
                for path in DOCS for command in doc_commands(path)]


NOT_RUN = [(doc, command) for doc, command in ALL_COMMANDS if runnable(command)]
#: Programs of the docs' setup steps (a ROS machine, a workspace): not run, known by name.
SETUP_PROGRAMS = {'source', 'mkdir', 'git', 'cd', 'sudo', 'rosdep', 'colcon', 'python3',
                  'export', '~/ros_venv/bin/pip', '../shared/ros-tools/install.sh'}
#: ros2 CLI verbs the docs may use.
ROS2_VERBS = {'run', 'launch', 'topic', 'param', 'node', 'bag', 'service', 'interface', 'pkg'}


def test_every_command_not_run_here_is_checked_otherwise():
    """
    Check each documented command that cannot run here for what can be checked.

    A bench script exists and has every option given; ``ros2 run`` runs a console script of
    setup.py (or the CLI), ``ros2 launch`` a launch file of launch/; ``make`` a Makefile
    target; a console script by path is one of setup.py's; a synopsis names a command of
    the parser; anything else is a known setup program (a typo such as ``rrrp-dynamic
    solve`` is none of these).
    """
    setup = (ROOT / 'setup.py').read_text(encoding='utf-8')
    makefile = (ROOT / 'Makefile').read_text(encoding='utf-8')
    commands = subparsers()
    for doc, command in NOT_RUN:
        words, where = command.split(), f'{doc}: {command}'
        if words[0] == 'python' and words[1].startswith('bench/'):
            script = ROOT / words[1]
            assert script.is_file(), where
            source = script.read_text(encoding='utf-8')
            for option in re.findall(r'(?<!\S)--[\w-]+', command):
                assert f"'{option}'" in source, f'{where}: no option {option}'
        elif words[0] == 'ros2':
            assert words[1] in ROS2_VERBS, where
            if words[1:3] == ['run', 'rrrp_dynamics']:
                assert words[3] == 'rrrp-dynamics' or f"'{words[3]} = rrrp_dynamics." in setup, \
                    where
            if words[1:3] == ['launch', 'rrrp_dynamics']:
                assert (ROOT / 'launch' / words[3]).is_file(), where
        elif words[0] == 'make':
            assert re.search(rf'^{re.escape(words[1])}:', makefile, re.MULTILINE), where
        elif words[0].startswith('.venv/bin/'):
            assert f"'{words[0].split('/')[-1]} = rrrp_dynamics." in setup, where
        elif words[0] == 'rrrp-dynamics':
            assert SYNOPSIS.search(command) and words[1] in commands, where
        else:
            assert words[0] in SETUP_PROGRAMS, f'{where}: not a command known to the docs'


@pytest.mark.parametrize('doc', sorted({doc for doc, command in ALL_COMMANDS
                                        if runnable(command) is None}))
def test_offline_commands_run_as_written(doc, tmp_path, monkeypatch, capsys):
    if doc == 'doc/twin.md' and importlib.util.find_spec('mujoco') is None:
        pytest.skip("the twin's commands need mujoco: pip install -e '.[sim]'")
    monkeypatch.chdir(tmp_path)
    write_paper_setpoints(tmp_path / 'traj.csv')
    shutil.copytree(ROOT / 'config', tmp_path / 'config')    # --model config/… as written
    ran = 0
    for command in [c for d, c in ALL_COMMANDS if d == doc and runnable(c) is None]:
        for variant in variants(command):
            argv = shlex.split(variant)[1:]
            if argv[0] == 'replay' and '--live' in argv:
                argv[argv.index('--live')] = '--offline'   # the stand-in (see the module)
            code = cli.main(argv)
            output = capsys.readouterr()
            assert code == 0, f'{doc}: {variant!r} exited {code}:\n{output.out}{output.err}'
            ran += 1
    assert ran >= 3
    if doc == 'doc/cli.md':                    # what the commands claim to leave behind
        paper = np.loadtxt(tmp_path / 'paper3.csv', delimiter=',', skiprows=1)
        solved = np.loadtxt(tmp_path / 'forces.csv', delimiter=',', skiprows=1)
        assert paper.shape == solved.shape == (31, 7)
        assert np.allclose(paper, solved, rtol=0, atol=1e-9)
        for bag in ('cond3', 'cond3_100hz', 'mine', 'expected', 'measured'):
            assert (tmp_path / bag / 'metadata.yaml').is_file(), bag
        assert (tmp_path / 'forces.png').read_bytes().startswith(b'\x89PNG')


@pytest.mark.parametrize('doc, index, code', [
    (path.relative_to(ROOT).as_posix(), index, code) for path in DOCS
    for index, code in enumerate(blocks(path, 'python'))])
def test_python_blocks_run_as_written(doc, index, code, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    namespace = {}
    exec(compile(code, f'{doc}[python block {index}]', 'exec'), namespace)
    forces = namespace['result'].actuator_forces
    assert forces.shape == (6,) and np.all(np.isfinite(forces))
    if 'wrench=[0] * 6' in code:     # at home, at rest, no load: the spec's home value
        assert np.allclose(forces, 16.99994, rtol=0, atol=1e-5)
    else:                            # 5 N down on the platform: the legs carry it, and more
        assert np.all(forces > 16.99994)


def test_docs_have_runnable_blocks():
    """Check that the docs hold the blocks the tests above run (not silently none)."""
    assert sum(len(blocks(path, 'python')) for path in DOCS) >= 2
    assert sum(runnable(c) is None for _, c in ALL_COMMANDS) >= 8
