"""
The compiled kernels and where they are kept: numba's cache, keyed by the kernels' sources.

The kernels that Python calls (``entry``: the IK kernel, the pipeline over rows and the
``direct`` solver's finish) are compiled by numba for one explicit signature each and kept
on disk.  numba's own cache sits beside each source file and is keyed by that one file, so
an edit of a file whose functions a kernel inlined went unnoticed, and an installed,
read-only package could not use a cache filled at install time.  Here every entry kernel is
kept in one directory whose name is a hash of all the kernel sources and of the Python,
numba and llvmlite versions (``cache_key``); any edit, upgrade or other interpreter gives
a new, empty directory, so stale code is never loaded.  The directory is, first that
applies:

1. ``RRRP_KERNEL_CACHE=DIR``: DIR/<key>;
2. ``NUMBA_CACHE_DIR=DIR`` (numba's own override): DIR/rrrp_dynamics/<key>;
3. the package's ``_kernels/<key>`` beside these sources, when it holds a build for this
   CPU (filled by ``rrrp-dynamics compile`` at install time: ``make venv``, ``colcon
   build``; read-only later is fine); else that of another copy of the package on sys.path
   that holds one (the same key is the same sources: a source tree beside its colcon
   install); else the package's own again, when it can be written;
4. the user's cache, ``$XDG_CACHE_HOME`` (default ~/.cache)/rrrp_dynamics/<key>.

A compile writes ``manifest.json`` there: the key, the versions, the CPU it was built for
(numba keys its entries by CPU too, and compiles again on another one) and each kernel's
compile time.  ``prepare`` tells, before anything is loaded, whether the kernels will load
or compile, and says why and for how long before a compile.

The cache classes live below numba's public API (numba.core.caching); ``entry`` checks what
it relies on and otherwise falls back to numba's own ``cache=True``, with one warning.

Core (no ROS): imports nothing of the package; numba.
"""
from __future__ import annotations

import hashlib
from importlib import metadata
import json
import os
from pathlib import Path
import platform
import sys
import time
from typing import Callable
import warnings

import numba
from numba import njit

PACKAGE_DIR = Path(__file__).resolve().parent
#: The modules whose code is compiled into the kernels (or shapes them: this one, the
#: kernels' argument types).
KERNEL_MODULES = ('rotation', 'model', 'system_layout', 'kernel_state', 'kinematics',
                  'newton_euler', 'regressor', 'kernel_cache', 'forward_kernels')
#: numba's options of every kernel.  Not numba's own cache: it keys a function by its own
#: file alone, so it would keep code inlined from a file edited since; the entry kernels are
#: cached whole (``entry``).
COMPILE_OPTIONS = {'error_model': 'numpy', 'fastmath': False}
#: The functions only kernels call: without the Python and C wrappers numba would compile
#: for each (less to compile; Python cannot call them, but their ``py_func`` can be).
INNER_OPTIONS = {**COMPILE_OPTIONS, 'no_cpython_wrapper': True, 'no_cfunc_wrapper': True}
MANIFEST = 'manifest.json'
#: A cold compile of every kernel on the project's 2-core machine (doc/performance.md), for
#: the estimate printed before a compile when no earlier compile here says better.
TYPICAL_COMPILE_SECONDS = 55

#: The entry kernels in the order they were defined (``entry`` adds them).
ENTRIES: list['EntryKernel'] = []


def cache_key() -> str:
    """Return the hash of the kernel sources and of the Python, numba, llvmlite versions."""
    if _state.key is None:
        digest = hashlib.sha256()
        for module in KERNEL_MODULES:
            digest.update(module.encode() + b'\0')
            digest.update((PACKAGE_DIR / f'{module}.py').read_bytes())
        digest.update(f'{sys.version}|{numba.__version__}|{_llvmlite_version()}'.encode())
        _state.key = digest.hexdigest()[:16]
    return _state.key


def host_cpu() -> dict:
    """Return the CPU numba compiles for: its target, name and features (numba's key)."""
    if _state.cpu is None:
        try:                                 # numba's own: what it keys its cache by
            from numba.core.registry import cpu_target
            triple, name, features = cpu_target.target_context.codegen().magic_tuple()
        except Exception:  # noqa: BLE001 — internals that differ: a coarser description
            triple, name, features = platform.machine(), platform.processor(), ''
        _state.cpu = {'target': triple, 'name': name, 'features': features}
    return _state.cpu


