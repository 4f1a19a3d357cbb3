"""``python -m train leaderboard``: docs/leaderboard.md and its plots from leaderboard/*.csv.

Reads every results CSV in ``leaderboard/`` (one per controller and protocol,
written by ``python -m drubble_gym.benchmark`` or ``python -m train protocol``)
and writes, for each protocol that has at least one:

* in ``docs/leaderboard.md``: the score table (total and per-axis scores, the
  controller's compute time per step), the nominal table, the per-level
  success rates and means, and each row's command, package version and
  commit;
* ``docs/leaderboard_<protocol>.png``: the per-axis scores of every
  controller side by side.

The output depends on the CSVs alone (sorted by score, then name), so the
same CSVs give the same bytes. A CSV recorded with another digest of its
protocol than the current definition is refused (re-run it), and so is one
whose scores are not what its level rows give by the protocol's rules, or
whose level rows are duplicated, unknown or missing
(``drubble_gym.benchmark.check_result``). Axes a CSV did not run show as
``—`` and its total is marked partial; a ``<protocol>_<name>_partial.csv``
beside a complete ``<protocol>_<name>.csv`` is left out. A ``|`` in a cell
is escaped.

The ceiling: ``leaderboard/ceiling.csv`` (optional), one row per start of
``Drubble-v0`` with a ``seed`` column and the best return found by
trajectory optimization in a ``ceiling`` (or ``ceiling_return``) column; its
mean over its starts is shown as the nominal table's ceiling row, with the
number of starts it covers. Without the file the row says it is absent. Its
other ``<name>_return`` columns (the returns of controllers from the same
starts; ``python -m train ceiling --add-returns``) give the table "Against the
ceiling": each controller's mean return and its gap to the ceiling per start,
with ``<name>_ms_per_step`` when present.

A results CSV whose controller recorded a ``controller_description`` (its
``describe()``, e.g. the MPC's variant) gets a line under the score table with
that description and its compute time per step in ms.

``--check`` writes nothing and exits 1 when docs/leaderboard.md is not what
the CSVs give.
"""

from __future__ import annotations

import argparse
import csv
import io
import math
from pathlib import Path
from typing import Any

from drubble_gym.benchmark import PROTOCOLS, Protocol, check_result, read_csv
from drubble_gym.benchmark.results import PARTIAL_SUFFIX
from train.runs.layout import REPO_ROOT

ROOT = REPO_ROOT
CEILING_FILE = "ceiling.csv"
CEILING_COLUMNS = ("ceiling", "ceiling_return")


def load_results(folder: Path) -> dict[str, list[dict[str, Any]]]:
    """The results CSVs in ``folder`` by protocol name, each list sorted for the board
    (more axes run first, then the total score, then the name)."""
    by_protocol: dict[str, list[dict[str, Any]]] = {}
    paths = sorted(Path(folder).glob("*.csv"))
    for path in paths:
        if path.name == CEILING_FILE or _complete_beside(path, paths):
            continue
        res = read_csv(path)
        check_result(res)  # the scores are what the rows and the protocol's rules give
        protocol = PROTOCOLS[res["meta"]["protocol"]]
        if res["meta"].get("protocol_digest") != protocol.digest():
            raise ValueError(f"{path} was run with another definition of {protocol.name} "
                             f"(digest {res['meta'].get('protocol_digest', '?')[:12]}, now "
                             f"{protocol.digest()[:12]}): re-run it")
        by_protocol.setdefault(protocol.name, []).append(res)
    for rows in by_protocol.values():
        names = [r["meta"]["controller"] for r in rows]
        if len(set(names)) != len(names):
            raise ValueError(f"two CSVs of one protocol name the same controller: {names}")
        rows.sort(key=lambda r: (-_axes_run(r), -r["total"], r["meta"]["controller"]))
    return by_protocol


def _complete_beside(path: Path, paths: list[Path]) -> bool:
    """Whether ``path`` is a partial result with the complete one beside it (shown instead)."""
    stem = path.stem.removesuffix(PARTIAL_SUFFIX)
    return stem != path.stem and path.with_name(f"{stem}.csv") in paths


def _axes_run(res: dict) -> int:
    return sum(1 for a in res["axes"].values() if a["score"] is not None)


