"""
The compiled kernels' cache (kernel_cache): keyed by every kernel source, filled at install.

Real subprocesses with caches of their own (RRRP_KERNEL_CACHE, HOME): a key that changes
with any kernel source and with nothing else; a read-only install that loads its prebuilt
kernels and writes nothing; one without them that compiles into the user's cache, whose
fresh compile (the JIT path) gives the cached kernels' forces to 1e-12 N; numba internals
that differ (the fallback, one warning); the node's first start on an empty cache, which
says that it compiles before it goes quiet and then gets ready.
"""
from __future__ import annotations

import ast
import contextlib
import json
import os
from pathlib import Path
import re
import shutil
import subprocess
import sys
import tempfile

from domains import module_domain
import numpy as np
import pytest
import ros_helpers as rh
from rrrp_dynamics import dynamics, kernel_cache
from test_compiled_core import _make_read_only, _read_only_command

PACKAGE = Path(kernel_cache.__file__).resolve().parent
#: The two tests that compile every kernel (about 35 s each) skip where the same CI run has
#: run them already: .ci/ros-test sets this after make test.
cold_compile = pytest.mark.skipif(
    os.environ.get('RRRP_SKIP_COLD_COMPILE_TESTS') == '1',
    reason='RRRP_SKIP_COLD_COMPILE_TESTS=1: the cold compiles ran in make test of this CI run')
DOMAIN_ID = module_domain(55)
#: Forces of the paper trajectory (condition 3 at 1 kHz, 2 s) and two random motions, by
#: solve() along the stream and by solve_batch: printed as JSON by a fresh process.
FORCES_SCRIPT = """
import json, sys
import numpy as np
from rrrp_dynamics import InverseDynamics, kernel_cache
from rrrp_dynamics.rotation import matrix_to_quaternion
from rrrp_dynamics.trajectory import paper_state, paper_wrench_on_platform, SinusoidalMotion

def table():
    rows = []
    for k in range(0, 2000, 4):
        s = paper_state(k * 1e-3)
        rows.append((s.position, matrix_to_quaternion(s.rotation), s.twist, s.accel,
                     paper_wrench_on_platform(k * 1e-3, s.rotation)))
    rng = np.random.default_rng(18)
    for _ in range(2):
        motion = SinusoidalMotion.random(rng)
        wrench = rng.uniform(-20, 20, 6) * [1, 1, 1, 0.1, 0.1, 0.1]
        for k in range(300):
            s = motion.state(k * 1e-3)
            rows.append((s.position, matrix_to_quaternion(s.rotation), s.twist, s.accel,
                         wrench))
    return rows

needed = kernel_cache.compile_needed()
kernel_cache.prepare()                   # a compile here is the JIT path: this process's code
rows = table()
dyn = InverseDynamics()
stream = [dyn.solve(*row).actuator_forces.tolist() for row in rows]
batch = InverseDynamics().solve_batch(*(np.array(c) for c in zip(*rows)), threads=2)
print(json.dumps({'needed': needed, 'directory': str(kernel_cache.cache_directory()),
                  'stream': stream, 'batch': batch.actuator_forces.tolist()}))
"""


def _run(script: str, env: dict, cwd: Path | None = None, command=None):
    argv = command or [sys.executable, '-c', script]
    done = subprocess.run(argv, env=env, capture_output=True, text=True, timeout=900,
                          cwd=cwd)
    assert done.returncode == 0, done.stderr[-3000:]
    return done


def _key_of(package_parent: Path) -> str:
    env = dict(os.environ, PYTHONPATH=str(package_parent), PYTHONDONTWRITEBYTECODE='1')
    return _run('from rrrp_dynamics import kernel_cache; print(kernel_cache.cache_key())',
                env, cwd=package_parent).stdout.strip()


def _clean_env(**extra) -> dict:
    env = {k: v for k, v in os.environ.items()
           if not k.startswith(('NUMBA_CACHE', 'RRRP_KERNEL')) and k != 'XDG_CACHE_HOME'}
    env.update(extra)
    return env


def _copy_package(target: Path, with_kernels: bool):
    ignore = ['__pycache__'] + ([] if with_kernels else ['_kernels'])
    shutil.copytree(PACKAGE, target / 'rrrp_dynamics', ignore=shutil.ignore_patterns(*ignore))


def test_the_key_changes_with_every_kernel_source_and_nothing_else(tmp_path):
    _copy_package(tmp_path, with_kernels=False)
    first = _key_of(tmp_path)
    assert first == kernel_cache.cache_key()
    copy = tmp_path / 'rrrp_dynamics'
    with open(copy / 'cli.py', 'a', encoding='utf-8') as text:        # not a kernel source
        text.write('\n# an edit of the command line\n')
    assert _key_of(tmp_path) == first
    keys = {first}
    for module in kernel_cache.KERNEL_MODULES:
        with open(copy / f'{module}.py', 'a', encoding='utf-8') as text:
            text.write('\n# an edit\n')
        keys.add(_key_of(tmp_path))
    assert len(keys) == len(kernel_cache.KERNEL_MODULES) + 1


