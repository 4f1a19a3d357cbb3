"""python -m train leaderboard: docs/leaderboard.md from leaderboard/*.csv, byte for byte."""

from __future__ import annotations

import csv
import shutil
from pathlib import Path

import pytest

from drubble_gym.benchmark import PROTOCOLS, read_csv
from train import cli
from train.leaderboard import page as leaderboard

ROOT = Path(__file__).resolve().parent.parent
CSV_DIR = ROOT / "leaderboard"
COMMITTED = sorted(p for p in CSV_DIR.glob("*.csv") if p.name != leaderboard.CEILING_FILE)


def copy_board(tmp_path: Path, with_ceiling: bool = False) -> Path:
    folder = tmp_path / "leaderboard"
    folder.mkdir()
    for path in COMMITTED:
        shutil.copy(path, folder / path.name)
    ceiling = CSV_DIR / leaderboard.CEILING_FILE
    if with_ceiling and ceiling.is_file():
        shutil.copy(ceiling, folder / ceiling.name)
    return folder


def test_committed_csvs_are_results_of_the_current_protocols():
    assert {p.name for p in COMMITTED} >= {
        "drubble-v1_zero.csv", "drubble-v1_random.csv", "drubble-v1_pd.csv",
        "drubble-v1_lqr.csv", "juggle-v1_game_ai.csv"}
    for path in COMMITTED:
        res = read_csv(path)
        protocol = PROTOCOLS[res["meta"]["protocol"]]
        assert res["meta"]["protocol_digest"] == protocol.digest(), path.name
        assert res["levels"][0]["episodes"] == len(protocol.nominal_seeds)
        for meta in ("command", "package_version", "git_commit", "act_us_per_step"):
            assert res["meta"][meta], (path.name, meta)


def test_the_committed_leaderboard_is_what_its_csvs_give():
    text, _ = leaderboard.render(CSV_DIR)
    assert (ROOT / "docs" / "leaderboard.md").read_text() == text
    assert cli.main(["leaderboard", "--check"]) == 0


def test_regenerating_twice_gives_the_same_bytes(tmp_path):
    folder = copy_board(tmp_path, with_ceiling=True)  # the committed board, ceiling included
    for out in ("a", "b"):
        assert cli.main(["leaderboard", "--csv", str(folder), "--docs", str(tmp_path / out)]) == 0
    names = sorted(p.name for p in (tmp_path / "a").iterdir())
    assert names == ["leaderboard.md", "leaderboard_drubble-v1.png",
                     "leaderboard_drubble-v1_levels.png", "leaderboard_juggle-v1.png",
                     "leaderboard_juggle-v1_levels.png"]
    for name in names:
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes(), name
    assert (tmp_path / "a" / "leaderboard.md").read_text() == \
        (ROOT / "docs" / "leaderboard.md").read_text()


def test_rows_are_ranked_by_total_score():
    results = leaderboard.load_results(CSV_DIR)["drubble-v1"]
    names = [r["meta"]["controller"] for r in results]
    totals = [r["total"] for r in results]
    assert totals == sorted(totals, reverse=True)
    assert names.index("lqr") < names.index("zero") and names.index("pd") < names.index("zero")


def test_the_ceiling_row_reads_ceiling_csv_and_handles_its_absence(tmp_path):
    folder = copy_board(tmp_path)
    text, _ = leaderboard.render(folder)
    assert "not computed (no leaderboard/ceiling.csv)" in text
    (folder / "ceiling.csv").write_text("seed,lqr_return,ceiling\n0,450,470\n1,460,480\n")
    text, _ = leaderboard.render(folder)
    assert "| ceiling (trajectory optimization, 2 starts, seeds 0..1) | 475.0 |" in text
    (folder / "ceiling.csv").write_text("seed,best\n0,470\n")
    with pytest.raises(ValueError, match="needs a 'seed' column and one of"):
        leaderboard.render(folder)


