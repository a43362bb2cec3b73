"""InnovationStats (core/estimator/innovations.py): the signature of each kind of misfit."""
from __future__ import annotations

import math
import re

import numpy as np

from terra_ros.core.estimator.innovations import InnovationStats

DT = 0.02            # 50 Hz updates, as the estimator's 20 ms blocks
ALPHA = DT / 2.0


def _feed(u_by_channel: dict) -> InnovationStats:
    st = InnovationStats()
    n = len(next(iter(u_by_channel.values())))
    chans = tuple(u_by_channel)
    for k in range(n):
        st.add(chans, [u_by_channel[c][k] for c in chans], [1.0] * len(chans), ALPHA)
    return st


def test_each_signature_is_named_for_what_it_is():
    rng = np.random.default_rng(0)
    n = 3000
    t = np.arange(n) * DT
    st = _feed({"drawbar_pull_N": 4.0 + rng.normal(size=n),          # a bias
                "normal_force_N": 5.0 * rng.normal(size=n),           # white, too large
                "torque_Nm": 6.0 * np.sin(9.0 * t) + 0.3 * rng.normal(size=n)})  # a line at 9
    assert st.channel("drawbar_pull_N")["kind"] == "mean"
    assert st.channel("normal_force_N")["kind"] == "noise"
    tq = st.channel("torque_Nm")
    assert tq["kind"] == "fluctuation" and tq["lag1_corr"] > 0.9
    share, peak = st.spectrum_share("torque_Nm", DT, 9.0)
    assert share > 0.9 and abs(peak - 9.0) < 0.5
    share_off, _ = st.spectrum_share("torque_Nm", DT, 25.0)     # not at another frequency
    assert share_off < 0.1
    text = st.describe(DT, 9.0)
    parts = text.split("; ")
    tq_part = next(p for p in parts if p.startswith("torque innovations"))
    assert "fluctuating part" in tq_part and "biased" not in tq_part
    assert re.search(r"(9[0-9] %|100 %) of it within 15 % of the dynamic term's 9 rad/s", tq_part)
    assert re.search(r"peak at (8\.[6-9]\d*|9\.[0-4]\d*|9) rad/s", tq_part), tq_part
    assert any(p.startswith("drawbar pull") and "biased: the mean force model" in p for p in parts)
    assert any(p.startswith("normal force") and "declared noise is too small" in p for p in parts)


def test_a_well_described_channel_is_not_named():
    rng = np.random.default_rng(1)
    st = _feed({"drawbar_pull_N": rng.normal(size=2000), "torque_Nm": rng.normal(size=2000)})
    assert st.describe(DT, 9.0) == ""
    assert abs(st.channel("torque_Nm")["rms"] - 1.0) < 0.3


def test_bad_values_are_skipped_not_propagated():
    st = InnovationStats()
    st.add(("torque_Nm",), [math.nan], [1.0], ALPHA)
    st.add(("torque_Nm",), [1.0], [0.0], ALPHA)
    assert st.as_dict() == {}
    assert st.spectrum_share("torque_Nm", DT, 9.0) == (math.nan, math.nan) or \
        all(math.isnan(x) for x in st.spectrum_share("torque_Nm", DT, 9.0))
