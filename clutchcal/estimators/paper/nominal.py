"""The baseline of Tables 4–5: the clutch torque "from the nominal engine torque".

``T̂_ec,n = C_i T'_e,n``: eq. (14) in steady state (``J_d ω̇_e`` neglected), with the
raw nominal engine torque ``T'_e,n`` of the engine ECU scaled by eq. (26).

- ``nominal_raw``: ``C_i = 1``, the ECU's number as it is;
- ``nominal_scaled``: ``C_i`` calibrated beforehand, as the paper did "for the sake of
  fair comparison" (§4.2): the calibration file's ``[engine] torque_constant`` when one
  is given, else the batch estimate from this log's idle-charging windows
  (:func:`~clutchcal.estimators.paper.scaling.batch_torque_constant`), else 1.

The inertia term is left out on purpose: eq. (14) solved with a differentiated engine
speed is the forward observer without its filter, and the table's first row is the
estimate that uses no engine dynamics at all. It is a gross estimate while the clutch
is open (the engine then drives only its own inertia); metrics evaluate every row on
the same window, where the clutch transmits torque.

The scaling itself, with the calibration file's offset, is
:func:`clutchcal.estimators.paper.scaling.corrected_engine_torque` (one definition for
every estimator).
"""