def test_a_csv_of_another_protocol_definition_is_refused(tmp_path):
    folder = copy_board(tmp_path)
    path = folder / "drubble-v1_lqr.csv"
    digest = PROTOCOLS["drubble-v1"].digest()
    path.write_text(path.read_text().replace(digest, "0" * 64))
    with pytest.raises(ValueError, match="another definition of drubble-v1.*re-run it"):
        leaderboard.render(folder)


def test_axes_not_run_show_as_dashes_and_the_total_as_partial(tmp_path):
    folder = copy_board(tmp_path)
    text, _ = leaderboard.render(folder)
    lqr = next(line for line in text.splitlines() if line.startswith("| ") and "| lqr |" in line)
    res = read_csv(folder / "drubble-v1_lqr.csv")
    missing = [a for a, v in res["axes"].items() if v["score"] is None]
    if missing:
        assert lqr.count("| — |") + lqr.count("| — | —") >= 1
        assert f"({len(res['axes']) - len(missing)}/{len(res['axes'])} axes)" in lqr
    else:
        assert "—" not in lqr


def test_ceiling_columns_give_the_gap_table_and_the_closing_note(tmp_path):
    folder = copy_board(tmp_path)
    (folder / "ceiling.csv").write_text(
        "seed,lqr_return,ceiling_return,optimized_return,mpc_x_return,mpc_x_ms_per_step\n"
        "0,450,470,470,468,3.0\n1,460,480,479,477,5.0\n")
    text, _ = leaderboard.render(folder)
    assert "| mpc_x | 472.50 | 2.50 | 2.00 to 3.00 | 4.00 |" in text
    assert "| lqr | 455.00 | 20.00 | 20.00 to 20.00 |  |" in text
    assert "| optimized |" not in text  # the optimizer's own replay is not a controller
    note = text[text.index("### Closing note"):]
    assert "Mean gap to the ceiling (475.00 on 2 starts): mpc_x 2.50, lqr 20.00." in note
    assert "mpc_x 4.00 ms in the ceiling run (0.20 periods, within real time)" in note
    for res in leaderboard.load_results(folder)["drubble-v1"]:
        assert f"{res['meta']['controller']} {res['total']:.3f}" in note


def test_a_described_row_shows_its_description_and_ms_per_step(tmp_path):
    folder = copy_board(tmp_path)
    text, _ = leaderboard.render(folder)
    described = [r for r in leaderboard.load_results(folder)["drubble-v1"]
                 if r["meta"].get("controller_description")]
    assert described, "the committed board has the MPC row with its description"
    for res in described:
        meta = res["meta"]
        ms = float(meta["act_us_per_step"]) / 1000
        assert f"- `{meta['controller']}`: {meta['controller_description']}; {ms:.2f} ms" in text
        assert f"{meta['controller']} {ms:.2f} ms in its protocol run" in text


def test_committed_commands_hold_no_absolute_path():
    """A committed result names the files it used relative to the repository, never the
    machine it was made on."""
    import shlex

    for path in sorted((ROOT / "leaderboard").glob("*.csv")):
        for row in csv.reader(path.read_text().splitlines()):
            if row[:2] == ["meta", "command"]:
                command = next(v for v in row[2:] if v)
                tokens = [t.partition("=")[2] or t for t in shlex.split(command)]
                assert not [t for t in tokens if t.startswith("/")], (path.name, command)


def test_portable_command_makes_absolute_paths_relative(tmp_path):
    from drubble_gym.benchmark.provenance import portable_command

    here = str(tmp_path)
    text = portable_command("python -m drubble_gym.benchmark",
                            ["--out", f"{here}/leaderboard", "--policy", f"ppo={here}/runs/a",
                             "--controller", "lqr", "--policy", "ppo=runs/b"], cwd=here)
    assert text == ("python -m drubble_gym.benchmark --out leaderboard --policy ppo=runs/a "
                    "--controller lqr --policy ppo=runs/b")
    assert "--out ../x" in portable_command("p", ["--out", f"{tmp_path.parent}/x"], cwd=here)
