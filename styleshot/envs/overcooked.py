"""Overcooked as a PettingZoo `ParallelEnv` over the `overcooked` package (paper §4.1, App. B).

The dynamics, layouts, rewards and lossless encoding are the package's (`OvercookedEnv.step`);
this module only adds the PettingZoo API around them:

- agents `player_0` and `player_1`; `env.agents[i]` is player i; action k is `Action.ALL_ACTIONS[k]`
  (↑ ↓ → ← stay interact), all six always legal, so there is no action mask;
- observations: each player's lossless grid encoding (`mdp.lossless_state_encoding`, W×H×26, so
  5×4×26 on cramped_room), `observation="grid"`, or flattened for an MLP (`"flat"`, the default);
- rewards: one team reward for both players, the sparse delivery reward (20 a soup) plus
  `shaping_factor` × the package's shaped rewards of both players (onion in pot 3, dish pickup 3,
  soup pickup 5); the factor is set, and annealed by the trainer, with `set_shaping_factor`;
- the episode truncates at `horizon` steps (no terminal states);
- `info[agent]["record"]`, one float32 vector of what the style features read, its columns named
  by `RECORD_FIELDS` (`record_fields(record)` gives them by name): x, y and partner_x, partner_y,
  orientation (index of `Direction.ALL_DIRECTIONS`), held and partner_held (index of `HELD`),
  blocked (a move that left the player where it was), collision (the package's collision rule
  fired, for both players), sparse_reward and shaped_reward (this player's own), then one
  `event_<name>` flag per `EVENT_TYPES` entry (soup_delivery, potting_onion, ...) for this step.
  One vector, not a dict of keys, so TorchRL writes one tensor per step.

The package pickles motion planners into its own site-packages folder; `use_planner_cache` is
the one place that points it at ours (`STYLESHOT_CACHE`, default ~/.cache/styleshot).
"""

from __future__ import annotations

import functools
import os
from pathlib import Path

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from styleshot import StyleshotError

AGENTS = ("player_0", "player_1")
GROUP = "player"  # TorchRL's group of both agents (PettingZooWrapper groups "player_<i>" as "player")
NUM_ACTIONS = 6
HELD = ("nothing", "onion", "tomato", "dish", "soup")


@functools.lru_cache(maxsize=1)
def layouts() -> tuple[str, ...]:
    """Every two-chef layout the `overcooked` package ships (four of its test layouts have one or three)."""
    from overcooked.static import LAYOUTS_DIR
    from overcooked.utils import read_layout_dict

    names = sorted(p.stem for p in Path(LAYOUTS_DIR).glob("*.layout"))
    return tuple(n for n in names if sum(c.isdigit() for c in read_layout_dict(n)["grid"]) == 2)


def planner_cache() -> Path:
    return Path(os.environ.get("STYLESHOT_CACHE", Path.home() / ".cache" / "styleshot")) / "overcooked_planners"


def use_planner_cache() -> Path:
    """Point the package's motion-planner pickles at our cache folder (the one patch we make): the
    planners are written by `overcooked.planning.planners` and read by `overcooked.data.planners`."""
    import overcooked.data.planners as reader
    import overcooked.planning.planners as writer

    folder = planner_cache()
    folder.mkdir(parents=True, exist_ok=True)
    reader.PLANNERS_DIR = writer.PLANNERS_DIR = str(folder)
    return folder


def event_types() -> list[str]:
    from overcooked.mdp.overcooked_mdp import EVENT_TYPES

    return list(EVENT_TYPES)


RECORD_STATE = ("x", "y", "partner_x", "partner_y", "orientation", "held", "partner_held", "blocked",
                "collision", "sparse_reward", "shaped_reward")
EVENTS: tuple[str, ...] = tuple(event_types())  # the package's per-step event flags, in its order
RECORD_FIELDS: tuple[str, ...] = RECORD_STATE + tuple(f"event_{e}" for e in EVENTS)
FIELD = {name: i for i, name in enumerate(RECORD_FIELDS)}  # column of each field in a record


