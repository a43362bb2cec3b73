"""`terra-ros estimate` streams the bag (issue 13 item 5): bagio.BagStream reads it MCAP chunk
by MCAP chunk, estimator.ArrayFeed takes the pieces; the result must be the one of the
whole-bag path (read_bag + estimate_arrays), and odd bags must still get read_bag's handling."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from terra_ros.cli import main
from terra_ros.core import bagio
from terra_ros.core.estimator import ArrayFeed, estimate_arrays, measured_channels
from terra_ros.core.samples import SAMPLE_FIELDS

REPO = Path(__file__).resolve().parents[1]
BUNDLED = ("smooth_W15_i050", "g16x10_W48_i035")


def _estimate_json(capsys, *argv) -> dict:
    assert main(["estimate", *map(str, argv), "--json", "--no-progress"]) == 0
    out = json.loads(capsys.readouterr().out)
    out.pop("realtime_factor")                # timings
    out.pop("realtime_factor_with_reading")
    return out


@pytest.mark.parametrize("name", BUNDLED)
def test_streamed_estimate_is_the_whole_bag_estimate(name, capsys, tmp_path):
    bag = REPO / "bags" / name
    stream = bagio.BagStream(bag)
    chunks = list(stream)
    assert len(chunks) > 1                    # really read in pieces
    whole = bagio.read_bag(bag, sim=False)
    for f in ("stamp_ns",) + SAMPLE_FIELDS:
        got = np.concatenate([c[f] for c in chunks])
        assert np.array_equal(got, getattr(whole, f), equal_nan=True), f
    assert stream.diagnostics == whole.diagnostics and stream.samples == len(whole)
    streamed = _estimate_json(capsys, bag, "--csv", tmp_path / "s.csv")
    in_memory = _estimate_json(capsys, bag, "--csv", tmp_path / "m.csv", "--no-stream")
    assert streamed == in_memory
    assert (tmp_path / "s.csv").read_bytes() == (tmp_path / "m.csv").read_bytes()
    assert not list(tmp_path.glob(".estimate_*"))        # the streamed CSV's temporary file


def test_pieces_of_any_size_give_the_same_numbers():
    bag = bagio.read_bag(REPO / "bags" / BUNDLED[1], sim=False)
    final, hist = estimate_arrays(bag.config, bag)
    cols = [np.asarray(getattr(bag, f)) for f in SAMPLE_FIELDS]
    feed = ArrayFeed(bag.config, measured_channels(bag))
    cuts = [0, 1, 7, 999, 4000, 4001, len(bag)]
    for a, b in zip(cuts, cuts[1:]):
        feed.feed([c[a:b] for c in cols])
    got, got_hist = feed.finish()
    assert got.values == final.values and got.t_s == final.t_s
    assert [e.values for e in got_hist] == [e.values for e in hist]


def test_truncated_and_corrupt_bags_keep_the_whole_bag_error(tmp_path, capsys):
    from test_bagio import _make_case              # the bad bags of test_bagio
    good = REPO / "bags" / BUNDLED[0]
    for case in ("truncated", "corrupt_chunk"):
        p = _make_case(case, good, tmp_path)
        with pytest.raises(bagio.NotStreamable):
            list(bagio.BagStream(p))
        assert main(["estimate", str(p), "--json", "--no-progress"]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "corrupt" in err[0], err


def test_a_channel_nan_only_at_the_start_is_read_whole(tmp_path, capsys):
    """Torque NaN in the first MCAP chunk, finite later: the whole-bag path counts it as
    measured (NaN samples rejected as faults); the stream must not decide from its first
    chunk, so the command gives the whole-bag result."""
    import dataclasses

    import yaml
    src = bagio.read_bag(REPO / "bags" / BUNDLED[0], sim=False)
    blk = src.as_block()
    tq = blk.torque_Nm.copy()
    tq[:3000] = np.nan
    out = tmp_path / "late_torque"
    bagio.write_bag(out, dataclasses.replace(blk, torque_Nm=tq), yaml.safe_load(src.config_yaml),
                    truth_samples=False)
    first = next(iter(bagio.BagStream(out)))
    assert np.all(np.isnan(first["torque_Nm"])) and len(first["t_s"]) < 3000
    streamed = _estimate_json(capsys, out)
    assert streamed == _estimate_json(capsys, out, "--no-stream")
    assert "torque_Nm" in streamed["channels"] and streamed["health"]["channel_faults"]


def test_the_compiled_record_walk_finds_the_records_the_python_walk_finds(monkeypatch):
    """Long bags walk the MCAP records with numba (mcap_walk); it must give the Python
    loop's arrays, and the stream the same samples either way."""
    from terra_ros.core import mcap_walk
    pytest.importorskip("numba")
    bag = REPO / "bags" / BUNDLED[0]
    data = next(bag.glob("*.mcap")).read_bytes()
    a = np.frombuffer(data, np.uint8)
    for start, end in ((8, len(a) - 8), (8, len(a) // 2)):      # whole file; cut mid-record
        py = mcap_walk.walk_records_python(a, start, end)
        jit = mcap_walk.walk_records(a, start, end, compiled=True)
        assert all(np.array_equal(x, y) for x, y in zip(py[:3], jit[:3])) and py[3] == jit[3]
    s_py, s_jit = bagio.BagStream(bag), bagio.BagStream(bag)
    s_jit.compiled_walk = True
    for x, y in zip(s_py, s_jit):
        assert all(np.array_equal(x[f], y[f], equal_nan=True) for f in x)


def _records_bytes(rng, lens) -> np.ndarray:
    """MCAP-like records (opcode, uint64 LE length, random body) of the given lengths."""
    out = bytearray()
    for n in lens:
        out += bytes([int(rng.integers(0, 16))]) + int(n).to_bytes(8, "little")
        out += rng.integers(0, 256, int(n), dtype=np.uint8).tobytes()
    return np.frombuffer(bytes(out), np.uint8)


def test_the_numpy_record_walk_finds_the_records_the_python_walk_finds(monkeypatch):
    """walk_records predicts repeating stretches with NumPy and checks every length: the
    Python walk's arrays on each chunk of two bags (config messages break the repetition at
    a fixed interval), and on made-up records: repeating, with a cycle, perturbed, random,
    a range ending mid-record or starting off a record."""
    from terra_ros.core import mcap_walk
    seen = []
    walk = mcap_walk.walk_records

    def both(a, start, end, compiled=False):
        got = walk(a, start, end, compiled=compiled)
        ref = mcap_walk.walk_records_python(a, start, end)
        seen.append(len(ref[0]))
        assert all(np.array_equal(x, y) and x.dtype == y.dtype for x, y in zip(ref[:3], got[:3]))
        assert ref[3] == got[3]
        return got

    monkeypatch.setattr(mcap_walk, "walk_records", both)
    for name in BUNDLED:
        for _ in bagio.BagStream(REPO / "bags" / name):
            pass
    assert max(seen) > 1000                       # chunks of thousands of records walked
    rng = np.random.default_rng(5)
    for trial in range(150):
        pattern = list(rng.integers(0, 60, int(rng.integers(1, 9))))
        every = int(rng.integers(2, 700))         # an odd record every `every` records
        n = int(rng.integers(0, 4000))
        lens = np.array([200 if k % every == every - 1 else pattern[k % len(pattern)]
                         for k in range(n)], np.int64)
        for _ in range(int(rng.integers(0, 3))):
            if n:
                lens[rng.integers(0, n)] = rng.integers(0, 60)
        if trial % 5 == 0:
            lens = rng.integers(0, 50, n)
        a = _records_bytes(rng, lens)
        for start, end in ((0, len(a)), (0, int(rng.integers(0, len(a) + 1))),
                           (int(rng.integers(0, 40)), len(a))):
            both(a, start, end, compiled=bool(trial % 3 == 0))


def test_byte_rows_are_the_gathered_bytes():
    """BagStream takes a topic's messages as rows of a sliding-window view: the bytes of
    the index gather it replaced, for any starts (regular, irregular, none)."""
    rng = np.random.default_rng(3)
    a = rng.integers(0, 256, 20000, dtype=np.uint8)
    for _ in range(50):
        w = int(rng.integers(1, 40))
        regular = np.cumsum(rng.choice([w + 3, w + 3, w + 60], size=int(rng.integers(0, 200))))
        for st in (regular[regular + w <= len(a)].astype(np.int64),
                   np.sort(rng.integers(0, len(a) - w, int(rng.integers(0, 200)))).astype(np.int64)):
            ref = a[st[:, None] + np.arange(w)]
            got = bagio._byte_rows(a, st, w)
            assert got.shape == ref.shape and got.dtype == ref.dtype and np.array_equal(got, ref)


def test_wheels_from_metadata_are_the_opened_bags(tmp_path):
    """`estimate` takes the wheels from metadata.yaml (no rosbags open); the same list as
    opening the bag, and a bag whose metadata does not parse still gets the one-line error."""
    for name in BUNDLED:
        bag = REPO / "bags" / name
        assert bagio.bag_wheels(bag, from_metadata=True) == bagio.bag_wheels(bag) == ["/"]
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "metadata.yaml").write_text("rosbag2_bagfile_information: [\n")
    with pytest.raises(bagio.BagError) as exc:
        bagio.bag_wheels(bad, from_metadata=True)
    assert len(str(exc.value).splitlines()) == 1


def test_a_declared_rate_the_stamps_contradict_is_corrected_with_a_diagnostic(tmp_path, capsys):
    """A source logging at 500 Hz that declares the testbed's 1 kHz: the stamps' rate is
    used (streamed and whole-bag alike, with the same diagnostic), so the estimates are
    those of the same data declared at 500 Hz -- not a ripple amplitude halved by blocks
    twice as long as the model of the averaging assumes."""
    from dataclasses import fields, replace
    from terra_ros.core import synth
    d = synth.SourceDraw("smooth", 80.0, 28.0, 0.036, 0.85, True, (1, -1, 1), 0.4, 15.0, 4)
    cfg, blk = synth.simulate_source(d, duration_s=6.0)
    keep = np.arange(0, len(blk.t_s), 2)
    half = replace(blk, **{f.name: np.asarray(getattr(blk, f.name))[keep] for f in fields(blk)
                           if np.ndim(getattr(blk, f.name)) == 1})
    doc = synth.contract_document(cfg, d)
    right = {**doc, "run": {**doc["run"], "sample_rate_Hz": 500.0}}
    wrong = {**doc, "run": {**doc["run"], "sample_rate_Hz": 1000.0}}
    b_right = synth.write_contract_bag(tmp_path / "right", half, right)
    b_wrong = synth.write_contract_bag(tmp_path / "wrong", half, wrong)
    stream = bagio.BagStream(b_wrong)
    list(stream)
    whole = bagio.read_bag(b_wrong)
    note = "run.sample_rate_Hz: declared 1000 Hz, the /wheel/wrench stamps give 500 Hz: 500 Hz used"
    assert note in stream.diagnostics and stream.diagnostics == whole.diagnostics
    assert stream.config.run.sample_rate_Hz == whole.config.run.sample_rate_Hz == 500.0
    assert not any("sample_rate_Hz" in x for x in bagio.read_bag(b_right).diagnostics)
    got, ref = _estimate_json(capsys, b_wrong), _estimate_json(capsys, b_right)
    assert note in got["diagnostics"]
    assert got["estimates"] == ref["estimates"]
    whole_json = _estimate_json(capsys, b_wrong, "--no-stream")
    assert whole_json["estimates"] == ref["estimates"]


def test_a_gap_in_the_stamps_is_named_by_both_readers(tmp_path):
    """0.3 s of samples missing (a paused logger) at 2.5 s: one diagnostic line, the same
    from the streamed and the whole-bag reader; short losses (2 periods) are not gaps."""
    from dataclasses import fields, replace
    from terra_ros.core import synth
    d = synth.SourceDraw("smooth", 80.0, 28.0, 0.036, 0.85, False, (1, 1, 1), 0.3, 15.0, 5)
    cfg, blk = synth.simulate_source(d, duration_s=5.0)
    t = blk.t_s - blk.t_s[0]
    keep = np.flatnonzero(((t < 2.5) | (t >= 2.8)) & (np.arange(len(t)) % 997 != 500))

    def cut(idx):
        return replace(blk, **{f.name: np.asarray(getattr(blk, f.name))[idx] for f in fields(blk)
                               if np.ndim(getattr(blk, f.name)) == 1})
    doc = synth.contract_document(cfg, d)
    bag = synth.write_contract_bag(tmp_path / "gap", cut(keep), doc)
    stream = bagio.BagStream(bag)
    list(stream)
    whole = bagio.read_bag(bag)
    lines = [x for x in whole.diagnostics if x.startswith("stamps:")]
    assert lines == ["stamps: 1 gap longer than 5 sample periods (the longest 0.301 s, "
                     "2.5 s after the first sample)"], whole.diagnostics
    assert stream.diagnostics == whole.diagnostics
    short = synth.write_contract_bag(tmp_path / "short", cut(np.flatnonzero(np.arange(len(t)) % 997 != 500)), doc)
    assert not any(x.startswith("stamps:") for x in bagio.read_bag(short).diagnostics)
