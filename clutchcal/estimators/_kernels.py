"""Compiled single-pass kernels of the fast paths (numba).

Each kernel runs one estimator of §3 over one segment (the per-sample states and the
C_i law: over the log) in a single pass: inputs read once, the output written once,
no temporaries. The discrete systems are the exact ZOH ones of the estimator modules
(coefficients computed there, cached); what the kernels replace is the way they were
run, ``scipy.signal.lfilter`` plus a dozen to two dozen numpy passes of glue per
estimator (products, ``np.where`` pairs, delayed copies, FIR sums), which cost most of
the estimate chain's time. Measured with ``python benchmarks/bench_estimate.py`` (1 h
at 1 kHz, README): the forward observer's order-2 recursion runs 5–7x faster here
than ``lfilter`` on the same coefficients, and the chain went from 12.6 to 28–43 M
samples/s.

- :func:`observer2`: the forward observer of eq. (15)–(20), its FIR part and its
  order-2 recursion (transposed direct form II, as ``lfilter`` runs it), and
  :func:`feedforward_form`, its feedforward form from its output;
- :func:`engaged_ratio`: the total ratio of the gear on the engaged shaft;
- :func:`balance`: the reverse balance of eq. (22)–(25) — momentum increments and
  torques, every input but the wheel speed ``D`` samples late — and its filter ``P^n``
  as ``n`` first-order stages;
- :func:`switched_first_order`: the combination of eq. (28) with its switched gain (the
  paper's row; clutchcal's delay-matched form is :mod:`._fusion_kernels`);
- :func:`scaling_inputs` and :func:`torque_constant_law`: the filtered inputs of the
  C_i law of eq. (26)–(27) over the idle-charging windows, and the law itself, held
  between its window samples;
- the per-sample states: :func:`reverse_mode_degraded`, :func:`idle_charging`;
- :func:`lfilter3`: ``scipy.signal.lfilter`` of 3 taps from rest, bit for bit (so the
  estimate path need not import ``scipy.signal``).

Tests hold every kernel to the per-sample Python references (1e-9 relative) or to
the numpy definitions (exactly), on random inputs. Arguments are contiguous float64
arrays (:func:`f64`; :data:`EMPTY` for an input the log lacks) and plain scalars;
``cache=True`` keeps the machine code beside this file (or in numba's user cache), so
only the first run after an install compiles (about 3 s).
"""

from __future__ import annotations

import threading

import numpy as np

_JIT = {"cache": True, "nogil": True, "fastmath": False, "error_model": "numpy"}

#: The kernels; each is compiled (or loaded from numba's cache) on first use, so that
#: importing clutchcal does not import numba (~0.5 s with its first cache load).
KERNELS = ("observer2", "engaged_ratio", "balance", "switched_first_order",
           "reverse_mode_degraded", "idle_charging", "torque_constant_law",
           "feedforward_form", "scaling_inputs", "lfilter3", "wheel_slip")


#: The "input not logged" arguments of the kernels (float64, bool).
EMPTY = np.empty(0)
EMPTY_MASK = np.empty(0, dtype=np.bool_)


#: The gear code of a NaN (or absurd) reported gear: unknown (not neutral).
GEAR_UNKNOWN = -999


def f64(x) -> np.ndarray:
    """``x`` as the contiguous float64 array the kernels take (no copy if it is one)."""
    return np.ascontiguousarray(x, dtype=np.float64)


#: Small functions the kernels call (compiled inline into them).
_HELPERS = ("_gear",)
_lock = threading.Lock()


def compile_lazily(g: dict, name: str, kernels, helpers, lock: threading.Lock):
    """Kernel ``name`` of the module whose globals are ``g``, compiled on first use
    (``_name`` jitted, ``helpers`` jitted inline into it) and cached there: the
    ``__getattr__`` of the kernel modules, so importing them does not import numba."""
    if name not in kernels:
        raise AttributeError(f"module {g['__name__']!r} has no attribute {name!r}")
    with lock:
        if name not in g:
            from numba import njit

            for h in helpers:
                if not hasattr(g[h], "py_func"):
                    g[h] = njit(inline="always", **_JIT)(g[h])
            g[name] = njit(**_JIT)(g["_" + name])
    return g[name]