def _package_imports(module: str) -> set:
    """Return the package modules that a module of the package imports."""
    tree = ast.parse((PACKAGE / f'{module}.py').read_text(encoding='utf-8'))
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.level == 1:
            found.update([node.module.split('.')[0]] if node.module
                         else [alias.name for alias in node.names])
    return found


def test_the_kernel_modules_are_every_module_the_kernels_import():
    """
    Every module compiled into a kernel is in KERNEL_MODULES, hence in the cache key.

    The package modules the kernel modules import, and what those import, are kernel
    modules or compile nothing (their edits cannot change a kernel: no numba in them); a
    module that compiles anything is a kernel module.
    """
    kernels = set(kernel_cache.KERNEL_MODULES)
    python_only, todo = set(), list(kernels)
    while todo:
        for other in _package_imports(todo.pop()) - kernels - python_only:
            python_only.add(other)
            todo.append(other)
    assert python_only == {'errors', 'drive'}
    for path in PACKAGE.glob('*.py'):
        text = path.read_text(encoding='utf-8')
        compiles = re.search(r'\bnjit\b|@(kernel_cache\.)?entry\b', text)
        assert bool(compiles) <= (path.stem in kernels), f'{path.stem} compiles kernels'
        if path.stem in python_only:
            assert not re.search(r'^(import|from) numba', text, re.M), path.stem
    assert {'system_layout', 'kernel_state', 'kinematics', 'newton_euler'} <= kernels


def _prebuilt():
    """Make sure the package's own _kernels holds a build for this machine."""
    if kernel_cache.cache_directory() != kernel_cache.package_directory():
        pytest.skip('the kernel cache is redirected (RRRP_KERNEL_CACHE / NUMBA_CACHE_DIR)')
    kernel_cache.prepare()
    assert kernel_cache.compile_needed() is None


@contextlib.contextmanager
def _read_only_install(with_kernels: bool):
    """Yield (install, HOME, env, command of FORCES_SCRIPT) of a read-only copy of the package."""
    tmp = Path(tempfile.mkdtemp(prefix='rrrp_read_only_'))
    try:
        tmp.chmod(0o755)
        install = tmp / 'site'
        _copy_package(install, with_kernels=with_kernels)
        _make_read_only(install)
        home = tmp / 'home'
        home.mkdir()
        home.chmod(0o777)
        env = _clean_env(HOME=str(home), PYTHONPATH=str(install), PYTHONDONTWRITEBYTECODE='1')
        command = _read_only_command(install, [sys.executable, '-c', FORCES_SCRIPT])
        yield install, home, env, command
    finally:
        for root, _, _ in os.walk(tmp):
            os.chmod(root, 0o755)
        shutil.rmtree(tmp, ignore_errors=True)


def test_a_read_only_install_loads_its_prebuilt_kernels_and_writes_nothing():
    _prebuilt()
    with _read_only_install(with_kernels=True) as (install, home, env, command):
        result = json.loads(_run('', env, cwd=home, command=command).stdout)
        assert result['needed'] is None
        assert Path(result['directory']) == (install / 'rrrp_dynamics' / '_kernels'
                                             / kernel_cache.cache_key())
        assert not [p for p in home.rglob('*') if p.is_file()], 'wrote into HOME'
        np.testing.assert_allclose(result['stream'][0], _cached_forces()[0][0], rtol=0,
                                   atol=1e-12)


def test_a_second_copy_of_the_same_sources_loads_the_build_of_the_first(tmp_path):
    """A source tree first on sys.path, its colcon install after it: the install's build."""
    _prebuilt()
    source, install = tmp_path / 'src', tmp_path / 'site'
    _copy_package(source, with_kernels=False)
    _copy_package(install, with_kernels=True)
    env = _clean_env(HOME=str(tmp_path), PYTHONDONTWRITEBYTECODE='1',
                     PYTHONPATH=os.pathsep.join([str(source), str(install)]))
    result = json.loads(_run(FORCES_SCRIPT, env, cwd=tmp_path).stdout)
    assert result['needed'] is None
    assert Path(result['directory']) == (install / 'rrrp_dynamics' / '_kernels'
                                         / kernel_cache.cache_key())
    assert not (source / 'rrrp_dynamics' / '_kernels').exists()
    np.testing.assert_allclose(result['batch'], _cached_forces()[1], rtol=0, atol=1e-12)


def _cached_forces():
    """Return the forces of FORCES_SCRIPT from this process (its kernels from the cache)."""
    namespace = {}
    exec(FORCES_SCRIPT.split('needed = ')[0], namespace)      # the imports and table()
    rows = namespace['table']()
    dyn = dynamics.InverseDynamics()
    stream = np.array([dyn.solve(*row).actuator_forces for row in rows])
    batch = dynamics.InverseDynamics().solve_batch(*(np.array(c) for c in zip(*rows)),
                                                   threads=2).actuator_forces
    return stream, batch