def _llvmlite_version() -> str:
    try:
        return metadata.version('llvmlite')
    except metadata.PackageNotFoundError:
        return '?'


def package_directory() -> Path:
    """Return the package's own directory for this key (where the install step compiles)."""
    return PACKAGE_DIR / '_kernels' / cache_key()


def cache_directory() -> Path:
    """Return the directory of this key's kernels (module docstring: which and why)."""
    if _state.directory is None:
        _state.directory = _choose_directory()
    return _state.directory


def _choose_directory() -> Path:
    own = os.environ.get('RRRP_KERNEL_CACHE')
    if own:
        return Path(own).expanduser().resolve() / cache_key()
    if numba.config.CACHE_DIR:
        return Path(numba.config.CACHE_DIR).expanduser().resolve() / 'rrrp_dynamics' / cache_key()
    package = package_directory()
    if _built_here(read_manifest(package)):
        return package
    for other in _other_copies():     # e.g. a source tree beside its colcon install
        if _built_here(read_manifest(other)):
            return other
    if _writable(package):
        return package
    base = Path(os.environ.get('XDG_CACHE_HOME') or Path.home() / '.cache')
    return base / 'rrrp_dynamics' / cache_key()


def _other_copies() -> list[Path]:
    """Return this key's directory in the other copies of the package on sys.path."""
    copies = []
    for entry in sys.path:
        try:
            directory = (Path(entry or '.') / 'rrrp_dynamics' / '_kernels').resolve()
        except OSError:
            continue
        if directory.parent != PACKAGE_DIR and directory / cache_key() not in copies:
            copies.append(directory / cache_key())
    return copies


def _writable(directory: Path) -> bool:
    """Tell whether directory exists or can be made, and a file can be written in it."""
    try:
        directory.mkdir(parents=True, exist_ok=True)
        probe = directory / f'.probe-{os.getpid()}'
        probe.write_bytes(b'')
        probe.unlink()
        return True
    except OSError:
        return False


def read_manifest(directory: Path) -> dict | None:
    """Return the manifest of a compile in directory, or None (none, or unreadable)."""
    try:
        manifest = json.loads((directory / MANIFEST).read_text(encoding='utf-8'))
    except (OSError, ValueError):
        return None
    return manifest if isinstance(manifest, dict) else None


def _built_here(manifest: dict | None) -> bool:
    """Tell whether the manifest is of every entry kernel, for this key and this CPU."""
    return (manifest is not None and manifest.get('key') == cache_key()
            and manifest.get('cpu') == host_cpu()
            and set(manifest.get('kernels', {})) >= {kernel.__name__ for kernel in ENTRIES})


def write_manifest(seconds: dict, compiled: bool) -> Path | None:
    """Record the kernels' build in cache_directory(); None when it cannot be written."""
    directory = cache_directory()
    manifest = {'key': cache_key(), 'cpu': host_cpu(), 'python': platform.python_version(),
                'numba': numba.__version__, 'llvmlite': _llvmlite_version(),
                'compiled': compiled,
                'kernels': {name: round(value, 2) for name, value in seconds.items()},
                'created': time.strftime('%Y-%m-%dT%H:%M:%S%z')}
    try:
        directory.mkdir(parents=True, exist_ok=True)
        temporary = directory / f'{MANIFEST}.{os.getpid()}'
        temporary.write_text(json.dumps(manifest, indent=1) + '\n', encoding='utf-8')
        temporary.replace(directory / MANIFEST)
    except OSError:
        return None
    return directory / MANIFEST


def compile_needed() -> str | None:
    """
    Say whether loading the kernels needs a compile, and why; None: they load.

    The reason names what is missing: no build at all (the first start after an install
    that did not compile), one for another CPU, or one of other sources or versions.
    """
    directory = cache_directory()
    manifest = read_manifest(directory)
    if _built_here(manifest):
        return None
    if manifest is not None and manifest.get('cpu') != host_cpu():
        built = manifest.get('cpu', {}).get('name', '?')
        return f'the kernels in {directory} were built for the CPU {built}, not this one'
    others = [d for d in directory.parent.glob('*') if d.name != directory.name
              and (d / MANIFEST).is_file()]
    if others:
        return ('the kernel sources or the numba version changed since the last build in '
                f'{directory.parent}')
    return 'none compiled yet for these sources on this machine'


