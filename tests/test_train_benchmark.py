"""python -m train benchmark on a few seeds."""

from __future__ import annotations

import csv
import math

import pytest

from train import cli  # noqa: E402
from train.evaluation import benchmark


def test_benchmark_on_3_seeds_fills_every_column(tmp_path, capsys):
    out = tmp_path / "bench"
    assert cli.main(["benchmark", "--seeds", "3", "--out", str(out), "--quiet"]) == 0
    printed = capsys.readouterr().out
    assert "| controller | return | success |" in printed
    assert "### Robustness" in printed
    rows = list(csv.DictReader(open(out / "benchmark.csv")))
    assert len(rows) == 4 * 4  # conditions x controllers
    assert set(rows[0]) == set(benchmark.COLUMNS)
    for r in rows:
        for k in benchmark.COLUMNS:
            assert r[k] not in ("", None), (r["controller"], k)
            if k not in ("condition", "controller"):
                assert math.isfinite(float(r[k])), (r["controller"], k)
    by = {(r["condition"], r["controller"]): r for r in rows}
    assert {c for c, _ in by} == set(benchmark.CONDITIONS)
    lqr, zero = by["nominal", "lqr"], by["nominal", "zero"]
    assert float(lqr["return_mean"]) > float(zero["return_mean"]) + 250
    assert float(lqr["success_rate"]) == 1.0 and float(zero["success_rate"]) == 0.0
    assert float(zero["effort_s"]) == 0.0 and float(zero["max_abs_Qx_N"]) == 0.0
    assert float(lqr["settle_time_s"]) < float(zero["settle_time_s"]) == 10.0
    assert (out / "seat_error.png").stat().st_size > 1000
    assert (out / "benchmark.md").read_text().count("\n|") >= 5 + 12


def test_benchmark_metrics_of_one_episode():
    import numpy as np

    err = np.r_[np.full(100, 0.5), np.full(400, 0.05)]
    ep = {"seat_error": err, "length": 500, "terminated": False, "return": 1.0,
          "actions": np.full((500, 4), 0.5), "Q": np.tile([1.0, -2.0, 3.0, -4.0], (500, 1))}
    m = benchmark.episode_metrics(ep, 0.02, 500)
    assert m["success"] and m["settle"] == pytest.approx(2.0)
    assert m["effort"] == pytest.approx(500 * 4 * 0.25 * 0.02)
    assert list(m["maxQ"]) == [1.0, 2.0, 3.0, 4.0]
    ep["terminated"] = True
    m = benchmark.episode_metrics(ep, 0.02, 500)
    assert not m["success"] and m["settle"] == 10.0


def test_benchmark_rejects_a_missing_policy_run(tmp_path):
    with pytest.raises(SystemExit, match="--policy"):
        cli.main(["benchmark", "--seeds", "1", "--policy", str(tmp_path), "--out",
                  str(tmp_path / "b")])


def test_benchmark_takes_a_plug_in_controller_and_survives_a_failing_one(tmp_path, monkeypatch,
                                                                         capsys):
    (tmp_path / "bench_plugin.py").write_text(
        "import numpy as np\n\n"
        "def still(obs):\n    return np.zeros(4)\n\n"
        "def broken(obs):\n    return np.zeros(5)\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    out = tmp_path / "bench"
    code = cli.main(["benchmark", "--seeds", "2", "--no-robustness", "--controllers", "zero",
                           "--controller", "mine=bench_plugin:still",
                           "--controller", "bench_plugin:broken", "--out", str(out), "--quiet"])
    assert code == 1
    err = capsys.readouterr().err
    assert ("controller 'broken' failed in episode (condition nominal, seed 0) at step 0: "
            "act() returned an action of shape (5,)") in err
    rows = {r["controller"]: r for r in csv.DictReader(open(out / "benchmark.csv"))}
    assert set(rows) == {"zero", "mine"}
    assert rows["mine"]["return_mean"] == rows["zero"]["return_mean"]


def test_benchmark_rows_raise_a_controller_error_without_a_failures_list():
    from drubble_gym.benchmark import ControllerError

    with pytest.raises(ControllerError, match="'nan' failed.*non-finite"):
        benchmark.benchmark_rows("Drubble-v0", {"nan": lambda obs: [math.nan] * 4}, [0])
