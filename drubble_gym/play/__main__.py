"""``python -m drubble_gym.play``: play a dRuBbLe env with the keyboard or a gamepad."""

from __future__ import annotations

import argparse
import sys

from .game import DIFFICULTY_KEYS, NoDisplayError, PlayGame, check_display


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m drubble_gym.play",
        description="Play dRuBbLe: arrows run (left/right) and push the legs (up/down), "
                    "W/S extend/retract the arm, A/D tilt the stool; Space sets the "
                    "throw's angle, then its speed (Enter: the seeded throw); P pauses, "
                    "R restarts, Q quits.")
    parser.add_argument("--env", default="DrubbleJuggle-v0",
                        help="env id (default DrubbleJuggle-v0; also Drubble-v0, "
                             "DrubbleVolley-v0, DrubbleDouble-v0)")
    parser.add_argument("--difficulty", choices=sorted(set(DIFFICULTY_KEYS.values())),
                        default=None, help="DrubbleJuggle-v0's difficulty (default: hard)")
    parser.add_argument("--seed", type=int, default=None,
                        help="seed of the first game (game k uses seed + k); default random")
    parser.add_argument("--record", metavar="DATASET_ID", default=None,
                        help="record the games as this new Minari dataset "
                             "(e.g. drubble/DrubbleJuggle-v0/human-v0)")
    parser.add_argument("--scores", metavar="FILE", default=None,
                        help="high-score file (default: high_scores.json in the user data dir)")
    parser.add_argument("--fps", type=float, default=None,
                        help="frames per second (default: the env's, real time)")
    other = parser.add_mutually_exclusive_group()
    other.add_argument("--level", choices=("easy", "normal", "hard"), default=None,
                       help="DrubbleVolley-v0: the computer player's level (default normal)")
    other.add_argument("--opponent", metavar="RUN", default=None,
                       help="Volley / Double: play against (with) a trained agent: 'agent' "
                            "(the shipped one), a run folder, a model .zip or a .npz")
    other.add_argument("--two-players", action="store_true",
                       help="Volley / Double: two people on one keyboard (player 0: "
                            "A/D W/S T/G Z/X, player 1: arrows I/K J/L) or two gamepads")
    args = parser.parse_args(argv)
    try:
        check_display()
        game = PlayGame(args.env, difficulty=args.difficulty, seed=args.seed,
                        record=args.record, scores_path=args.scores, fps=args.fps,
                        level=args.level, opponent=args.opponent,
                        two_players=args.two_players)
        game.run()
    except NoDisplayError as e:
        print(f"drubble_gym.play: {e}", file=sys.stderr)
        return 2
    except ValueError as e:
        print(f"drubble_gym.play: {e}", file=sys.stderr)
        return 2
    if game.last_result is not None:
        print(f"last game: {game.last_result}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
