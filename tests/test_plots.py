"""The fine-tune figures: the moving average and each figure drawn from known values."""

from __future__ import annotations

import numpy as np

from styleshot.media.plots import return_bars_png, smooth, style_vector_png, training_rewards_png


def test_smooth_is_a_trailing_moving_average():
    assert np.allclose(smooth(np.array([1.0, 2, 3, 4, 5]), 2), [1, 1.5, 2.5, 3.5, 4.5])
    assert np.allclose(smooth(np.array([3.0, 3, 3]), 10), [3, 3, 3])


def test_each_figure_is_drawn(tmp_path):
    steps = range(50, 1050, 50)
    history = {"train/total_reward": [(s, 2.0 + s / 1000) for s in steps], "train/env_reward": [(s, 2.0) for s in steps],
               "train/style_reward": [(s, s / 1000) for s in steps], "train/style_weight": [(s, min(1.0, s / 500)) for s in steps]}
    paths = [training_rewards_png(history, tmp_path / "a.png", "t"),
             style_vector_png({"fine-tune": np.full(4, 0.25), "target": np.array([0, 0, 0.5, 0.5])},
                              ["a", "b", "c", "d"], tmp_path / "b.png", "t"),
             return_bars_png([{"label": "posture", "Original RL": [300.0, 310], "Fine-tune RL": [500.0, 520]}],
                             tmp_path / "c.png", "t")]
    assert all(p.stat().st_size > 5_000 for p in paths)
