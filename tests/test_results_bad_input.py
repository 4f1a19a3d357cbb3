"""Bad input on the benchmark's results and the leaderboard (issue 23, items 6 to 9): a file
that is not a results CSV, scores that are not what the rows give, a result written over
or half written, an empty controller spec, a ``|`` in a name."""

from __future__ import annotations

import csv
import shutil
from pathlib import Path

import pytest

from drubble_gym.benchmark import (
    PROTOCOLS,
    ProtocolResult,
    check_result,
    read_csv,
    result_file_name,
    write_csv,
)
from drubble_gym.benchmark import cli as bench_cli
from drubble_gym.benchmark import results as results_module
from train import cli
from train.leaderboard import page as leaderboard

ROOT = Path(__file__).resolve().parent.parent
LQR = ROOT / "leaderboard" / "drubble-v1_lqr.csv"


def rows_of(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def write_rows(path: Path, rows: list[dict[str, str]], drop: str | None = None) -> Path:
    names = [c for c in rows[0] if c != drop]
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=names, lineterminator="\n", extrasaction="ignore")
        w.writeheader()
        w.writerows(rows)
    return path


def board(tmp_path: Path) -> Path:
    """A copy of the committed leaderboard folder."""
    folder = tmp_path / "leaderboard"
    folder.mkdir()
    for path in (ROOT / "leaderboard").glob("*.csv"):
        shutil.copy(path, folder / path.name)
    return folder


def result_from(path: Path, axes: list[str] | None = None) -> ProtocolResult:
    """The ``ProtocolResult`` a CSV records (of ``axes`` only, if given)."""
    res = read_csv(path)
    protocol = PROTOCOLS[res["meta"]["protocol"]]
    ran = axes or [a.name for a in protocol.axes]
    scores = {a: res["axes"][a]["score"] for a in ran}
    return ProtocolResult(
        protocol=protocol, controller=res["meta"]["controller"],
        levels=[dict(lv) for lv in res["levels"] if lv["axis"] in ("nominal", *ran)],
        axis_scores=scores, total=protocol.total_score(scores),
        complete=len(ran) == len(protocol.axes), steps=1, act_seconds=0.0, step_seconds=1.0,
        wall_seconds=0.0, meta={"package_version": "0", "git_commit": "0" * 40})


# ------------------------------------------------------------------ 7: not a results CSV
@pytest.mark.parametrize("column", ["value", "return_std", "record", "score", "weight"])
def test_a_missing_column_is_named(column, tmp_path):
    path = write_rows(tmp_path / "x.csv", rows_of(LQR), drop=column)
    with pytest.raises(ValueError, match=f"not a results CSV: column '{column}' missing"):
        read_csv(path)


def test_a_file_cut_short_is_named(tmp_path):
    text = LQR.read_text()
    path = tmp_path / "x.csv"
    path.write_text(text[:text.index("level,mass,x0.9") + 40])  # an interrupted write
    with pytest.raises(ValueError, match="mass/x0.9 is not a number"):
        read_csv(path)
    path.write_text("")
    with pytest.raises(ValueError, match="not a results CSV: column 'record' missing"):
        read_csv(path)


def test_a_cell_that_is_not_a_number_and_a_duplicated_axis_row_are_named(tmp_path):
    rows = rows_of(LQR)
    rows[20]["return_mean"] = "lots"
    with pytest.raises(ValueError, match="return_mean 'lots' .* is not a number"):
        read_csv(write_rows(tmp_path / "x.csv", rows))
    rows = rows_of(LQR)
    rows.append(next(r for r in rows if r["record"] == "axis"))
    with pytest.raises(ValueError, match="the axis row 'mass' appears twice"):
        read_csv(write_rows(tmp_path / "x.csv", rows))


# ------------------------------------------------------------------ 6: the scores are checked
def tampered(tmp_path: Path, change) -> Path:
    folder = board(tmp_path)
    path = folder / LQR.name
    rows = rows_of(path)
    change(rows)
    write_rows(path, rows)
    return folder


def level_row(rows, axis, label):
    return next(r for r in rows if r["record"] == "level" and (r["axis"], r["level"]) ==
                (axis, label))