def __getattr__(name: str):
    return compile_lazily(globals(), name, KERNELS, _HELPERS, _lock)


def _gear(x):
    """The reported gear as an integer, rounded half to even; NaN or absurd values
    -> :data:`GEAR_UNKNOWN` (-999)."""
    if not abs(x) <= 1e6:
        return -999
    return int(np.rint(x))


def _observer2(num1, u1, scale, num2, u2, den, zi, out):
    """``out = lfilter([1], den, N_1 (scale u_1) + N_2 u_2, zi)`` for ``len(den) == 3``.

    ``num1``, ``num2``: 3 taps each (zero-padded), zero prehistory; ``scale`` multiplies
    ``u1`` sample by sample (empty: 1); ``zi``: the 2 states of the transposed direct
    form (:func:`clutchcal.estimators.forward.forward_filter`).
    """
    if u2.shape[0] != u1.shape[0] or out.shape[0] != u1.shape[0]:
        raise ValueError("arrays of different lengths")
    n = u1.shape[0]
    scaled = scale.shape[0] == n
    a1, a2 = den[1] / den[0], den[2] / den[0]
    b10, b11, b12 = num1[0] / den[0], num1[1] / den[0], num1[2] / den[0]
    b20, b21, b22 = num2[0] / den[0], num2[1] / den[0], num2[2] / den[0]
    z0, z1 = zi[0], zi[1]
    p1, p2 = 0.0, 0.0          # u1[k-1], u1[k-2]
    q1, q2 = 0.0, 0.0          # u2[k-1], u2[k-2]
    for k in range(n):
        x1 = u1[k] * scale[k] if scaled else u1[k]
        x2 = u2[k]
        w = x1 * b10 + p1 * b11 + p2 * b12 + x2 * b20 + q1 * b21 + q2 * b22
        y = z0 + w
        z0 = z1 - y * a1
        z1 = -(y * a2)
        out[k] = y
        p2, p1 = p1, x1
        q2, q1 = q1, x2
    return out


def _engaged_ratio(mode, gear, wheel_speed, shaft1, shaft2, ratios, lut, mids1, mids2,
                  base, min_wheel_speed, out):
    """``out[k] = i_t i_f`` of :func:`clutchcal.estimators.modes.engaged_ratio`.

    ``mode`` int8 (0 neutral, 1/2 shaft), ``gear`` float64 (rounded half to even),
    ``shaft1``/``shaft2`` empty when not logged; ``lut``, ``mids1``, ``mids2``, ``base``
    from :func:`clutchcal.estimators.modes._ratio_tables`.
    """
    if (gear.shape[0] != mode.shape[0] or wheel_speed.shape[0] != mode.shape[0] or
            out.shape[0] != mode.shape[0]):
        raise ValueError("arrays of different lengths")
    n = mode.shape[0]
    ng = ratios.shape[0]
    nm = mids1.shape[0]
    nl = lut.shape[0]
    shafts = shaft1.shape[0] == n and shaft2.shape[0] == n
    for k in range(n):
        md = mode[k]
        if md == 0:
            out[k] = 1.0
            continue
        w = abs(wheel_speed[k])
        if shafts and w > min_wheel_speed:
            on2 = md == 2
            sh = abs(shaft2[k]) if on2 else abs(shaft1[k])
            code = base if on2 else 0
            for i in range(nm):
                thr = (mids2[i] if on2 else mids1[i]) * w
                if sh > thr:
                    code += 1
            out[k] = lut[min(code, nl - 1)]
        else:
            out[k] = ratios[min(max(_gear(gear[k]), 1), ng) - 1]
    return out


