"""Compiling the simulator's 1 ms step with numba, from its one Python definition.

The plant step (:mod:`clutchcal.sim.plant`), the supervisor (:mod:`clutchcal.sim.control`)
and the engine and motor maps (:mod:`clutchcal.sim.powertrain`) are written once, as
plain Python functions over float64 arrays and scalars. Called as they are, they are
the Python reference; :func:`compiled` returns the numba-compiled twin of one of them.

The twin is compiled from a copy of the function bound to a copy of its module's
namespace in which every other simulator function is replaced by its compiled twin, so
compiled code calls compiled code while the module's own names stay pure Python (the
reference never calls machine code). numba is imported on first use only, so importing
clutchcal does not import it; ``cache=True`` keeps the machine code beside the package
(or in numba's user cache), so only the first run after an install compiles.
"""

from __future__ import annotations

import importlib
import threading
import types

_JIT = {"cache": True, "nogil": True, "fastmath": False, "error_model": "numpy"}

#: The functions that run compiled, by module (every one may call any other).
FUNCTIONS = {
    "clutchcal.sim.powertrain": ("wot", "friction", "indicated_max", "load_for",
                                 "motor_limit"),
    "clutchcal.sim.control": ("sup_step", "driving_state", "update_mode",
                              "engine_speed_control", "motor_speed_control", "schedule",
                              "engine_clutch", "transmission", "dct_shift_step",
                              "amt_shift_step", "amt_torque_factor"),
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

    mods = {m: importlib.import_module(m) for m in FUNCTIONS}
    spaces = {m: dict(vars(mod)) for m, mod in mods.items()}
    for m, names in FUNCTIONS.items():
        for name in names:
            f = getattr(mods[m], name)
            twin = types.FunctionType(f.__code__, spaces[m], f.__name__, f.__defaults__,
                                      f.__closure__)
            twin.__qualname__ = f.__qualname__
            twin.__module__ = f.__module__
            _compiled[name] = njit(**_JIT)(twin)
    # every namespace sees every compiled function under the name it uses
    for m, space in spaces.items():
        for key, value in list(space.items()):
            if isinstance(value, types.FunctionType) and value.__name__ in _compiled \
                    and value.__module__ in FUNCTIONS:
                space[key] = _compiled[value.__name__]