def set_total(rows):
    next(r for r in rows if r["record"] == "total")["score"] = "0.999"


def duplicate_level(rows):
    row = dict(level_row(rows, "mass", "x0.7"))
    row.update(success_rate="1", return_mean="499", score="0.998")
    rows.insert(rows.index(level_row(rows, "mass", "x0.8")), row)


def rename_level(rows):
    level_row(rows, "mass", "x0.7")["level"] = "x0.75"


def drop_level(rows):
    rows.remove(level_row(rows, "delay", "3 steps"))


def set_level_score(rows):
    level_row(rows, "delay", "3 steps")["score"] = "0.9"


def set_axis_score(rows):
    next(r for r in rows if r["record"] == "axis" and r["axis"] == "pushes")["score"] = "0.9"


def set_weight(rows):
    next(r for r in rows if r["record"] == "axis" and r["axis"] == "mass")["weight"] = "5"


def set_episodes(rows):
    level_row(rows, "mass", "x0.9")["episodes"] = "3"


def unknown_axis(rows):
    row = dict(level_row(rows, "mass", "x0.9"))
    row["axis"] = "wind"
    rows.insert(rows.index(level_row(rows, "mass", "x0.9")), row)


@pytest.mark.parametrize("change, rule", [
    (set_total, r"the total records score 0.999, its rows and the protocol's rules give 0.652"),
    (duplicate_level, "level row mass/x0.7 appears twice"),
    (rename_level, "level row mass/x0.75: unknown level"),
    (unknown_axis, "level row wind/x0.9: unknown level \\('wind' is not an axis"),
    (drop_level, "axis delay ran but its level rows 3 steps are missing"),
    (set_level_score, "level delay/3 steps records score 0.9"),
    (set_axis_score, "axis pushes records score 0.9"),
    (set_weight, "axis mass has weight 5, drubble-v1 gives it 0.5"),
    (set_episodes, "level mass/x0.9 has 3 episodes, drubble-v1 runs 20"),
])
def test_the_leaderboard_recomputes_the_scores_and_refuses_what_they_are_not(
        change, rule, tmp_path):
    folder = tampered(tmp_path, change)
    docs = tmp_path / "docs"
    docs.mkdir()
    shutil.copy(ROOT / "docs" / "leaderboard.md", docs / "leaderboard.md")
    with pytest.raises(ValueError, match=rule):
        leaderboard.render(folder)
    with pytest.raises(SystemExit, match=rule):
        cli.main(["leaderboard", "--check", "--csv", str(folder), "--docs", str(docs)])
    with pytest.raises(SystemExit, match=rule):  # and nothing is written
        cli.main(["leaderboard", "--csv", str(folder), "--docs", str(docs)])
    assert (docs / "leaderboard.md").read_bytes() == (ROOT / "docs" / "leaderboard.md").read_bytes()
    assert sorted(p.name for p in docs.iterdir()) == ["leaderboard.md"]


def test_every_committed_result_and_a_written_one_pass_the_check(tmp_path):
    for path in (ROOT / "leaderboard").glob("*_*.csv"):
        check_result(read_csv(path))
    partial = write_csv(result_from(LQR, ["delay", "pushes"]), tmp_path / "p.csv", "cmd")
    res = read_csv(partial)
    check_result(res)
    assert not res["complete"] and res["total"] == pytest.approx(
        (res["axes"]["delay"]["score"] + res["axes"]["pushes"]["score"]) / 2)


# ------------------------------------------------------------------ 8: atomic, kept, partial
def test_write_csv_keeps_an_existing_file_unless_told(tmp_path):
    path = tmp_path / "out" / "drubble-v1_lqr.csv"
    path.parent.mkdir()
    path.write_text("the committed result\n")
    result = result_from(LQR, ["delay"])
    with pytest.raises(FileExistsError, match="exists .* it is kept; give overwrite=True"):
        write_csv(result, path, "cmd")
    assert path.read_text() == "the committed result\n"
    write_csv(result, path, "cmd", overwrite=True)
    assert read_csv(path)["axes"]["delay"]["score"] == result.axis_scores["delay"]
    assert sorted(p.name for p in path.parent.iterdir()) == [path.name]  # no temporary left