def load_ceiling(folder: Path) -> dict[str, Any] | None:
    """``{"mean", "n", "seeds"}`` of ``folder/ceiling.csv``, None when there is none.
    Raises ``ValueError`` for a file without a seed and a ceiling column."""
    path = Path(folder) / CEILING_FILE
    if not path.is_file():
        return None
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    column = next((c for c in CEILING_COLUMNS if rows and c in rows[0]), None)
    if not rows or column is None or "seed" not in rows[0]:
        raise ValueError(f"{path} needs a 'seed' column and one of {CEILING_COLUMNS}, one row "
                         f"per start; got columns {list(rows[0]) if rows else 'none'}")
    values = [float(r[column]) for r in rows]
    if not all(math.isfinite(v) for v in values):
        raise ValueError(f"{path}: a non-finite {column}")
    controllers = {}
    for name in rows[0]:
        if name.endswith("_return") and name not in (*CEILING_COLUMNS, "optimized_return"):
            returns = [float(r[name]) for r in rows]
            times = [float(r[name[:-len("_return")] + "_ms_per_step"])
                     for r in rows if r.get(name[:-len("_return")] + "_ms_per_step")]
            controllers[name[:-len("_return")]] = {
                "gaps": [c - v for c, v in zip(values, returns)],
                "mean": sum(returns) / len(returns),
                "ms_per_step": sum(times) / len(times) if len(times) == len(rows) else None}
    return {"mean": sum(values) / len(values), "n": len(values),
            "seeds": sorted(int(r["seed"]) for r in rows), "controllers": controllers}


def _seeds(seeds: list[int] | tuple[int, ...]) -> str:
    s = list(seeds)
    if s == list(range(s[0], s[0] + len(s))):
        return f"seeds {s[0]}..{s[-1]}"
    return "seeds " + ", ".join(map(str, s))


def _f(v: float, digits: int = 3) -> str:
    return "—" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{v:.{digits}f}"


