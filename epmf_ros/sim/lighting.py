"""The light of a scene: day, dusk or night, drawn apart from the scene's things (sim/scene.py), with the
sun's direction, the direct and sky light and the camera's noise and exposure (sim/camera.py renders it)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

LIGHTINGS = ("day", "dusk", "night")
LIGHTING_WEIGHTS = (0.6, 0.25, 0.15)


@dataclass(frozen=True)
class Lighting:
    name: str  # day | dusk | night
    sun: np.ndarray  # unit vector towards the sun (world frame)
    sun_color: np.ndarray  # irradiance of direct light, RGB
    ambient: np.ndarray  # sky light, RGB
    sky_top: np.ndarray
    sky_horizon: np.ndarray
    noise: float  # read noise, in 8-bit counts
    exposure: float


def draw_lighting(rng: np.random.Generator) -> Lighting:
    """Day, dusk or night (LIGHTING_WEIGHTS), the sun's direction and the light's colours and noise."""
    name = LIGHTINGS[rng.choice(3, p=LIGHTING_WEIGHTS)]
    azimuth = rng.uniform(0, 2 * np.pi)
    if name == "day":
        elevation = rng.uniform(np.radians(25), np.radians(65))
        sun_color, ambient = (np.full(3, rng.uniform(0.65, 0.85)),
                              np.array([0.36, 0.38, 0.42]) * rng.uniform(0.9, 1.2))
        sky_top, sky_horizon = np.array([0.35, 0.55, 0.85]), np.array([0.75, 0.82, 0.9])
        noise, exposure = rng.uniform(1.0, 3.0), rng.uniform(1.0, 1.3)
    elif name == "dusk":
        elevation = rng.uniform(np.radians(2), np.radians(10))
        sun_color = np.array([1.0, 0.68, 0.42]) * rng.uniform(0.45, 0.7)
        ambient = np.array([0.16, 0.15, 0.2]) * rng.uniform(0.8, 1.2)
        sky_top, sky_horizon = np.array([0.2, 0.22, 0.4]), np.array([0.9, 0.55, 0.35])
        noise, exposure = rng.uniform(3.0, 6.0), rng.uniform(0.8, 1.1)
    else:
        elevation = np.radians(-20)
        sun_color, ambient = np.zeros(3), np.array([0.03, 0.03, 0.045]) * rng.uniform(0.7, 1.4)
        sky_top, sky_horizon = np.array([0.01, 0.01, 0.03]), np.array([0.06, 0.05, 0.06])
        noise, exposure = rng.uniform(6.0, 12.0), rng.uniform(1.0, 1.5)
    sun = np.array([np.cos(elevation) * np.cos(azimuth), np.cos(elevation) * np.sin(azimuth),
                    np.sin(elevation)])
    return Lighting(name, sun, sun_color, ambient, sky_top, sky_horizon, float(noise), float(exposure))