def _balance(motor_torque, motor_speed, wheel_speed, mode, ratio, shaft1, shaft2,
            road_grade, m_avg, d, motor_inertia, je1, je2, vehicle_inertia, wheel_radius,
            roll_gain, roll_speed, drag_gain, weight, dt, tau_min, tau_coef, order, dq, v):
    """The reverse balance of eq. (22)–(25), raw (``order = 0``) or filtered.

    Raw: ``dq[k] = J_v Δω̄_w / (i_t i_f) + J_m Δω_m + J_ec Δω_c`` [N m s] and ``v[k] =
    T_v(ω̄_w) / (i_t i_f) - T_m`` [N m] (``/(i_t i_f)`` and ``J_ec`` 0 in neutral), with
    ``ω̄_w`` the wheel speed averaged over the last ``m_avg`` samples (``ω_w[0]`` before
    the start) and every other input taken ``d`` samples late (its first value before
    the start). ``shaft1``/``shaft2`` empty: ``J_ec Δω_c = J_e (i_t i_f) Δω̄_w``;
    ``road_grade`` empty: level road. Road load of eq. (13): ``roll_gain = K_rr m g``,
    faded linearly below ``roll_speed``; ``drag_gain = ρ C_d A / 2``; ``weight = m g``.

    Filtered (``order = n >= 1``): ``dq[k] = P^n (Δq / dt + v)[k]``, ``P`` the stage
    ``x = a x + (1 - a) w``, ``a = exp(-n dt / τ)``, every stage at rest on ``v[0]``
    (:func:`clutchcal.estimators.derivative.balance_filter_reference`); ``v`` unused.
    The lag ``τ = max(tau_min, tau_coef R^(-2/3))`` follows the delayed sample's ratio
    ``R`` (``tau_min`` in neutral; :func:`clutchcal.estimators.reverse.filter_law`);
    the stages' states carry through each change, only the pole switches.
    """
    if (motor_torque.shape[0] != motor_speed.shape[0] or
            wheel_speed.shape[0] != motor_speed.shape[0] or
            mode.shape[0] != motor_speed.shape[0] or
            ratio.shape[0] != motor_speed.shape[0] or
            dq.shape[0] != motor_speed.shape[0]):
        raise ValueError("arrays of different lengths")
    n = motor_speed.shape[0]
    shafts = shaft1.shape[0] == n and shaft2.shape[0] == n
    graded = road_grade.shape[0] == n
    w0 = wheel_speed[0]
    inv_dt, inv_m, inv_roll = 1.0 / dt, 1.0 / m_avg, 1.0 / roll_speed  # no divides below
    nst = max(order, 1)
    pole_min = np.exp(-dt * nst / tau_min) if tau_min > 0 else 0.0
    pole_r = pole_min
    stages = np.zeros(nst)
    st0 = st1 = 0.0                        # the two stages of the default order, unrolled
    s = 0.0
    last_r, inv_r0 = np.nan, 0.0
    for k in range(n):
        j = k - d if k >= d else 0                 # the delayed sample
        md = mode[j]
        r = ratio[j]
        if r != last_r:                            # the ratio changes only with the gear
            last_r, inv_r0 = r, 1.0 / r
            tau = tau_coef * abs(r) ** (-2.0 / 3.0) if tau_coef > 0 else 0.0
            pole_r = np.exp(-dt * nst / tau) if tau > tau_min else pole_min
        inv_r = inv_r0 if md != 0 else 0.0
        pole = pole_r if md != 0 else pole_min
        gain = 1.0 - pole
        # momentum increment: wheel (m-sample average), motor, engaged input shaft
        acc = 0.0
        if k > 0:
            back = wheel_speed[k - m_avg] if k >= m_avg else w0
            dww = (wheel_speed[k] - back) * inv_m
            acc = dww * vehicle_inertia * inv_r
            if k >= d + 1:
                acc += (motor_speed[j] - motor_speed[j - 1]) * motor_inertia
                if shafts:
                    if md == 1:
                        acc += (shaft1[j] - shaft1[j - 1]) * je1
                    elif md == 2:
                        acc += (shaft2[j] - shaft2[j - 1]) * je2
            if not shafts:
                je = je1 if md == 1 else (je2 if md == 2 else 0.0)
                acc += je * r * dww
        # the window sum, running; summed afresh every 1024 samples (no drift)
        if k & 1023 == 0:
            s = 0.0
            for i in range(k - m_avg + 1, k + 1):
                s += wheel_speed[i] if i > 0 else w0
        else:
            s += wheel_speed[k] - (wheel_speed[k - m_avg] if k >= m_avg else w0)
        vx = wheel_radius * (s * inv_m)
        roll = vx * inv_roll
        roll = 1.0 if roll > 1.0 else (-1.0 if roll < -1.0 else roll)   # NaN stays NaN
        roll *= roll_gain
        if graded:
            th = road_grade[j]
            f = roll + drag_gain * vx * abs(vx)
            f = f + weight * np.sin(th) + roll * (np.cos(th) - 1.0)
        else:
            f = vx * drag_gain * abs(vx) + roll
        vk = wheel_radius * f * inv_r - motor_torque[j]
        if order == 0:
            dq[k] = acc
            v[k] = vk
            continue
        x = acc * inv_dt + vk
        if order == 2:
            if k == 0:
                st0 = st1 = vk
            st0 = pole * st0 + gain * x
            st1 = pole * st1 + gain * st0
            dq[k] = st1
            continue
        if k == 0:
            stages[:] = vk
        for i in range(order):
            x = pole * stages[i] + gain * x
            stages[i] = x
        dq[k] = x


