"""``bpa bench`` runs each implementation in a fresh process and prints one table."""
from __future__ import annotations

import json

import pytest

from bpa.app.benchmarking import make_cloud
from bpa.app.cli import main


def test_bench_prints_a_table_and_writes_json(tmp_path, capsys):
    out = tmp_path / "bench.json"
    code = main(["bench", "--sizes", "3000", "--cases", "bunny", "--impl", "bpa", "--workers", "1",
                 "--no-compile-time", "--json", str(out)])
    assert code == 0
    text = capsys.readouterr().out
    assert "us/pt" in text and "bunny" in text
    rows = json.loads(out.read_text())["rows"]
    assert rows[0]["faces"] > 4000 and rows[0]["nonmanifold_edges"] == 0
    assert rows[0]["empty_ball_violations"] == 0 and rows[0]["peak_mb"] >= 0


def test_bench_rejects_unknown_cases(capsys):
    assert main(["bench", "--cases", "teapot", "--no-compile-time"]) == 2
    assert "unknown case 'teapot'" in capsys.readouterr().err


def test_benchmark_clouds_are_seeded_and_sized():
    a = make_cloud("five-scans", 1000)
    b = make_cloud("five-scans", 1000)
    assert a[0].shape == (1000, 3) and (a[0] == b[0]).all()
    assert len(make_cloud("bunny-3radii", 500)[2]) == 3
    with pytest.raises(ValueError, match="case must be one of"):
        make_cloud("teapot", 1000)
