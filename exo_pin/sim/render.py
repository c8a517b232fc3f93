"""A small software renderer of the sagittal leg for ``render_mode="rgb_array"`` (no display)."""

from __future__ import annotations

import numpy as np

#: Colours (RGB) of the drawn legs.
ACTUAL_COLOUR = (40, 100, 200)
DESIRED_COLOUR = (230, 120, 40)
BACKGROUND = (250, 250, 250)


def _segment(
    image: np.ndarray, a: np.ndarray, b: np.ndarray, colour: tuple[int, int, int], width: float
) -> None:
    h, w, _ = image.shape
    lo = np.floor(np.minimum(a, b) - width).astype(int)
    hi = np.ceil(np.maximum(a, b) + width).astype(int)
    x0, y0 = max(lo[0], 0), max(lo[1], 0)
    x1, y1 = min(hi[0], w - 1), min(hi[1], h - 1)
    if x1 < x0 or y1 < y0:
        return
    ys, xs = np.mgrid[y0 : y1 + 1, x0 : x1 + 1]
    p = np.stack([xs, ys], axis=-1).astype(float)
    d = b - a
    t = np.clip(((p - a) @ d) / max(float(d @ d), 1e-12), 0.0, 1.0)
    dist = np.linalg.norm(p - (a + t[..., None] * d), axis=-1)
    image[y0 : y1 + 1, x0 : x1 + 1][dist <= width] = colour


def draw_leg(
    actual: np.ndarray, desired: np.ndarray | None = None, size: int = 320, extent: float = 1.0
) -> np.ndarray:
    """Draw the leg (hip, knee, ankle points, x forward / z up [m]) as an RGB image.

    Args:
        actual: Points of the simulated leg, shape (3, 2).
        desired: Points of the leg at the desired angles (drawn thinner, behind), or ``None``.
        size: Image side [px].
        extent: Half-width of the drawn square around the hip [m].

    Returns:
        ``uint8`` array of shape (size, size, 3).
    """
    image = np.empty((size, size, 3), dtype=np.uint8)
    image[:] = BACKGROUND
    scale = size / (2.0 * extent)

    def to_px(points: np.ndarray) -> np.ndarray:
        px = np.empty_like(points, dtype=float)
        px[:, 0] = size / 2 + points[:, 0] * scale
        px[:, 1] = size * 0.15 - points[:, 1] * scale
        return px

    if desired is not None:
        d = to_px(np.asarray(desired, dtype=float))
        for i in range(2):
            _segment(image, d[i], d[i + 1], DESIRED_COLOUR, 3.0)
    p = to_px(np.asarray(actual, dtype=float))
    for i in range(2):
        _segment(image, p[i], p[i + 1], ACTUAL_COLOUR, 7.0)
    for point in p:
        _segment(image, point, point, (30, 30, 30), 9.0)
    return image