def _switched_first_order(forward, reverse, lff, lfb, degraded, gains, dt, out):
    """Eq. (28) in the w-form of :mod:`clutchcal.estimators.combined`::

        T[k] = a_k T[k-1] + (1 - a_k) T_f[k] + a_k L_ff[k] (T_r[k] - T_r[k-1])

    ``a_k = exp(-L_fb[k] dt)`` (recomputed only where ``L_fb`` changes), ``T[-1] =
    T_f[0]``: the state is carried through every switch of the gains. The gains per
    sample are ``lff``, ``lfb``, or, when those are empty, ``gains = (L_ff, L_fb,
    L_ff degraded, L_fb degraded)`` switched by the mask ``degraded``.
    """
    n = forward.shape[0]
    arrays = lff.shape[0] == n
    if (reverse.shape[0] != n or out.shape[0] != n
            or (arrays and lfb.shape[0] != n) or (not arrays and degraded.shape[0] != n)):
        raise ValueError("arrays of different lengths")
    prev = forward[0]
    last = np.nan
    a = 0.0
    for k in range(n):
        if arrays:
            gf, gb = lff[k], lfb[k]
        elif degraded[k]:
            gf, gb = gains[2], gains[3]
        else:
            gf, gb = gains[0], gains[1]
        if gb != last:
            a = np.exp(-gb * dt)
            last = gb
        inc = (reverse[k] - reverse[k - 1]) * gf if k > 0 else 0.0
        prev = a * prev + (forward[k] * (1.0 - a) + inc * a)
        out[k] = prev
    return out


def _reverse_mode_degraded(gear, clutch1, clutch2, flag1, flag2, flag3, shifts, mode,
                           degraded, flags_only):
    """:func:`clutchcal.estimators.modes.reverse_mode` into ``mode`` (int8) and, when
    ``degraded`` is not empty, the mask of eq. (28)'s degraded gains before the hold:
    any flag above 0.5 (``flag*`` empty when not logged), a clutch engaged with an
    unknown gear (:func:`clutchcal.estimators.modes.unknown_gear`) or, with ``shifts``,
    a DCT shift (:func:`clutchcal.estimators.modes.shifting`). ``shifts`` < 0: the
    flags alone (the paper's condition; no unknown gear either). ``flags_only``, when
    not empty, receives the flags alone as well (both masks in one pass)."""
    if (clutch1.shape[0] != gear.shape[0] or clutch2.shape[0] != gear.shape[0] or
            mode.shape[0] != gear.shape[0]):
        raise ValueError("arrays of different lengths")
    n = gear.shape[0]
    flags = (flag1.shape[0] == n, flag2.shape[0] == n, flag3.shape[0] == n)
    want = degraded.shape[0] == n
    both = flags_only.shape[0] == n
    for k in range(n):
        g = _gear(gear[k])
        unknown = g == -999
        c1 = clutch1[k] > 0.5
        c2 = clutch2[k] > 0.5
        odd = (g & 1) == 1 or unknown
        md = (1 if c1 else 0) + (2 if c2 else 0)
        if md == 3:
            md = 1 if odd else 2
        if g <= 0 and not unknown:
            md = 0
        mode[k] = md
        if not want:
            continue
        dg = ((flags[0] and flag1[k] > 0.5) or (flags[1] and flag2[k] > 0.5)
              or (flags[2] and flag3[k] > 0.5))
        if both:
            flags_only[k] = dg
        if shifts >= 0 and not dg:
            dg = unknown and md != 0
        if shifts > 0 and not dg and g > 0:
            dg = (c1 and c2) or md == (2 if odd else 1)
        degraded[k] = dg


