"""Two-player matches: Volley points against the computer player, random and zero
opponents and a pool's round-robin with Elo ratings; Double games of a pair.

The measures that self-play training, its selection and ``python -m train benchmark
--env DrubbleVolley-v0`` report.
"""

from __future__ import annotations

import json
import math
from functools import partial
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from drubble_gym.benchmark.games import games_table
from drubble_gym.benchmark.runner import run_episode
from drubble_gym.controllers.policy import PolicyController
from train.policies.load import load_snapshot, pool_snapshots
from train.profiles.players import DOUBLE_ID, ENV_ID, computer_for
from train.runs.folder import atomic_write, read_best, read_run
from train.runs.layout import GAMES_ELO_FILE, GAMES_FILE, GAMES_JSON_FILE, MODEL_FILE

RALLY_TIME_LIMIT = 30.0  # s: DrubbleVolley-v0's default, the benchmarks' unless told
POOL_MAX = 12  # players in the benchmark's round-robin unless told (66 pairs)
POOL_SERVES = 10  # serves each way of every pair of the round-robin unless told


def check_rally_time_limit(rally_time_limit: Any) -> str:
    """Raise ``ValueError`` unless the limit is a positive number of seconds; returns the
    suffix of the tables written with it (none for the default)."""
    if not (isinstance(rally_time_limit, (int, float)) and rally_time_limit > 0):
        raise ValueError(f"--rally-time-limit must be a positive number of seconds, "
                         f"got {rally_time_limit!r}")
    return "" if rally_time_limit == RALLY_TIME_LIMIT else f"_{rally_time_limit:g}s"


def _is_let(info: dict[str, Any]) -> bool:
    return bool(info["let"])


class _PointTally:
    """What :func:`play_points` counts of one point, as :func:`run_episode`'s hooks: the
    rally length (seat contacts), whether player 0's seat touched the ball (``touch``)
    and whether the ball went from player 0's half to the other (``over``)."""

    def __init__(self, env: gym.Env) -> None:
        self.env = env
        self.rally, self.touch, self.over, self.x = 0, False, False, 0.0

    def start(self, obs: np.ndarray, info: dict[str, Any]) -> None:
        self.x = self.env.unwrapped.ball[0]

    def observe(self, obs: np.ndarray, reward: float, terminated: bool, truncated: bool,
                info: dict[str, Any]) -> None:
        self.rally = max(self.rally, info["rally_hits"])
        self.touch |= bool(info["impact"]) and info["ball"][0] < 0.0
        self.over |= self.x < 0.0 <= info["ball"][0]
        self.x = info["ball"][0]


def play_points(player: Any, opponent: Any, serves: int, server: int,
                rally_time_limit: float = RALLY_TIME_LIMIT, first_seed: int = 0
                ) -> dict[str, Any]:
    """``serves`` points (seeds ``first_seed`` on) served by ``server``, each played until a
    point is won or the rally becomes a let (``rally_time_limit`` s without a point): points
    won by player 0 and by player 1, lets, the rally lengths (seat contacts), and in how
    many points player 0's seat touched the ball (``touched``) and player 0 sent the ball
    over the net (``sent_over``: the ball went from its half to the other)."""
    env = gym.make(ENV_ID, opponent=opponent, points_to_win=1,
                   rally_time_limit=rally_time_limit)
    won, lost, lets, rallies, touched, sent_over = 0, 0, 0, [], 0, 0
    for seed in range(first_seed, first_seed + serves):
        tally = _PointTally(env)
        ep = run_episode(env, player, seed=seed, options={"server": [server]},
                         name="player 0", where="Volley point", start=tally.start,
                         observe=tally.observe, stop=_is_let)
        r = ep["rewards"][-1]
        won += r > 0
        lost += r < 0
        lets += r == 0
        rallies.append(tally.rally)
        touched += tally.touch
        sent_over += tally.over
    return {"won": int(won), "lost": int(lost), "lets": int(lets), "served": serves,
            "rally_mean": float(np.mean(rallies)), "rally_max": int(np.max(rallies)),
            "touched": int(touched), "sent_over": int(sent_over)}


