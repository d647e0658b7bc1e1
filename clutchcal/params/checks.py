"""The physical range of every parameter key: one definition, used when a file is
read (:mod:`.load`) and when a table is changed in code (:meth:`.tables.Params.with_observer`)."""

from __future__ import annotations

import math
from dataclasses import fields
from typing import Any

from clutchcal.errors import ParameterError

_POSITIVE = {
    "engine_inertia", "motor_inertia", "mass", "wheel_radius", "equivalent_inertia",
    "air_density", "forward_bandwidth", "forward_damping", "derivative_time_constant",
    "reverse_filter_time_constant", "reverse_filter_order", "shaft_stiffness",
    # [kalman]
    "engine_torque_noise", "motor_torque_noise", "wheel_torque_noise",
    "clutch_torque_rate", "locked_clutch_noise", "engine_error_std", "engine_error_time",
    "road_load_std", "road_load_time", "shift_torque_rate", "shift_start_std",
    "damper_speed_noise", "degraded_deweight", "wheel_noise_factor",
    "divergence_factor",
    # [modes]
    "lock_speed_tolerance", "engine_running_speed", "wheel_slip_ratio",
    "wheel_slip_min_speed", "max_road_acceleration", "dct_slip_threshold",
    "torque_bound_factor", "event_torque_threshold",
    # [kalman]
    "initial_clutch_torque_std", "pinned_twist_std", "neutral_torque_std",
    # [identify]
    "sensor_cutoff", "sensor_max_lag", "sensor_min_speed_change",
    "torque_constant_min_window", "shaft_band_low", "shaft_band_high", "timing_cutoff",
    "road_load_cutoff",
    # [health]
    "nis_doubtful", "nis_unusable", "gated_doubtful", "gated_unusable",
    "engine_side_doubtful", "engine_side_unusable", "out_of_bound_doubtful",
    "out_of_bound_unusable", "fallback_doubtful", "fallback_unusable",
    "disagreement_doubtful", "disagreement_unusable", "min_rate", "min_wheel_rate",
    "torque_constant_mismatch", "agreement_time", "latency_tolerance",
}
_NONNEGATIVE = {"rolling_resistance", "drag_area", "feedback_gain",
                "feedback_gain_degraded", "scaling_gain", "wheel_speed_period",
                "wheel_speed_latency", "degrade_in_shifts", "degraded_hold",
                "shaft_damping", "wheel_speed_resolution", "reverse_torque_noise",
                "paper_feedback_gain", "fusion_settle_tolerance", "fusion_gate",
                # [kalman]
                "degraded_load_factor", "engine_speed_std", "motor_speed_std",
                "wheel_speed_std", "nis_gate", "capacity_factor", "capacity_margin", "locked_crossover_time",
                "divergence_margin",
                # [modes]
                "min_lock_time", "open_capacity", "idle_min_torque", "idle_settle_time",
                "ratio_min_wheel_speed", "standstill_speed", "torque_bound",
                "torque_bound_margin",
                # [health]
                "uncalibrated_torque_constant_std"}


def number(value: Any, key: str, path: str) -> float:
    """``value`` as a finite float, else a :class:`ParameterError` naming ``key``."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ParameterError(f"{key} must be a number, got {value!r}", path=path)
    try:
        v = float(value)
    except OverflowError:  # a TOML integer beyond any float
        raise ParameterError(f"{key} must be finite, got an integer of "
                             f"{value.bit_length()} bits", path=path) from None
    if not math.isfinite(v):
        raise ParameterError(f"{key} must be finite, got {value!r}", path=path)
    return v


def check_value(key: str, v: float, path: str, section: str) -> None:
    """Check a value against its key's physical range (``_POSITIVE``, ``_NONNEGATIVE``)."""
    qual = f"[{section}] {key}"
    if key in _POSITIVE and v <= 0:
        raise ParameterError(f"{qual} must be > 0, got {v:g}", path=path)
    if key in _NONNEGATIVE and v < 0:
        raise ParameterError(f"{qual} must be >= 0, got {v:g}", path=path)
    if key == "feedforward_gain" and not 0 <= v <= 1:
        raise ParameterError(f"{qual} must be within [0, 1], got {v:g}", path=path)
    if key == "fusion_settle_tolerance" and not v < 1:
        raise ParameterError(f"{qual} must be below 1, got {v:g}", path=path)


def check_table(o: Any, section: str, path: str) -> None:
    """Validate every value of a table dataclass (``section`` names it in errors)."""
    for f in fields(o):
        check_value(f.name, number(getattr(o, f.name), f"[{section}] {f.name}", path), path,
                     section)


def check_observer(o: Any, path: str) -> None:
    """Validate an :class:`Observer` table (e.g. after gains were changed)."""
    check_table(o, "observer", path)
