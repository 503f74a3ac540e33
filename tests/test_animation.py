"""The episode animation: one frame per ``stride`` steps, the robot drawn where it is."""

from __future__ import annotations

import numpy as np
import pytest

from gpijax.controllers import SimpleController
from gpijax.errors import OutputError
from gpijax.plots import animate_episode
from gpijax.scenario import Scenario
from gpijax.simulation import simulate


def test_gif_has_a_frame_per_stride_and_the_robot_moves(tmp_path):
    from PIL import Image

    s = Scenario()
    ep = simulate(s, SimpleController(s), seed=0, steps=9)
    path = animate_episode(ep, s, tmp_path / "a.gif", stride=2, fps=10, name="simple")
    with Image.open(path) as im:
        assert im.n_frames == 5  # states 0, 2, 4, 6, 8 of 10
        assert im.info["duration"] == 100 and im.info["loop"] == 0
        frames = []
        for i in range(im.n_frames):
            im.seek(i)
            frames.append(np.asarray(im.convert("RGB"), dtype=int))
    # consecutive frames differ (the robot, its trail and the clock move) ...
    assert all(np.any(a != b) for a, b in zip(frames, frames[1:], strict=False))
    # ... but only in a small part of the picture: the world is the same background
    changed = np.mean(np.any(frames[0] != frames[-1], axis=-1))
    assert 0 < changed < 0.2


def test_bad_extension_is_refused_before_drawing(tmp_path):
    s = Scenario()
    ep = simulate(s, SimpleController(s), seed=0, steps=2)
    with pytest.raises(OutputError):
        animate_episode(ep, s, tmp_path / "a.png")
    assert not list(tmp_path.iterdir())