def test_an_interrupted_write_leaves_the_old_file_whole(tmp_path, monkeypatch):
    path = write_csv(result_from(LQR), tmp_path / "drubble-v1_lqr.csv", "cmd")
    before = path.read_bytes()
    rows = results_module.result_rows

    def half_then_interrupted(result, command=None):
        yield from rows(result, command)[:10]
        raise KeyboardInterrupt

    monkeypatch.setattr(results_module, "result_rows", half_then_interrupted)
    with pytest.raises(KeyboardInterrupt):
        write_csv(result_from(LQR, ["delay"]), path, "cmd", overwrite=True)
    assert path.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == [path.name]


@pytest.fixture
def fake_runs(monkeypatch):
    """``cli.run_protocol`` returning the committed LQR result (of the axes asked for)."""
    calls = []

    def run_protocol(obj, protocol, name=None, axes=None, progress=None):
        calls.append(axes)
        return result_from(LQR, axes)

    monkeypatch.setattr(bench_cli, "run_protocol", run_protocol)
    return calls


def test_a_partial_run_writes_beside_the_complete_result(tmp_path, fake_runs):
    out = board(tmp_path)
    committed = (out / LQR.name).read_bytes()
    assert bench_cli.main(["--controller", "lqr", "--axes", "delay", "--out", str(out),
                           "--quiet"]) == 0
    assert (out / LQR.name).read_bytes() == committed
    partial = out / "drubble-v1_lqr_partial.csv"
    assert partial.name == result_file_name(PROTOCOLS["drubble-v1"], "lqr", complete=False)
    assert not read_csv(partial)["complete"]
    text, _ = leaderboard.render(out)  # the complete result is shown, the partial left out
    assert text == (ROOT / "docs" / "leaderboard.md").read_text()
    (out / LQR.name).unlink()
    assert "(1/9 axes)" in leaderboard.render(out)[0]


def test_an_existing_result_stops_the_run_before_it_starts(tmp_path, fake_runs):
    out = board(tmp_path)
    committed = (out / LQR.name).read_bytes()
    with pytest.raises(SystemExit, match="drubble-v1_lqr.csv already exist.*--overwrite"):
        bench_cli.main(["--controller", "lqr", "--controller", "pd2=pd", "--out", str(out)])
    assert fake_runs == [] and (out / LQR.name).read_bytes() == committed
    assert not (out / "drubble-v1_pd2.csv").exists()
    assert bench_cli.main(["--controller", "lqr", "--out", str(out), "--overwrite",
                           "--quiet"]) == 0
    assert fake_runs == [None] and "--overwrite" in read_csv(out / LQR.name)["meta"]["command"]
    assert "--overwrite" in bench_cli.build_parser().format_help()
    assert "_partial.csv" in bench_cli.build_parser().format_help()


# ------------------------------------------------------------------ 9: small ones
@pytest.mark.parametrize("argv, rule", [
    (["--controller", ""], "--controller needs a value"),
    (["--controller", "mine="], "--controller needs a value"),
    (["--policy", ""], "--policy needs a value"),
    (["--controller", "|=zero"], "controller name '\\|' has no usable character"),
    (["--controller", "zero", "--axes", ","], "--axes names no axis"),
])
def test_empty_specs_are_one_line_errors(argv, rule, tmp_path):
    with pytest.raises(SystemExit, match=rule):
        bench_cli.main([*argv, "--out", str(tmp_path)])
    assert list(tmp_path.iterdir()) == []


def test_a_pipe_in_a_controller_name_is_escaped_in_the_tables(tmp_path):
    folder = board(tmp_path)
    path = folder / "drubble-v1_zero.csv"
    rows = rows_of(path)
    next(r for r in rows if r["axis"] == "controller")["value"] = "ze|ro"
    write_rows(path, rows)
    text, _ = leaderboard.render(folder)
    assert "| ze\\|ro |" in text
    for table in text.split("\n\n"):
        lines = [ln for ln in table.splitlines() if ln.startswith("|")]
        cells = {ln.replace("\\|", "").count("|") for ln in lines}
        assert len(cells) <= 1, table  # every row of a table has the header's columns
