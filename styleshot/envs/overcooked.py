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

    def _observations(self) -> dict:
        encodings = self.mdp.lossless_state_encoding(self.base_env.state, horizon=self.horizon)
        return {agent: np.asarray(enc, dtype=np.float32).reshape(self._obs_shape)
                for agent, enc in zip(self.possible_agents, encodings)}

    def _infos(self, joint_action=None, before=None, mdp_infos=None) -> dict:
        """`info` per agent after a reset, or after `joint_action` took state `before` to the current one."""
        from overcooked.mdp.actions import Direction

        state = self.base_env.state
        positions = state.player_positions
        held = [HELD.index(p.held_object.name) if p.held_object is not None else 0 for p in state.players]
        blocked, collision = [0.0, 0.0], 0.0
        events = np.zeros((2, len(self.events)), dtype=np.float32)
        sparse, shaped = [0.0, 0.0], [0.0, 0.0]
        if joint_action is not None:
            old_positions = before.player_positions
            intended = tuple(self.mdp._move_if_direction(p.position, p.orientation, a)[0]
                             for p, a in zip(before.players, joint_action))  # the package's move, before collisions
            collision = float(self.mdp.is_transition_collision(old_positions, intended))
            blocked = [float(a in Direction.ALL_DIRECTIONS and new == old)
                       for a, old, new in zip(joint_action, old_positions, positions)]
            flags = mdp_infos["event_infos"]
            events = np.array([flags[name] for name in self.events], dtype=np.float32).T
            sparse, shaped = mdp_infos["sparse_reward_by_agent"], mdp_infos["shaped_reward_by_agent"]
        infos = {}
        for i, agent in enumerate(self.possible_agents):
            state_part = (*positions[i], *positions[1 - i], Direction.ALL_DIRECTIONS.index(state.players[i].orientation),
                          held[i], held[1 - i], blocked[i], collision, sparse[i], shaped[i])
            infos[agent] = {"record": np.concatenate([np.asarray(state_part, dtype=np.float32), events[i]])}
        return infos

    def reset(self, seed=None, options=None):
        """The layout's standard start state (Overcooked is deterministic; `seed` changes nothing)."""
        self.base_env.reset(regen_mdp=False)
        self.agents = list(self.possible_agents)
        return self._observations(), self._infos()

    def joint_action(self, actions: dict) -> tuple:
        """The package's joint action for `{agent: index}`; anything but an integer 0-5 is refused."""
        from overcooked import Action

        joint = []
        for agent in self.possible_agents:
            a = actions.get(agent) if isinstance(actions, dict) else None
            value = np.asarray(a).item() if a is not None and np.asarray(a).size == 1 else a
            if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)) or not 0 <= value < NUM_ACTIONS:
                raise StyleshotError(f"The Overcooked action of {agent} must be an integer in 0-5, got {a!r}.")
            joint.append(Action.ALL_ACTIONS[int(value)])
        return tuple(joint)

    def step(self, actions: dict):
        if not self.agents:
            raise StyleshotError("This Overcooked episode is over (or was never reset): call reset() before step().")
        joint = self.joint_action(actions)
        before = self.base_env.state
        _, sparse, done, info = self.base_env.step(joint)
        team = float(sparse) + self.shaping_factor * float(sum(info["shaped_r_by_agent"]))
        observations, infos = self._observations(), self._infos(joint, before, self.base_env.last_mdp_infos)
        rewards = {agent: team for agent in self.agents}
        terminations = {agent: False for agent in self.agents}
        truncations = {agent: bool(done) for agent in self.agents}
        if done:
            self.agents = []
        return observations, rewards, terminations, truncations, infos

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
        """TorchRL's `PettingZooWrapper` for a parallel env whose agents all act at every step and
        end together (Overcooked): the same specs and keys, filled by stacking each key's arrays
        once per step rather than per agent and per key (measured: TorchRL's generic loop ran at
        0.13 of the raw game's speed, this one at 0.35)."""

        def _group(self, agents, observations, infos, extra: dict) -> TensorDict:
            info = {key: torch.from_numpy(np.stack([infos[a][key] for a in agents]).astype(np.float32, copy=False))
                    for key in infos[agents[0]]}
            return TensorDict({"observation": torch.from_numpy(np.stack([observations[a] for a in agents])),
                               "info": TensorDict(info, batch_size=[len(agents)]), **extra},
                              batch_size=[len(agents)])

        def _reset(self, tensordict=None, **kwargs):
            observations, infos = self._env.reset(**kwargs)
            out = {}
            for group, agents in self.group_map.items():
                false = torch.zeros(len(agents), 1, dtype=torch.bool)
                out[group] = self._group(agents, observations, infos,
                                         {"done": false, "terminated": false.clone(), "truncated": false.clone()})
            no = torch.zeros(1, dtype=torch.bool)
            return TensorDict({**out, "done": no, "terminated": no.clone(), "truncated": no.clone()}, batch_size=[])

        def _step(self, tensordict):
            actions = {}
            for group, agents in self.group_map.items():
                actions.update(zip(agents, tensordict.get((group, "action")).tolist()))
            observations, rewards, terminations, truncations, infos = self._env.step(actions)
            out = {}
            for group, agents in self.group_map.items():
                term = torch.tensor([[terminations[a]] for a in agents])
                trunc = torch.tensor([[truncations[a]] for a in agents])
                out[group] = self._group(agents, observations, infos, {
                    "reward": torch.tensor([[rewards[a]] for a in agents], dtype=torch.float32),
                    "terminated": term, "truncated": trunc, "done": term | trunc})
            term, trunc = any(terminations.values()), any(truncations.values())
            return TensorDict({**out, "terminated": torch.tensor([term]), "truncated": torch.tensor([trunc]),
                               "done": torch.tensor([term or trunc])}, batch_size=[])

    return TeamPettingZooWrapper


def make_overcooked_torchrl(seed: int | None = None, **env_kwargs):
    """The TorchRL env over `OvercookedParallelEnv(**env_kwargs)`: one group `player` of both agents,
    categorical actions, `("player", "info", "record")`, a root `step_count` and the team's
    `("player", "episode_reward")`."""
    import warnings

    from torchrl.envs import Compose, RewardSum, StepCounter, TransformedEnv

    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="PettingZoo in TorchRL is tested")  # 1.27 works; checked by our tests
        base = _team_wrapper_class()(OvercookedParallelEnv(**env_kwargs), categorical_actions=True, seed=seed)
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
    """The `OvercookedParallelEnv` inside a TorchRL env made by `make_overcooked_torchrl`."""
    return env.base_env._env


def set_shaping_factor(env, factor: float) -> None:
    """Set the shaped-reward factor of the game inside a TorchRL Overcooked env."""
    pettingzoo_env(env).set_shaping_factor(factor)