def computer(serves: int, player0_settings: dict[str, float] | None = None,
             rally_time_limit: float = RALLY_TIME_LIMIT) -> list[dict[str, Any]]:
    """The computer player against itself, ``serves`` points from each side (printed as a
    Markdown table); returns the two :func:`play_points` results. ``player0_settings``
    changes player 0's computer player (:class:`VolleyAIController` keywords, e.g.
    ``{"max_send_speed": 8.5}``); player 1 stays the default. A rally lasting
    ``rally_time_limit`` s without a point is a let."""
    player0 = computer_for(ENV_ID, player0_settings, "--player0-settings")
    print("| server | won by player 0 | won by player 1 | won by the server | lets | "
          "mean rally (contacts) | max |")
    print("|---|---|---|---|---|---|---|")
    results = []
    for server in (0, 1):
        res = play_points(player0, computer_for(ENV_ID), serves, server, rally_time_limit)
        by_server = res["won"] if server == 0 else res["lost"]
        print(f"| player {server} | {res['won']} | {res['lost']} | {by_server}/{serves} | "
              f"{res['lets']} | {res['rally_mean']:.1f} | {res['rally_max']} |")
        results.append(res)
    return results


def elo_ratings(names: list[str], results: dict[tuple[int, int], float],
                rounds: int = 200) -> list[float]:
    """Elo ratings (mean 1000) fitted to the pairwise point shares by repeated updates."""
    ratings = np.full(len(names), 1000.0)
    for _ in range(rounds):
        for (i, j), share in results.items():
            expected = 1.0 / (1.0 + 10 ** ((ratings[j] - ratings[i]) / 400.0))
            ratings[i] += 8.0 * (share - expected)
            ratings[j] -= 8.0 * (share - expected)
    return list(ratings - ratings.mean() + 1000.0)


def evenly_spaced(items: list[Any], most: int | None) -> list[Any]:
    """At most ``most`` of ``items``, evenly spaced, the first and last kept (all if None)."""
    if most is None or len(items) <= most:
        return list(items)
    if most < 2:
        raise ValueError(f"pool_max must be at least 2, got {most}")
    picks = np.linspace(0, len(items) - 1, most).round().astype(int)
    return [items[k] for k in sorted(set(picks.tolist()))]


def benchmark(run: Path, serves: int, pool_serves: int,
              pool_max: int | None = POOL_MAX,
              rally_time_limit: float = RALLY_TIME_LIMIT,
              which: str = "final") -> dict[str, Any]:
    """The run's final policy (``which="best"``: the one :func:`select` kept) against the
    computer player, random and zero opponents (``serves`` points from each side, seeds
    ``0..serves-1``), and the pool's round-robin (``pool_serves`` from each side a pair; at
    most ``pool_max`` players, the policy and evenly spaced snapshots, None for all) with
    Elo ratings, a rally of ``rally_time_limit`` s without a point being a let. Writes
    ``benchmark.md``, ``elo.md`` and ``elo.png`` into the run (with another limit,
    ``benchmark_<L>s.md``, ``elo_<L>s.md`` and ``elo_<L>s.png``; for the best policy,
    ``benchmark_best.md`` and so on, so that the default tables stay); returns the
    figures. The best policy is refused when its selection played any of these seeds."""

    if not (run / MODEL_FILE).is_file():
        raise ValueError(f"{run} is not a self-play run folder (no model.zip)")
    suffix = check_rally_time_limit(rally_time_limit)
    if pool_max is not None and pool_max < 3:
        raise ValueError(f"pool_max must be at least 3 (the pool's first and last snapshots "
                         f"and the policy), got {pool_max}")
    if which == "best":
        chosen = read_best(run)
        seen = range(chosen["first_seed"], chosen["first_seed"] + chosen["serves"])
        if seen.start < serves:
            raise ValueError(f"{run}'s best policy was selected on seeds {seen.start}.."
                             f"{seen.stop - 1}, which overlap the benchmark's 0..{serves - 1}: "
                             f"select it again with a higher --first-seed")
        suffix = "_best" + suffix
    elif which != "final":
        raise ValueError(f"which must be 'final' or 'best', not {which!r}")
    policy = PolicyController.from_run(run, which)
    against, lines = _against_fixed_opponents(policy, serves, rally_time_limit)
    (run / f"benchmark{suffix}.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    names, ratings, results = _pool_round_robin(run, policy, which, pool_serves, pool_max,
                                                rally_time_limit, suffix)
    return {"against": against, "elo": dict(zip(names, ratings)), "pairs": results}


