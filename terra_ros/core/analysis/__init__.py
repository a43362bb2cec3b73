"""Closing the loop on testbed data (issue 5): residuals of the declared model, their
diagnosis, a catalogue of candidate effects, selection on held-out data, and a report.

>>> from terra_ros.core.analysis import RunData, analyze, write_report
>>> data = RunData.from_bag(bagio.read_bag(path, sim=False))
>>> result = analyze(data, progress=print)
>>> write_report(result, "report_dir")

Only the declared configuration (/testbed/config) and the measurements are used.
"""
from .data import AnalysisError, RunData, apply_filter
from .report import to_json, write_report
from .select import DELTA_H, analyze

__all__ = ["AnalysisError", "RunData", "apply_filter", "analyze", "to_json", "write_report",
           "DELTA_H"]
