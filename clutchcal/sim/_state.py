"""The supervisor's state, its codes and its commands, as the compiled step holds them.

The supervisor (:mod:`clutchcal.sim.control`, :mod:`clutchcal.sim.gearbox`) keeps its
state in an integer array (``S_*``: codes, gears, flags, counters) and a float array
(``F_*``: capacities, integrators, timers) and writes its commands into a float array
(``C_*``), so that numba runs it inside the plant's loop.
"""

from __future__ import annotations

import numpy as np

DT_CONTROL = 0.01
#: SOC modes (the trace's ``mode`` column).
CHARGE, NORMAL, DISCHARGE = 0, 1, 2
#: Engine clutch phases of the TCU (the trace's ``ec_phase`` column).
OPEN, STARTING, SYNCING, ENGAGING, LOCKED, RELEASING = 0, 1, 2, 3, 4, 5
#: Driving states.
STOP, BRAKE, COAST, LAUNCH, ACCEL = 0, 1, 2, 3, 4
#: Shift phases (the trace's ``shift`` column): DCT torque / inertia phase; AMT torque
#: out / synchronisation with both clutches open / on-coming clutch closing.
NO_SHIFT, TORQUE_PHASE, INERTIA_PHASE, AMT_CLOSE = 0, 1, 2, 3
#: engine clutch capacity [N m] at which the engine's slip target reaches zero
SLIP_ZERO_CAPACITY = 80.0

# integer state
(S_MODE, S_PHASE, S_GEAR, S_GEAR1, S_GEAR2, S_NEUTRAL, S_LAUNCHING, S_ENGINE_ON, S_FUEL,
 S_SHIFT, S_SHIFT_TO, S_SHIFT_FROM, S_TCS_TICKS) = range(13)
N_INT_STATE = 13
# float state
(F_EC_CAP, F_SPEED_I, F_MOTOR_I, F_TCS, F_ABS, F_OFF_TIMER, F_LOCK_TIMER,
 F_SHIFT_S) = range(8)
N_FLOAT_STATE = 8
# commands
(C_FUEL, C_LOAD, C_STARTER, C_MOTOR, C_EC, C_C1, C_C2, C_GEAR1, C_GEAR2, C_GEAR,
 C_BRAKE_FRONT, C_BRAKE_REAR, C_BRAKE_ACTIVE, C_ABS, C_TCS, C_MODE, C_PHASE,
 C_SHIFT) = range(18)
N_COMMANDS = 18


def initial_state(soc0: float) -> tuple[np.ndarray, np.ndarray]:
    """The supervisor's state at key-on: ``(integer state, float state)``."""
    si = np.zeros(N_INT_STATE, dtype=np.int64)
    sf = np.zeros(N_FLOAT_STATE)
    si[S_MODE] = CHARGE if soc0 < 0.30 else (DISCHARGE if soc0 > 0.80 else NORMAL)
    si[S_PHASE] = OPEN
    si[S_GEAR], si[S_GEAR1], si[S_GEAR2] = 1, 1, 2
    sf[F_TCS] = sf[F_ABS] = 1.0
    return si, sf

