"""`terra-ros published` honours or refuses every option it is given (issue 15 item 8): the
refusals are one line with exit 2, before any simulation runs."""
from __future__ import annotations

import pytest

from terra_ros import cli


@pytest.mark.parametrize("argv, words", [
    (["--report", "--cell", "4.4", "0.5"], "--cell cannot be used with --report"),
    (["--report", "--params", "x.yaml"], "--params cannot be used with --report"),
    (["--report", "--raw"], "--raw cannot be used with --report"),
    (["--fit-yaml"], "--fit-yaml needs --report"),
    (["--out", "/tmp/never_written.md"], "--out needs --report"),
])
def test_options_the_report_cannot_honour_are_refused(capsys, tmp_path, argv, words):
    argv = [a.replace("/tmp/never_written.md", str(tmp_path / "r.md")) for a in argv]
    rc = cli.main(["published", *argv, "--no-cache"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and words in err and "\n" not in err, err
    assert not (tmp_path / "r.md").exists()


def test_report_options_are_declared_honoured():
    """The options --report does use are exactly these (a new option must be sorted into
    honoured or refused in check_options)."""
    from terra_ros.commands import published
    p = cli.build_parser(["published"])
    sub = next(a for a in p._actions if a.__class__.__name__ == "_SubParsersAction")
    dests = {a.dest for a in sub.choices["published"]._actions} - {"help"}
    honoured = {"report", "out", "fit_yaml", "no_cache", "workers"}
    refused = {"cell", "params", "raw"}
    assert dests == honoured | refused, dests
    assert callable(published.check_options)
