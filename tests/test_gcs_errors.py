"""GCS errors carry their exit code and report themselves, as click's exceptions do."""

from __future__ import annotations

import io
import sys

import pytest

import gcs
from agentd.errors import MissionError, UnreachableError
from agentd.transport.base import TransportError
from gcs.errors import BadInput, GcsError, GcsFailure, UsageError, as_gcs_error
from gcs.report import write_report


def test_each_error_knows_its_exit_code_and_how_it_is_reported() -> None:
    cases = [(UsageError("--polygon", "expected 3 points"), 2, "gcs nfz: error: --polygon: expected 3 points\n"),
             (GcsFailure("no vehicle answered"), 1, "gcs nfz: failed: no vehicle answered\n")]
    for error, code, text in cases:
        out = io.StringIO()
        assert error.show("nfz", file=out) == code == error.exit_code and out.getvalue() == text


def test_the_onboard_packages_errors_map_to_bad_input_or_failure() -> None:
    bad = as_gcs_error(MissionError("expected a number", source="site.yaml", path="targets[0]"))
    assert isinstance(bad, BadInput) and bad.exit_code == 2 and str(bad) == "site.yaml: targets[0]: expected a number"
    assert as_gcs_error(UnreachableError("walled in")).exit_code == 2  # any MissionError is the operator's input
    net = as_gcs_error(TransportError("zenoh session closed"))
    assert isinstance(net, GcsFailure) and net.exit_code == 1 and str(net) == "zenoh session closed"
    mine = UsageError("--key", "missing")
    assert as_gcs_error(mine) is mine and isinstance(mine, GcsError)


def test_a_report_without_the_gcs_extra_names_the_missing_package_and_writes_nothing(tmp_path, monkeypatch) -> None:
    monkeypatch.delitem(sys.modules, "gcs.plots", raising=False)
    monkeypatch.delattr(gcs, "plots", raising=False)
    monkeypatch.setitem(sys.modules, "matplotlib", None)  # what an install without [gcs] looks like to import
    out = tmp_path / "report"
    with pytest.raises(GcsFailure) as err:
        write_report(None, out)  # type: ignore[arg-type]  # fails before it looks at the report
    assert err.value.exit_code == 1 and "matplotlib" in str(err.value) and "uav-fleet-planner[gcs]" in str(err.value)
    assert not out.exists()
