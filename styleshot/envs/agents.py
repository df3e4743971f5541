"""The four rule-based partner styles of Overcooked (paper App. C.1): planner-driven policies whose
bias is explicit and parameterised.

Every agent plays one player of an `OvercookedParallelEnv`, reads the package's state and plans with
a breadth-first search over the layout's walkable tiles. They share one task logic for onion soup:
serve a soup in hand; carry a dish to a cooking or ready pot; put an onion into a pot that needs one;
start a full pot; fetch a dish while a soup cooks; fetch an onion. They differ only in `StyleBias`:

- selfish: plans through the partner and never yields; competes (fetches a dish, onions, even when
  the partner already does), so it collides and blocks;
- cooperative: plans around the partner and yields on path conflicts (steps aside); does the
  partner's missing step (a dish while the partner carries the last onion, an onion while it carries
  a dish);
- enjoyable: random and inefficient: idles and wanders, with a low success rate;
- efficient: throughput-first and neutral: shortest paths around the partner, no yielding, no
  competing, no idling.

On a split layout (the two players' walkable regions do not meet: forced_coordination, the
asymmetric ones) every style plans only toward tiles next to its own region and hands items over
across the counters both regions touch: an item whose destination it cannot reach goes onto an
empty shared counter (an onion leaves one free, for a dish; else it is parked on a counter of its
own), items already on shared counters count as on their way, and the player who cannot use an item
never takes it back. On a connected layout (cramped_room, the paper's) none of this runs.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np

from styleshot import StyleshotError

N, S, E, W, STAY, INTERACT = range(6)
MOVES = {N: (0, -1), S: (0, 1), E: (1, 0), W: (-1, 0)}


@dataclass(frozen=True)
class StyleBias:
    avoid_partner: bool = True   # plan around the partner's tile
    yield_prob: float = 0.0      # on a path conflict with the partner, step aside with this probability
    complement: bool = False     # take the task the partner is not doing (its missing step)
    compete: bool = False        # chase the same item as the partner (a second dish, the onions)
    random_prob: float = 0.0     # a uniformly random action with this probability
    idle_prob: float = 0.0       # stay put with this probability
    backoff_prob: float = 0.5    # after a move the partner blocked, wait one step with this probability


STYLE_BIASES = {
    "selfish": StyleBias(avoid_partner=False, compete=True, backoff_prob=0.0),
    "cooperative": StyleBias(yield_prob=0.9, complement=True, backoff_prob=1.0),
    "enjoyable": StyleBias(yield_prob=0.3, random_prob=0.35, idle_prob=0.35),
    "efficient": StyleBias(),
}




def player_regions(mdp) -> list[set]:
    """Each player's region: the walkable tiles connected to its start tile."""
    walkable, regions = set(mdp.get_valid_player_positions()), []
    for start in mdp.start_player_positions:
        seen, frontier = {start}, deque([start])
        while frontier:
            x, y = frontier.popleft()
            for dx, dy in MOVES.values():
                nxt = (x + dx, y + dy)
                if nxt in walkable and nxt not in seen:
                    seen.add(nxt)
                    frontier.append(nxt)
        regions.append(seen)
    return regions


def touches(tile, region: set) -> bool:
    return any((tile[0] + dx, tile[1] + dy) in region for dx, dy in MOVES.values())


def is_split(layout: str) -> bool:
    """Whether the two players' regions of `layout` do not meet (items change hands over counters)."""
    from overcooked import OvercookedGridworld

    first, second = player_regions(OvercookedGridworld.from_layout_name(layout))
    return first != second