HELD_INDEX = {name: i for i, name in enumerate(HELD)}


@functools.lru_cache(maxsize=1)
def _orientations() -> dict:
    """Index of each of the package's directions (the moves of `Action.ALL_ACTIONS`)."""
    from overcooked.mdp.actions import Direction

    return {d: i for i, d in enumerate(Direction.ALL_DIRECTIONS)}


def record_fields(record) -> dict:
    """A record's columns by name (the last axis of `record` is the record)."""
    return {name: record[..., i] for i, name in enumerate(RECORD_FIELDS)}


def _game(mdp, horizon: int):
    """The package's `OvercookedEnv` on `mdp`, keeping each step's MDP infos (event flags included),
    which its `step` otherwise folds into per-episode stats."""
    from overcooked import OvercookedEnv

    class EventKeepingEnv(OvercookedEnv):
        def _update_game_stats(self, infos):
            self.last_mdp_infos = infos
            super()._update_game_stats(infos)

    return EventKeepingEnv(mdp_generator_fn=lambda *_, **__: mdp, horizon=horizon, info_level=0)


def max_episode_steps(env_cfg) -> int:
    """Steps in an Overcooked game: its horizon."""
    return int(env_cfg.horizon)


def check_settings(layout: str, horizon: int, observation: str = "flat") -> None:
    """One sentence for an unknown layout, a horizon ≤ 0 or an unknown observation kind."""
    if layout not in layouts():
        raise StyleshotError(f"Unknown Overcooked layout '{layout}': expected one of {', '.join(layouts())}.")
    if isinstance(horizon, bool) or not isinstance(horizon, (int, np.integer)) or horizon <= 0:
        raise StyleshotError(f"env.horizon must be a positive number of steps, got {horizon}.")
    if observation not in ("flat", "grid"):
        raise StyleshotError(f"Unknown Overcooked observation '{observation}': expected flat or grid.")


