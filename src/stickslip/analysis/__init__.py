"""Measured data: reading drilling logs, measuring their stick-slip, calibrating the model.

``Log.load(path)`` reads CSV/TSV, MATLAB (v5 and v7.3) and NetCDF/HDF5 files and finds the
channels by name (:mod:`.logs`); :func:`analyze` measures the severity (:mod:`.severity`);
:func:`calibrate` fits the bit-rock law and the string to the log (:mod:`.calibration`).
See ``docs/model.md`` §12 for every formula.
"""
from .calibration import CalibrationResult, calibrate
from .logs import CHANNELS, Log
from .severity import AnalysisResult, analyze

__all__ = ["CHANNELS", "Log", "analyze", "AnalysisResult", "calibrate", "CalibrationResult"]