class RuleAgent:
    """One player's policy: `act()` → an action index for the env's current state."""

    def __init__(self, env, player: int, bias: StyleBias, seed: int = 0):
        self.env, self.player, self.bias = env, int(player), bias
        self.rng = np.random.default_rng(seed)
        self.walkable = set(env.mdp.get_valid_player_positions())
        self.yields = 0
        self.waited = 0  # consecutive steps spent waiting for the partner to clear the way
        self.patience = 3
        self.last = None  # (position, action) of the previous step
        regions = player_regions(env.mdp)
        self.region, partner_region = regions[self.player], regions[1 - self.player]  # tiles each can stand on
        self.split = self.region != partner_region
        self.shared = [c for c in env.mdp.get_counter_locations()
                       if touches(c, self.region) and touches(c, partner_region)] if self.split else []

    def reachable(self, tiles: list) -> list:
        """The tiles of `tiles` this player can interact with (all of them on a connected layout)."""
        return [t for t in tiles if touches(t, self.region)] if self.split else tiles

    def deliver(self, goals: list, state, item: str) -> list:
        """Where to take the `item` in hand: `goals`, or, on a split layout where none is reachable,
        an empty shared counter (an onion leaves one free), else a counter of our own."""
        reachable = self.reachable(goals)
        if reachable or not self.split:
            return reachable
        empty = [c for c in self.shared if not state.has_object(c)]
        if empty and (item != "onion" or len(empty) > 1):
            return empty
        return [c for c in self.reachable(self.env.mdp.get_empty_counter_locations(state)) if c not in self.shared]

    # ------------------------------------------------------------------ what to do
    def targets(self, state) -> list[tuple[int, int]]:
        """The tiles to interact with next (dispensers, pots, counters, the serving window)."""
        mdp, me, partner = self.env.mdp, state.players[self.player], state.players[1 - self.player]
        held = me.held_object.name if me.held_object is not None else None
        partner_held = partner.held_object.name if partner.held_object is not None else None
        pots = mdp.get_pot_states(state)
        soup_coming = pots["ready"] + pots["cooking"]
        needs_onion = pots["empty"] + mdp.get_partially_full_pots(pots)
        counters = mdp.get_counter_objects_dict(state)
        if held == "soup":
            return self.deliver(mdp.get_serving_locations(), state, held)
        if held == "dish":
            return self.deliver(soup_coming or mdp.get_full_but_not_cooking_pots(pots) or needs_onion, state, held)
        if held == "onion":
            return self.deliver(needs_onion or mdp.get_empty_counter_locations(state), state, held)
        full = self.reachable(mdp.get_full_but_not_cooking_pots(pots))
        if full:
            return full
        missing = sum(3 - len(state.get_object(p).ingredients) if state.has_object(p) else 3 for p in needs_onion)
        dishes = mdp.get_dish_dispenser_locations() + counters.get("dish", [])
        onions = mdp.get_onion_dispenser_locations() + counters.get("onion", [])
        compete = self.bias.compete
        if self.split and not self.reachable(mdp.get_pot_locations()):  # a giver: shared items are on their way
            compete = False  # nobody to race across a counter
            missing -= sum(c in self.shared for c in counters.get("onion", []))
            partner_held = "dish" if any(c in self.shared for c in counters.get("dish", [])) else partner_held
            dishes, onions = [d for d in dishes if d not in self.shared], [o for o in onions if o not in self.shared]
        dishes, onions = self.reachable(dishes), self.reachable(onions)
        dish_wanted = bool(soup_coming) or missing <= 1  # a soup cooks, or will once one more onion is in
        if self.bias.complement and partner_held == "onion" and missing <= 1 and (dishes or not self.split):
            return dishes  # the partner brings the last onion: have the dish ready
        if soup_coming and (partner_held != "dish" or compete) and (dishes or not self.split):
            return dishes
        if needs_onion and missing > 0 and (missing > 1 or partner_held != "onion" or compete) \
                and (onions or not self.split):
            return onions
        if dish_wanted and (partner_held != "dish" or compete):
            return dishes  # fetch the dish ahead of time
        return []

    # ------------------------------------------------------------------ how to get there
    def path(self, start, goals: set, blocked: set) -> list | None:
        """Shortest list of move actions from `start` to any tile of `goals` (None if none is reachable)."""
        frontier, seen = deque([(start, [])]), {start}
        while frontier:
            pos, moves = frontier.popleft()
            if pos in goals:
                return moves
            for a, (dx, dy) in MOVES.items():
                nxt = (pos[0] + dx, pos[1] + dy)
                if nxt in self.walkable and nxt not in seen and nxt not in blocked:
                    seen.add(nxt)
                    frontier.append((nxt, moves + [a]))
        return None

    def act(self) -> int:
        action = self._act()
        self.last = (self.env.game_state.players[self.player].position, action)
        return action

    def _act(self) -> int:
        if self.bias.random_prob and self.rng.random() < self.bias.random_prob:
            return int(self.rng.integers(6))
        if self.bias.idle_prob and self.rng.random() < self.bias.idle_prob:
            return STAY
        state = self.env.game_state
        me, partner = state.players[self.player], state.players[1 - self.player]
        blocked = (self.last is not None and self.last[1] in MOVES and self.last[0] == me.position
                   and (me.position[0] + MOVES[self.last[1]][0], me.position[1] + MOVES[self.last[1]][1]) in self.walkable)
        if blocked and self.bias.backoff_prob and self.rng.random() < self.bias.backoff_prob:
            return STAY  # we bumped into the partner (or it into us): let it pass first
        targets = self.targets(state)
        if not targets:  # nothing to do: make room if the partner is next to us
            near = abs(me.position[0] - partner.position[0]) + abs(me.position[1] - partner.position[1]) == 1
            return self.step_aside(me.position, partner.position) if near else STAY
        for a, (dx, dy) in MOVES.items():  # next to a target: face it (a blocked move turns), then interact
            if (me.position[0] + dx, me.position[1] + dy) in targets:
                return INTERACT if MOVES[a] == me.orientation else a
        goals = {(t[0] - dx, t[1] - dy) for t in targets for dx, dy in MOVES.values()} & self.walkable
        free = self.path(me.position, goals, {partner.position})
        through = self.path(me.position, goals, set())
        if through is None:
            return STAY
        if free is not None and len(free) == len(through):
            self.waited = 0
            return free[0]  # the partner is not in the way
        if self.bias.yield_prob and self.rng.random() < self.bias.yield_prob:
            self.yields += 1
            return self.step_aside(me.position, partner.position)
        if self.bias.avoid_partner and free:  # around the partner, the long way
            self.waited = 0
            return free[0]
        if self.bias.avoid_partner and self.waited < self.patience:
            self.waited += 1
            return STAY  # wait for the partner to move
        self.waited = 0
        return through[0] if through else int(self.rng.integers(4))  # push through, or shake loose

    def step_aside(self, pos, partner_pos) -> int:
        """Yield: a move to a free tile away from the partner, else hand the item over or wait."""
        options = [a for a, (dx, dy) in MOVES.items()
                   if (pos[0] + dx, pos[1] + dy) in self.walkable and (pos[0] + dx, pos[1] + dy) != partner_pos]
        if options:
            far = max(options, key=lambda a: abs(pos[0] + MOVES[a][0] - partner_pos[0]) + abs(pos[1] + MOVES[a][1] - partner_pos[1]))
            return far
        return STAY