def estimated_seconds() -> float:
    """Return what a compile of every kernel took here before, or TYPICAL_COMPILE_SECONDS."""
    for directory in (cache_directory().parent, package_directory().parent):
        for manifest_path in sorted(directory.glob(f'*/{MANIFEST}')):
            manifest = read_manifest(manifest_path.parent)
            if manifest and manifest.get('compiled') and manifest.get('cpu') == host_cpu():
                return float(sum(manifest['kernels'].values()))
    return TYPICAL_COMPILE_SECONDS


#: Compiled in a process of its own beside the others when a compile has two CPUs: the
#: largest kernel, which shares little with the rest.
SEPARATE_KERNEL = 'solve_rows'
#: What the separate process runs (it defines the entry kernels and compiles one).
_COMPILE_ONE = ('import sys; import rrrp_dynamics.dynamics; '
                'from rrrp_dynamics.kernel_cache import ENTRIES; '
                '[k.compiled() for k in ENTRIES if k.__name__ == sys.argv[1]]')


def prepare(report: Callable[[str], None] | None = None, jobs: int | None = None) -> dict:
    """
    Load every entry kernel, compiling what is missing; say so before a compile.

    Before a compile ``report`` (e.g. a logger's info) gets one line with the reason and
    the usual duration, then one a kernel.  With two CPUs or more (``jobs``, default the
    CPUs this process may use) SEPARATE_KERNEL compiles in a child process meanwhile,
    into the same cache, and is loaded from there.  Writes the manifest after a compile.
    Returns {kernel name: seconds}.
    """
    reason = compile_needed()
    if reason is not None and report is not None:
        report(f'compiling the core kernels ({reason}; about {estimated_seconds():.0f} s, '
               f'once: they are kept in {cache_directory()})')
    jobs = len(os.sched_getaffinity(0)) if jobs is None else jobs
    child = None
    seconds, start = {}, time.perf_counter()
    if reason is not None and jobs > 1:
        child = _start_separate_compile()
    # The child's kernel last: the others compile here meanwhile, not after waiting for it.
    order = sorted(ENTRIES, key=lambda kernel: child is not None
                   and kernel.__name__ == SEPARATE_KERNEL)
    for number, kernel in enumerate(order, 1):
        began, where = time.perf_counter(), ''
        if child is not None and kernel.__name__ == SEPARATE_KERNEL:
            began, where = start, ' (in a child process, beside the others)'
            if child.wait() != 0 and report is not None:
                report(f'the separate compile of {SEPARATE_KERNEL} failed (exit code '
                       f'{child.returncode}): compiling it here')
        kernel.compiled()
        seconds[kernel.__name__] = time.perf_counter() - began
        if reason is not None and report is not None:
            report(f'kernel {number}/{len(ENTRIES)} {kernel.__name__}: '
                   f'{seconds[kernel.__name__]:.1f} s{where}')
    if reason is not None:
        if write_manifest(seconds, compiled=True) is None and report is not None:
            report(f'could not write {cache_directory() / MANIFEST}: the next start '
                   'compiles again (set RRRP_KERNEL_CACHE to a writable directory)')
        elif report is not None:
            report(f'core kernels compiled in {time.perf_counter() - start:.1f} s')
        _remove_stale_builds()
    return seconds


def _remove_stale_builds():
    """Remove the package's builds of other keys (its own directory: old sources)."""
    import shutil
    if cache_directory() != package_directory():
        return                        # a shared cache may serve other installs: kept
    for other in package_directory().parent.iterdir():
        if other.is_dir() and other.name != cache_key():
            shutil.rmtree(other, ignore_errors=True)


