"""A headless drawing of the quarter car on the road (numpy only, no display needed)."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from .dynamics import SIGNAL_INDEX

__all__ = ["render_frame", "FRAME_SHAPE"]

FRAME_SHAPE = (300, 240, 3)  # height, width, RGB
_PIXELS_PER_METRE = 600.0    # vertical exaggeration is none: 1 mm = 0.6 px
_ROAD_Y, _WHEEL_Y, _BODY_Y = 260, 200, 95  # rest positions (pixel rows of the centres)

_SKY = (235, 242, 250)
_ROAD = (90, 90, 90)
_WHEEL = (30, 30, 30)
_BODY = (40, 90, 170)
_SPRING = (200, 60, 40)
_DAMPER = (230, 170, 30)


def _box(frame: NDArray[np.uint8], top: float, bottom: float, left: int, right: int,
         colour: tuple[int, int, int]) -> None:
    height = frame.shape[0]
    t = int(np.clip(round(top), 0, height))
    b = int(np.clip(round(bottom), 0, height))
    if b > t:
        frame[t:b, left:right] = colour


def render_frame(signals: NDArray[np.float64], stroke: float) -> NDArray[np.uint8]:
    """RGB frame (FRAME_SHAPE, uint8) of the car in the state given by one row of signals.

    Heights are drawn to scale around their rest positions; the deflection is clamped to the
    stroke so the drawing stays inside the frame.
    """
    frame = np.empty(FRAME_SHAPE, dtype=np.uint8)
    frame[:] = _SKY
    scale = _PIXELS_PER_METRE
    road = signals[SIGNAL_INDEX["road_height"]]
    wheel = signals[SIGNAL_INDEX["wheel_pos"]]
    body = signals[SIGNAL_INDEX["body_pos"]]
    limit = 2.0 * stroke
    road_y = _ROAD_Y - scale * float(np.clip(road, -limit, limit))
    wheel_y = _WHEEL_Y - scale * float(np.clip(wheel, -limit, limit))
    body_y = _BODY_Y - scale * float(np.clip(body, -limit, limit))
    _box(frame, road_y, FRAME_SHAPE[0], 0, FRAME_SHAPE[1], _ROAD)
    _box(frame, wheel_y - 30, min(wheel_y + 30, road_y), 90, 150, _WHEEL)      # tire
    _box(frame, body_y + 25, wheel_y - 30, 85, 95, _SPRING)                      # spring
    _box(frame, body_y + 25, wheel_y - 30, 145, 155, _DAMPER)                    # damper
    _box(frame, body_y - 25, body_y + 25, 40, 200, _BODY)                        # body
    return frame