def _wheel_slip(wheel_speed, vehicle_speed, wheel_radius, ratio, min_speed, starts, stops,
                periods, dts, max_acc, out):
    """:func:`clutchcal.estimators.modes.wheel_slip` into ``out`` (bool): slip against
    ``vehicle_speed`` (empty: not logged), and the change of ``r_w ω_w`` over ``periods[i]``
    samples (``dts[i]`` apart) of segment ``starts[i]:stops[i]`` above ``max_acc``
    [m/s²] (the samples of that span marked)."""
    n = wheel_speed.shape[0]
    if out.shape[0] != n:
        raise ValueError("arrays of different lengths")
    has_v = vehicle_speed.shape[0] == n
    for k in range(n):
        s = False
        if has_v:
            v = vehicle_speed[k]
            dv = abs(wheel_radius * wheel_speed[k] - v)
            s = dv > ratio * max(abs(v), min_speed)
        out[k] = s
    for i in range(starts.shape[0]):
        a, b, m = starts[i], stops[i], periods[i]
        lim = max_acc * m * dts[i]      # |Δω_w| r_w / (m dt) > max_acc
        for k in range(a + m, b):
            if abs(wheel_speed[k] - wheel_speed[k - m]) * wheel_radius > lim:
                for j in range(k - m, k + 1):
                    out[j] = True
    return out


def _idle_charging(gear, clutch1, clutch2, state, engine_speed, engine_torque,
                   locked, running_speed, min_torque, out):
    """:func:`clutchcal.estimators.modes.idle_charging` into ``out`` (bool)."""
    if (clutch1.shape[0] != gear.shape[0] or clutch2.shape[0] != gear.shape[0] or
            state.shape[0] != gear.shape[0] or
            engine_speed.shape[0] != gear.shape[0] or
            engine_torque.shape[0] != gear.shape[0] or out.shape[0] != gear.shape[0]):
        raise ValueError("arrays of different lengths")
    for k in range(gear.shape[0]):
        out[k] = (_gear(gear[k]) == 0 and clutch1[k] < 0.5 and clutch2[k] < 0.5
                  and state[k] == locked and engine_speed[k] > running_speed
                  and engine_torque[k] > min_torque)
    return out


def _torque_constant_law(index, r, p, gain, dt, c0, out):
    """C_i[k] for every sample of ``out`` (the value used at sample k) [-].

    At the window samples ``index`` (ascending) C_i is updated exactly for ``r``, ``p``
    held over a sample (:mod:`clutchcal.estimators.scaling`)::

        C[k+1] = a C[k] + (1 - a) r / p,   a = exp(-γ_s p dt),  p >= 0

    with ``(1 - a) / p`` written ``γ_s dt (1 - e^-x) / x`` (``x = γ_s p dt``; 1 as
    ``x -> 0``); between window samples it holds. Returns the final C_i.
    """
    n = out.shape[0]
    if r.shape[0] != index.shape[0] or p.shape[0] != index.shape[0]:
        raise ValueError("arrays of different lengths")
    c = c0
    pos = 0
    for i in range(index.shape[0]):
        k = min(index[i], n - 1)
        for m in range(pos, k + 1):
            out[m] = c
        pos = k + 1
        pk = p[i] if p[i] > 0.0 else 0.0
        x = gain * pk * dt
        a = np.exp(-x)
        frac = -np.expm1(-x) / x if x > 1e-12 else 1.0
        c = a * c + gain * dt * frac * r[i]
    for m in range(pos, n):
        out[m] = c
    return c


