"""Online estimation of the soil and the dynamic pressure term (pure core, no ROS imports).

An unscented Kalman filter (filterpy) over the dynamic pressure-sinkage model of Irani (2011),
split along its seams:

* :mod:`.measurement`: the wheel-soil measurement model (named state blocks: soil, ripple,
  offsets, eta, sinkage when not measured), h(x) from the same kernel as
  :func:`terra_ros.core.model.force_parts`, the typed :class:`Measurement`;
* :mod:`.driver`: gating, block averaging, the filterpy ``predict``/``update(z, R, hx)``
  step on the channels present, soil-change handling, health (:class:`OnlineEstimator`);
* :mod:`.options`: the options in groups (:class:`EstimatorParams`);
* :mod:`.offline`: whole arrays, the slip sweep, observability.

The sample record and channel names live in :mod:`terra_ros.core.samples`.
See docs/estimator.md.
"""
from ..samples import CHANNELS, FORCE_CHANNELS, Sample
from .driver import (MEAS_CHANNELS, Estimate, OnlineEstimator, SourceError, UpdateResult,
                     check_channels)
from .measurement import (ESTIMATE_NAMES, ESTIMATE_UNITS, Measurement, MeasurementModel,
                          Processing, StateLayout, soil_forces)
from .offline import ArrayFeed, estimate_arrays, measured_channels, observability, simulate_slip_sweep
from .options import GROUPS, EstimatorParams

_Processing = Processing          # earlier private name, still importable

__all__ = ["CHANNELS", "FORCE_CHANNELS", "MEAS_CHANNELS", "Sample", "Estimate", "OnlineEstimator",
           "SourceError", "UpdateResult", "check_channels", "ESTIMATE_NAMES", "ESTIMATE_UNITS",
           "Measurement", "MeasurementModel", "Processing", "StateLayout", "soil_forces",
           "ArrayFeed", "estimate_arrays", "measured_channels", "observability", "simulate_slip_sweep",
           "GROUPS", "EstimatorParams"]
