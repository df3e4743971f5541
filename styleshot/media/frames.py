"""Rollouts you can look at: Hopper replayed offscreen into an animated GIF, ẑ drawn over each frame.

A Hopper observation is (qpos[1:], qvel), so a trajectory replays exactly into MuJoCo's state, the
x position integrated from the forward velocity: a demonstration file and a graded rollout render the
same way, with no env in the loop. Rendering is offscreen on the CPU (`MUJOCO_GL=egl`, set here
unless the user chose a backend; osmesa where EGL is absent). A GIF (Pillow, already installed
with matplotlib) plays in the MLflow UI and in any browser without a codec.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from styleshot import StyleshotError

BAR_COLOURS = [(31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189), (140, 86, 75)]


def hopper_frames(observations: np.ndarray, every: int = 2, width: int = 240, height: int = 180) -> list[np.ndarray]:
    """RGB frames of a Hopper trajectory's observations [T, 11], one per `every` steps."""
    os.environ.setdefault("MUJOCO_GL", "egl")
    os.environ.setdefault("LP_NUM_THREADS", "1")  # Mesa's software rasteriser: one thread, beside a one-thread job
    import gymnasium as gym

    observations = np.asarray(observations, dtype=np.float64)
    if observations.ndim != 2 or observations.shape[1] != 11:
        raise StyleshotError(f"A Hopper trajectory to render needs observations [T, 11], got {list(observations.shape)}.")
    env = gym.make("Hopper-v5", render_mode="rgb_array", width=width, height=height)
    try:
        env.reset(seed=0)
        hopper = env.unwrapped
        env.render()  # builds the offscreen viewer, whose free camera is then kept on the torso
        camera = hopper.mujoco_renderer._get_viewer("rgb_array").cam
        x, frames = 0.0, []
        for t, obs in enumerate(observations):
            hopper.set_state(np.concatenate([[x], obs[:5]]), obs[5:])
            if t % every == 0:
                camera.lookat[0] = x
                frames.append(env.render().copy())
            x += obs[5] * hopper.dt
    except Exception as exc:  # noqa: BLE001 - no GL backend is one user-facing problem
        raise StyleshotError(f"Hopper cannot render offscreen ({type(exc).__name__}: {exc}): set MUJOCO_GL=egl "
                             "or osmesa, or profile.video=false.") from None
    finally:
        env.close()
    return frames


def draw_style_bars(frame: np.ndarray, z: np.ndarray | None, styles: list[str]) -> np.ndarray:
    """`frame` with a small bar per style (ẑ of the window that ends at this step) in its top-left corner."""
    from PIL import Image, ImageDraw

    image = Image.fromarray(frame)
    draw = ImageDraw.Draw(image)
    bar_width = 44
    for k, style in enumerate(styles):
        y = 4 + 11 * k
        draw.rectangle([4, y, 4 + bar_width, y + 8], fill=(235, 235, 235))
        if z is not None:
            draw.rectangle([4, y, 4 + int(round(bar_width * float(z[k]))), y + 8], fill=BAR_COLOURS[k % len(BAR_COLOURS)])
        draw.text((8 + bar_width, y - 2), style, fill=(20, 20, 20))
    return np.asarray(image)


def step_styles(embed, observations, actions, window: int) -> list[np.ndarray | None]:
    """Per step t, ẑ of the `window`-step window ending at t (None until the first window fills)."""
    import torch

    from styleshot.features import sliding_windows

    obs, act = torch.as_tensor(observations, dtype=torch.float32), torch.as_tensor(actions, dtype=torch.float32)
    if len(obs) < window:
        return [None] * len(obs)
    with torch.no_grad():
        z = embed(sliding_windows(obs, window, 1), sliding_windows(act, window, 1)).numpy()
    return [None] * (window - 1) + list(z)


def write_gif(frames: list[np.ndarray], path: str | os.PathLike, fps: int = 25) -> Path:
    """An animated GIF of `frames` at `fps`, written atomically."""
    from PIL import Image

    from styleshot.atomic import atomic_path

    if not frames:
        raise StyleshotError(f"No frames to write to {path}.")
    images = [Image.fromarray(f) for f in frames]
    with atomic_path(path) as tmp:
        images[0].save(tmp, format="GIF", save_all=True, append_images=images[1:], duration=int(1000 / fps), loop=0)
    return Path(path)


def hopper_gif(observations, actions, path, styles: list[str], embed=None, window: int = 40, every: int = 2,
               max_steps: int | None = None) -> Path:
    """A Hopper trajectory as a GIF at `path`: the replayed frames, with ẑ bars if `embed` is given."""
    observations, actions = np.asarray(observations)[:max_steps], np.asarray(actions)[:max_steps]
    frames = hopper_frames(observations, every)
    z = step_styles(embed, observations, actions, window) if embed is not None else [None] * len(observations)
    frames = [draw_style_bars(f, z[t * every], styles) for t, f in enumerate(frames)]
    # MuJoCo steps are dt = 0.008 s: every 2nd step at 25 fps is about real time / 2.5, slow enough to read.
    return write_gif(frames, path)


TERRAIN_COLOURS = {"X": (168, 140, 110), "P": (90, 90, 90), "O": (240, 200, 60), "T": (220, 70, 60),
                   "D": (235, 235, 245), "S": (60, 170, 90), " ": (245, 240, 225)}
