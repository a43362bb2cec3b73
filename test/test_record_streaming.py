"""Streaming bag writing: BagWriter block by block gives write_bag's bytes, and a streamed
`record` (two passes, one simulated second at a time) gives the in-memory recording's bag."""
from __future__ import annotations

import hashlib
from dataclasses import replace
from pathlib import Path

import pytest

from terra_ros.commands.record import make_bag
from terra_ros.core import bagio
from terra_ros.core.config import contract_config_dict, load_config
from terra_ros.core.testbed import simulate

REPO = Path(__file__).resolve().parents[1]
GROUSER = load_config(REPO / "config" / "grouser_16x10.yaml")
SMOOTH = load_config(REPO / "config" / "smooth_wheel.yaml")


def _mcap_digest(bag: Path) -> str:
    (f,) = sorted(bag.glob("*.mcap"))
    return hashlib.sha256(f.read_bytes()).hexdigest()


@pytest.fixture(scope="module")
def block():
    cfg = replace(GROUSER, sensor=replace(GROUSER.sensor, enabled=True))
    return cfg, simulate(cfg, duration_s=2.5, seed=1)


def test_block_by_block_gives_the_same_bytes(block, tmp_path):
    cfg, blk = block
    declared = contract_config_dict(cfg)
    truth = {"note": "test"}
    # the same bag name in two directories: rosbag2 metadata names the .mcap after it
    bagio.write_bag(tmp_path / "one" / "bag", blk, declared, truth=truth)
    with bagio.BagWriter(tmp_path / "blocks" / "bag", declared, truth) as w:
        k = 0
        for n in (1, 37, 250, 1000, 711):        # tails shorter than a /sim/samples message
            w.write_block(blk.slice(slice(k, k + n)))
            k += n
        w.write_block(blk.slice(slice(k, None)))
    assert w.samples == len(blk)
    assert _mcap_digest(tmp_path / "one" / "bag") == _mcap_digest(tmp_path / "blocks" / "bag")
    back = bagio.read_bag(tmp_path / "blocks" / "bag")
    assert len(back) == len(blk)


def test_writer_errors_leave_no_bag_and_keep_an_existing_one(block, tmp_path):
    cfg, blk = block
    declared = contract_config_dict(cfg)
    with pytest.raises(bagio.BagError, match="empty"):
        bagio.BagWriter(tmp_path / "empty", declared).close()
    assert not (tmp_path / "empty").exists()
    bagio.write_bag(tmp_path / "keep", blk.slice(slice(0, 50)), declared)
    before = _mcap_digest(tmp_path / "keep")
    with pytest.raises(bagio.BagError, match="increase strictly"):
        with bagio.BagWriter(tmp_path / "keep", declared, overwrite=True) as w:
            w.write_block(blk.slice(slice(100, 200)))
            w.write_block(blk.slice(slice(150, 250)))     # goes back in time
    assert _mcap_digest(tmp_path / "keep") == before
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []


def test_streamed_record_equals_the_in_memory_one(tmp_path):
    kw = dict(duration_s=6.3, seed=4, settle_s=0.55, decimate=3, slip_steps=[0.2, 0.4],
              step_every_s=3.0)
    a = make_bag(SMOOTH, tmp_path / "mem" / "bag", stream=False, **kw)
    b = make_bag(SMOOTH, tmp_path / "str" / "bag", stream=True, **kw)
    assert (a["samples"], a["duration_s"]) == (b["samples"], b["duration_s"])
    ma = list(bagio.iter_bag_messages(tmp_path / "mem" / "bag"))
    mb = list(bagio.iter_bag_messages(tmp_path / "str" / "bag"))
    assert len(ma) == len(mb) > 4 * 2000
    assert [m for m in ma if m[0] != bagio.SIM_TRUTH] == [m for m in mb if m[0] != bagio.SIM_TRUTH]
    ta = bagio.read_bag(tmp_path / "mem" / "bag").truth
    tb = bagio.read_bag(tmp_path / "str" / "bag").truth
    assert ta["segments"] == tb["segments"]
    for sa, sb in zip(ta["steady_state"], tb["steady_state"], strict=True):
        for key, va in sa.items():
            assert sb[key] == pytest.approx(va, rel=1e-12, abs=1e-15), key