def _against_fixed_opponents(policy: Any, serves: int, rally_time_limit: float
                             ) -> tuple[dict[str, dict[str, Any]], list[str]]:
    """The policy's points against the computer player, random and zero, ``serves`` served
    by each side: the figures and their Markdown table."""
    from drubble_gym.controllers import RandomController, ZeroController

    lines = [f"| opponent | points won (of {2 * serves}) | lost | lets | serving | receiving "
             f"| mean rally (contacts) | touched | sent over |",
             "|---|---|---|---|---|---|---|---|---|"]
    against: dict[str, dict[str, Any]] = {}
    for name, opponent in (("computer player", "game_ai"), ("random", RandomController()),
                           ("zero", ZeroController())):
        a = play_points(policy, opponent, serves, 0, rally_time_limit)
        b = play_points(policy, opponent, serves, 1, rally_time_limit)
        won = a["won"] + b["won"]
        touched, over = a["touched"] + b["touched"], a["sent_over"] + b["sent_over"]
        against[name] = {"won": won, "lost": a["lost"] + b["lost"],
                         "lets": a["lets"] + b["lets"], "serving": a["won"],
                         "receiving": b["won"], "points": 2 * serves, "touched": touched,
                         "sent_over": over}
        lines.append(f"| {name} | {won} ({won / (2 * serves):.0%}) | {a['lost'] + b['lost']} | "
                     f"{a['lets'] + b['lets']} | {a['won']}/{serves} | {b['won']}/{serves} | "
                     f"{(a['rally_mean'] + b['rally_mean']) / 2:.1f} | {touched} | {over} |")
    return against, lines


def _pool_round_robin(run: Path, policy: Any, which: str, pool_serves: int,
                      pool_max: int | None, rally_time_limit: float, suffix: str
                      ) -> tuple[list[str], list[float], dict[tuple[int, int], float]]:
    """The round-robin of evenly spaced pool snapshots and the policy, ``pool_serves`` a
    side a pair, with Elo ratings (``elo<suffix>.md`` and ``.png`` in the run)."""
    picked = evenly_spaced(pool_snapshots(run), None if pool_max is None else pool_max - 1)
    names = [p.stem for p in picked] + [which]
    players = [load_snapshot(p) for p in picked] + [policy]
    results: dict[tuple[int, int], float] = {}
    for i in range(len(players)):
        for j in range(i + 1, len(players)):
            games = [play_points(players[i], players[j], pool_serves, s, rally_time_limit)
                     for s in (0, 1)]
            results[i, j] = sum(g["won"] + 0.5 * g["lets"] for g in games) / (2 * pool_serves)
    ratings = elo_ratings(names, results)
    if not math.isfinite(sum(ratings)):
        raise RuntimeError("non-finite Elo ratings")
    lines = ["| player | Elo |", "|---|---|"] + [f"| {n} | {r:.0f} |"
                                                 for n, r in zip(names, ratings)]
    (run / f"elo{suffix}.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    _elo_plot(dict(zip(names, ratings)), run / f"elo{suffix}.png", "Elo (one-point games)",
              f"Round-robin of the pool ({2 * pool_serves} serves a pair)")
    print(f"wrote {run / f'benchmark{suffix}.md'}, {run / f'elo{suffix}.md'} and "
          f"{run / f'elo{suffix}.png'}")
    return names, ratings, results