def make_style_agent(style: str, env, player: int = 0, seed: int = 0) -> RuleAgent:
    if style not in STYLE_BIASES:
        raise StyleshotError(f"Unknown Overcooked partner style '{style}': expected one of {', '.join(STYLE_BIASES)}.")
    return RuleAgent(env, player, STYLE_BIASES[style], seed)


def play_episode(env, policies) -> dict:
    """One episode with `policies[i]()` → player i's action: per-player stats of what happened, and
    player 0's trajectory (`records` [T, len(RECORD_FIELDS)], `actions` [T]) for the style features."""
    from styleshot.envs.overcooked import FIELD

    env.reset()
    soups, idle, collisions, steps = [0, 0], [0, 0], 0, 0
    records, taken = [], []
    while env.agents:
        actions = {agent: policy() for agent, policy in zip(env.possible_agents, policies)}
        before = env.game_state
        _, _, _, _, infos = env.step(actions)
        records.append(infos["player_0"]["record"])
        taken.append(actions["player_0"])
        after = env.game_state
        steps += 1
        collisions += int(infos["player_0"]["record"][FIELD["collision"]])
        for i, agent in enumerate(env.possible_agents):
            soups[i] += int(infos[agent]["record"][FIELD["event_soup_delivery"]])
            idle[i] += int(before.players[i] == after.players[i])
    return {"soups": soups, "idle_ratio": [n / steps for n in idle], "collisions": collisions, "steps": steps,
            "records": np.stack(records), "actions": np.asarray(taken, dtype=np.int64)}


def style_report(layout: str = "cramped_room", episodes: int = 3, horizon: int = 400, seed: int = 0,
                 partner: str = "efficient") -> dict:
    """Per style (as player 0, beside a `partner` rule agent): soups per episode (player 0's own and
    the team's), idle ratio, collisions and yields per episode."""
    from styleshot.envs.overcooked import OvercookedParallelEnv

    report = {}
    for k, style in enumerate(STYLE_BIASES):
        env = OvercookedParallelEnv(layout, horizon=horizon)
        me, mate = make_style_agent(style, env, 0, seed + k), make_style_agent(partner, env, 1, seed + 100 + k)
        runs = [play_episode(env, [me.act, mate.act]) for _ in range(episodes)]
        report[style] = {
            "soups": float(np.mean([r["soups"][0] for r in runs])),
            "team_soups": float(np.mean([sum(r["soups"]) for r in runs])),
            "idle_ratio": float(np.mean([r["idle_ratio"][0] for r in runs])),
            "collisions": float(np.mean([r["collisions"] for r in runs])),
            "yields": me.yields / episodes,
        }
    return report