class OvercookedParallelEnv(ParallelEnv):
    """Two chefs on one `overcooked` layout, as a PettingZoo parallel env (see the module doc)."""

    metadata = {"name": "styleshot_overcooked_v0", "render_modes": [], "is_parallelizable": True}

    def __init__(self, layout: str = "cramped_room", horizon: int = 400, shaping_factor: float = 1.0,
                 observation: str = "flat", old_dynamics: bool = False):
        from overcooked import OvercookedGridworld

        check_settings(layout, horizon, observation)
        use_planner_cache()
        self.layout, self.horizon, self.observation = layout, int(horizon), observation
        self.mdp = OvercookedGridworld.from_layout_name(layout, old_dynamics=old_dynamics)
        self.base_env = _game(self.mdp, self.horizon)
        self.shaping_factor = float(shaping_factor)
        self.possible_agents = list(AGENTS)
        self.agents: list[str] = []
        self.first_cut: int | None = None  # the first episode truncates at this step (games out of phase)
        self.events = EVENTS
        grid = tuple(int(n) for n in self.mdp.lossless_state_encoding_shape)
        self._obs_shape = grid if observation == "grid" else (int(np.prod(grid)),)

    @functools.lru_cache(maxsize=None)
    def observation_space(self, agent):
        return spaces.Box(0.0, np.inf, shape=self._obs_shape, dtype=np.float32)

    @functools.lru_cache(maxsize=None)
    def action_space(self, agent):
        return spaces.Discrete(NUM_ACTIONS)

    def set_shaping_factor(self, factor: float) -> None:
        self.shaping_factor = float(factor)

    @property
    def game_state(self):
        """The package's `OvercookedState` now."""
        return self.base_env.state

    def observations(self) -> np.ndarray:
        """Both players' observations now, [2, *observation shape] float32 (the package's encoding)."""
        encodings = self.mdp.lossless_state_encoding(self.base_env.state, horizon=self.horizon)
        return np.array(encodings, dtype=np.float32).reshape(len(encodings), *self._obs_shape)

    def records(self, joint_action=None, before=None, mdp_infos=None) -> np.ndarray:
        """Both players' `info["record"]` [2, len(RECORD_FIELDS)] after a reset, or after
        `joint_action` took state `before` to the current one (built as one flat list, then one array)."""
        orientations = _orientations()
        state = self.base_env.state
        (x0, y0), (x1, y1) = now = state.player_positions
        held = [HELD_INDEX[p.held_object.name] if p.held_object is not None else 0 for p in state.players]
        facing = [orientations[p.orientation] for p in state.players]
        if joint_action is None:
            zeros = [0] * (len(RECORD_FIELDS) - FIELD["blocked"])  # nothing happened yet
            values = [x0, y0, x1, y1, facing[0], held[0], held[1], *zeros, x1, y1, x0, y0, facing[1], held[1], held[0], *zeros]
            return np.array(values, dtype=np.float32).reshape(2, -1)
        old = before.player_positions
        intended = tuple(self.mdp._move_if_direction(p.position, p.orientation, a)[0]
                         for p, a in zip(before.players, joint_action))  # the package's move, before collisions
        collision = self.mdp.is_transition_collision(old, intended)
        sparse, shaped = mdp_infos["sparse_reward_by_agent"], mdp_infos["shaped_reward_by_agent"]
        first, second = zip(*mdp_infos["event_infos"].values())  # the package fills it in EVENT_TYPES order, as EVENTS
        values = [x0, y0, x1, y1, facing[0], held[0], held[1],
                  joint_action[0] in orientations and now[0] == old[0], collision, sparse[0], shaped[0],
                  *first,
                  x1, y1, x0, y0, facing[1], held[1], held[0],
                  joint_action[1] in orientations and now[1] == old[1], collision, sparse[1], shaped[1],
                  *second]
        return np.array(values, dtype=np.float32).reshape(2, -1)

    def _per_agent(self, observations, records):
        return ({agent: observations[i] for i, agent in enumerate(self.possible_agents)},
                {agent: {"record": records[i]} for i, agent in enumerate(self.possible_agents)})

    def restart(self) -> tuple[np.ndarray, np.ndarray]:
        """`reset` as arrays: (observations, records) of both players."""
        self.base_env.reset(regen_mdp=False)
        self.agents = list(self.possible_agents)
        return self.observations(), self.records()

    def reset(self, seed=None, options=None):
        """The layout's standard start state (Overcooked is deterministic; `seed` changes nothing)."""
        return self._per_agent(*self.restart())

    def joint_action(self, actions: dict) -> tuple:
        """The package's joint action for `{agent: index}`; anything but an integer 0-5 is refused."""
        from overcooked import Action

        joint = []
        for agent in self.possible_agents:
            a = actions.get(agent) if isinstance(actions, dict) else None
            value = a if type(a) is int or a is None or np.asarray(a).size != 1 else np.asarray(a).item()
            if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)) or not 0 <= value < NUM_ACTIONS:
                raise StyleshotError(f"The Overcooked action of {agent} must be an integer in 0-5, got {a!r}.")
            joint.append(Action.ALL_ACTIONS[int(value)])
        return tuple(joint)

    def advance(self, actions: dict) -> tuple[np.ndarray, np.ndarray, float, bool]:
        """`step` as arrays: (observations, records, team reward, episode over)."""
        return self.advance_joint(self.joint_action(actions))

    def advance_joint(self, joint: tuple) -> tuple[np.ndarray, np.ndarray, float, bool]:
        """`advance` with the package's joint action, already checked (the TorchRL wrapper checks a
        whole batch of action indices at once)."""
        if not self.agents:
            raise StyleshotError("This Overcooked episode is over (or was never reset): call reset() before step().")
        before = self.base_env.state
        _, sparse, done, info = self.base_env.step(joint)
        team = float(sparse) + self.shaping_factor * float(sum(info["shaped_r_by_agent"]))
        if self.first_cut is not None and self.base_env.state.timestep >= self.first_cut:
            done, self.first_cut = True, None
        if done:
            self.agents = []
        return self.observations(), self.records(joint, before, self.base_env.last_mdp_infos), team, bool(done)

    def step(self, actions: dict):
        agents = list(self.agents)
        observations, records, team, done = self.advance(actions)
        observations, infos = self._per_agent(observations, records)
        return (observations, {a: team for a in agents}, {a: False for a in agents}, {a: done for a in agents}, infos)

    def render(self):
        return None

    def close(self):
        pass