def play_double(player: Any, partner: Any, seeds: int) -> dict[str, float]:
    """``seeds`` DrubbleDouble-v0 games (seeds ``0..seeds-1``), ``player`` as player 0 and
    ``partner`` as player 1: the mean and standard deviation of the bounces (both players'
    scored seat bounces) and of the game's score, and the mean game time (s)."""
    env = gym.make(DOUBLE_ID, partner=partner)
    step_time = env.unwrapped.task.step_time
    bounces, scores, times = [], [], []
    for seed in range(seeds):
        ep = run_episode(env, player, seed=seed, name="player 0", where="Double game")
        bounces.append(ep["info"]["bounces"])
        scores.append(ep["info"]["score"])
        times.append(ep["length"] * step_time)
    return {"bounces": float(np.mean(bounces)), "bounces_std": float(np.std(bounces)),
            "score": float(np.mean(scores)), "score_std": float(np.std(scores)),
            "time": float(np.mean(times)), "games": seeds}


def double_benchmark(runs: list[Path], seeds: int, self_partner: bool = False,
                     out: Path | None = None) -> list[dict[str, Any]]:
    """The computer-player pair, then each run's policy with the computer partner (and,
    with ``self_partner``, with itself) on DrubbleDouble-v0's seeds ``0..seeds-1``; prints
    a Markdown table (and writes it to ``out/games.md`` with ``out``) and returns its
    rows."""
    pairs: list[tuple[str, Any, Any]] = [("computer player", computer_for(DOUBLE_ID), "game_ai")]
    for run in runs:
        if not (Path(run) / MODEL_FILE).is_file():
            raise ValueError(f"{run} is not a training run folder (no model.zip)")
        pairs.append((f"{Path(run).name}", PolicyController.from_run(run), "game_ai"))
        if self_partner:
            pairs.append((f"{Path(run).name}", PolicyController.from_run(run),
                          PolicyController.from_run(run)))
    lines = [f"| player 0 | player 1 | bounces (mean ± sd, {seeds} games) | score (mean ± sd) "
             "| game time (s) |", "|---|---|---|---|---|"]
    print("\n".join(lines), flush=True)
    rows = []
    for name, player, partner in pairs:
        res = play_double(player, partner, seeds)
        mate = "computer player" if partner == "game_ai" else "itself"
        lines.append(f"| {name} | {mate} | {res['bounces']:.2f} ± {res['bounces_std']:.2f} | "
                     f"{res['score']:.0f} ± {res['score_std']:.0f} | {res['time']:.1f} |")
        print(lines[-1], flush=True)
        rows.append({"player": name, "partner": mate, **res})
    if out is not None:
        text = "\n".join(lines) + "\n"
        atomic_write(Path(out) / GAMES_FILE, lambda tmp: tmp.write_text(text))
    return rows


def report(kind: str, run: Path | None, games: int = 100, which: str = "final",
           league_games: int = 20) -> Any:
    """A two-player env's benchmark (``kind``: its profile's ``matches``): Volley's whole
    games (:func:`games_benchmark`), Double's pairs (:func:`double_benchmark`, the run
    with the computer partner and with itself); each writes its table to the run's
    ``games.md`` and the figures to ``games.json``. Without a run, the computer players
    alone."""
    if kind == "double":
        runs = [] if run is None else [Path(run)]
        figures: Any = {"pairs": double_benchmark(runs, games, self_partner=bool(runs),
                                                  out=run)}
    else:
        figures = games_benchmark(run, games, 0, which, league_games)
    if run is not None:
        text = json.dumps({"which": which, "games": games, **figures}, indent=2,
                          default=float) + "\n"
        atomic_write(Path(run) / GAMES_JSON_FILE, lambda tmp: tmp.write_text(text))
    return figures


