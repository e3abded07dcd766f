"""`gaitwise experiments` and `gaitwise report` from the command line (reduced parts)."""

from __future__ import annotations

import ast
import json
import re
from pathlib import Path

import pytest

from backend.cli import main
from backend.experiments.report import write_report


def test_experiments_json_has_the_headline_keys(capsys: pytest.CaptureFixture[str]) -> None:
    code = main(["experiments", "--json", "--quick", "--seed", "1", "--only", "semisynthetic"])
    assert code == 0
    out = json.loads(capsys.readouterr().out)
    assert out["seed"] == 1 and out["quick"] is True
    gce = out["gait_choice_error"]
    # The raw per-packet label (DPs = 1) is the baseline every rule is shown beside.
    assert set(gce) == {"raw", "thesis_block", "thesis_block_walked", "thesis", "ours"}
    assert set(gce["ours"]) == {"1", "2", "3", "5", "10", "20", "30", "50", "80", "100"}
    assert all(0.0 <= v <= 1.0 for per in gce.values() for v in per.values())
    assert set(out["decision_latency_cycles"]) == {"raw", "thesis_block_walked", "thesis",
                                                   "ours"}
    # Every number says what it is; none of the semi-synthetic ones is a fit target or real.
    prov = out["provenance"]
    assert {"gait_choice_error", "decision_latency_cycles"} <= set(prov)
    assert all(p["kind"] == "held-out" for p in prov.values()), prov
    assert set(out["provenance_legend"]) == {"fit target", "held-out", "independent"}
    assert any("Garcia Bermudez" in n for n in out["notes"])


def test_experiments_rejects_an_unknown_part(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["experiments", "--only", "astrology"]) == 2
    assert "valid parts" in capsys.readouterr().err


def test_experiments_help_describes_the_command(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        main(["experiments", "--help"])
    help_text = " ".join(capsys.readouterr().out.split())
    assert "--quick" in help_text
    # --only lists every part the error message accepts (it once left out unknown).
    assert main(["experiments", "--only", "astrology"]) == 2
    err = capsys.readouterr().err
    valid = ast.literal_eval(err.split("valid parts: ", 1)[1].strip())
    assert "unknown" in valid
    listed = help_text.split("run only these parts (repeatable): ", 1)[1]
    for part in valid:
        assert re.search(rf"\b{part}\b", listed), (part, listed)


def test_report_writes_figures_and_markdown(tmp_path: Path) -> None:
    path = write_report(tmp_path / "rep", seed=0, quick=True,
                        parts=("simulator", "semisynthetic"))
    text = path.read_text()
    assert "Table 3-1" in text and "Fig 5-13" in text and "thesis" in text
    for png in ("fig_3_4_5.png", "fig_4_7_8.png", "fig_4_10.png", "fig_4_12.png",
                "fig_5_8.png", "fig_5_9_12.png", "fig_5_13.png", "fig_5_14.png"):
        f = tmp_path / "rep" / png
        assert f.stat().st_size > 5000, png
        assert f"]({png})" in text
        assert f.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    results = json.loads((tmp_path / "rep" / "results.json").read_text())
    assert "fig_5_13" in results["tables"]


def test_report_refuses_a_file_as_output(tmp_path: Path) -> None:
    f = tmp_path / "x"
    f.write_text("")
    with pytest.raises(ValueError, match="not a folder"):
        write_report(f, parts=("semisynthetic",), quick=True)


@pytest.mark.parametrize("command", ["experiments", "report"])
def test_negative_seed_is_refused(command: str, capsys: pytest.CaptureFixture[str]) -> None:
    assert main([command, "--seed", "-1"]) == 2
    assert "--seed must be an integer >= 0" in capsys.readouterr().err
