"""The settings of a self-play run, one frozen value: what ``python -m train selfplay
train`` takes as flags and what ``run.json`` records."""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from typing import Any

from train.profiles.players import DOUBLE_ID, ENV_ID, computer_for


@dataclass(frozen=True)
class SelfPlaySettings:
    """How PPO trains against its pool (``train.selfplay.fit``): it stops after
    ``timesteps`` or, if given, ``max_minutes`` of wall-clock, whichever comes first;
    every ``join_every`` PPO updates the policy joins the pool.

    All ``n_envs`` envs step in one native vector env; the opponents are a
    :class:`BatchPoolOpponents` (``slots`` policies of the pool refreshed at every
    rollout, the computer at a share going linearly from ``computer_share`` to
    ``computer_share_end`` over ``timesteps``). ``shaping`` is passed to the env
    (Double: on if nonzero), ``points_to_win`` too (Volley only). With ``normalize`` the
    observations and rewards go through SB3's ``VecNormalize`` and every snapshot is saved
    with its statistics (``snapshot_<k>.pkl``), which its copy in the pool uses.

    ``warm_start="computer"`` first clones the computer player into the policy's actor
    (:func:`train.selfplay.warmstart.warm_start`: ``bc_samples`` expert steps with action
    noise ``bc_noise``, then ``dagger_rounds`` DAgger rounds of as many steps, ``bc_epochs``
    epochs per fit, each round also ``bc_other_players`` (random, zero, self) as the other
    player; with ``normalize`` the expert data sets the observation statistics, frozen),
    plays the clone against the computer on ``bc_eval_serves`` serves from each side, and
    starts the pool with it; ``run.json`` records both under ``warm_start``. A run folder
    as ``warm_start`` starts from its policy instead
    (:func:`train.selfplay.warmstart.load_warm_start`, the same ``net_arch``). During the
    first ``value_warmup_updates`` PPO updates the actor (and ``log_std``) is frozen, so
    that only the critic learns the clone's returns. ``timesteps=0`` stops after the warm
    start. With ``bc_anchor_steps``, after each PPO update the actor takes that many Adam
    steps (PPO's ``learning_rate``) of the MSE to the computer player's actions on 4096
    observations of the rollout (:class:`train.selfplay.warmstart.ComputerAnchor`), which
    keeps it near the computer while PPO changes it. ``expert_settings`` (keywords of the computer
    player, e.g. ``{"max_send_speed": 8.5}``) change the computer player that is cloned and
    that the anchor pulls toward; the computer opponent (or partner) stays the default. A
    run that fails before it is written removes the folder it created."""

    timesteps: int = 200_000
    n_envs: int = 8
    join_every: int = 5
    seed: int = 0
    computer_share: float = 0.0
    max_minutes: float | None = None
    n_steps: int = 512
    env_id: str = ENV_ID
    computer_share_end: float | None = None
    shaping: float = 0.0
    points_to_win: int | None = None
    normalize: bool = False
    slots: int = 4
    batch_size: int = 256
    log_every: int = 10
    net_arch: tuple[int, ...] = (64, 64)
    log_std_init: float = 0.0
    learning_rate: float = 3e-4
    warm_start: str = "none"
    bc_samples: int = 200_000
    dagger_rounds: int = 2
    bc_epochs: int = 20
    bc_noise: float = 0.1
    bc_eval_serves: int = 20
    value_warmup_updates: int = 0
    n_epochs: int = 10
    target_kl: float | None = None
    bc_anchor_steps: int = 0
    bc_other_players: tuple[str, ...] = ()
    expert_settings: dict[str, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        object.__setattr__(self, "bc_other_players", tuple(self.bc_other_players))
        object.__setattr__(self, "expert_settings", dict(self.expert_settings or {}))

    def check(self) -> None:
        """``ValueError`` naming the flag of the first setting out of its range."""
        from train.selfplay import warmstart

        s = self
        warmstart.check_warm_start(s.warm_start, s.bc_samples, s.dagger_rounds, s.bc_epochs,
                                   s.bc_noise, s.value_warmup_updates)
        if not (isinstance(s.bc_eval_serves, int) and s.bc_eval_serves >= 0):
            raise ValueError(f"--bc-eval-serves must be a whole number >= 0, "
                             f"got {s.bc_eval_serves!r}")
        if not (isinstance(s.n_epochs, int) and s.n_epochs >= 1):
            raise ValueError(f"--n-epochs must be a whole number >= 1, got {s.n_epochs!r}")
        if s.target_kl is not None and not s.target_kl > 0:
            raise ValueError(f"--target-kl must be positive, got {s.target_kl}")
        warmstart.check_other_players(s.bc_other_players)
        if not (isinstance(s.bc_anchor_steps, int) and s.bc_anchor_steps >= 0):
            raise ValueError(f"--bc-anchor-steps must be a whole number >= 0, "
                             f"got {s.bc_anchor_steps!r}")
        if not s.learning_rate > 0:
            raise ValueError(f"--learning-rate must be positive, got {s.learning_rate}")
        if not (isinstance(s.timesteps, int) and s.timesteps >= 0):
            raise ValueError(f"--timesteps must be a whole number >= 0, got {s.timesteps!r}")
        if s.env_id not in (ENV_ID, DOUBLE_ID):
            raise ValueError(f"env_id must be {ENV_ID} or {DOUBLE_ID}, got {s.env_id!r}")
        if s.expert_settings:
            if s.warm_start != "computer" and not s.bc_anchor_steps:
                raise ValueError("--expert-settings needs --warm-start computer or "
                                 "--bc-anchor-steps: nothing else uses the expert")
            computer_for(s.env_id, s.expert_settings)  # raises for a setting it does not take


def settings_from_args(args: Any) -> SelfPlaySettings:
    """The settings the parsed flags of ``python -m train selfplay train`` give (a field
    without a flag keeps its default; ``--env`` is ``env_id``)."""
    given = {f.name: getattr(args, f.name) for f in fields(SelfPlaySettings)
             if hasattr(args, f.name)}
    return SelfPlaySettings(**given, env_id=args.env)
