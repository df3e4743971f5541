"""The four Hopper style shapings: each term moves with its own statistic, in a real env too."""

from __future__ import annotations

import math

import pytest
import torch

from conftest import SMOKE, compose_cfg
from styleshot import StyleshotError
from styleshot.envs import make_env
from styleshot.envs.hopper import shaping_params, style_shaping

PARAMS = compose_cfg(SMOKE).env.shaping


def obs(z=None, angle=0.0, x_vel=0.0):
    """A Hopper observation; the torso at posture's target height unless `z` is given."""
    z = PARAMS.posture.target_height if z is None else z
    o = torch.zeros(1, 11)
    o[0, 0], o[0, 1], o[0, 5] = z, angle, x_vel
    return o


def bonus(style, next_obs=None, action=None, prev=None):
    action = torch.zeros(1, 3) if action is None else action
    prev = torch.full_like(action, math.nan) if prev is None else prev
    return style_shaping(style, PARAMS[style], obs() if next_obs is None else next_obs, action, prev).item()


def test_smooth_penalises_action_changes_but_not_the_first_step():
    a, b = torch.tensor([[0.5, -0.5, 0.2]]), torch.tensor([[-0.5, 0.5, 0.2]])
    assert bonus("smooth", action=a, prev=a) == 0.0
    assert bonus("smooth", action=a, prev=None) == 0.0
    assert bonus("smooth", action=a, prev=b) == pytest.approx(-PARAMS.smooth.weight * 2.0)
    half = torch.tensor([[0.5, 0.0, 0.0]])  # one joint changes by 0.5: 0.5 under |Δa|, 0.25 under Δa²
    for power, penalty in ((1, 0.5), (2, 0.25)):
        params = {**PARAMS.smooth, "power": power}
        assert style_shaping("smooth", params, obs(), half, torch.zeros(1, 3)).item() == pytest.approx(-params["weight"] * penalty)


def test_energy_penalises_torque():
    a = torch.tensor([[1.0, -1.0, 0.5]])
    assert bonus("energy", action=a) == pytest.approx(-PARAMS.energy.weight * 2.25)
    assert bonus("energy", action=torch.zeros(1, 3)) == 0.0


def test_posture_is_best_upright_at_the_target_height():
    best = bonus("posture", next_obs=obs())
    assert best == pytest.approx(PARAMS.posture.angle_weight)
    assert bonus("posture", next_obs=obs(angle=0.1)) < best
    assert bonus("posture", next_obs=obs(angle=-0.1)) == bonus("posture", next_obs=obs(angle=0.1))
    tall = {**PARAMS.posture, "height_weight": 1.0}  # the height term, wherever the default weighs it
    assert style_shaping("posture", tall, obs(z=1.0), torch.zeros(1, 3), torch.zeros(1, 3)).item() < \
        style_shaping("posture", tall, obs(), torch.zeros(1, 3), torch.zeros(1, 3)).item()


def test_speed_rewards_forward_velocity():
    assert bonus("speed", next_obs=obs(x_vel=2.0)) == pytest.approx(2.0 * PARAMS.speed.weight)
    assert bonus("speed", next_obs=obs(x_vel=-1.0)) < 0


@pytest.mark.parametrize("style", ["smooth", "energy", "posture", "speed"])
def test_shaped_env_adds_exactly_the_shaping_term(style):
    """The expert's env is v5 with the style's own Hopper arguments (`gym_kwargs`), plus exactly the term."""
    from omegaconf import OmegaConf, open_dict

    cfg = compose_cfg(SMOKE)
    own = OmegaConf.to_container(cfg.env.shaping[style]).get("gym_kwargs", {})
    plain_cfg = cfg.env.copy()
    with open_dict(plain_cfg):
        plain_cfg.gym_kwargs = own
    plain, shaped = make_env(plain_cfg, seed=3), make_env(cfg.env, seed=3, shaping=style)
    torch.manual_seed(0)
    actions = torch.rand(70, 3) * 2 - 1  # crosses the 60-step episode limit: one reset inside
    plain_td, shaped_td = plain.reset(), shaped.reset()
    prev = torch.full((3,), math.nan)
    for t, a in enumerate(actions):
        plain_td["action"], shaped_td["action"] = a, a
        p, plain_td = plain.step_and_maybe_reset(plain_td)
        s, shaped_td = shaped.step_and_maybe_reset(shaped_td)
        expected = style_shaping(style, shaping_params(cfg.env, style), p["next", "observation"], a, prev)
        assert torch.allclose(s["next", "reward"], p["next", "reward"] + expected, atol=1e-5), t
        assert torch.equal(s["next", "observation"], p["next", "observation"])
        prev = torch.full((3,), math.nan) if p["next", "done"].item() else a


def test_unknown_shaping_is_one_sentence():
    with pytest.raises(StyleshotError, match="No shaping for style 'selfish'"):
        make_env(compose_cfg(SMOKE).env, seed=0, shaping="selfish")


def test_collector_carries_the_shaping_reward():
    from torchrl.collectors import Collector

    cfg = compose_cfg(SMOKE)
    env = make_env(cfg.env, seed=0, shaping="energy")
    collector = Collector(env, None, frames_per_batch=100, total_frames=100)
    batch = next(iter(collector))
    collector.shutdown()
    energy = -cfg.env.shaping.energy.weight * batch["action"].pow(2).sum(-1, keepdim=True)
    assert torch.allclose(batch["next", "shaping_reward"], energy, atol=1e-6)


def test_an_experts_own_hopper_arguments_reach_its_env_and_no_other():
    """`env.shaping.posture.gym_kwargs`: the posture expert's training and shaped evaluation envs end an episode
    when the torso leaves ±0.1 rad; the plain env (every graded rollout) keeps v5's ±0.2."""
    from styleshot.envs.hopper import EpisodeBatch

    cfg = compose_cfg([*SMOKE, "profile.terminate_when_unhealthy=true", "profile.max_episode_steps=1000",
                       "env.shaping.posture.gym_kwargs.healthy_angle_range=[-0.1,0.1]"])
    lengths, last_angle = {}, {}
    for name, shaping in (("plain", None), ("posture", "posture")):
        env = make_env(cfg.env, seed=5, shaping=shaping)
        td, torch_gen = env.reset(), torch.Generator().manual_seed(1)
        for t in range(1000):
            td["action"] = torch.rand(3, generator=torch_gen) * 2 - 1
            out, td = env.step_and_maybe_reset(td)
            if out["next", "done"].item():
                break
        lengths[name], last_angle[name] = t + 1, out["next", "observation"][1].abs().item()
        ranges = EpisodeBatch(cfg.env, seed=0, n=1, shaping=shaping).envs[0].unwrapped._healthy_angle_range
        assert tuple(ranges) == ((-0.1, 0.1) if shaping else (-0.2, 0.2))
    assert lengths["posture"] < lengths["plain"]
    assert 0.1 < last_angle["posture"] <= 0.2  # it ended on the narrower range, where v5 would have gone on
