"""Compiling the simulator's 1 ms step with numba, from its one Python definition.

The plant step (:mod:`clutchcal.sim.plant`), the supervisor (:mod:`clutchcal.sim.control`,
:mod:`clutchcal.sim.gearbox`) and the engine and motor maps (:mod:`clutchcal.sim.powertrain`) are written once, as
plain Python functions over float64 arrays and scalars. Called as they are, they are
the Python reference; :func:`compiled` returns the numba-compiled twin of one of them.

The twin is compiled from a copy of the function bound to a copy of its module's
namespace in which every other simulator function is replaced by its compiled twin, so
compiled code calls compiled code while the module's own names stay pure Python (the
reference never calls machine code). numba is imported on first use only, so importing
clutchcal does not import it. The machine code is cached beside the package (or in
numba's user cache), so only the first run after an install compiles (about 15 s);
numba's cache knows only the file of the function it compiled, so the cache key of
:func:`~clutchcal.sim.plant.run` also holds a hash of all these modules' source: an
edit to the supervisor recompiles the loop that inlines it.
"""

from __future__ import annotations

import hashlib
import importlib
import threading
import types

_JIT = {"nogil": True, "fastmath": False, "error_model": "numpy"}
#: The functions called from Python, which get a cache.
ENTRY_POINTS = ("run",)

#: The functions that run compiled, by module (every one may call any other).
FUNCTIONS = {
    "clutchcal.sim.powertrain": ("wot", "friction", "indicated_max", "load_for",
                                 "motor_limit"),
    "clutchcal.sim.gearbox": ("schedule", "transmission", "dct_shift_step",
                              "amt_shift_step", "amt_torque_factor"),
    "clutchcal.sim.control": ("sup_step", "driving_state", "update_mode",
                              "engine_speed_control", "motor_speed_control",
                              "engine_clutch"),
    "clutchcal.sim.plant": ("run", "pgs", "interp_bp"),
}

_lock = threading.Lock()
_compiled: dict[str, object] = {}


def compiled(name: str):
    """The compiled twin of the simulator function ``name`` (compiled on first use)."""
    with _lock:
        if not _compiled:
            _build()
    return _compiled[name]


def _build() -> None:
    from numba import njit
    from numba.core.caching import FunctionCache

    mods = {m: importlib.import_module(m) for m in FUNCTIONS}
    digest = hashlib.sha256()
    for mod in mods.values():
        with open(mod.__file__, "rb") as f:
            digest.update(f.read())
    source_hash = digest.hexdigest()

    class SourceCache(FunctionCache):
        def _index_key(self, sig, codegen):
            return super()._index_key(sig, codegen) + (source_hash,)

    spaces = {m: dict(vars(mod)) for m, mod in mods.items()}
    for m, names in FUNCTIONS.items():
        for name in names:
            f = getattr(mods[m], name)
            twin = types.FunctionType(f.__code__, spaces[m], f.__name__, f.__defaults__,
                                      f.__closure__)
            twin.__qualname__ = f.__qualname__
            twin.__module__ = f.__module__
            disp = njit(**_JIT)(twin)
            if name in ENTRY_POINTS:
                disp._cache = SourceCache(disp.py_func)
            _compiled[name] = disp
    # every namespace sees every compiled function under the name it uses
    for m, space in spaces.items():
        for key, value in list(space.items()):
            if isinstance(value, types.FunctionType) and value.__name__ in _compiled \
                    and value.__module__ in FUNCTIONS:
                space[key] = _compiled[value.__name__]