HELD_LETTERS = {1: "o", 2: "t", 3: "d", 4: "S"}  # onion, tomato, dish, soup (styleshot.envs.overcooked.HELD)
CHEF_COLOURS = [(40, 90, 200), (200, 60, 140)]  # player 0 (the styled chef), player 1


def overcooked_frames(records, layout: str, every: int = 2, cell: int = 36) -> list[np.ndarray]:
    """Plain grid drawings of an Overcooked game from player 0's records [T, len(RECORD_FIELDS)]: the
    layout's terrain (counters, pots P, onions O, dishes D, serving S), both chefs (player 0 blue) with
    a mark on the side they face and the letter of what they hold. Pot contents are not in a record,
    so they are not drawn."""
    from overcooked import OvercookedGridworld
    from overcooked.mdp.actions import Direction
    from PIL import Image, ImageDraw

    from styleshot.envs.overcooked import FIELD

    terrain = OvercookedGridworld.from_layout_name(layout).terrain_mtx
    rows, cols = len(terrain), len(terrain[0])
    background = Image.new("RGB", (cols * cell, rows * cell), (255, 255, 255))
    draw = ImageDraw.Draw(background)
    for y, row in enumerate(terrain):
        for x, kind in enumerate(row):
            draw.rectangle([x * cell, y * cell, (x + 1) * cell - 1, (y + 1) * cell - 1],
                           fill=TERRAIN_COLOURS.get(kind, (200, 200, 200)), outline=(120, 120, 120))
            if kind not in (" ", "X"):
                draw.text((x * cell + cell // 2 - 3, y * cell + cell // 2 - 6), kind, fill=(0, 0, 0))
    records = np.asarray(records)
    frames = []
    for t in range(0, len(records), every):
        r = records[t]
        image = background.copy()
        draw = ImageDraw.Draw(image)
        chefs = [(r[FIELD["x"]], r[FIELD["y"]], r[FIELD["orientation"]], r[FIELD["held"]]),
                 (r[FIELD["partner_x"]], r[FIELD["partner_y"]], None, r[FIELD["partner_held"]])]
        for k, (x, y, facing, held) in enumerate(chefs):
            cx, cy, radius = (x + 0.5) * cell, (y + 0.5) * cell, cell * 0.35
            draw.ellipse([cx - radius, cy - radius, cx + radius, cy + radius], fill=CHEF_COLOURS[k])
            if facing is not None:
                dx, dy = Direction.ALL_DIRECTIONS[int(facing)]
                draw.ellipse([cx + dx * radius - 4, cy + dy * radius - 4, cx + dx * radius + 4, cy + dy * radius + 4],
                             fill=(255, 255, 255))
            if int(held) in HELD_LETTERS:
                draw.text((cx - 3, cy - 6), HELD_LETTERS[int(held)], fill=(255, 255, 255))
        frames.append(np.asarray(image))
    return frames


def overcooked_gif(records, actions, path, layout: str, styles: list[str], embed=None, window: int = 40,
                   every: int = 2, max_steps: int | None = None) -> Path:
    """An Overcooked game (player 0's records) as a GIF at `path`, with ẑ bars if `embed` is given."""
    records, actions = np.asarray(records)[:max_steps], np.asarray(actions)[:max_steps]
    frames = overcooked_frames(records, layout, every)
    z = step_styles(embed, records, actions, window) if embed is not None else [None] * len(records)
    frames = [draw_style_bars(pad_top(f, 11 * len(styles) + 6), z[t * every], styles) for t, f in enumerate(frames)]
    return write_gif(frames, path, fps=8)


def pad_top(frame: np.ndarray, rows: int) -> np.ndarray:
    """`frame` with `rows` white rows above it (room for the ẑ bars over a small grid)."""
    return np.concatenate([np.full((rows, *frame.shape[1:]), 255, dtype=frame.dtype), frame], axis=0)


def frame_strip(observations, path, count: int = 6, width: int = 240, height: int = 180) -> Path:
    """`count` evenly spaced frames of a Hopper trajectory side by side, as a PNG (a figure of a style)."""
    observations = np.asarray(observations)
    every = max(1, len(observations) // count)
    return save_strip(hopper_frames(observations, every, width, height)[:count], path)


def overcooked_strip(records, path, layout: str, count: int = 6) -> Path:
    """`count` evenly spaced grid drawings of an Overcooked game (player 0's records) side by side, as a PNG."""
    records = np.asarray(records)
    every = max(1, len(records) // count)
    return save_strip(overcooked_frames(records, layout, every)[:count], path)


def save_strip(frames: list[np.ndarray], path, gap: int = 4) -> Path:
    """`frames` side by side with a white `gap` between them, as a PNG at `path` (atomically)."""
    from PIL import Image

    from styleshot.atomic import atomic_path

    white = np.full((frames[0].shape[0], gap, frames[0].shape[2]), 255, dtype=frames[0].dtype)
    row = np.concatenate([part for f in frames for part in (f, white)][:-1], axis=1)
    with atomic_path(path) as tmp:
        Image.fromarray(row).save(tmp, format="PNG")
    return Path(path)