def _feedforward_form(forward, torque, state, locked, num, den, tail, out):
    """``out = forward + (P/A) Δg``: the observer of eq. (17)–(20) from the plain one.

    ``Δg[k] = (T[k] - T[k-1])`` where neither sample is ``locked`` (else 0; a NaN
    torque stays NaN, as a product with 0 does), ``Δg[0] = 0``; ``P/A`` with ``num``
    and ``den`` (3 taps each, zero-padded) run like ``lfilter`` (transposed direct form
    II) from rest at the first increment and stopped ``tail`` samples after the last
    one of a burst, where it has decayed below 1e-16 of it (started again from rest
    at the next increment): the clutch slips for a few samples of a log, so the filter
    runs only there.
    """
    n = forward.shape[0]
    if torque.shape[0] != n or state.shape[0] != n or out.shape[0] != n:
        raise ValueError("arrays of different lengths")
    b0, b1, b2 = num[0] / den[0], num[1] / den[0], num[2] / den[0]
    a1, a2 = den[1] / den[0], den[2] / den[0]
    z0 = z1 = 0.0
    active = False
    quiet = 0
    for k in range(n):
        x = 0.0
        if k > 0:
            free = state[k] != locked and state[k - 1] != locked
            x = (torque[k] - torque[k - 1]) * (1.0 if free else 0.0)
        if x != 0.0:                      # (NaN too)
            active, quiet = True, 0
        elif active:
            quiet += 1
            if quiet >= tail:
                active, z0, z1 = False, 0.0, 0.0
        if not active:
            out[k] = forward[k]
            continue
        y = z0 + b0 * x
        z0 = z1 + x * b1 - y * a1
        z1 = x * b2 - y * a2
        out[k] = forward[k] + y
    return out


def _lfilter3(num, den, x, out):
    """``out = lfilter(num, den, x)`` from rest, ``num`` and ``den`` 3 taps each
    (zero-padded): transposed direct form II in the order of operations of scipy's
    ``lfilter`` (normalized by ``den[0]`` first), so the result is the same, bit for bit.
    """
    if out.shape[0] != x.shape[0]:
        raise ValueError("arrays of different lengths")
    b0, b1, b2 = num[0] / den[0], num[1] / den[0], num[2] / den[0]
    a1, a2 = den[1] / den[0], den[2] / den[0]
    z0 = z1 = 0.0
    for k in range(x.shape[0]):
        xk = x[k]
        y = z0 + b0 * xk
        z0 = z1 + xk * b1 - y * a1
        z1 = xk * b2 - y * a2
        out[k] = y
    return out


def _scaling_inputs(starts, stops, time, dt, engine_torque, engine_speed, motor_torque,
                    motor_speed, motor_inertia, engine_inertia, tau, settle, index, r, p):
    """``r``, ``p`` of :mod:`clutchcal.estimators.scaling` over the windows
    ``starts[i]:stops[i]``, into ``index``, ``r``, ``p``; returns how many samples.

    ``r = D[J_m ω_m + J_d ω_e] + P[-T_m]`` in one filter pass (as
    :func:`clutchcal.estimators.derivative.derivative_plus_lowpass`), ``p =
    P[T'_e,n]``, ``P`` the ZOH low-pass of ``tau`` restarted at rest on each window's
    first sample (``tau <= 0``: backward difference, no low-pass); samples of the first
    ``settle`` seconds of a window (by ``time``, or ``dt`` apart when ``time`` is
    empty) are left out.
    """
    timed = time.shape[0] > 0
    a = np.exp(-dt / tau) if tau > 0 else 0.0
    g = 1.0 - a
    inv_tau = 1.0 / tau if tau > 0 else 0.0
    m = 0
    for w in range(starts.shape[0]):
        s, e = starts[w], stops[w]
        t0 = time[s] if timed else 0.0
        q_prev = motor_inertia * motor_speed[s] + engine_inertia * engine_speed[s]
        xw = q_prev - tau * -motor_torque[s]       # the filters at rest on sample s
        xp = engine_torque[s]
        for k in range(s, e):
            q = motor_inertia * motor_speed[k] + engine_inertia * engine_speed[k]
            v = -motor_torque[k]
            if tau > 0:
                rk, pk = (q - xw) * inv_tau, xp
            else:
                rk, pk = ((q - q_prev) / dt if k > s else 0.0) + v, engine_torque[k]
            tt = time[k] if timed else (k - s) * dt
            if tt >= t0 + settle - 1e-9:
                index[m], r[m], p[m] = k, rk, pk
                m += 1
            xw = a * xw + g * (q - tau * v)
            xp = a * xp + g * engine_torque[k]
            q_prev = q
    return m