@cold_compile
def test_a_read_only_install_without_kernels_compiles_into_the_user_cache_as_the_jit():
    """
    Without prebuilt kernels a read-only install compiles into $HOME/.cache.

    The fresh compile there is the JIT path; its forces equal those of the kernels this
    process loaded from its cache to 1e-12 N, along a stream and in a batch.
    """
    with _read_only_install(with_kernels=False) as (install, home, env, command):
        runs = [json.loads(_run('', env, cwd=home, command=command).stdout)
                for _ in range(2)]
        user_cache = home / '.cache' / 'rrrp_dynamics' / kernel_cache.cache_key()
        assert runs[0]['needed'] is not None and runs[1]['needed'] is None
        assert Path(runs[0]['directory']) == user_cache
        manifest = json.loads((user_cache / 'manifest.json').read_text())
        assert manifest['cpu'] == kernel_cache.host_cpu()
        assert set(manifest['kernels']) == {k.__name__ for k in kernel_cache.ENTRIES}
        assert not list(install.rglob('*.nb*')), 'numba wrote beside the read-only sources'
        stream, batch = _cached_forces()
        np.testing.assert_allclose(np.array(runs[0]['stream']), stream, rtol=0, atol=1e-12)
        np.testing.assert_allclose(np.array(runs[0]['batch']), batch, rtol=0, atol=1e-12)
        np.testing.assert_allclose(np.array(runs[1]['stream']), stream, rtol=0, atol=1e-12)


FALLBACK_SCRIPT = """
import warnings
from numba.core import caching
del caching._CacheLocator                      # a numba whose internals differ
from rrrp_dynamics import kernel_cache
with warnings.catch_warnings(record=True) as caught:
    warnings.simplefilter('always')
    twice = kernel_cache.entry('float64(float64)')(lambda x: 2.0 * x)
    thrice = kernel_cache.entry('float64(float64)')(lambda x: 3.0 * x)
    print(twice(1.5), thrice(1.5))
print(len(caught), caught[0].message if caught else '')
"""


def test_numba_internals_that_differ_fall_back_to_numbas_cache_with_one_warning(tmp_path):
    script = tmp_path / 'fallback.py'            # a file: numba's cache needs the source's
    script.write_text(FALLBACK_SCRIPT, encoding='utf-8')
    env = _clean_env(NUMBA_CACHE_DIR=str(tmp_path / 'cache'))
    lines = _run('', env, cwd=tmp_path, command=[sys.executable, str(script)]).stdout
    lines = lines.splitlines()
    assert lines[0] == '3.0 4.5'
    count, message = lines[1].split(' ', 1)
    assert count == '1' and "numba's own cache" in message


@cold_compile
def test_the_node_says_it_compiles_on_an_empty_cache_then_gets_ready(tmp_path):
    env = dict(rh.subprocess_env(DOMAIN_ID), RRRP_KERNEL_CACHE=str(tmp_path / 'cache'))
    for start in ('cold', 'warm'):
        log = tmp_path / f'{start}.log'
        with open(log, 'wb') as stream:
            process = subprocess.Popen([rh.node_script()], stdout=stream,
                                       stderr=subprocess.STDOUT, env=env)
        try:
            rh.wait_ready(process, log)
        finally:
            process.send_signal(2)
            process.wait(timeout=rh.TIMEOUT)
        lines = log.read_text().splitlines()
        ready = next(i for i, line in enumerate(lines) if ']: ready:' in line)
        compiling = [i for i, line in enumerate(lines) if 'compiling the core kernels' in line]
        if start == 'cold':
            assert compiling and compiling[0] < ready, lines
            assert any('core kernels compiled in' in line for line in lines[:ready])
        else:
            assert not compiling, lines
        assert sum('ready' in line for line in lines) == 1, lines


def test_compile_check_says_whether_they_are_compiled(tmp_path):
    env = _clean_env(RRRP_KERNEL_CACHE=str(tmp_path))
    command = [sys.executable, '-m', 'rrrp_dynamics.cli', 'compile', '--check']
    done = subprocess.run(command, env=env, capture_output=True, text=True, timeout=120)
    assert done.returncode == 1 and 'need a compile' in done.stdout
    assert not list(tmp_path.rglob('*.nbi'))


def test_a_manifest_of_another_cpu_is_a_compile_with_its_reason(tmp_path, monkeypatch):
    monkeypatch.setenv('RRRP_KERNEL_CACHE', str(tmp_path))
    monkeypatch.setattr(kernel_cache._state, 'directory', None)
    directory = kernel_cache.cache_directory()
    assert directory == tmp_path / kernel_cache.cache_key()
    directory.mkdir()
    manifest = {'key': kernel_cache.cache_key(), 'cpu': {'name': 'other', 'features': ''},
                'kernels': {k.__name__: 1.0 for k in kernel_cache.ENTRIES}}
    (directory / 'manifest.json').write_text(json.dumps(manifest))
    assert 'built for the CPU other' in kernel_cache.compile_needed()
    manifest['cpu'] = kernel_cache.host_cpu()
    (directory / 'manifest.json').write_text(json.dumps(manifest))
    assert kernel_cache.compile_needed() is None