@functools.lru_cache(maxsize=1)
def _team_wrapper_class():
    """`TeamPettingZooWrapper`, built on first use so importing this module does not import TorchRL."""
    import torch
    from tensordict import TensorDict
    from torchrl.envs import PettingZooWrapper

    class TeamPettingZooWrapper(PettingZooWrapper):
        """TorchRL's `PettingZooWrapper` for parallel envs whose agents all act at every step and end
        together (Overcooked), over one game or several stepped in lockstep.

        The specs and keys are the stock wrapper's (made from the first game); with n > 1 games they
        gain a leading batch dimension [n], so one TorchRL step (and one policy call) advances every
        game. Each step's TensorDict is filled by stacking arrays once, not per agent and per key
        (`python -m styleshot.bench overcooked_env`, idle: 0.25 of the raw game's speed with one
        game, 0.77 with 64, 0.83 with 256; TorchRL's generic loop ran at 0.13 with one, under load)."""

        def __init__(self, games: list, **kwargs):
            from overcooked import Action

            self._games = list(games)
            self._moves = Action.ALL_ACTIONS  # action index k → the package's action
            self._last = [None] * len(self._games)  # each game's last (observations, records); None before its first
            super().__init__(self._games[0], **kwargs)
            if len(self._games) > 1:  # the stock wrapper refuses a batch size: expand its specs ourselves
                locked = self.is_spec_locked
                self.set_spec_lock_(False)
                n = len(self._games)
                self.__dict__["_output_spec"] = self.output_spec.expand(n)
                self.__dict__["_input_spec"] = self.input_spec.expand(n)
                self.__dict__["_batch_size"] = torch.Size([n])
                self.set_spec_lock_(locked)

        @property
        def games(self) -> list:
            return self._games

        def _outputs(self, observations: list, records: list, flags: dict) -> TensorDict:
            """The step's TensorDict from each game's (observations, records) and the team's flags [n, 1, 1]."""
            observations, records = np.stack(observations), np.stack(records)  # [n, 2, ...]
            if not self.batch_size:
                observations, records = observations[0], records[0]
            batch = self.batch_size + (len(self._games[0].possible_agents),)
            group = {k: v.reshape(*self.batch_size, 1, 1).expand(*batch, 1).clone() for k, v in flags.items()}
            root = {k: v.reshape(*self.batch_size, 1).clone() for k, v in flags.items() if k != "reward"}
            group = TensorDict({"observation": torch.from_numpy(observations),
                                "info": TensorDict({"record": torch.from_numpy(records)}, batch_size=batch), **group},
                               batch_size=batch)
            return TensorDict({GROUP: group, **root}, batch_size=self.batch_size)

        def _reset(self, tensordict=None, **kwargs):
            reset = tensordict.get("_reset", None) if tensordict is not None else None
            which = [True] * len(self._games) if reset is None else reset.reshape(-1).tolist()
            # a game not reset reports its last step's arrays (TorchRL keeps its own values for it anyway):
            # encoding all n states again at every partial reset cost out-of-phase games 16 % of their speed
            arrays = [game.restart() if now else self._last[k] or (game.observations(), game.records())
                      for k, (game, now) in enumerate(zip(self._games, which))]
            self._last = arrays
            false = torch.zeros(len(self._games), 1, 1, dtype=torch.bool)
            return self._outputs(*zip(*arrays), {"done": false, "terminated": false, "truncated": false})

        def _step(self, tensordict):
            actions = tensordict.get((GROUP, "action")).reshape(len(self._games), -1)
            if actions.is_floating_point() or bool(((actions < 0) | (actions >= NUM_ACTIONS)).any()):
                raise StyleshotError(f"Overcooked actions must be integers in 0-5, got {actions.tolist()}.")
            moves = self._moves
            steps = [game.advance_joint((moves[a], moves[b])) for game, (a, b) in zip(self._games, actions.tolist())]
            observations, records, rewards, over = zip(*steps)
            self._last = list(zip(observations, records))
            done = torch.tensor(over).reshape(-1, 1, 1)
            return self._outputs(observations, records, {  # no terminal states: an episode ends at the horizon
                "reward": torch.tensor(rewards, dtype=torch.float32).reshape(-1, 1, 1),
                "terminated": torch.zeros_like(done), "truncated": done, "done": done.clone()})

    return TeamPettingZooWrapper


