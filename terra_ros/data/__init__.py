"""Published numbers from the thesis, one source of truth: ``thesis_tables.yaml``.

>>> from terra_ros.data import thesis_tables, rms_cells
>>> t = thesis_tables()                 # the YAML as printed (sinkage in mm, forces in N)
>>> cells = rms_cells("model")          # flat list of RMS cells in SI units (sinkage in m)

See the YAML header for the ERRATA 6 caveat (Table 5.2's drawbar-pull |Delta| column).
"""
from __future__ import annotations

from functools import lru_cache
from pathlib import Path

import yaml

DATA_DIR = Path(__file__).resolve().parent
TABLES_YAML = DATA_DIR / "thesis_tables.yaml"

#: printed key -> (contract channel name, factor to SI)
_SI = {"sinkage_mm": ("sinkage_m", 1e-3), "drawbar_pull_N": ("drawbar_pull_N", 1.0),
       "normal_force_N": ("normal_force_N", 1.0)}


@lru_cache(maxsize=1)
def _load() -> dict:
    return yaml.safe_load(TABLES_YAML.read_text())


def thesis_tables() -> dict:
    """The whole YAML document (a fresh copy; values as printed in the thesis)."""
    import copy
    return copy.deepcopy(_load())


def rms_cells(column: str = "model", tables=("4.3", "4.4", "4.5", "5.2")) -> list[dict]:
    """One dict per RMS cell of the given column (``model`` or ``experimental``), SI units.

    Keys: table, preset, normal_load_N, slip, eta, channel (contract name), value (SI),
    printed (as in the thesis), printed_unit.
    """
    if column not in ("model", "experimental"):
        raise ValueError("column must be 'model' or 'experimental'")
    out = []
    doc = _load()["rms_tables"]
    for tid in tables:
        tab = doc[tid]
        for key, values in tab[column].items():
            channel, factor = _SI[key]
            for slip, eta, v in zip(tab["slips"], tab["eta"], values):
                out.append({"table": tid, "preset": tab["preset"],
                            "normal_load_N": float(tab["normal_load_N"]), "slip": float(slip),
                            "eta": float(eta), "channel": channel, "value": float(v) * factor,
                            "printed": float(v), "printed_unit": key.rsplit("_", 1)[1]})
    return out