def _table(header: list[str], rows: list[list[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(c.replace("|", "\\|") for c in r) + " |" for r in rows]
    return "\n".join(lines) + "\n"


def _total(res: dict, protocol: Protocol) -> str:
    run = _axes_run(res)
    text = f"**{res['total']:.3f}**"
    return text if res["complete"] else f"{text} ({run}/{len(protocol.axes)} axes)"


def _nominal_cells(protocol: Protocol, level: dict) -> list[str]:
    if protocol.env_id == "Drubble-v0":
        return [f"{level['return_mean']:.1f} ± {level['return_std']:.1f}",
                f"{100 * level['success_rate']:.0f} %", f"{level['rms_seat_error_m']:.3f}",
                f"{level['effort_s']:.2f}", f"{level['settle_time_s']:.2f}"]
    return [f"{level['bounces_mean']:.2f} ± {level['bounces_std']:.2f}",
            f"{level['distance_mean']:.1f}", f"{level['max_height_mean']:.2f}",
            f"{level['score_mean']:.0f}", f"{level['game_s_mean']:.1f}",
            f"{100 * level['success_rate']:.0f} %"]


NOMINAL_HEADERS = {
    "Drubble-v0": ["return", "success", "RMS seat error (m)", "effort ∫‖a‖²dt (s)",
                   "settle (s)"],
    "DrubbleJuggle-v0": ["bounces", "distance (m)", "max height (m)", "game score",
                         "game time (s)", "ball kept up"],
}


def protocol_section(protocol: Protocol, results: list[dict], ceiling: dict | None,
                     plot_name: str) -> str:
    """The Markdown of one protocol's leaderboard."""
    return "".join([
        _intro(protocol), _scores(protocol, results), f"\n![per-axis scores]({plot_name})\n\n",
        f"![score per axis level]({level_plot_name(plot_name)})\n\n",
        _nominal(protocol, results, ceiling), _against_ceiling(protocol, ceiling),
        _per_level(protocol, results), _how_run(results),
        closing_note(protocol, results, ceiling)])


def _intro(protocol: Protocol) -> str:
    return (f"## {protocol.env_id}: protocol `{protocol.name}`\n\n"
            f"{protocol.description}. Version {protocol.version}, definition digest "
            f"`{protocol.digest()[:12]}`. Nominal: {len(protocol.nominal_seeds)} starts "
            f"({_seeds(protocol.nominal_seeds)}); every other level: "
            f"{len(protocol.level_seeds)} starts ({_seeds(protocol.level_seeds)}); "
            f"{protocol.episodes} episodes per controller.\n\n"
            f"A level scores `{protocol.score_figure} / {protocol.score_scale:g}` (clipped to "
            f"1) when more than {100 * protocol.pass_fraction:.0f} % of its starts succeed, "
            "else 0; an axis scores the mean of its levels; the total is the weighted mean of "
            f"the axes (weights: {', '.join(f'{a.name} {a.weight:g}' for a in protocol.axes)})."
            "\n\n")


def _scores(protocol: Protocol, results: list[dict]) -> str:
    """The ranked scores, and what the rows that describe themselves are."""
    out = io.StringIO()
    w = out.write
    w("### Scores\n\n")
    header = ["rank", "controller", "total", *(a.name for a in protocol.axes),
              "act (µs/step)", "act / env step"]
    rows = []
    for i, res in enumerate(results, 1):
        meta = res["meta"]
        rows.append([str(i), meta["controller"], _total(res, protocol),
                     *(_f(res["axes"].get(a.name, {}).get("score")) for a in protocol.axes),
                     f"{float(meta['act_us_per_step']):.1f}",
                     f"{float(meta['act_per_env_step']):.2f}"])
    w(_table(header, rows))
    if any(not r["complete"] for r in results):
        w("\n`—`: axis not run (the env does not take its keywords yet); a partial total is "
          "the weighted mean over the axes that ran.\n")
    described = [res for res in results if res["meta"].get("controller_description")]
    if described:
        w("\nWhat the rows that describe themselves are (the controller's `describe()`, "
          "recorded in its CSV), with their compute time per control step:\n\n")
        for res in described:
            meta = res["meta"]
            w(f"- `{meta['controller']}`: {meta['controller_description']}; "
              f"{float(meta['act_us_per_step']) / 1000:.2f} ms per step.\n")
    return out.getvalue()


def _nominal(protocol: Protocol, results: list[dict], ceiling: dict | None) -> str:
    """The nominal table, with the ceiling's row on Drubble-v0."""
    rows = [[res["meta"]["controller"], *_nominal_cells(protocol, res["levels"][0])]
            for res in results]
    if protocol.env_id == "Drubble-v0":
        if ceiling is None:
            rows.append(["ceiling (trajectory optimization)", "not computed "
                         f"(no leaderboard/{CEILING_FILE})", "", "", "", ""])
        else:
            covered = ("the same starts" if ceiling["seeds"] == list(protocol.nominal_seeds)
                       else f"{ceiling['n']} starts, {_seeds(ceiling['seeds'])}")
            rows.append([f"ceiling (trajectory optimization, {covered})",
                         f"{ceiling['mean']:.1f}", "", "", "", ""])
    return (f"### Nominal ({len(protocol.nominal_seeds)} starts, "
            f"{_seeds(protocol.nominal_seeds)})\n\n"
            + _table(["controller", *NOMINAL_HEADERS[protocol.env_id]], rows))


def _against_ceiling(protocol: Protocol, ceiling: dict | None) -> str:
    """Drubble-v0's controllers start by start against the trajectory-optimization ceiling."""
    if protocol.env_id != "Drubble-v0" or ceiling is None or not ceiling["controllers"]:
        return ""
    text = (f"\n### Against the ceiling ({ceiling['n']} starts, {_seeds(ceiling['seeds'])})\n\n"
            f"Start by start against the best return found offline (mean "
            f"{ceiling['mean']:.2f}); the columns `<name>_return` of "
            f"`leaderboard/{CEILING_FILE}`, written by `python -m train ceiling --mpc` (the "
            "ceiling, `lqr` and `mpc_ipopt`, the IPOPT MPC) and by `python -m train ceiling "
            f"--add-returns leaderboard/{CEILING_FILE} --controller NAME=SPEC` or `--policy "
            "NAME=RUN` (the others; `docs/mpc.md` gives each command).\n\n")
    rows = []
    for name, c in sorted(ceiling["controllers"].items(), key=lambda kv: -kv[1]["mean"]):
        gaps = c["gaps"]
        rows.append([name, f"{c['mean']:.2f}", f"{sum(gaps) / len(gaps):.2f}",
                     f"{min(gaps):.2f} to {max(gaps):.2f}",
                     "" if c["ms_per_step"] is None else f"{c['ms_per_step']:.2f}"])
    return text + _table(["controller", "mean return", "mean gap to the ceiling",
                          "gap per start", "ms/step"], rows)


def _per_level(protocol: Protocol, results: list[dict]) -> str:
    """Each axis: every controller's success rate and mean score figure per level."""
    out = ["\n### Per level: success rate and mean " + protocol.score_figure + "\n\n"]
    for axis in protocol.axes:
        ran = [r for r in results if r["axes"].get(axis.name, {}).get("score") is not None]
        out.append(f"**{axis.name}**: {axis.description}.\n\n")
        if not ran:
            out.append("Not run by any controller yet.\n\n")
            continue
        cells = []
        for res in ran:
            by_label = {lv["level"]: lv for lv in res["levels"] if lv["axis"] == axis.name}
            cells.append([res["meta"]["controller"], *(
                f"{100 * by_label[lv.label]['success_rate']:.0f} % / "
                f"{by_label[lv.label][protocol.score_figure + '_mean']:.1f}"
                for lv in axis.levels)])
        out.append(_table(["controller", *(lv.label for lv in axis.levels)], cells) + "\n")
    return "".join(out)


def _how_run(results: list[dict]) -> str:
    rows = [[res["meta"]["controller"], f"`{res['meta']['command']}`",
             res["meta"]["package_version"], f"`{res['meta']['git_commit'][:12]}`"
             + (" (dirty)" if res["meta"]["git_commit"].endswith("-dirty") else ""),
             res["meta"]["wall_s"], res["meta"].get("load_average_1min", "")]
            for res in results]
    return "### How each row was run\n\n" + _table(
        ["controller", "command", "version", "commit", "wall (s)", "load"], rows)


def closing_note(protocol: Protocol, results: list[dict], ceiling: dict | None) -> str:
    """Every row's total, the mean gaps to the ceiling, and the compute time per step of
    the rows that describe themselves (and of the ceiling's controllers that have no
    row) against the env's control period."""
    import gymnasium as gym

    import drubble_gym  # noqa: F401  (registers the env ids)

    env = gym.make(protocol.env_id, **dict(protocol.env_kwargs))
    period_ms = 1000.0 * env.unwrapped.dt
    env.close()
    parts = ["Total scores: " + ", ".join(
        f"{r['meta']['controller']} {r['total']:.3f}" for r in results) + "."]
    controllers = ceiling["controllers"] if ceiling is not None and \
        protocol.env_id == "Drubble-v0" else {}
    if controllers:
        gaps = sorted(controllers.items(), key=lambda kv: sum(kv[1]["gaps"]) / len(kv[1]["gaps"]))
        parts.append(f"Mean gap to the ceiling ({ceiling['mean']:.2f} on {ceiling['n']} "
                     f"starts): " + ", ".join(
                         f"{name} {sum(c['gaps']) / len(c['gaps']):.2f}" for name, c in gaps)
                     + ".")
    timed = [(r["meta"]["controller"], float(r["meta"]["act_us_per_step"]) / 1000,
              "in its protocol run") for r in results if r["meta"].get("controller_description")]
    names = {r["meta"]["controller"] for r in results}
    timed += [(name, c["ms_per_step"], "in the ceiling run") for name, c in controllers.items()
              if name not in names and c["ms_per_step"] is not None and name.startswith("mpc")]
    if timed:
        parts.append(f"Compute time per step against the {period_ms:g} ms control period: "
                     + "; ".join(f"{name} {ms:.2f} ms {where} ({ms / period_ms:.2f} periods, "
                                 f"{'within' if ms <= period_ms else 'over'} real time)"
                                 for name, ms, where in timed) + ".")
    return "\n### Closing note\n\n" + " ".join(parts) + "\n"


def render(folder: Path, plot_prefix: str = "leaderboard_") -> tuple[str, dict[str, list]]:
    """``(markdown, {plot file name: results})`` for the CSVs in ``folder``."""
    results = load_results(folder)
    ceiling = load_ceiling(folder)
    parts = ["# Leaderboard\n\n",
             "Generated by `python -m train leaderboard` from the CSVs in `leaderboard/`; "
             "do not edit by hand. To add a controller, see `leaderboard/README.md`.\n\n"]
    plots = {}
    for name, protocol in PROTOCOLS.items():
        if name not in results:
            continue
        plot = f"{plot_prefix}{name}.png"
        parts.append(protocol_section(protocol, results[name], ceiling, plot) + "\n")
        plots[plot] = results[name]
    if not plots:
        parts.append(f"No results yet in {folder}.\n")
    return "".join(parts).rstrip("\n") + "\n", plots


def score_plot(protocol: Protocol, results: list[dict], path: Path) -> None:
    """Grouped bars: one group per axis, one bar per controller (axes not run left out)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    axes = [a.name for a in protocol.axes]
    fig, ax = plt.subplots(figsize=(10, 4), dpi=100)
    width = 0.8 / max(1, len(results))
    for i, res in enumerate(results):
        scores = [res["axes"].get(a, {}).get("score") for a in axes]
        xs = [j + (i - (len(results) - 1) / 2) * width for j, s in enumerate(scores)
              if s is not None]
        ax.bar(xs, [s for s in scores if s is not None], width,
               label=f"{res['meta']['controller']} ({res['total']:.3f})")
    for j, a in enumerate(axes):
        if all(res["axes"].get(a, {}).get("score") is None for res in results):
            ax.text(j, 0.02, "not run", ha="center", va="bottom", rotation=90, color="0.4")
    ax.set_xticks(np.arange(len(axes)), axes, rotation=20)
    ax.set_xlim(-0.6, len(axes) - 0.4)
    ax.set_ylim(0, 1.2)
    ax.set_yticks(np.linspace(0, 1, 6))
    ax.set_ylabel("axis score")
    ax.set_title(f"{protocol.env_id}, protocol {protocol.name}: per-axis scores "
                 "(legend: total score)")
    ax.legend(fontsize=8, ncol=min(4, len(results)), loc="upper center")
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, metadata={"Software": None})
    plt.close(fig)


def level_plot_name(plot_name: str) -> str:
    """The file of the per-level plot beside the per-axis plot ``plot_name``."""
    stem, dot, suffix = plot_name.rpartition(".")
    return f"{stem}_levels{dot}{suffix}"


def level_plot(protocol: Protocol, results: list[dict], path: Path) -> None:
    """One panel per axis: each row's score at each of the axis's levels (rows that did
    not run the axis left out of its panel)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    columns = min(3, len(protocol.axes))
    rows = -(-len(protocol.axes) // columns)
    fig, panels = plt.subplots(rows, columns, figsize=(4 * columns, 2.8 * rows), dpi=100,
                               squeeze=False, sharey=True)
    for panel, axis in zip(panels.flat, protocol.axes):
        labels = [lv.label for lv in axis.levels]
        for res in results:
            scores = {lv["level"]: lv["score"] for lv in res["levels"] if lv["axis"] == axis.name}
            if len(scores) == len(labels):
                panel.plot(range(len(labels)), [scores[label] for label in labels], "o-",
                           markersize=3, label=res["meta"]["controller"])
        panel.set_title(axis.name, fontsize=9)
        panel.set_xticks(range(len(labels)), labels, rotation=30, fontsize=7)
        panel.set_ylim(-0.05, 1.05)
        panel.grid(alpha=0.3)
    for panel in list(panels.flat)[len(protocol.axes):]:
        panel.set_visible(False)
    handles, names = panels.flat[0].get_legend_handles_labels()
    fig.legend(handles, names, loc="lower center", ncol=min(6, max(1, len(names))), fontsize=8)
    fig.suptitle(f"{protocol.env_id}, protocol {protocol.name}: level scores", fontsize=10)
    fig.tight_layout(rect=(0, 0.06, 1, 0.97))
    fig.savefig(path, metadata={"Software": None})
    plt.close(fig)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m train leaderboard", description=__doc__.split(
        "\n")[0])
    p.add_argument("--csv", default=str(ROOT / "leaderboard"), help="folder of the CSVs")
    p.add_argument("--docs", default=str(ROOT / "docs"), help="folder of leaderboard.md")
    p.add_argument("--check", action="store_true",
                   help="exit 1 when leaderboard.md differs from what the CSVs give")
    return p


def run(args: argparse.Namespace) -> int:
    try:
        text, plots = render(Path(args.csv))
    except ValueError as exc:
        raise SystemExit(f"error: {exc}") from exc
    md = Path(args.docs) / "leaderboard.md"
    if args.check:
        same = md.is_file() and md.read_text() == text
        print(f"{md} is {'up to date' if same else 'NOT what the CSVs give'}")
        return 0 if same else 1
    md.parent.mkdir(parents=True, exist_ok=True)
    md.write_text(text)
    for name, results in plots.items():
        protocol = PROTOCOLS[results[0]["meta"]["protocol"]]
        score_plot(protocol, results, md.parent / name)
        level_plot(protocol, results, md.parent / level_plot_name(name))
    print(f"wrote {md}, " + ", ".join(str(md.parent / n) + f" and its {level_plot_name(n)}"
                                        for n in plots))
    return 0