def games_benchmark(run: Path | None, games: int = 100, first_seed: int = 0,
                    which: str = "final", league_games: int = 20) -> dict[str, Any]:
    """Whole Volley games to 5 with the env's defaults (``drubble_gym.benchmark.games``):
    the run's policy (``which``: final or best) against the computer player at every
    level, a random and a zero opponent, ``games`` games each on seeds ``first_seed ..``
    (the first server alternating); and the Elo league of all of them, the levels also
    playing each other ``league_games`` games a pair, and the run's warm-start clone and
    pool snapshots (:func:`league_members`) ``league_games`` against each level. Without
    a run, the league of the levels alone. Writes ``games.md`` and ``games_elo.png``
    into the run (prints them either way) and returns the rows and the ratings."""
    from drubble_gym.benchmark.games import elo, match
    from drubble_gym.controllers.volley_ai import VOLLEY_LEVELS, VolleyAIController

    opponents: dict[str, Any] = {f"computer ({level})": VolleyAIController(level=level)
                                 for level in VOLLEY_LEVELS}
    rows: dict[str, dict[str, Any]] = {}
    records: dict[tuple[str, str], tuple[int, int]] = {}
    if run is not None:
        policy = PolicyController.from_run(run, which)
        for name, opponent in {**opponents, "random": "random", "zero": "zero"}.items():
            rows[name] = match(policy, opponent, games, first_seed)
            records[("policy", name)] = (rows[name]["won"], rows[name]["lost"])
            print(games_table({name: rows[name]}, games, first_seed)[-1], flush=True)
    levels = list(VOLLEY_LEVELS)
    for i, a in enumerate(levels):
        for b in levels[i + 1:]:
            player = partial(VolleyAIController.from_env, level=a)  # player 0's side
            res = match(player, opponents[f"computer ({b})"], league_games, first_seed)
            records[(f"computer ({a})", f"computer ({b})")] = (res["won"], res["lost"])
    for name, member in ({} if run is None else league_members(Path(run))).items():
        for level in levels:
            res = match(member, opponents[f"computer ({level})"], league_games, first_seed)
            records[(name, f"computer ({level})")] = (res["won"], res["lost"])
    ratings = elo(records)
    text = _games_table(rows, ratings, games, first_seed)
    print(text)
    if run is not None:
        atomic_write(Path(run) / GAMES_FILE, lambda tmp: tmp.write_text(text))
        _elo_plot(ratings, Path(run) / GAMES_ELO_FILE)
    return {"against": rows, "elo": ratings}


LEAGUE_SNAPSHOTS = 6  # pool snapshots in the league, evenly spaced, the last among them


def league_members(run: Path) -> dict[str, Any]:
    """The run's other policies for the Elo league: the warm-start clone (the run folder
    its ``run.json`` started from, when it is one) and up to :data:`LEAGUE_SNAPSHOTS` of
    its pool snapshots, evenly spaced and the last among them, by name."""
    members: dict[str, Any] = {}
    start = (read_run(run).get("warm_start") or {}).get("from")
    if isinstance(start, str) and (Path(start) / MODEL_FILE).is_file():
        members["clone (warm start)"] = PolicyController.from_run(Path(start))
    snapshots = pool_snapshots(run)
    if snapshots:
        picks = np.linspace(0, len(snapshots) - 1, min(LEAGUE_SNAPSHOTS, len(snapshots)))
        for k in sorted({int(round(i)) for i in picks}):
            members[snapshots[k].stem.replace("_", " ")] = load_snapshot(snapshots[k])
    return members


def _games_table(rows: dict[str, dict[str, Any]], ratings: dict[str, float], games: int,
                 first_seed: int) -> str:
    lines = games_table(rows, games, first_seed)
    lines += ["", "| player | Elo |", "|---|---|"]
    lines += [f"| {n} | {v:.0f} |" for n, v in sorted(ratings.items(), key=lambda kv: -kv[1])]
    return "\n".join(lines) + "\n"


def _elo_plot(ratings: dict[str, float], path: Path, xlabel: str = "Elo (whole games)",
              title: str = "") -> None:
    """The players' Elo ratings as horizontal bars, lowest at the bottom, into ``path``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = sorted(ratings, key=ratings.get)
    fig, ax = plt.subplots(figsize=(6, 3))
    ax.barh(range(len(names)), [ratings[n] for n in names])
    ax.set_yticks(range(len(names)), names)
    ax.set_xlabel(xlabel)
    if title:
        ax.set_title(title)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
