"""Procedural textures for the rendered world: rich, non-repeating, seeded.

Structure from motion needs texture that is distinctive everywhere (no repeated pattern a
matcher could confuse): multi-octave colour noise plus random strokes and dots. Images are
H×W×3 uint8 RGB; one texel is one pixel of the returned array.

Texture levels (the perception benchmark's axis): ``rich`` (busy print, features
everywhere), ``medium`` (the same at a third of the contrast and fewer marks), ``weak``
(faint, large blotches and a sparse scatter of small marks: a plastic bottle with little
print) and ``none`` (plain colour).
"""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import NDArray


def _octave_noise(size: int, rng: np.random.Generator, octaves: int = 6) -> NDArray[np.float32]:
    """Sum of bicubically up-sampled white noise at halving scales, in [0, 1], H×W×3."""
    total = np.zeros((size, size, 3), np.float32)
    amplitude = 1.0
    for octave in range(octaves):
        cells = max(2, size >> (octaves - octave + 1))
        coarse = rng.random((cells, cells, 3), dtype=np.float32)
        total += amplitude * cv2.resize(coarse, (size, size), interpolation=cv2.INTER_CUBIC)
        amplitude *= 0.9
    total -= total.min()
    return total / max(float(total.max()), 1e-6)


def rich_texture(size: int, seed: int) -> NDArray[np.uint8]:
    """A size×size colour texture with features at every scale and no repetition."""
    rng = np.random.default_rng(seed)
    image = _octave_noise(size, rng)
    image = np.clip((image - 0.5) * 1.8 + 0.5, 0.0, 1.0)
    canvas = (image * 255).astype(np.uint8)
    n = size * size // 2500
    for _ in range(n):
        colour = tuple(int(c) for c in rng.integers(0, 256, 3))
        x, y = (int(v) for v in rng.integers(0, size, 2))
        if rng.random() < 0.5:
            radius = int(rng.integers(1, max(2, size // 150)))
            cv2.circle(canvas, (x, y), radius, colour, -1, lineType=cv2.LINE_AA)
        else:
            dx, dy = (int(v) for v in rng.integers(-size // 40, size // 40 + 1, 2))
            cv2.line(canvas, (x, y), (x + dx, y + dy), colour, 1 + int(rng.integers(0, 2)),
                     lineType=cv2.LINE_AA)
    return canvas


def table_texture(size: int, seed: int) -> NDArray[np.uint8]:
    """A calmer, wood-like texture for the table: still matchable, less busy than objects."""
    rng = np.random.default_rng(seed)
    noise = _octave_noise(size, rng, octaves=7)[..., 0]
    grain = 0.5 + 0.5 * np.sin(np.linspace(0, 60 * np.pi, size)[None, :] + 8 * noise)
    fine = _octave_noise(size, rng, octaves=8)[..., 1]
    value = 0.3 * grain + 0.7 * fine
    base = np.array([150, 110, 70], np.float32)
    image = base[None, None, :] * (0.6 + 0.6 * value[..., None])
    return np.clip(image, 0, 255).astype(np.uint8)


TEXTURE_LEVELS = ("rich", "medium", "weak", "none")
"""Levels accepted by :func:`object_texture`, from most to least texture."""


def object_texture(level: str, size: int, seed: int) -> NDArray[np.uint8]:
    """A size×size object texture of ``level`` (one of :data:`TEXTURE_LEVELS`)."""
    if level == "rich":
        return rich_texture(size, seed)
    rng = np.random.default_rng(seed)
    base = np.array([190, 172, 150], np.float32)
    if level == "none":
        return np.broadcast_to(base.astype(np.uint8), (size, size, 3)).copy()
    if level == "medium":
        rich = rich_texture(size, seed).astype(np.float32)
        grey = rich.mean(axis=2, keepdims=True)
        image = base + 0.33 * (0.5 * rich + 0.5 * grey - grey.mean())
        return np.clip(image, 0, 255).astype(np.uint8)
    if level == "weak":
        blotches = _octave_noise(size, rng, octaves=3)  # large, soft, low contrast
        image = base * (0.92 + 0.12 * blotches)
        canvas = np.clip(image, 0, 255).astype(np.uint8)
        for _ in range(size * size // 40000):  # sparse small marks
            x, y = (int(v) for v in rng.integers(0, size, 2))
            tone = tuple(int(c) for c in (base * rng.uniform(0.55, 0.8)))
            cv2.circle(canvas, (x, y), int(rng.integers(2, max(3, size // 300))), tone, -1,
                       lineType=cv2.LINE_AA)
        return canvas
    raise ValueError(f"unknown texture level '{level}' (one of {', '.join(TEXTURE_LEVELS)})")
