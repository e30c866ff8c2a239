"""Reliability of resources: rendering reuses one surface and opens no window,
and ``close()`` is idempotent."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from bicycle_env import BicyclePlanarVectorEnv


# ======================================================================================
# Resources
# ======================================================================================

def test_rgb_array_rendering_reuses_its_surface_and_opens_no_window(monkeypatch):
    """A few hundred rgb_array frames (through resets) draw on one off-screen surface:
    no pygame surface is made per frame, and no display is opened."""
    pygame = pytest.importorskip("pygame")
    env = gym.make("BicyclePlanar-v0", render_mode="rgb_array", max_episode_steps=120)
    env.reset(seed=0)
    env.render()
    renderer = env.unwrapped._renderer
    surface = renderer._surf
    made = []

    class CountingSurface(pygame.Surface):
        def __init__(self, *args, **kwargs):
            made.append(args)
            super().__init__(*args, **kwargs)

    monkeypatch.setattr(pygame, "Surface", CountingSurface)
    rng = np.random.default_rng(0)
    frames = 0
    for _ in range(300):
        _, _, terminated, truncated, _ = env.step(rng.uniform(-0.3, 1.0, 2).astype(np.float32))
        if terminated or truncated:
            env.reset()
        frame = env.render()
        assert frame.shape == (renderer.height, renderer.width, 3)
        frames += 1
    assert env.unwrapped._renderer is renderer and renderer._surf is surface
    # The text background may grow a few times as the speed text widens; never per frame.
    assert len(made) <= 3, made
    assert pygame.display.get_surface() is None
    env.close()
    env.close()


def test_closed_env_can_be_used_again_and_closed_again():
    """close() twice, then the env resets, steps and renders again (a new renderer),
    and closes twice again."""
    pytest.importorskip("pygame")
    env = gym.make("BicyclePlanar-v0", render_mode="rgb_array")
    env.reset(seed=0)
    env.render()
    env.close()
    env.close()
    assert env.unwrapped._renderer is None
    env.reset(seed=0)
    obs, *_ = env.step(np.zeros(2, dtype=np.float32))
    assert np.all(np.isfinite(obs)) and env.render().ndim == 3
    env.close()
    env.close()


@pytest.mark.parametrize("render_mode", [None, "rgb_array"])
def test_vector_env_close_is_idempotent(render_mode):
    if render_mode is not None:
        pytest.importorskip("pygame")
    envs = BicyclePlanarVectorEnv(num_envs=2, render_mode=render_mode)
    envs.reset(seed=0)
    envs.step(np.zeros((2, 2), dtype=np.float32))
    if render_mode is not None:
        assert [frame.ndim for frame in envs.render()] == [3, 3]
    envs.close()
    envs.close()
    assert envs.closed and envs._renderer is None
