"""Which colony engine runs: the compiled one (numba) when it can be imported, else numpy.

``engine`` (a planner parameter) is ``"auto"`` (compiled when available, numpy otherwise),
``"compiled"`` (compiled, an error if numba is missing) or ``"numpy"`` (always the numpy
engine).  numba is imported on the first compiled solve, not when this module is, so code
that never plans pays nothing for it; the kernels are cached on disk by numba
(``cache=True``: ``__pycache__`` beside :mod:`.colony_jit`, or ``NUMBA_CACHE_DIR``), so
only the first solve after an install (or after a change to ``colony_jit.py``) compiles.
"""

from __future__ import annotations

ENGINES = ("auto", "compiled", "numpy")

_kernels = None
_import_error: str | None = None
_wait_loading = None        # waits for a load started by load_in_background


def load_in_background(start) -> None:
    """Start loading the kernels concurrently: ``start(fn)`` runs ``fn`` (on a thread of the
    process shell; the core starts none) and returns a callable that waits for it to finish
    (and returns at once when called from that thread itself).  :func:`kernels` then waits
    for that load instead of starting its own."""
    global _wait_loading
    _wait_loading = start(_load)


def kernels():
    """The :mod:`.colony_jit` module with its kernels ready (loaded from numba's cache, or
    compiled, on the first call: a solve calls this before its time budget starts), or None
    when numba cannot be imported."""
    if _wait_loading is not None:
        _wait_loading()
    return _load()


def _load():
    global _kernels, _import_error
    if _kernels is None and _import_error is None:
        try:
            from . import colony_jit
        except ImportError as exc:      # numba absent (or broken): the numpy engine serves
            _import_error = f"{type(exc).__name__}: {exc}"
        else:
            _kernels = colony_jit
            try:
                _warm()
            except Exception as exc:    # a kernel that does not compile: the numpy engine serves
                _kernels, _import_error = None, f"kernels failed to build: {type(exc).__name__}: {exc}"
    return _kernels


def _warm() -> None:
    """One tiny compiled solve: every kernel is loaded or compiled for the argument types
    the planners pass (one signature each)."""
    import numpy as np

    from ..grid import OccupancyGrid
    from .colony import ColonySettings, run
    settings = ColonySettings(ants=2, iterations=2, engine="compiled", heuristic="geodesic", prune_paths=True)
    run(OccupancyGrid(np.zeros((3, 3), dtype=bool)), (0, 0), (2, 2), "cornercut", settings, np.random.default_rng(0))


def warm() -> bool:
    """Load or compile the kernels now (e.g. at install or start-up); False without numba."""
    return kernels() is not None


def available() -> bool:
    return kernels() is not None


def resolve(engine: str) -> str:
    """``"compiled"`` or ``"numpy"`` for a requested ``engine``; raises ValueError for an
    unknown name or for ``"compiled"`` without numba."""
    if engine not in ENGINES:
        raise ValueError(f"engine must be one of {', '.join(ENGINES)}, got {engine!r}")
    if engine == "numpy":
        return "numpy"
    if available():
        return "compiled"
    if engine == "compiled":
        raise ValueError(f"engine 'compiled' needs numba ({_import_error}); install the 'fast' extra "
                         "or use engine 'auto' / 'numpy'")
    return "numpy"
