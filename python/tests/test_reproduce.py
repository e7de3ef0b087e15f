"""emrl.reproduce: the library's runner, the same files as `emrl reproduce`."""

import csv
import json
import subprocess

import pytest

import emrl


def files(d):
    return sorted(p.relative_to(d).as_posix() for p in d.rglob("*") if p.is_file())


def records(d):
    with open(d / "episodes.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    for r in rows:
        r.pop("wall_s")
    return rows


def test_reproduce_matches_the_cli(tmp_path, emrl_cli):
    summary = emrl.reproduce("fig4-puddle", quick=True, out=tmp_path / "py", jobs=1)
    assert isinstance(summary, dict)
    assert summary["experiment"] == "fig4-puddle" and summary["quick"] is True
    assert set(summary["methods"]) == set(summary["method_order"])
    on_disk = json.loads((tmp_path / "py" / "fig4-puddle" / "summary.json").read_text())
    assert on_disk == summary
    subprocess.run(
        emrl_cli + ["reproduce", "fig4-puddle", "--quick", "--out", str(tmp_path / "cli"), "--jobs", "1"],
        check=True,
        capture_output=True,
    )
    py_dir, cli_dir = tmp_path / "py" / "fig4-puddle", tmp_path / "cli" / "fig4-puddle"
    assert files(py_dir) == files(cli_dir)
    # the same records, number for number (all but the wall time)
    assert records(py_dir) == records(cli_dir)
    cli_summary = json.loads((cli_dir / "summary.json").read_text())
    for s in (summary, cli_summary):
        s.pop("wall_s")
        for m in s["methods"].values():
            for k in [k for k in m if "wall" in k or k.endswith("_s")]:
                m.pop(k)
    assert summary == cli_summary


def test_reproduce_errors(tmp_path):
    with pytest.raises(ValueError, match="did you mean 'fig4-puddle'"):
        emrl.reproduce("fig4-pudle", out=tmp_path)
    with pytest.raises(ValueError, match="jobs"):
        emrl.reproduce("fig4-puddle", jobs=0, out=tmp_path)
    assert "fig4-puddle" in emrl.experiment_ids()


def test_reproduce_all_quick(tmp_path):
    summaries = emrl.reproduce("all", quick=True, out=tmp_path, jobs=2)
    assert "fig4-puddle" in summaries and "fig7-s2" in summaries
    assert (tmp_path / "REPORT.md").exists()
    for id, s in summaries.items():
        assert s["experiment"] == id and s["quick"] is True
        assert (tmp_path / id / "summary.json").exists()
