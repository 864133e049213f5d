"""Preprocessing: smoothing, differentiation, resampling, trimming, alignment, current to torque."""

from payloadid.signal.align import align_pair, cut, find_lag, resample, trim
from payloadid.signal.filters import FILTERS, butter_lowpass, central_difference, moving_average, rloess, smooth
from payloadid.signal.prepare import Motion, SignalConfig, prepare, prepare_pair, split_halves

__all__ = [
    "FILTERS", "Motion", "SignalConfig", "align_pair", "butter_lowpass", "central_difference", "find_lag",
    "cut", "moving_average", "prepare", "prepare_pair", "resample", "rloess", "smooth", "split_halves", "trim",
]
