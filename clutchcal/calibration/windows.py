"""Where a log can calibrate what: engine clutch open, idle charging in neutral.

The engine clutch state comes from ``engine_clutch_state`` when the log has it, and is
otherwise derived from the speeds across the clutch (DESIGN.md, "windows"): locked
while the engine and motor turn together, open while they differ and the actuator map
says the clutch carries nothing (``clutch_torque_nominal``, when logged). Without a
capacity signal, slipping cannot be told from open by speeds alone; such windows are
marked as derived in the fit's ``computed_from``.
"""

from __future__ import annotations

import numpy as np

from clutchcal.errors import MissingSignalsError
from clutchcal.signals import CLUTCH_LOCKED, CLUTCH_OPEN, CLUTCH_SLIPPING, Log, runs

#: Speed difference across the engine clutch below which it counts as locked [rad/s].
SLIP_TOLERANCE = 3.0
#: Engine speed below which the engine counts as stopped [rad/s] (~190 rpm).
ENGINE_STOPPED = 20.0
#: Nominal clutch capacity below which the clutch counts as open [N m].
OPEN_CAPACITY = 1.0


def clutch_state(log: Log, *, slip_tolerance: float = SLIP_TOLERANCE
                 ) -> tuple[np.ndarray, str]:
    """Engine clutch state per sample (0 open, 1 slipping, 2 locked) and its origin.

    Parameters
    ----------
    log
        Needs ``engine_clutch_state``, or ``engine_speed`` and ``motor_speed``
        (``clutch_torque_nominal`` optional).
    slip_tolerance
        |ω_e − ω_m| below which a running engine is locked to the motor [rad/s].

    Returns
    -------
    state : (n,) int array
    origin : ``"engine_clutch_state"`` or a description of the derivation
    """
    if "engine_clutch_state" in log:
        return np.rint(log["engine_clutch_state"]).astype(np.int64), "engine_clutch_state"
    log.require(["engine_speed", "motor_speed"], needed_by="engine clutch windows")
    we, wm = log["engine_speed"], log["motor_speed"]
    slip = np.abs(we - wm)
    locked = (slip < slip_tolerance) & (we > ENGINE_STOPPED)
    apart = (slip >= slip_tolerance) | (we <= ENGINE_STOPPED)   # a stopped engine: not locked
    origin = "derived from engine_speed, motor_speed"
    if "clutch_torque_nominal" in log:
        carries = log["clutch_torque_nominal"] > OPEN_CAPACITY
        open_ = apart & ~carries
        origin += ", clutch_torque_nominal"
    else:
        open_ = apart
    state = np.full(len(log), CLUTCH_SLIPPING, dtype=np.int64)
    state[open_] = CLUTCH_OPEN
    state[locked] = CLUTCH_LOCKED
    return state, origin


def neutral(log: Log) -> tuple[np.ndarray, str]:
    """True where no torque passes the transmission clutches (eq. 25 holds).

    Both DCT clutches disengaged (``clutch1_engaged``, ``clutch2_engaged``) and, where
    logged, ``gear`` = 0; at least one of the two must be in the log.
    """
    parts, used = [], []
    if "clutch1_engaged" in log and "clutch2_engaged" in log:
        parts.append((log["clutch1_engaged"] < 0.5) & (log["clutch2_engaged"] < 0.5))
        used += ["clutch1_engaged", "clutch2_engaged"]
    if "gear" in log:
        parts.append(np.rint(log["gear"]) == 0)
        used.append("gear")
    if not parts:
        raise MissingSignalsError(["gear"], needed_by="the idle-charging (neutral) window",
                                  path=log.source)
    m = parts[0]
    for p in parts[1:]:
        m = m & p
    return m, ", ".join(used)


def trim(spans: list[tuple[int, int]], time: np.ndarray, *, start_guard: float = 0.0,
         end_guard: float = 0.0, min_duration: float = 0.0) -> list[tuple[int, int]]:
    """Spans shortened by guards at each end [s], keeping those still ``min_duration`` long."""
    out = []
    for i0, i1 in spans:
        t0, t1 = time[i0] + start_guard, time[i1 - 1] - end_guard
        j0 = int(np.searchsorted(time, t0 - 1e-9, side="left"))
        j1 = int(np.searchsorted(time, t1 + 1e-9, side="right"))
        if j1 > j0 and time[j1 - 1] - time[j0] >= min_duration:
            out.append((j0, j1))
    return out


def open_windows(log: Log, *, guard: float = 0.05, min_duration: float = 0.3
                 ) -> tuple[list[tuple[int, int]], str]:
    """Spans with the engine clutch fully open (§5.2), trimmed by ``guard`` [s]."""
    state, origin = clutch_state(log)
    spans = trim(runs(state == CLUTCH_OPEN, log.segments), log.time, start_guard=guard,
                 end_guard=guard, min_duration=min_duration)
    return spans, origin


def idle_charging_windows(log: Log, *, start_guard: float = 0.5, end_guard: float = 0.1,
                          min_duration: float = 0.5, min_engine_speed: float = ENGINE_STOPPED
                          ) -> tuple[list[tuple[int, int]], str]:
    """Spans of idle charging (§3.3): transmission in neutral, engine clutch locked,
    engine running; the first ``start_guard`` seconds after the clutch locks are left
    out (the engagement transient), as are the last ``end_guard``."""
    state, origin = clutch_state(log)
    n_mask, n_origin = neutral(log)
    m = n_mask & (state == CLUTCH_LOCKED)
    if "engine_speed" in log:
        m &= log["engine_speed"] > min_engine_speed
    spans = trim(runs(m, log.segments), log.time, start_guard=start_guard,
                 end_guard=end_guard, min_duration=min_duration)
    return spans, f"{origin}; neutral from {n_origin}"