def _start_separate_compile():
    """Start the child that compiles SEPARATE_KERNEL into this cache; None if it can't."""
    import subprocess
    env = dict(os.environ, RRRP_KERNEL_CACHE=str(cache_directory().parent))
    env['PYTHONPATH'] = os.pathsep.join(filter(None, [str(PACKAGE_DIR.parent),
                                                      env.get('PYTHONPATH')]))
    try:
        return subprocess.Popen([sys.executable, '-c', _COMPILE_ONE, SEPARATE_KERNEL],
                                env=env, stdin=subprocess.DEVNULL,
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    except OSError:
        return None


# ----- the cache below numba's public API ------------------------------------------------
class _State:
    key = None
    cpu = None
    directory = None
    fallback_warned = False
    save_warned = False
    cache_class = None


_state = _State()


def _cache_class():
    """Return numba's FunctionCache with our locator; None when its internals differ."""
    if _state.cache_class is not None:
        return _state.cache_class or None
    try:
        from numba.core import caching
        from numba.core.dispatcher import Dispatcher
        needed = (caching._CacheLocator, caching.CompileResultCacheImpl,
                  caching.FunctionCache)
        ok = (all(isinstance(c, type) for c in needed)
              and all(hasattr(caching._CacheLocator, name) for name in (
                  'ensure_cache_path', 'get_cache_path', 'get_source_stamp',
                  'get_disambiguator', 'from_function'))
              and hasattr(caching.CacheImpl, '_locator_classes')
              and hasattr(Dispatcher, 'disable_compile') and hasattr(Dispatcher, 'compile'))
    except (ImportError, AttributeError):
        ok = False
    if not ok:
        _state.cache_class = False
        return None

    class KernelLocator(caching._CacheLocator):
        """Every entry kernel in cache_directory(), stamped with cache_key()."""

        def __init__(self, py_func, py_file):
            self._lineno = py_func.__code__.co_firstlineno
            self._path = str(cache_directory())

        def ensure_cache_path(self):
            # No write probe (numba's): a prebuilt, read-only directory serves loads.
            os.makedirs(self._path, exist_ok=True)

        def get_cache_path(self):
            return self._path

        def get_source_stamp(self):
            return cache_key()

        def get_disambiguator(self):
            return str(self._lineno)

        @classmethod
        def from_function(cls, py_func, py_file):
            return cls(py_func, py_file)

    class KernelCacheImpl(caching.CompileResultCacheImpl):
        _locator_classes = [KernelLocator]

    class KernelCache(caching.FunctionCache):
        _impl_class = KernelCacheImpl

        def save_overload(self, sig, data):
            try:
                super().save_overload(sig, data)
            except OSError as err:        # read-only: this process keeps what it compiled
                if not _state.save_warned:
                    _state.save_warned = True
                    warnings.warn(f'rrrp_dynamics: cannot keep the compiled kernels in '
                                  f'{self.cache_path} ({err.strerror}); the next start '
                                  'compiles again (set RRRP_KERNEL_CACHE)', stacklevel=2)

    _state.cache_class = KernelCache
    return KernelCache


class EntryKernel:
    """
    A kernel called from Python: numba with an explicit signature, compiled when first used.

    Compiling (or loading from the kernel cache) at the first call instead of at the import
    keeps a process from loading the kernels it does not use; ``compiled()`` returns numba's
    dispatcher itself, for the hot path.
    """

    def __init__(self, signature, function, options):
        self.signature, self.py_func, self.options = signature, function, options
        self.__name__, self.__doc__ = function.__name__, function.__doc__
        self._dispatcher = None
        ENTRIES.append(self)

    def compiled(self):
        """Return the compiled kernel (compile it, or load it from the cache, first)."""
        if self._dispatcher is None:
            cache = _cache_class()
            if cache is None:
                if not _state.fallback_warned:
                    _state.fallback_warned = True
                    warnings.warn(f'rrrp_dynamics: numba {numba.__version__} lacks the cache '
                                  "internals the kernel cache uses: numba's own cache "
                                  '(beside the sources) instead', stacklevel=2)
                self._dispatcher = njit(self.signature, cache=True,
                                        **self.options)(self.py_func)
            else:
                dispatcher = njit(cache=False, **self.options)(self.py_func)
                dispatcher._cache = cache(self.py_func)
                dispatcher.compile(self.signature)
                dispatcher.disable_compile()     # this signature only, as njit(signature)
                self._dispatcher = dispatcher
        return self._dispatcher

    def __call__(self, *args):
        """Call the compiled kernel."""
        return self.compiled()(*args)


def entry(signature, **options):
    """Decorate a kernel that Python calls: an EntryKernel of this signature."""
    return lambda function: EntryKernel(signature, function, options)