def make_overcooked_torchrl(seed: int | None = None, num_envs: int = 1, stagger: bool | None = None, **env_kwargs):
    """The TorchRL env over `num_envs` games of `OvercookedParallelEnv(**env_kwargs)`, stepped in
    lockstep (batch size [] for one game, [num_envs] for more): one group `player` of both agents,
    categorical actions, `("player", "info", "record")`, a root `step_count` and the team's
    `("player", "episode_reward")`.

    `stagger` (the default with more than one game): game k's first episode truncates after
    horizon − k·horizon // num_envs steps, so the games run out of phase from then on and every
    collector batch holds every part of an episode, as one game's batches do; without it every
    game is at the same step of its episode."""
    import warnings

    from torchrl.envs import Compose, RewardSum, StepCounter, TransformedEnv

    if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
        raise StyleshotError(f"env.num_envs must be a positive number of games, got {num_envs}.")
    games = [OvercookedParallelEnv(**env_kwargs) for _ in range(int(num_envs))]
    if num_envs > 1 if stagger is None else stagger:
        for k, game in enumerate(games[1:], start=1):
            game.first_cut = game.horizon - k * game.horizon // len(games)
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="PettingZoo in TorchRL is tested")  # 1.27 works; checked by our tests
        base = _team_wrapper_class()(games, categorical_actions=True, seed=seed)
    return TransformedEnv(base, Compose(StepCounter(), RewardSum(in_keys=[(GROUP, "reward")],
                                                                  out_keys=[(GROUP, "episode_reward")])))


def team_task_metrics(batch, horizon: int, prefix: str = "train") -> dict:
    """Per-episode rates of a collected batch, whatever the shaping factor: the team's delivery
    reward (20 a soup of the order) and the package's unscaled shaped reward."""
    record = batch["next", GROUP, "info", "record"]  # [..., n_agents, len(RECORD_FIELDS)]
    per_step = lambda name: record[..., FIELD[name]].sum(-1).float().mean().item() * horizon  # noqa: E731
    return {f"{prefix}/delivery_reward_per_episode": per_step("sparse_reward"),
            f"{prefix}/shaped_reward_per_episode": per_step("shaped_reward")}


def pettingzoo_env(env) -> OvercookedParallelEnv:
    """The (first) `OvercookedParallelEnv` inside a TorchRL env made by `make_overcooked_torchrl`."""
    return env.base_env.games[0]


def set_shaping_factor(env, factor: float) -> None:
    """Set the shaped-reward factor of every game inside a TorchRL Overcooked env."""
    for game in env.base_env.games:
        game.set_shaping_factor(factor)
